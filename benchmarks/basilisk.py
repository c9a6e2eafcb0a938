"""The Basilisk engine against the MuJoCo plant on SIM (issue 19): parity and realtime factors.

    python benchmarks/basilisk.py --json basilisk.json [--duration S] [--segment S] [--orbit] [--integrator RK2]

Keys of the JSON file:
  realtime_factor         {mujoco_python, mujoco_compiled, basilisk}: lists, one per repetition,
                          of simulated s per wall s over ``--segment`` seconds of SIM flown back to
                          back by each loop (the same load conditions for the three)
  basilisk_to_python_loop the median ratio of Basilisk's realtime factor to the MuJoCo Python loop's
  mission                 {mujoco, basilisk[, basilisk_leo]}: the metrics of SIM over ``--duration``
                          (default the scenario's 130 s); with ``--orbit``, also in a 500 km circular
                          orbit (51.6 deg) on Basilisk
  parity                  {capture_time_s_difference, approach error ratios, post-grasp ratio and
                          settling differences (relative)} between the two engines
  orbit_effect            {at_time_s, client_drift_over_approach_m, base_drift_over_approach_m,
                          max_gravity_gradient_torque_Nm}: positions in W at the end of the approach
                          (or of the run), orbit minus no orbit (with --orbit)
  cpu_realtime_factor     as realtime_factor, simulated s per CPU s of this process (what a busy
                          shared machine changes less)
  integrator              Basilisk's ([simulation] basilisk_integrator, --integrator)
  machine                 cpu count, load average at the start, versions
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the results to this file")
    ap.add_argument("--duration", type=float, default=None, help="mission length, s (default: the scenario's)")
    ap.add_argument("--segment", type=float, default=10.0, help="length of the back-to-back timing runs, s")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--orbit", action="store_true", help="also fly SIM in a 500 km orbit on Basilisk")
    ap.add_argument("--integrator", default="RK4", choices=("RK4", "RK2"), help="Basilisk's integrator")
    args = ap.parse_args(argv)

    from orbitgrasp import load_scenario
    from orbitgrasp.mission import run_mission
    from orbitgrasp.orbit import OrbitSpec
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission

    sc = load_scenario("sim", {"simulation": {"basilisk_integrator": args.integrator}})
    out: dict = {"machine": {"cpus": os.cpu_count(), "load_average": os.getloadavg(), "platform": platform.platform(),
                             "python": sys.version.split()[0]}, "integrator": args.integrator}
    rtf: dict[str, list[float]] = {"mujoco_python": [], "mujoco_compiled": [], "basilisk": []}
    cpu: dict[str, list[float]] = {k: [] for k in rtf}

    def timed(key, fly):
        c = time.process_time()
        res = fly()
        rtf[key].append(res.metrics["realtime_factor"])
        cpu[key].append(args.segment / (time.process_time() - c))

    for _ in range(args.repeat):
        timed("mujoco_python", lambda: run_mission(sc, duration=args.segment, loop="python"))
        timed("mujoco_compiled", lambda: run_mission(sc, duration=args.segment, loop="auto"))
        timed("basilisk", lambda: run_basilisk_mission(sc, duration=args.segment))
    out["realtime_factor"] = rtf
    out["cpu_realtime_factor"] = cpu
    out["basilisk_to_python_loop"] = statistics.median(b / p for b, p in zip(rtf["basilisk"], rtf["mujoco_python"]))
    print("realtime factors over", args.segment, "s:", rtf, "per CPU s:", cpu, flush=True)

    rm = run_mission(sc, duration=args.duration, loop="auto")
    rb = run_basilisk_mission(sc, duration=args.duration)
    out["mission"] = {"mujoco": rm.metrics, "basilisk": rb.metrics}
    m, b = rm.metrics, rb.metrics
    parity = {}
    if m["captured"] and b["captured"]:
        parity["capture_time_s_difference"] = b["capture_time_s"] - m["capture_time_s"]
    for key in ("approach_max_ee_position_error_m", "approach_max_ee_orientation_error_deg",
                "approach_max_joint_tracking_error_deg"):
        parity[key.replace("approach_max_", "ratio_")] = b[key] / m[key]
    for key in ("post_grasp_max_force_ratio", "post_grasp_max_torque_ratio", "post_grasp_settling_time_s"):
        if m.get(key) and b.get(key):
            parity[key.replace("post_grasp_", "relative_difference_")] = (b[key] - m[key]) / m[key]
    out["parity"] = parity
    print("parity:", parity, flush=True)

    if args.orbit:
        orbit = OrbitSpec(altitude_m=500e3, inclination_deg=51.6)
        ro = run_basilisk_mission(sc, duration=args.duration, orbit=orbit)
        out["mission"]["basilisk_leo"] = ro.metrics
        t = rb.log["t"]
        k = min(int(np.searchsorted(t, sc.approach_time - 1e-9)), len(t) - 1, len(ro.log["t"]) - 1)
        out["orbit_effect"] = {
            "at_time_s": float(t[k]),
            "client_drift_over_approach_m": float(np.linalg.norm(ro.log["client_position"][k] - rb.log["client_position"][k])),
            "base_drift_over_approach_m": float(np.linalg.norm(ro.log["base_position"][k] - rb.log["base_position"][k])),
            "max_gravity_gradient_torque_Nm": ro.metrics["orbit_max_gravity_gradient_torque_Nm"],
        }
        print("orbit:", out["orbit_effect"], flush=True)

    keys = sorted(set(m) | set(b))
    cols = ["mujoco", "basilisk"] + (["basilisk_leo"] if args.orbit else [])
    print(f"{'metric':45s} " + " ".join(f"{c:>24s}" for c in cols))
    for key in keys:
        print(f"{key:45s} " + " ".join(f"{str(out['mission'][c].get(key)):>24.24s}" for c in cols))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
