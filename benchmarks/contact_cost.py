"""The cost of contacts and clearance per control step (issue 14), SIM through the compiled loop.

    python benchmarks/contact_cost.py [--duration S] [--rounds N]

Flies the first ``S`` simulated seconds of SIM (default 30: the approach, the capture, 10 s of
stabilization) ``N`` times each way, alternating: the plant as it is (MuJoCo's contact
detection while some pair is within 5 cm, the clearance of every pair after every step, the grasp
pair's exemption) and the plant without either (contact detection off, no clearance: the plant
before issue 14). Prints the process CPU time per control step (us), which a shared machine
changes less than the wall time, and the difference.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco

from orbitgrasp.mission import build_plant, run_mission
from orbitgrasp.scenario import load_scenario


def once(sc, duration: float, monitor: bool) -> float:
    plant = build_plant(sc)
    if not monitor:  # no contact detection, no clearance
        plant.monitor_clearance = False
        plant.switch_contacts = lambda: None
        plant.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    c0 = time.process_time()
    r = run_mission(sc, plant=plant, duration=duration)
    steps = r.metrics["compiled_loop_steps"] + r.metrics["python_loop_steps"]
    return (time.process_time() - c0) / steps * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)
    sc = load_scenario("sim")
    run_mission(sc, duration=1.0)  # (imports, first compiled calls)
    res = {False: [], True: []}
    for _ in range(a.rounds):
        for monitor in (False, True):
            res[monitor].append(once(sc, a.duration, monitor))
    off, on = statistics.median(res[False]), statistics.median(res[True])
    print("without contacts and clearance:", ", ".join(f"{x:.1f}" for x in res[False]), "us per step (CPU)")
    print("with contacts and clearance:   ", ", ".join(f"{x:.1f}" for x in res[True]), "us per step (CPU)")
    print(f"cost: {on - off:.1f} us per step ({(on - off) / off * 100:.0f} %), medians")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
