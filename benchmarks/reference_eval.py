"""Per-call cost and agreement of the approach references (``orbitgrasp.reference``).

    python benchmarks/reference_eval.py [--baseline SRC_OR_REV] [--calls N] [--rounds K] [--compiled]

For the SIM and HIL scenarios the references are built as the controller builds them at the
start of the approach (``UnifiedController._start_approach``), from the scenario's initial
state. ``--baseline`` names another version of ``orbitgrasp/reference.py`` and
``orbitgrasp/spatial.py``: the ``src`` directory of another checkout (e.g. a git worktree) or a
git revision of this repository (e.g. ``HEAD~1``). Both files are loaded as a separate package,
so the two versions run side by side in one process. Without it only the current code is timed.

Printed per scenario and function:

* timing: median wall time per call (us) at the controller's 1 kHz cadence, ``--calls`` calls
  along the approach ``[t0, t0 + t_a)`` and as many after ``t0 + t_a`` (``approach`` is timed in
  both regimes). Baseline and current run alternately, ``--rounds`` times each, and the smallest
  median of the rounds is reported (the machine may be shared).
* agreement (with ``--baseline``): over 20,000 times spanning ``t < t0``, the approach, after
  ``t_a`` and beyond the prediction horizon (plus the segment boundaries of the dense output),
  the largest absolute difference of any output component, the largest difference relative to
  the size of that output (``max|new - old| / max|old|`` per returned vector or matrix) and the
  share of calls whose outputs are all equal (``==``, so 0.0 and -0.0 count as equal).
* with ``--compiled``: the compiled evaluation (``reference.CompiledApproach``, csrc/reference.hpp)
  of the approach and joint references per step, one call per step and one ``fill`` per block of
  10 steps (as ``fastloop`` asks for them), against this checkout's float code, and the largest
  difference between the two over the same comparison times.
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MODULE_FILES = ("reference.py", "spatial.py")


def load_reference_module(src_or_rev: str, name: str):
    """``orbitgrasp.reference`` of another version, imported as ``<name>.reference``."""
    pkg_dir = Path(src_or_rev) / "orbitgrasp"
    if pkg_dir.is_dir():
        return _import_package_module(pkg_dir, name)
    with tempfile.TemporaryDirectory(prefix="reference_baseline_") as tmp:  # a git revision
        for f in MODULE_FILES:
            text = subprocess.run(
                ["git", "-C", str(REPO), "show", f"{src_or_rev}:src/orbitgrasp/{f}"],
                check=True, capture_output=True, text=True,
            ).stdout
            (Path(tmp) / f).write_text(text)
        return _import_package_module(Path(tmp), name)


def _import_package_module(pkg_dir: Path, name: str):
    """``pkg_dir/reference.py`` imported as ``<name>.reference`` (with ``pkg_dir/spatial.py``)."""
    pkg = types.ModuleType(name)
    pkg.__path__ = [str(pkg_dir)]
    sys.modules[name] = pkg
    return importlib.import_module(f"{name}.reference")


def approach_inputs(scenario_name: str) -> dict:
    """Constructor arguments of the references, as ``UnifiedController._start_approach`` forms
    them from the first measurement (the scenario's initial state, at t = 0)."""
    from orbitgrasp.control.unified import config_from_scenario
    from orbitgrasp.scenario import load_scenario
    from orbitgrasp.spatial import quat_xyzw_from_rotation

    sc = load_scenario(scenario_name)
    cfg = config_from_scenario(sc)
    t0, c, ee0 = 0.0, sc.client, sc.ee_pose0
    return {
        "predictor": (c.body.inertia, c.grasp_rotation, c.grasp_translation, t0, sc.client_position0,
                      quat_xyzw_from_rotation(sc.client_rotation0), sc.client_twist0, cfg.prediction_horizon),
        "approach": (np.array(ee0.rotation), np.array(ee0.translation), cfg.approach_time),
        "joints": (sc.q0_arm, cfg.q_grasp, cfg.approach_time, t0),
        "t0": t0, "t_a": cfg.approach_time, "horizon": cfg.prediction_horizon,
    }


def build(mod, inp: dict) -> dict:
    """The callables under test, built from one version of the module."""
    pred = mod.ClientMotionPredictor(*inp["predictor"])
    traj = mod.ApproachTrajectory(pred, *inp["approach"])
    joints = mod.JointTrajectory(*inp["joints"])
    return {"approach": traj, "grasp": pred.grasp, "client": pred.client, "joints": joints, "_pred": pred}


def outputs(result) -> tuple[np.ndarray, ...]:
    """The arrays of one call's result (FrameMotion or joint tuple)."""
    if isinstance(result, tuple):
        return result
    return result.R, result.p, result.v, result.a


def comparison_times(inp: dict, pred, n: int = 20_000) -> list[float]:
    """Increasing times over all regimes, the approach most densely (s)."""
    t0, ta, hz = inp["t0"], inp["t_a"], inp["horizon"]
    parts = [
        np.linspace(t0 - 5.0, t0, n // 10, endpoint=False),
        np.linspace(t0, t0 + ta, n // 2),
        np.linspace(t0 + ta, t0 + hz, n // 4),
        np.linspace(t0 + hz, t0 + hz + 20.0, n - n // 10 - n // 2 - n // 4),
        t0 + pred._sol.t,  # the dense output's segment boundaries
        [t0 + ta],
    ]
    return sorted(float(t) for t in np.concatenate(parts))


def compare(old: dict, new: dict, times: list[float]) -> dict:
    """Largest absolute and relative differences and the share of identical calls, per function."""
    res = {}
    for key in ("approach", "grasp", "client", "joints"):
        abs_max = rel_max = 0.0
        same = 0
        for t in times:
            a, b = outputs(old[key](t)), outputs(new[key](t))
            equal = True
            for x, y in zip(a, b):
                d = float(np.max(np.abs(y - x)))
                abs_max = max(abs_max, d)
                scale = float(np.max(np.abs(x)))
                rel_max = max(rel_max, d / scale if scale > 0.0 else d)
                equal = equal and np.array_equal(x, y)
            same += equal
        res[key] = (abs_max, rel_max, same / len(times))
    return res


def median_us(fn, times: list[float]) -> float:
    """Median wall time per call of ``fn(t)`` over ``times`` (us)."""
    pc = time.perf_counter
    samples = []
    for t in times:
        start = pc()
        fn(t)
        samples.append(pc() - start)
    return float(np.median(samples)) * 1e6


def timing(mods: dict, inp: dict, calls: int, rounds: int) -> dict:
    """Smallest round median (us) per version, function and regime."""
    t0, ta = inp["t0"], inp["t_a"]
    dt = 1e-3  # the controller's period
    during = [t0 + k * dt for k in range(calls)]
    after = [t0 + ta + k * dt for k in range(calls)]
    cases = [("approach", "t < t_a", during), ("approach", "t > t_a", after), ("grasp", "t < t_a", during),
             ("client", "t < t_a", during), ("joints", "t < t_a", during), ("joints", "t > t_a", after)]
    best: dict = {}
    for _ in range(rounds):
        for version, mod in mods.items():
            for key, regime, times in cases:
                fn = build(mod, inp)[key]  # fresh objects: no state carried between cases
                us = median_us(fn, times)
                k = (key, regime, version)
                best[k] = min(best.get(k, np.inf), us)
    return best


def compiled_section(inp: dict, calls: int, rounds: int) -> None:
    """The compiled evaluation (reference.CompiledApproach, csrc/reference.hpp) against the float
    code of this checkout: the approach and joint references together, per step, one call per step
    and one ``fill`` per block of 10 steps (as the compiled mission loop asks for them), and their
    agreement over the comparison times."""
    import orbitgrasp.reference as current
    from orbitgrasp.control import compiled

    objs = build(current, inp)
    ca = current.CompiledApproach.build(compiled._core, objs["approach"], objs["joints"])
    if ca is None:
        print("compiled: orbitgrasp._core has no ApproachReference (rebuild the core)")
        return
    t0, n = inp["t0"], objs["joints"].q0.shape[0]
    during = [t0 + k * 1e-3 for k in range(calls)]
    blocks = [np.array(during[i:i + 10]) for i in range(0, len(during) - 9, 10)]
    out = (np.empty((10, 3, 3)), np.empty((10, 3)), np.empty((10, 6)), np.empty((10, 6)),
           np.empty((10, n)), np.empty((10, n)), np.empty((10, n)))
    best = {}
    for _ in range(rounds):
        for label, fn, times, per in (
                ("float code", lambda t: (objs["approach"](t), objs["joints"](t)), during, 1),
                ("compiled, per call", ca, during, 1),
                ("compiled, fill of 10", lambda b: ca.fill(b, *out), blocks, 10)):
            best[label] = min(best.get(label, np.inf), median_us(fn, times) / per)
    print("approach + joints per step (t < t_a), us:")
    for label, us in best.items():
        print(f"  {label:<22}{us:9.2f}  ({best['float code'] / us:5.1f}x)")
    worst, same, times = 0.0, 0, comparison_times(inp, objs["_pred"])
    for t in times:
        f, *q = ca(t)
        a = outputs(objs["approach"](t)) + tuple(objs["joints"](t))
        b = (f.R, f.p, f.v, f.a, *q)
        d = max(float(np.max(np.abs(x - y))) for x, y in zip(a, b))
        worst, same = max(worst, d), same + (d == 0.0)
    print(f"  agreement over {len(times)} times: max abs diff {worst:.2e}, identical {same / len(times):.1%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", help="src directory of another checkout, or a git revision")
    ap.add_argument("--calls", type=int, default=20_000, help="timed calls per case and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compiled", action="store_true",
                    help="also time the compiled evaluation (csrc/reference.hpp) against this checkout's float code")
    args = ap.parse_args()

    import orbitgrasp.reference as current

    mods = {"current": current}
    if args.baseline:
        mods = {"baseline": load_reference_module(args.baseline, "_baseline_orbitgrasp"), **mods}

    for scenario_name in ("sim", "hil"):
        inp = approach_inputs(scenario_name)
        print(f"\n== {scenario_name.upper()}: t0 = {inp['t0']} s, t_a = {inp['t_a']} s, horizon = {inp['horizon']} s")
        best = timing(mods, inp, args.calls, args.rounds)
        cols = list(mods)
        head = "".join(f"{c + ' us':>13}" for c in cols) + ("      speedup" if len(cols) == 2 else "")
        print(f"{'function':<10}{'regime':<9}{head}")
        for key, regime in dict.fromkeys((k[0], k[1]) for k in best):
            vals = [best[(key, regime, c)] for c in cols]
            line = "".join(f"{v:13.2f}" for v in vals)
            if len(cols) == 2:
                line += f"{vals[0] / vals[1]:12.1f}x"
            print(f"{key:<10}{regime:<9}{line}")
        if args.baseline:
            old, new = build(mods["baseline"], inp), build(mods["current"], inp)
            times = comparison_times(inp, new["_pred"])
            print(f"agreement over {len(times)} times in [{times[0]:.1f}, {times[-1]:.1f}] s:")
            print(f"{'function':<10}{'max abs diff':>14}{'max rel diff':>14}{'identical':>11}")
            for key, (d_abs, d_rel, same) in compare(old, new, times).items():
                print(f"{key:<10}{d_abs:14.2e}{d_rel:14.2e}{same:10.1%}")
        if args.compiled:
            compiled_section(inp, args.calls, args.rounds)


if __name__ == "__main__":
    main()
