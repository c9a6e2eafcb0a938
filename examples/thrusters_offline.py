"""Fly a finished run's base-wrench command through an on/off thruster layout, open loop.

    python examples/thrusters_offline.py runs/sim [--layout sim|hil|FILE.toml] [--deadband FRACTION]

Reads ``log.parquet`` of a run folder (``orbitgrasp run sim --out runs/sim``), averages the
controller's commanded base force and torque (``cmd_base_force``, ``cmd_base_torque``, base
axes) over each valve period, allocates the average (``ThrusterAllocator``), modulates the
thrusts into on-times (``PulseModulator``, on-times in whole 1 ms control steps) and prints what
the valves would have done: saturation, pulses, duty cycle, propellant, and the commanded-vs-
realized wrench per valve period and as accumulated impulse.

Open loop: the plant of that run flew the continuous wrench; the realized thrust does not feed
back here (the plant integration is still open; README, "On/off thrusters"). The log is sampled
every ``log_every`` control steps, so the period average is that of the logged samples.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from orbitgrasp.actuation import PulseModulator, ThrusterAllocator, load_layout
from orbitgrasp.analysis.logio import read_log
from orbitgrasp.errors import OrbitgraspError


def replay(run: Path, layout_name: str = "sim", deadband: float | None = None, resolution: float = 0.001) -> dict:
    """``deadband``: the Schmitt trigger's arming level as a fraction of f_max (disarm at half of
    it); None: the modulator's default, 0: none."""
    log, _meta = read_log(run / "log.parquet")
    layout = load_layout(layout_name)
    alloc = ThrusterAllocator(layout)
    levels = {} if deadband is None else {"on_level": deadband * layout.max_force}
    mod = PulseModulator.for_layout(layout, resolution=resolution, **levels)
    T = layout.valve_period
    t = log["t"]
    w_cmd = np.hstack([log["cmd_base_force"], log["cmd_base_torque"]])
    k = np.floor((t - t[0]) / T + 1e-9).astype(int)
    periods = int(k.max())  # the last period is left out (it may be partial)
    cmd, alloc_w, real_w, post = [], [], [], []
    saturated = 0
    for p in range(periods):
        sel = k == p
        w = w_cmd[sel].mean(axis=0)
        a = alloc.allocate(w[:3], w[3:])
        saturated += not a.exact
        tau = mod.step(a.forces)
        cmd.append(w)
        alloc_w.append(a.wrench)
        real_w.append(layout.B @ (layout.max_force * tau / T))  # period-mean realized wrench
        post.append(bool(log["post_grasp"][sel].max() > 0.5))
    cmd, alloc_w, real_w, post = map(np.array, (cmd, alloc_w, real_w, post))
    duration = periods * T
    # accumulated impulse (N s, N m s) realized minus allocated, at every period boundary
    cum = np.cumsum((real_w - alloc_w) * T, axis=0)
    g_prop = layout.propellant_per_impulse
    return {
        "periods": periods,
        "duration_s": duration,
        "saturated_periods": saturated,
        "allocation_error_max": np.abs(alloc_w - cmd).max(axis=0),
        "period_error_rms": np.sqrt(((real_w - alloc_w) ** 2).mean(axis=0)),
        "period_error_max": np.abs(real_w - alloc_w).max(axis=0),
        "accumulated_impulse_error_max": np.abs(cum).max(axis=0),
        "pulses": int(mod.pulses.sum()),
        "pulses_per_s_max": float(mod.pulses.max() / duration),
        "duty_cycle_max": float(mod.duty_cycle().max()),
        "propellant_pulsed_kg": float(mod.realized_impulse @ g_prop),
        "propellant_allocated_kg": float((mod.commanded_impulse) @ g_prop),
        "dropped_impulse_Ns": float(mod.dropped_impulse.sum()),
        "total_impulse_Ns": float(mod.realized_impulse.sum()),
        "tracking_bound_Ns": float(mod.bound.max()),
        "post_grasp_periods": int(post.sum()),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--layout", default="sim")
    ap.add_argument("--deadband", type=float, default=None,
                    help="arming level of the deadband as a fraction of f_max (disarm at half); 0: none")
    args = ap.parse_args(argv)
    try:
        if not (args.run / "log.parquet").is_file():
            raise OrbitgraspError(f"{args.run}: no log.parquet (a run folder of 'orbitgrasp run')")
        r = replay(args.run, args.layout, args.deadband)
    except OrbitgraspError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    np.set_printoptions(precision=3, suppress=True)
    for key, val in r.items():
        print(f"{key:32s} {val}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
