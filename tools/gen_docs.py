"""Regenerate the reference pages (docs/scenario-reference.md, docs/campaign-reference.md,
docs/log.md) from the code: ``python tools/gen_docs.py``; ``--check`` only reports stale pages
(exit 1), as tests/test_docs.py does. See orbitgrasp.docsgen."""

from __future__ import annotations

import sys
from pathlib import Path

from orbitgrasp import docsgen

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    if "--check" in argv:
        bad = docsgen.stale(ROOT)
        for rel in bad:
            print(f"{rel}: stale (run python tools/gen_docs.py)", file=sys.stderr)
        return 1 if bad else 0
    for p in docsgen.write(ROOT):
        print(p.relative_to(ROOT))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
