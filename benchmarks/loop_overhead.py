"""Per-step cost of the mission loop outside the controller, on the SIM scenario.

    python benchmarks/loop_overhead.py [--src SRC] [--baseline SRC] [--rounds N] [--duration S] [--json OUT]

Times, in µs per call (median over blocks of 100 calls, 5,000 calls per piece):
``MujocoPlant.measure`` (before and after the grasp), ``SensorModel.apply`` (ideal sensors),
``MujocoPlant.apply``, ``MujocoPlant.step``, ``MujocoPlant.capture_check`` and one log row
(``mission._record``); then the whole loop outside the controller (``run_mission`` with the
controller replaced by a replay of its recorded commands, µs per control step) and the wall time
of the mission itself (s, loop only: ``MissionResult.wall_time``).

It runs on the ``orbitgrasp`` package under ``--src`` (default: this checkout's ``src``);
``--baseline SRC`` also runs it on the package under ``SRC`` (e.g. the ``src`` folder of a
worktree of another revision) and prints both columns. Each round runs the baseline, then the
other, each in a fresh process; the table shows medians over the rounds (``--json``: every round).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

CALLS, BLOCK = 5000, 100
SRC = Path(__file__).resolve().parents[1] / "src"
ROWS = [
    ("measure_approach_us", "measure (approach), µs"),
    ("measure_grasped_us", "measure (grasped), µs"),
    ("sensors_apply_us", "SensorModel.apply (ideal), µs"),
    ("apply_us", "apply, µs"),
    ("step_us", "step (mj_step + mj_forward), µs"),
    ("capture_check_us", "capture_check, µs"),
    ("record_row_us", "_record (one log row), µs"),
    ("loop_outside_controller_us", "loop outside controller, µs/step"),
    ("mission_wall_s", "mission wall time, s"),
]


def _per_call_us(fn, calls: int = CALLS, block: int = BLOCK) -> float:
    """Median over blocks of ``block`` calls of the mean time of one call of ``fn`` (µs)."""
    pc = time.perf_counter
    means = []
    for _ in range(calls // block):
        t0 = pc()
        for _ in range(block):
            fn()
        means.append((pc() - t0) / block * 1e6)
    return statistics.median(means)


def bench_pieces(scenario) -> dict:
    """The loop pieces one at a time, on plants at the initial state."""
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.mission import Recorder, _record, build_plant
    from orbitgrasp.sensing.noise import SensorModel

    out = {}
    plant = build_plant(scenario)
    ctrl = UnifiedController.from_scenario(scenario)
    meas = plant.measure()
    cmd = ctrl.step(meas)
    out["measure_approach_us"] = _per_call_us(plant.measure)
    sensors = SensorModel(scenario.spec.sensors)
    out["sensors_apply_us"] = _per_call_us(lambda: sensors.apply(meas))
    out["apply_us"] = _per_call_us(lambda: plant.apply(cmd))
    out["capture_check_us"] = _per_call_us(plant.capture_check)
    rec = Recorder(CALLS + 2, 1)
    out["record_row_us"] = _per_call_us(lambda: _record(rec, plant, ctrl, meas, cmd))
    out["step_us"] = _per_call_us(plant.step)
    grasped = build_plant(scenario)
    grasped.close_grasp()
    out["measure_grasped_us"] = _per_call_us(grasped.measure)
    return out


def bench_missions(scenario, duration: float) -> dict:
    """The mission with the controller, then replayed without it (its commands and step infos
    recorded during the first run: the plant is deterministic, so the replay flies the same
    trajectory)."""
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.mission import run_mission

    class Recording(UnifiedController):
        trace: list
        replay = None

        def step(self, m):
            if self.replay is not None:
                cmd, self.info, self.phase = next(self.replay)
                return cmd
            cmd = super().step(m)
            self.trace.append((cmd, self.info, self.phase))
            return cmd

    ctrl = Recording.from_scenario(scenario)
    ctrl.trace = []
    real = run_mission(scenario, controller=ctrl, duration=duration)
    walls = []
    for _ in range(3):
        ctrl.replay = iter(ctrl.trace)
        replayed = run_mission(scenario, controller=ctrl, duration=duration)
        walls.append(replayed.wall_time)
    assert replayed.metrics["capture_time_s"] == real.metrics["capture_time_s"], "the replay diverged"
    return {"mission_wall_s": real.wall_time, "loop_outside_controller_us": statistics.median(walls) / len(ctrl.trace) * 1e6}


def worker(duration: float) -> dict:
    from orbitgrasp.scenario import load_scenario

    scenario = load_scenario("sim")
    return {**bench_pieces(scenario), **bench_missions(scenario, duration)}


def _run_worker(src: Path, duration: float) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, __file__, "--worker", "--duration", str(duration)]
    res = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=SRC, help="src folder of the orbitgrasp to time")
    ap.add_argument("--baseline", type=Path, help="src folder of the orbitgrasp to compare with")
    ap.add_argument("--rounds", type=int, default=3, help="fresh processes per version")
    ap.add_argument("--duration", type=float, default=25.0, help="simulated mission time (s)")
    ap.add_argument("--json", type=Path, help="write every round's results here")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.duration)))
        return 0
    versions = ({"baseline": args.baseline.resolve()} if args.baseline else {}) | {"this": args.src.resolve()}
    runs = {name: [] for name in versions}
    for r in range(args.rounds):
        for name, src in versions.items():
            print(f"round {r + 1}/{args.rounds}: {name} ...", file=sys.stderr)
            runs[name].append(_run_worker(src, args.duration))
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))
    med = {name: {k: statistics.median(run[k] for run in rs) for k, _ in ROWS} for name, rs in runs.items()}
    header = f"{'piece':36s}" + "".join(f"{name:>12s}" for name in versions)
    if args.baseline:
        header += f"{'ratio':>8s}"
    print(header)
    for key, label in ROWS:
        line = f"{label:36s}" + "".join(f"{med[name][key]:12.2f}" for name in versions)
        if args.baseline:
            line += f"{med['this'][key] / med['baseline'][key]:8.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
