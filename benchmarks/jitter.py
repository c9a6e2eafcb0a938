"""How much of a step's timing tail is the machine's: p99 / median of fixed computations.

    python benchmarks/jitter.py [--steps N] [--rounds R]

Each line times one computation N times (default 10,000), each time alone, as
``benchmarks/run.py`` times a controller step, and prints its median and p99 / median:

* ``ctrl.step`` on one SIM measurement, repeated (the state does not change), with and without
  Python's garbage collector;
* ``core.nominal`` alone (the compiled core's eqs. 7-16 at one state; Eigen temporaries);
* one MuJoCo RK4 step of the grasped system from one saved state (MuJoCo allocates nothing per
  step: its arena);
* a fixed numpy workload (solves of one 23 x 23 system) and a pure-Python loop of about 100 us.

If fixed, allocation-free computations show the same ratio as the controller step, the tail is
the machine's (interrupts, other tenants of the VM), not the step's.
"""

from __future__ import annotations

import argparse
import gc

import mujoco
from run import _stats, _time, numpy_workload  # (this folder: the benchmark suite's timer)


def _ratio(fn, n: int) -> tuple[float, float]:
    """Median (us) and p99 / median of ``n`` timings of ``fn`` (benchmarks/run.py's timer)."""
    st = _stats(_time(fn, n))
    return st["median"], st["p99"] / st["median"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)

    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.mission import build_plant
    from orbitgrasp.scenario import load_scenario

    sc = load_scenario("sim")
    plant = build_plant(sc)
    ctrl = UnifiedController.from_scenario(sc)
    meas = plant.measure()
    ctrl.step(meas)
    q, v = ctrl.state(meas)
    ref = ctrl.reference(meas.t, meas)
    core = ctrl._core

    grasped = build_plant(sc)
    grasped.close_grasp()
    m, d = grasped.model, grasped.data
    saved = mujoco.MjData(m)
    mujoco.mj_copyData(saved, m, d)

    def mujoco_step():
        mujoco.mj_copyData(d, m, saved)
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 1)
        mujoco.mj_RungeKutta(m, d, 4)
        mujoco.mj_forward(m, d)

    def python_work():
        s = 0.0
        for i in range(3000):
            s += i * 0.5
        return s

    pieces = [
        ("ctrl.step, one measurement repeated", lambda: ctrl.step(meas)),
        ("core.nominal alone (C++)", lambda: core.nominal(q, v, False, ref.R_e, ref.p_e, ref.v_e, ref.a_e, ref.q_n,
                                                          ref.dq_n, ref.ddq_n) if core is not None else None),
        ("MuJoCo RK4 step with the weld (no allocation)", mujoco_step),
        ("numpy: 12 solves of one 23 x 23 system", numpy_workload(12)),
        ("pure Python loop", python_work),
    ]
    for r in range(args.rounds):
        for name, fn in pieces:
            med, ratio = _ratio(fn, args.steps)
            print(f"round {r + 1}  {name:48s} median {med:7.1f} us  p99/median {ratio:.2f}")
        gc.disable()
        med, ratio = _ratio(lambda: ctrl.step(meas), args.steps)
        gc.enable()
        print(f"round {r + 1}  {'ctrl.step, garbage collector disabled':48s} median {med:7.1f} us  p99/median {ratio:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
