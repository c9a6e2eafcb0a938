"""The realtime factors of sim_flight, hil_hardware and sim measured back to back, in one process
(the three entries of ``scenario_realtime_factor``, with ``benchmarks/run.py``'s ``bench_mission``),
with the load average before and after each: the figures of README's flight-sensing paragraph.

    python benchmarks/flight_speed.py [--repeat N] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from run import bench_mission  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", help="write the runs here")
    args = ap.parse_args(argv)
    from orbitgrasp.scenario import bundled_scenario, load_scenario

    out: dict[str, list] = {}
    for _ in range(args.repeat):
        for name in ("sim_flight", "hil_hardware", "sim"):
            l0 = os.getloadavg()
            r = {k: v for k, v in bench_mission(load_scenario(str(bundled_scenario(name))), None).items() if k != "step_us"}
            r["load_before"], r["load_after"] = l0, os.getloadavg()
            out.setdefault(name, []).append(r)
            print(f"{name:13s} simulated s per wall s {r['realtime_factor']:5.2f}  per CPU s {r['cpu_realtime_factor']:5.2f}  "
                  f"wall {r['wall_s']:6.1f} s  steps compiled/Python {r['compiled_loop_steps']}/{r['python_loop_steps']}  "
                  f"load {l0[0]:.1f} -> {r['load_after'][0]:.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
