"""How well the robust force QP's cover covers the client uncertainty set (docs/theory.md,
"Robust force limit").

    python benchmarks/robust_cover.py [--states 30] [--samples 1000] [--seed 1]
    python benchmarks/robust_cover.py --cost [--calls 100]

For random post-grasp-like SIM states (grasp posture perturbed by 0.1 rad, random velocities of
0.03 and other generalized forces of 5, the client's CoM frame turned at random, a nominal F'_e
three times the limit) the robust-set QP is solved with eq. (21) enforced on a cover of the set;
then ``F_c`` is evaluated for ``--samples`` uniform interior clients of the set and the worst
``max_i |F_c,i| / F_c,max,i`` over all states is printed, for several sets and for the cover of
vertices only (2 CoM levels) and of the shipped 3-point CoM grid, without the QP's margin
(``SET_MARGIN = 0``) and with it. A value above 1 is a client inside the set for which the
enforced limit does not hold.

``--cost``: the CPU time per call of one post-grasp step's robust-set pieces on the compiled core
(the +-20 % mass/moments/CoM set, 432 clients, 2593 rows): the nominal law (``Core.nominal``),
the clients' maps and the QP's rows (``Core.force_problem``) and the QP (``ForceLimitQP.solve_problem``,
with Python's call) on the stacked rows, and the same QP on rows computed client by client with
the maps (``_core.robust_set_solve``, csrc/robust_set.hpp: what the compiled mission loop and the
compiled step run since session 7; with Python's call), the median of 5 repetitions of ``--calls`` calls each (CPU time of this process: on a shared
machine the wall time is longer).
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from orbitgrasp.control.qp import ForceLimitQP
from orbitgrasp.model.dynamics import ServicerDynamics, constraint_wrench_maps
from orbitgrasp.model.pinocchio_model import build_servicer_model
from orbitgrasp.model.uncertainty import ClientUncertainty
from orbitgrasp.scenario import load_scenario


def worst_inside(sc, ds, U, levels, margin, states, samples, seed):
    m = ds.servicer
    nom = sc.client.body
    F_max = np.array(sc.spec.qp.F_c_max)
    cover = U.vertices(nom, levels)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(states):
        q = m.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), sc.q_grasp + rng.normal(0, 0.1, m.n))
        v = rng.normal(0, 0.03, m.nv)
        ts = ds.evaluate(q, v)
        T = pin.SE3(pin.rpy.rpyToMatrix(*rng.normal(0, 0.5, 3)), np.array([0, 0, 1.0]) + rng.normal(0, 0.05, 3))
        G = rng.normal(0, 5, m.nv)
        qp = ForceLimitQP(F_max, "robust-set")
        qp.SET_MARGIN = margin
        S, f = constraint_wrench_maps(ts, G, v, T, cover)
        res = qp.solve(rng.normal(0, 3, 6) * F_max, S, f, ts.ee_rotation, ts.Je @ v, rng.normal(0, 1, 6))
        if not res.ok:
            continue
        Si, fi = constraint_wrench_maps(ts, G, v, T, U.sample(nom, rng, samples))
        Fc = Si @ res.x + fi
        R = ts.ee_rotation
        B = np.concatenate([Fc[:, :3] @ R, Fc[:, 3:] @ R], axis=1)
        worst = max(worst, float(np.max(np.abs(B) / F_max)))
    return len(cover), worst


def step_cost(calls: int) -> dict[str, float]:
    """CPU ms per call of the robust-set pieces of a post-grasp step (see the module docstring)."""
    import time

    from orbitgrasp.control import compiled
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.model.dynamics import ClientDynamics
    from orbitgrasp.model.pinocchio_model import attach_client, grasped_client_model

    sc = load_scenario("sim", {"client": {"uncertainty": {"mass_rel": 0.2, "principal_moi_rel": 0.2, "com_rel": 0.2}},
                               "qp": {"force_model": "robust-set"}})
    ctrl = UnifiedController.from_scenario(sc, core="compiled")
    core, qp = ctrl._core, ctrl.force_qp
    m = build_servicer_model(sc.servicer)
    T = pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([0, 0, 1.0]))
    sdyn, cdyn = ServicerDynamics(attach_client(m, sc.client, T)), ClientDynamics(grasped_client_model(sc.client, T))
    compiled.set_post_grasp(core, sdyn.servicer.model, sdyn.servicer.ee_frame, cdyn.client.model, cdyn.client.grasp_frame, T)
    q = m.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), sc.q_grasp + 0.05)
    v = np.random.default_rng(2).normal(0, 0.03, m.nv)
    z6, zn = np.zeros(6), np.zeros(m.n)
    F_max = np.array(sc.spec.qp.F_c_max)
    pieces = {
        "nominal law": lambda: core.nominal(q, v, True, np.eye(3), np.zeros(3), z6, z6, zn, zn, zn),
        "maps and rows": lambda: core.force_problem(F_max, 3),
        "QP": lambda: qp.solve_problem(core.F_e_nom.copy(), core.fH, core.fg, core.fC, core.fl, core.fu, core.Bf),
    }
    from orbitgrasp import _core

    if hasattr(_core, "robust_set_solve"):  # the rows client by client (what both compiled paths run)
        ws, warm = _core.WorkingSetQP(6, 6 * core.set_size() + 1), np.zeros(6)
        pieces["QP by client"] = lambda: _core.robust_set_solve(core, ws, F_max, warm)
    for f in pieces.values():  # (the QP's warm start: the solution at this state)
        f()
    out = {}
    for name, f in pieces.items():
        reps = []
        for _ in range(5):
            t0 = time.process_time()
            for _ in range(calls):
                f()
            reps.append(1e3 * (time.process_time() - t0) / calls)
        out[name] = float(np.median(reps))
    out["rows"] = int(core.fC.shape[0])
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--states", type=int, default=30)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cost", action="store_true", help="CPU time per call of a robust-set post-grasp step's pieces")
    ap.add_argument("--calls", type=int, default=100)
    a = ap.parse_args()
    if a.cost:
        c = step_cost(a.calls)
        print(f"robust-set post-grasp step, {c.pop('rows')} rows, CPU ms per call (median of 5 x {a.calls}):")
        for k, v in c.items():
            print(f"  {k:14s} {v:.3f}")
        return
    sc = load_scenario("sim")
    ds = ServicerDynamics(build_servicer_model(sc.servicer))
    nom = sc.client.body
    lever = float(np.linalg.norm(sc.client.grasp_translation))
    moi = np.diag(nom.inertia)
    z = np.zeros(3)
    sets = {
        "mass +-20 %": ClientUncertainty(0.2 * nom.mass, z, z, z),
        "moments +-20 %": ClientUncertainty(0.0, 0.2 * moi, z, z),
        "CoM +-20 %": ClientUncertainty(0.0, z, np.full(3, 0.2 * lever), z),
        "mass, moments, CoM +-20 %": ClientUncertainty(0.2 * nom.mass, 0.2 * moi, np.full(3, 0.2 * lever), z),
        # (moments +-40 % would break the triangle inequality of this spherical client)
        "mass, CoM +-40 %, moments +-20 %": ClientUncertainty(0.4 * nom.mass, 0.2 * moi, np.full(3, 0.4 * lever), z),
        "moments +-20 %, axes +-10 deg": ClientUncertainty(0.0, 0.2 * moi, z, np.full(3, np.radians(10.0))),
        "moments +-20 %, axes +-30 deg": ClientUncertainty(0.0, 0.2 * moi, z, np.full(3, np.radians(30.0))),
    }
    print(f"worst interior force ratio, {a.states} states x {a.samples} clients (seed {a.seed})")
    print(f"{'set':34s} {'cover':>14s} {'points':>6s} {'margin 0':>9s} {'margin':>9s}")
    for name, U in sets.items():
        for levels, label in ((2, "vertices"), (3, "3-pt CoM grid")):
            if levels == 3 and not np.any(U.com):
                continue
            k, w0 = worst_inside(sc, ds, U, levels, 0.0, a.states, a.samples, a.seed)
            _, w1 = worst_inside(sc, ds, U, levels, ForceLimitQP.SET_MARGIN, a.states, a.samples, a.seed)
            print(f"{name:34s} {label:>14s} {k:6d} {w0:9.5f} {w1:9.5f}")


if __name__ == "__main__":
    main()
