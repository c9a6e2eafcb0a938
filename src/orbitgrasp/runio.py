"""A run's output folder: writing it completely, or marking it incomplete with the reason.

Layout of ``DIR``::

    log.parquet        time series (every column of the mission log; readable without orbitgrasp)
    metrics.json       the Table III metrics and more (see analysis/metrics.py)
    scenario.toml      the scenario file as given; scenario.json: as resolved (validated, overrides)
    fig5_tasks.png, fig6_momentum.png
    STATUS             "complete" (or "complete: <why the mission ended early>", e.g. a collision),
                       or "incomplete: <reason>" while writing / after a failure
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np

from .errors import OrbitgraspError, OutputExistsError


def new_run_dir(root: Path, name: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{name}-{stamp}"
    out, k = base, 1
    while out.exists():
        k += 1
        out = Path(f"{base}-{k}")
    return out


def ensure_folder(out: Path, flag: str = "--out") -> Path:
    """Create the folder ``out`` (and its parents) if needed and check that files can be written
    in it; a user's mistake (``out`` is a file, a parent is read-only, ...) raises
    :class:`~orbitgrasp.errors.OrbitgraspError` naming ``flag``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OrbitgraspError(f"{flag} {out}: exists and is not a folder (name a folder)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".orbitgrasp-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OrbitgraspError(f"{flag} {out}: cannot write there ({exc.strerror or exc})") from None
    return out


def prepare_out_dir(out: Path, force: bool, flag: str = "--out") -> Path:
    """Create ``out``; refuse to overwrite an existing run unless ``force``."""
    out = Path(out)
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutputExistsError(f"{out}: the folder exists and is not empty (use --force to overwrite)")
        try:
            shutil.rmtree(out)
        except OSError as exc:
            raise OrbitgraspError(f"{flag} {out}: cannot remove the old folder ({exc.strerror or exc})") from None
    ensure_folder(out, flag)
    mark(out, "incomplete: running")
    return out


def mark(out: Path, status: str) -> None:
    (Path(out) / "STATUS").write_text(status + "\n")


def status(out: Path) -> str:
    p = Path(out) / "STATUS"
    return p.read_text().strip() if p.exists() else "unknown"


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating,)):
        x = float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def write_text(path: Path, text: str) -> Path:
    """Write a file atomically (a temporary file renamed): readers never see half of it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


def write_json(path: Path, data: dict) -> None:
    write_text(path, json.dumps(_jsonable(data), indent=2, sort_keys=False) + "\n")


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())
