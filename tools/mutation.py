"""Mutation testing of orbitgrasp with mutmut: one command, a score per module.

    python tools/mutation.py [--quick] [--module M ...] [--workers N] [--out FILE] [--work DIR]
                             [--report] [--survivors-of RESULTS] [--list]

What is mutated and which tests run is data, in ``tools/mutation.toml`` (one table per module:
its files, optionally only some functions, and its tests). Each module is one mutmut project in
``build/mutation/<module>/`` (a generated ``pyproject.toml`` and links to ``src/`` and
``tests/``), so modules run independently and an interrupted run resumes where it stopped
(mutmut keeps every verdict in ``build/mutation/<module>/mutants/``).

Mutants listed in ``tools/mutation_equivalent.toml`` (each with the reason it cannot change
behaviour) are left out of the score::

    score = killed / (mutants - equivalent - not run)   (timeouts and crashed test runs count as killed)

``--quick`` runs a seeded sample of ``quick_sample`` mutants per module (the CI run), all modules
in one mutmut project (``build/mutation/quick/``: the suite is imported, traced and run clean
once, not once per module), and exits 1 if the sampled kill rate is below ``quick_threshold``; a full run exits 1 if
any module is below ``threshold``. Both write the verdicts to ``--out`` (JSON, default
``build/mutation/results.json``) and print the score table and every survivor's diff.
``--survivors-of RESULTS`` runs again only the mutants that survived in an earlier results file
(after writing tests for them) and merges the verdicts; ``--report`` runs nothing.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import random
import shutil
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "tools" / "mutation.toml"
EQUIVALENT = ROOT / "tools" / "mutation_equivalent.toml"
WORK = ROOT / "build" / "mutation"

KILLED = {1: "killed", 3: "killed", 36: "timeout", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout",
          # the test run crashed (a mutant that hands a solver None: SIGSEGV; SIGABRT; SIGKILL after
          # the CPU limit): the tests did not pass, so the mutant is caught
          -11: "crashed", -6: "crashed", -9: "crashed"}


class MutationToolError(Exception):
    """A configuration or mutmut problem (printed as one line, exit 2)."""


def load_config() -> dict:
    cfg = tomllib.loads(CONFIG.read_text())
    for name, mod in cfg["modules"].items():
        for key in ("files", "tests"):
            if not mod.get(key):
                raise MutationToolError(f"{CONFIG}: modules.{name}.{key} is missing or empty")
        for f in mod["files"]:
            if not (ROOT / f).is_file():
                raise MutationToolError(f"{CONFIG}: modules.{name}.files: no such file {f}")
    return cfg


def load_equivalent() -> list[dict]:
    """The entries of ``tools/mutation_equivalent.toml``: ``function`` (mutmut's name of the
    function, e.g. ``orbitgrasp.analysis.metrics.x__peak``), ``change`` (the mutated line as
    ``mutmut show`` prints it, stripped) and ``reason``. Keyed by the change, not by mutmut's
    mutant number, so that an edit elsewhere in the file does not shift the list."""
    if not EQUIVALENT.is_file():
        return []
    out = tomllib.loads(EQUIVALENT.read_text()).get("equivalent", [])
    for e in out:
        for key in ("function", "change", "reason"):
            if not e.get(key):
                raise MutationToolError(f"{EQUIVALENT}: {e.get('function')}: every entry needs {key!r}")
    return out


def added_lines(diff: str) -> set[str]:
    return {ln[1:].strip() for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")}


def equivalent_entry(name: str, diff: str, equivalent: list[dict]) -> dict | None:
    """The entry that lists this mutant (its function and its mutated line), or None."""
    func = name.rsplit("__mutmut_", 1)[0]
    added = added_lines(diff)
    for e in equivalent:
        if e["function"] == func and e["change"].strip() in added:
            return e
    return None


def module_name(path: str) -> str:
    """``src/orbitgrasp/plants/mujoco.py`` -> ``orbitgrasp.plants.mujoco`` (the prefix of mutmut's mutant names)."""
    p = Path(path).with_suffix("")
    parts = p.parts[1:] if p.parts[0] == "src" else p.parts
    return ".".join(parts)


def mutant_patterns(mod: dict) -> list[str]:
    """mutmut name patterns of the module's mutants: ``pkg.mod.x_func__mutmut_*`` for a function,
    ``pkg.mod.xǁClassǁmethod__mutmut_*`` for a method; every mutant of the files if no
    ``functions`` are given."""
    pats = []
    for f in mod["files"]:
        m = module_name(f)
        funcs = mod.get("functions")
        if not funcs:
            pats.append(f"{m}.*")
            continue
        for fn in funcs:
            if "." in fn:
                cls, meth = fn.split(".", 1)
                pats.append(f"{m}.x\u01c1{cls}\u01c1{meth}__mutmut_*")
            else:
                pats.append(f"{m}.x_{fn}__mutmut_*")
    return pats


def prepare(name: str, mod: dict, cfg: dict, report_only: bool = False) -> Path:
    """The module's mutmut project folder, with its generated configuration."""
    wd = WORK / name
    if report_only:
        return wd
    wd.mkdir(parents=True, exist_ok=True)
    for link in ("src", "tests", *mod.get("also_copy", [])):
        p = wd / link
        if not p.exists():
            p.symlink_to(ROOT / link, target_is_directory=True)
    q = json.dumps
    text = textwrap.dedent(f"""\
        # generated by tools/mutation.py from tools/mutation.toml (module {name}); do not edit
        [tool.mutmut]
        source_paths = ["src/"]
        only_mutate = {q(mod["files"])}
        also_copy = {q(mod.get("also_copy", []))}
        pytest_add_cli_args = ["-p", "no:xdist", "-p", "no:cacheprovider", "-q", "-x"]
        pytest_add_cli_args_test_selection = {q(mod["tests"])}
        timeout_multiplier = {float(cfg.get("timeout_multiplier", 10.0))}
        timeout_constant = 5.0
        disable_mutation_types = {q(cfg.get("disable_mutation_types", []))}
        use_git_change_detection = false
        use_setproctitle = false

        [tool.pytest.ini_options]
        testpaths = ["tests"]
        markers = ["slow: closed-loop missions that take more than a few seconds"]
        """)
    cfg_path = wd / "pyproject.toml"
    if not cfg_path.is_file() or cfg_path.read_text() != text:
        # other files or mutation types: the generated mutants are void (mutmut itself re-runs
        # the mutants whose tests or selection changed)
        keys = ("only_mutate", "disable_mutation_types")
        old = cfg_path.read_text().splitlines() if cfg_path.is_file() else []
        if [ln for ln in old if ln.startswith(keys)] != [ln for ln in text.splitlines() if ln.startswith(keys)]:
            shutil.rmtree(wd / "mutants", ignore_errors=True)
        cfg_path.write_text(text)
    return wd


def mutmut(wd: Path, args: list[str], workers: int, capture: bool = False) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "mutmut", *args]
    if args[0] == "run":
        cmd[4:4] = ["--max-children", str(workers)]
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run(cmd, cwd=wd, env=env, text=True, capture_output=capture)


def generate(wd: Path, workers: int = 1) -> None:
    """Write the mutants and their meta files without running anything (for sampling)."""
    code = (
        "from mutmut.__main__ import copy_src_dir, copy_also_copy_files, setup_source_paths, create_mutants\n"
        "from mutmut.configuration import config\n"
        "import os\n"
        "config(); os.makedirs('mutants', exist_ok=True)\n"
        "copy_src_dir(); copy_also_copy_files(); setup_source_paths(); create_mutants(%d)\n" % workers
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=wd, text=True, capture_output=True)
    if r.returncode != 0:
        raise MutationToolError(f"mutmut could not generate the mutants in {wd}: {r.stderr.strip().splitlines()[-1:]}")


def show_all(wd: Path, names: list[str], files: list[str]) -> dict[str, str]:
    """``mutmut show`` of every name (mutants of ``files``), in one process (one ``mutmut show``
    each took 1-3 s: most of a module's run once it had a hundred survivors)."""
    if not names:
        return {}
    by_module = {module_name(f): f for f in files}
    jobs = {n: next((f for m, f in by_module.items() if n.startswith(m + ".")), None) for n in names}
    code = (
        "import json, sys\n"
        "from mutmut.configuration import config\n"
        "from mutmut.mutation.diff_apply import get_diff_for_mutant\n"
        "config()\n"
        "jobs = json.loads(sys.stdin.read()); out = {}\n"
        "for n, path in jobs.items():\n"
        "    try:\n"
        "        out[n] = get_diff_for_mutant(n, path=path)\n"
        "    except Exception as exc:\n"
        "        out[n] = f'(no diff: {type(exc).__name__}: {exc})'\n"
        "print(json.dumps(out))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=wd, input=json.dumps(jobs), text=True, capture_output=True)
    if r.returncode != 0:
        raise MutationToolError(f"mutmut could not show the mutants in {wd}: {r.stderr.strip().splitlines()[-1:]}")
    return {k: v.strip() for k, v in json.loads(r.stdout).items()}


def verdicts(wd: Path, mod: dict) -> dict[str, int | None]:
    """Exit code of every mutant of the module's files (``None``: not run yet)."""
    out: dict[str, int | None] = {}
    for f in mod["files"]:
        meta = wd / "mutants" / (f + ".meta")
        if meta.is_file():
            out.update(json.loads(meta.read_text())["exit_code_by_key"])
    pats = mutant_patterns(mod)
    skip = mutant_patterns({"files": mod["files"], "functions": mod["exclude_functions"]}) if mod.get("exclude_functions") else []
    return {k: v for k, v in out.items()
            if any(fnmatch.fnmatchcase(k, p) for p in pats) and not any(fnmatch.fnmatchcase(k, p) for p in skip)}


def status(code: int | None) -> str:
    if code is None:
        return "not run"
    if code in KILLED:
        return KILLED[code]
    return {0: "survived", 5: "no tests", 33: "no tests", 34: "skipped"}.get(code, f"suspicious ({code})")


def quick_sample(name: str, names: list[str], cfg: dict) -> list[str]:
    rng = random.Random(f"{cfg.get('quick_seed', 0)}:{name}")
    return sorted(rng.sample(sorted(names), min(int(cfg.get("quick_sample", 10)), len(names))))


def run_quick(chosen: list[str], mods: dict, cfg: dict, workers: int, equivalent: list[dict]) -> list[dict]:
    """The CI run: one mutmut project for all chosen modules (their files and the union of their
    tests), so the suite is imported, traced and run clean once, not once per module; the same
    seeded sample of each module's mutants as a per-module run would take; scored per module."""
    files = list(dict.fromkeys(f for m in chosen for f in mods[m]["files"]))
    tests = list(dict.fromkeys(t for m in chosen for t in mods[m]["tests"]))
    also = list(dict.fromkeys(a for m in chosen for a in mods[m].get("also_copy", [])))
    merged = {"files": files, "tests": tests, "also_copy": also}
    wd = prepare("quick", merged, cfg)
    t0 = time.monotonic()
    # always from a fresh copy: mutmut keeps a mutated file whose copy is newer than the source,
    # so a source changed while an earlier run was copying (a merge) would stay stale
    shutil.rmtree(wd / "mutants", ignore_errors=True)
    generate(wd, workers)
    picked = {}
    for name in chosen:
        sel = list(verdicts(wd, mods[name]))
        if not sel:
            raise MutationToolError(f"module {name}: no mutants match its files and functions")
        picked[name] = quick_sample(name, sel, cfg)
    every = sorted({k for v in picked.values() for k in v})
    log = wd / "last_run.log"
    r = mutmut(wd, ["run", *every], workers, capture=True)
    log.write_text(r.stdout + "\n" + r.stderr)
    if r.returncode != 0 and not any(c is not None for m in chosen for c in verdicts(wd, mods[m]).values()):
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise MutationToolError(f"mutmut failed for the quick run (see {log}): {tail[0]}")
    seconds = round(time.monotonic() - t0, 1)
    out = []
    for name in chosen:
        res = run_module(name, mods[name], cfg, False, workers, equivalent, report_only=True, wd=wd, names=picked[name])
        res["seconds"] = seconds
        out.append(res)
    return out


def run_module(name: str, mod: dict, cfg: dict, quick: bool, workers: int, equivalent: dict,
               report_only: bool = False, earlier: dict | None = None, wd: Path | None = None,
               names: list[str] | None = None) -> dict:
    """Run (or, ``report_only``, only score) one module; ``names``: score only these mutants of
    the project in ``wd`` (the quick run's)."""
    wd = wd or prepare(name, mod, cfg, report_only)
    t0 = time.monotonic()
    if not report_only:
        generate(wd, workers)
    selected = sorted(names if names is not None else verdicts(wd, mod))
    if not selected:
        raise MutationToolError(f"module {name}: no mutants match its files and functions")
    if earlier is not None:
        # --survivors-of: only what an earlier run left alive, against today's tests
        keep = {k: v for k, v in earlier["verdicts"].items() if k in selected}
        # (survivors now listed as equivalent need no run: their diff is in the earlier file)
        known = {k for k, d in earlier.get("survivors", {}).items() if equivalent_entry(k, d, equivalent)}
        known |= set(earlier.get("equivalent_mutants", {}))
        selected = sorted(k for k, v in keep.items() if v not in ("killed", "timeout", "crashed") and k not in known)
        if not selected:
            r = dict(earlier, seconds=0.0)
            return r
    if quick:
        selected = quick_sample(name, selected, cfg)
    log = wd / "last_run.log"
    if not report_only:
        r = mutmut(wd, ["run", *selected], workers, capture=True)
        log.write_text(r.stdout + "\n" + r.stderr)
    v = verdicts(wd, mod)
    v = {k: v.get(k) for k in selected}
    if earlier is not None:
        later = {k: status(c) for k, c in v.items()}
    if not report_only and r.returncode != 0 and not any(c is not None for c in v.values()):
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise MutationToolError(f"mutmut failed for module {name} (see {log}): {tail[0]}")
    rows = {k: status(c) for k, c in sorted(v.items())}
    if earlier is not None:
        rows = {**{k: st for k, st in keep.items()}, **later}
        rows = dict(sorted(rows.items()))
    diffs, eq = {}, {}
    caught = ("killed", "timeout", "crashed")
    known = (earlier or {}).get("survivors", {})
    shown = show_all(wd, [k for k, st in rows.items() if st not in (*caught, "not run") and not known.get(k)], mod["files"])
    for k, st in rows.items():
        if st not in (*caught, "not run"):
            d = known.get(k) or shown[k]
            e = equivalent_entry(k, d, equivalent)
            if e is not None and st == "survived":
                eq[k] = e["reason"]
            else:
                diffs[k] = d
    # mutants not run yet (an interrupted run) are reported, not scored
    not_run = [k for k, st in rows.items() if st == "not run"]
    for k in not_run:
        diffs.pop(k, None)
    counted = {k: s for k, s in rows.items() if k not in eq and s != "not run"}
    killed = sum(s in caught for s in counted.values())
    survivors = list(diffs)
    n = len(counted)
    return {
        "module": name,
        "files": mod["files"],
        "mutants": len(rows),
        "equivalent": len(eq),
        "not_run": len(not_run),
        "killed": killed,
        "survived": len(survivors),
        "score": killed / n if n else None,
        "seconds": round(time.monotonic() - t0, 1),
        "verdicts": rows,
        "survivors": diffs,
        "equivalent_mutants": eq,
    }


def table(results: list[dict]) -> str:
    lines = ["| module | mutants | equivalent | killed | survived | not run | score |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        s = "-" if r["score"] is None else f"{100 * r['score']:.1f} %"
        lines.append(f"| {r['module']} | {r['mutants']} | {r['equivalent']} | {r['killed']} | {r['survived']} "
                     f"| {r['not_run']} | {s} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    global WORK
    ap = argparse.ArgumentParser(prog="python tools/mutation.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a seeded sample of each module's mutants (the CI run)")
    ap.add_argument("--module", action="append", metavar="M", help="only this module of tools/mutation.toml (repeatable)")
    ap.add_argument("--workers", type=int, default=1, help="mutmut's parallel children (default 1)")
    ap.add_argument("--out", type=Path, default=None, help="JSON verdicts (default WORK/results.json)")
    ap.add_argument("--work", type=Path, default=None, help="mutmut's project folders (default build/mutation)")
    ap.add_argument("--list", action="store_true", help="list the modules and exit")
    ap.add_argument("--survivors-of", type=Path, metavar="RESULTS", help="run again only the mutants that survived in RESULTS (a results JSON), against the current tests")
    ap.add_argument("--report", action="store_true", help="run nothing: the table and survivors of the last runs")
    a = ap.parse_args(argv)
    WORK = (a.work or WORK).resolve()
    a.out = a.out or WORK / "results.json"
    try:
        cfg = load_config()
        equivalent = load_equivalent()
        mods = cfg["modules"]
        if a.list:
            for k, m in mods.items():
                print(f"{k}: {', '.join(m['files'])}; tests: {' '.join(m['tests'])}")
            return 0
        chosen = a.module or list(mods)
        unknown = [m for m in chosen if m not in mods]
        if unknown:
            raise MutationToolError(f"--module: unknown module {unknown[0]!r} (known: {', '.join(mods)})")
        if a.workers < 1:
            raise MutationToolError("--workers: expected a positive integer")
        results = []
        if a.quick and not a.report and not a.survivors_of:
            print(f"== quick: {', '.join(chosen)} in one mutmut project", flush=True)
            results = run_quick(chosen, mods, cfg, a.workers, equivalent)
            for r in results:
                print(f"   {r['module']}: {r['killed']} killed of {r['mutants'] - r['equivalent'] - r['not_run']} "
                      f"({r['equivalent']} equivalent, {r['not_run']} not run)", flush=True)
            chosen = []
        for name in chosen:
            print(f"== {name}: {', '.join(mods[name]['files'])}", flush=True)
            earlier = None
            if a.survivors_of:
                old = {m["module"]: m for m in json.loads(a.survivors_of.read_text())["modules"]}
                if name not in old:
                    continue
                earlier = old[name]
            r = run_module(name, mods[name], cfg, a.quick, a.workers, equivalent, report_only=a.report, earlier=earlier)
            print(f"   {r['killed']} killed of {r['mutants'] - r['equivalent'] - r['not_run']} ({r['equivalent']} equivalent, "
                  f"{r['not_run']} not run), {r['seconds']} s", flush=True)
            results.append(r)
    except MutationToolError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    a.out.parent.mkdir(parents=True, exist_ok=True)
    total_k = sum(r["killed"] for r in results)
    total_n = sum(r["mutants"] - r["equivalent"] - r["not_run"] for r in results)
    summary = {"quick": a.quick, "killed": total_k, "counted": total_n,
               "score": total_k / total_n if total_n else None, "modules": results}
    a.out.write_text(json.dumps(summary, indent=1))
    for r in results:
        for k, d in r["survivors"].items():
            print(f"\n-- survived: {k}\n{d}")
    print()
    print(table(results))
    print(f"\nall: {total_k} of {total_n} killed ({100 * total_k / max(total_n, 1):.1f} %); verdicts in {a.out}")
    if a.quick:
        thr = float(cfg.get("quick_threshold", 0.8))
        if total_n and total_k / total_n < thr:
            print(f"FAIL: sampled kill rate {total_k / total_n:.2f} < quick_threshold {thr}")
            return 1
    else:
        thr = float(cfg.get("threshold", 0.9))
        low = [r["module"] for r in results if r["score"] is not None and r["score"] < thr]
        if low:
            print(f"FAIL: below threshold {thr}: {', '.join(low)}")
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
