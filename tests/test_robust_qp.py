"""The robust force-limit QP (``force_model = "robust-set"``, issue 16): eq. (21) for every
client of the scenario's ``[client.uncertainty]`` set.

The states are post-grasp-like SIM states (grasp posture perturbed, random velocities and other
generalized forces, a nominal F'_e three times the limit); the clients' maps of eq. (19) come from
the closed form :func:`constraint_wrench_maps`, which is checked against Pinocchio's eq. (5)
(:func:`constraint_wrench_map`) for clients off the nominal one.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.control.qp import ForceLimitQP
from orbitgrasp.control.unified import UnifiedController
from orbitgrasp.errors import ScenarioError
from orbitgrasp.model.description import RigidBody
from orbitgrasp.model.dynamics import (ClientDynamics, ServicerDynamics, client_state_from_ee, constraint_wrench_map,
                                       constraint_wrench_maps)
from orbitgrasp.model.pinocchio_model import build_servicer_model, grasped_client_model
from orbitgrasp.model.uncertainty import ClientUncertainty
from orbitgrasp.scenario import load_scenario

SET20 = {"mass_rel": 0.2, "principal_moi_rel": 0.2, "com_rel": 0.2}


@pytest.fixture(scope="module")
def setup():
    sc = load_scenario("sim")
    m = build_servicer_model(sc.servicer)
    return sc, m, ServicerDynamics(m)


def states(setup, n, seed=1):
    """``n`` post-grasp-like states: (terms, Gamma_other, v, ee_T_client, F_e, stiffness wrench)."""
    sc, m, ds = setup
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = m.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), sc.q_grasp + rng.normal(0, 0.1, m.n))
        v = rng.normal(0, 0.03, m.nv)
        ts = ds.evaluate(q, v)
        T = pin.SE3(pin.rpy.rpyToMatrix(*rng.normal(0, 0.5, 3)), np.array([0, 0, 1.0]) + rng.normal(0, 0.05, 3))
        yield ts, rng.normal(0, 5, m.nv), v, T, rng.normal(0, 3, 6) * np.array(sc.spec.qp.F_c_max), rng.normal(0, 1, 6)


def ratio(ts, S, f, x, F_max):
    """max_i |B F_c,i| / F_c,max,i for each map (K)."""
    Fc = S @ x + f
    R = ts.ee_rotation
    B = np.concatenate([Fc[:, :3] @ R, Fc[:, 3:] @ R], axis=1)
    return np.max(np.abs(B) / F_max, axis=1)


def test_closed_form_maps_equal_pinocchio_eq5_for_off_nominal_clients(setup):
    sc, m, ds = setup
    bodies = [sc.client.body, RigidBody(300.0, [0.1, -0.05, 0.2], np.diag([50.0, 60.0, 70.0])),
              RigidBody(420.0, [-0.2, 0.2, -0.1], np.diag([40.0, 65.0, 70.0]))]
    for ts, G, v, T, _, _ in states(setup, 3):
        S, f = constraint_wrench_maps(ts, G, v, T, bodies)
        world_T_ee = pin.SE3(ts.ee_rotation, ts.ee_position)
        for k, b in enumerate(bodies):
            Tk = T * pin.SE3(np.eye(3), b.com)
            desc = dataclasses.replace(sc.client, body=RigidBody(b.mass, np.zeros(3), b.inertia))
            qc, vc = client_state_from_ee(world_T_ee, ts.Je @ v, Tk)
            S0, f0 = constraint_wrench_map(ts, ClientDynamics(grasped_client_model(desc, Tk)).evaluate(qc, vc), G, v, vc)
            assert np.allclose(S[k], S0, atol=1e-10) and np.allclose(f[k], f0, atol=1e-9)


def test_robust_qp_meets_the_limit_at_every_vertex_and_inside_the_set(setup):
    """Eq. (21) holds at every vertex of the +-20 % set (mass, moments, CoM) and, measured, at
    500 uniform interior clients per state; the vertices alone would not do for the CoM."""
    sc, m, ds = setup
    F_max = np.array(sc.spec.qp.F_c_max)
    U = load_scenario("sim", {"client": {"uncertainty": SET20}}).spec.client.uncertainty.resolve(sc.client)
    cover, verts = U.cover(sc.client.body), U.vertices(sc.client.body)
    assert len(verts) == 2**7 and len(cover) == 2**4 * 27
    rng = np.random.default_rng(7)
    worst_inside, worst_vertex, active = 0.0, 0.0, 0
    for ts, G, v, T, F_e, sw in states(setup, 12):
        S, f = constraint_wrench_maps(ts, G, v, T, cover)
        res = ForceLimitQP(F_max, "robust-set").solve(F_e, S, f, ts.ee_rotation, ts.Je @ v, sw)
        assert res.ok
        active += res.active
        Sv, fv = constraint_wrench_maps(ts, G, v, T, verts)
        worst_vertex = max(worst_vertex, ratio(ts, Sv, fv, res.x, F_max).max())
        Si, fi = constraint_wrench_maps(ts, G, v, T, U.sample(sc.client.body, rng, 500))
        worst_inside = max(worst_inside, ratio(ts, Si, fi, res.x, F_max).max())
        assert ts.Je[:, :] @ v @ res.x <= sw @ (ts.Je @ v) + 1e-9  # eq. (22)
    assert active >= 10  # the limit binds: the test is not vacuous
    assert worst_vertex <= 1.0 + 1e-7, worst_vertex
    assert worst_inside <= 1.0 + 1e-7, worst_inside


def test_working_set_qp_gives_the_full_qps_optimum(setup):
    """The robust force QP by constraint generation (csrc/qp.hpp WorkingSetQP, which both paths
    use) returns the optimum daqp finds on all 6K + 1 rows, meets every row, and needs only a few
    of them: cold (x_prev = 0), warm from the previous state's solution and from a wrong start."""
    from orbitgrasp.control import qp as qpmod

    core = qpmod._working_set_core()
    if core is None:
        pytest.skip("orbitgrasp._core without WorkingSetQP")
    sc, m, ds = setup
    F_max = np.array(sc.spec.qp.F_c_max)
    U = load_scenario("sim", {"client": {"uncertainty": SET20}}).spec.client.uncertainty.resolve(sc.client)
    cover = U.cover(sc.client.body)
    ws = ForceLimitQP(F_max, "robust-set")
    full = ForceLimitQP(F_max, "robust-set")
    assert isinstance(ws.qp_for_rows(6 * len(cover) + 1)._ws, core.WorkingSetQP)
    full._qps[6 * len(cover) + 1] = qpmod.DenseQP(6, 6 * len(cover) + 1)  # daqp on every row
    rng = np.random.default_rng(11)
    active = solved = 0
    for i, (ts, G, v, T, F_e, sw) in enumerate(states(setup, 12, seed=4)):
        S, f = constraint_wrench_maps(ts, G, v, T, cover)
        dense = ws.qp_for_rows(6 * len(cover) + 1)
        if i % 3 == 1:  # a wrong warm start
            dense.warm_start[:] = rng.normal(0, 3, 6) * F_max
        a = ws.solve(F_e, S, f, ts.ee_rotation, ts.Je @ v, sw)
        b = full.solve(F_e, S, f, ts.ee_rotation, ts.Je @ v, sw)
        assert a.ok == b.ok
        if not b.ok:  # (infeasible: both fall back to the nominal F'_e)
            continue
        solved += 1
        assert a.active == b.active
        assert np.allclose(a.x, b.x, rtol=1e-9, atol=1e-9 * np.abs(b.x).max()), (a.x, b.x)
        assert ratio(ts, S, f, a.x, F_max).max() <= (1 - ForceLimitQP.SET_MARGIN) * (1 + 1e-6)
        assert dense._ws.working_rows < 200 and dense._ws.fallbacks == 0
        active += a.active
    assert solved >= 10 and active >= 8  # the limit binds: the comparison is not vacuous


def test_zero_width_set_equals_the_nominal_qp(setup):
    sc, m, ds = setup
    F_max = np.array(sc.spec.qp.F_c_max)
    cover = ClientUncertainty().cover(sc.client.body)
    assert len(cover) == 1
    for ts, G, v, T, F_e, sw in states(setup, 5, seed=3):
        world_T_ee = pin.SE3(ts.ee_rotation, ts.ee_position)
        qc, vc = client_state_from_ee(world_T_ee, ts.Je @ v, T)
        S0, f0 = constraint_wrench_map(ts, ClientDynamics(grasped_client_model(sc.client, T)).evaluate(qc, vc), G, v, vc)
        nominal = ForceLimitQP(F_max, "full").solve(F_e, S0, f0, ts.ee_rotation, ts.Je @ v, sw)
        S, f = constraint_wrench_maps(ts, G, v, T, cover)
        robust = ForceLimitQP(F_max, "robust-set").solve(F_e, S, f, ts.ee_rotation, ts.Je @ v, sw)
        assert nominal.ok and robust.ok and nominal.active == robust.active
        assert np.allclose(robust.x, nominal.x, atol=1e-9 * np.abs(nominal.x).max())


def test_uncertainty_table_is_validated():
    with pytest.raises(ScenarioError, match="not both"):
        load_scenario("sim", {"client": {"uncertainty": {"mass_rel": 0.1, "mass_kg": 10.0}}})
    with pytest.raises(ScenarioError, match="uncertainty"):
        load_scenario("sim", {"client": {"uncertainty": {"mass_rel": -0.1}}})
    # bounds that claim impossible clients (a vertex without mass)
    sc = load_scenario("sim", {"client": {"uncertainty": {"mass_rel": 1.0}}, "qp": {"force_model": "robust-set"}})
    with pytest.raises(ScenarioError, match="client.uncertainty"):
        UnifiedController.from_scenario(sc)


def test_moment_bounds_are_cut_by_the_triangle_inequality():
    """+-40 % moments of a sphere-like client: the box's corners (0.6, 0.6, 1.4) are no rigid
    body; the cover keeps the cut polytope's vertices, all rigid bodies, and every consistent
    box sample is a convex combination of them (inside their hull)."""
    from scipy.spatial import Delaunay

    from orbitgrasp.model.description import check_inertia
    from orbitgrasp.model.uncertainty import moment_vertices

    I0 = np.full(3, 58.33)
    V = moment_vertices(I0, 0.4 * I0)
    assert len(V) == 14 and np.all(np.abs(V) <= 0.4 * I0 + 1e-9)
    for d in V:
        check_inertia("vertex", 1.0, np.diag(I0 + d))
    hull = Delaunay(V)
    rng = np.random.default_rng(0)
    D = rng.uniform(-0.4, 0.4, (4000, 3)) * I0
    I = I0 + D
    ok = (I[:, 0] + I[:, 1] >= I[:, 2]) & (I[:, 0] + I[:, 2] >= I[:, 1]) & (I[:, 1] + I[:, 2] >= I[:, 0])
    assert 0 < ok.sum() < len(D)
    assert np.all(hull.find_simplex(D[ok] * (1 - 1e-6)) >= 0)
    sc = load_scenario("sim", {"client": {"uncertainty": {"principal_moi_rel": 0.4}}, "qp": {"force_model": "robust-set"}})
    assert len(UnifiedController.from_scenario(sc)._set_bodies) == 14
    sc = load_scenario("sim", {"qp": {"force_model": "robust-set"}})
    with pytest.raises(ScenarioError, match=r"\[client.uncertainty\]"):
        UnifiedController.from_scenario(sc)


def test_compiled_robust_set_agrees_with_the_reference_path():
    """The compiled core's robust-set QP data (Core::set_maps, the closed form of eq. 19 for the
    432 clients of the cover) give the reference path's Gamma and F_e* to the compiled core's
    tolerance (1e-10 relative) in lockstep, with the set's limit binding."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_compiled import TOL, _check, _initial, _lockstep

    from orbitgrasp.control.unified import config_from_scenario

    sc = load_scenario("sim", {"client": {"uncertainty": SET20}, "qp": {"force_model": "robust-set"}})
    cfg = config_from_scenario(sc, F_c_max=np.array([0.3, 0.3, 0.3, 0.1, 0.1, 0.1]), tau_b_max=np.full(3, 0.2))
    ctrl = UnifiedController(sc.servicer, sc.client, cfg)
    assert ctrl.core == "compiled" and ctrl._core.set_size() == 2**4 * 27
    assert ctrl.force_rows() == 6 * 432 + 1
    q0, v0, c0 = _initial(sc, ctrl.model, np.random.default_rng(3), 0.02)
    rows = _lockstep(sc.servicer, sc.client, cfg, q0, v0, c0, 30, 60,
                     grasp_offset=pin.SE3(pin.exp3(np.array([0.01, -0.02, 0.01])), np.array([0.004, -0.003, 0.002])))
    post = [r for r in rows if r[0] == "post-grasp"]
    assert sum(r[3].force_qp_active for r in post) > len(post) // 2, "the set's limit never bound: nothing tested"
    _check(rows, TOL)


def test_compiled_set_maps_equal_the_closed_form(setup):
    """Core.S_set, f_set (C++) against constraint_wrench_maps (numpy) on the controller's state."""
    sc = load_scenario("sim", {"client": {"uncertainty": SET20}, "qp": {"force_model": "robust-set"}})
    ctrl = UnifiedController.from_scenario(sc, core="compiled")
    core = ctrl._core
    _sc, m, ds = setup
    for ts, Gamma_other, v, T, F_e, stiff in states(setup, 2, seed=5):
        break
    # the core's own state: post-grasp models at T, then one nominal() evaluation
    from orbitgrasp.control import compiled
    from orbitgrasp.model.pinocchio_model import attach_client

    sdyn = ServicerDynamics(attach_client(m, sc.client, T))
    cdyn = ClientDynamics(grasped_client_model(sc.client, T))
    compiled.set_post_grasp(core, sdyn.servicer.model, sdyn.servicer.ee_frame, cdyn.client.model, cdyn.client.grasp_frame, T)
    q = m.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), sc.q_grasp + 0.05)
    z6, zn = np.zeros(6), np.zeros(m.n)
    core.nominal(q, v, True, np.eye(3), np.zeros(3), z6, z6, zn, zn, zn)
    core.force_problem(np.array(sc.spec.qp.F_c_max), 3)
    ts = ds.evaluate(q, v)
    G_other = core.Gamma_mu + core.Gamma_T2 + core.JN[6 + m.n:].T @ core.Fp[6 + m.n:]
    S, f = constraint_wrench_maps(ts, G_other, v, T, ctrl._set_bodies)
    K = len(ctrl._set_bodies)
    assert np.allclose(core.S_set.reshape(K, 6, 6), S, rtol=1e-9, atol=1e-10)
    assert np.allclose(core.f_set.reshape(K, 6), f, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(f).max()))


def test_compiled_rows_by_client_give_the_stacked_optimum_and_meet_the_limit_inside_the_set(setup):
    """The compiled robust-set QP on rows computed client by client (_core.robust_set_solve:
    Core::set_values for the all-rows check, Core::set_rows for the working set; what the
    compiled mission loop and the compiled step run) returns the optimum of the stacked problem
    (Core::force_problem, daqp on all 6K + 1 rows), its active flag, and at its solution the
    exact F_c (numpy constraint_wrench_maps) of every vertex and of 300 uniform interior clients
    per state is within the limit; the limit binds on most states (not vacuous)."""
    from orbitgrasp.control import compiled
    from orbitgrasp.control import qp as qpmod
    from orbitgrasp.model.pinocchio_model import attach_client

    mod = qpmod._working_set_core()
    if mod is None or not hasattr(mod, "robust_set_solve"):
        pytest.skip("orbitgrasp._core without robust_set_solve")
    _sc, m, ds = setup
    sc = load_scenario("sim", {"client": {"uncertainty": SET20}, "qp": {"force_model": "robust-set"}})
    ctrl = UnifiedController.from_scenario(sc, core="compiled")
    core, bodies = ctrl._core, ctrl._set_bodies
    U = sc.spec.client.uncertainty.resolve(sc.client)
    verts = U.vertices(sc.client.body)
    K = len(bodies)
    F_max = np.array(sc.spec.qp.F_c_max)
    lim = (1 - ForceLimitQP.SET_MARGIN) * F_max
    ws, full = mod.WorkingSetQP(6, 6 * K + 1), qpmod.DenseQP(6, 6 * K + 1)
    warm = np.zeros(6)
    rng = np.random.default_rng(13)
    active = 0
    for i, (_ts, _G, v, T, _F, _sw) in enumerate(states(setup, 8, seed=9)):
        sdyn = ServicerDynamics(attach_client(m, sc.client, T))
        cdyn = ClientDynamics(grasped_client_model(sc.client, T))
        compiled.set_post_grasp(core, sdyn.servicer.model, sdyn.servicer.ee_frame, cdyn.client.model, cdyn.client.grasp_frame, T)
        q = m.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), sc.q_grasp + rng.normal(0, 0.1, m.n))
        p_d = rng.normal(0, 0.02 * (1 + i), 3)  # a set-point off the end effector: F'_e from small to far over the limit
        core.nominal(q, v, True, np.eye(3), np.asarray(core.ee_position) + p_d, np.zeros(6), np.zeros(6),
                     np.zeros(m.n), np.zeros(m.n), np.zeros(m.n))
        if i % 3 == 2:
            warm[:] = rng.normal(0, 3, 6) * F_max  # a wrong warm start
        x, ok, _it, act = mod.robust_set_solve(core, ws, F_max, warm)
        core.force_problem(F_max, 3)
        y, ok_full, _ = full.solve(core.fH, core.fg, core.fC, core.fl, core.fu)
        assert ok == ok_full
        if not ok:
            continue
        Fc = core.fC[: 6 * K] @ x + core.Bf
        assert act == bool(np.any(np.abs(Fc) >= np.tile(lim, K) * (1 - 1e-6)))
        assert np.allclose(x, y, rtol=1e-9, atol=1e-9 * np.abs(y).max()), (x, y)
        assert np.all(np.abs(Fc) <= np.tile(lim, K) * (1 + 1e-9) + 1e-12)
        assert ws.fallbacks == 0
        active += act
        ts = ds.evaluate(q, v)
        G_other = core.Gamma_mu + core.Gamma_T2 + core.JN[6 + m.n:].T @ core.Fp[6 + m.n:]
        for group in (verts, U.sample(sc.client.body, rng, 300)):
            S, f = constraint_wrench_maps(ts, G_other, v, T, group)
            assert ratio(ts, S, f, x, F_max).max() <= 1.0 + 1e-7
    assert active >= 5  # the limit binds: the test is not vacuous


# A short mission: 5 s approach (capture at 6.9 s), 0.5 s after the grasp (the force QP binds
# in the first ~0.2 s; the ratios then fall below 0.3). The latch closes at 0.1 mm/s relative
# speed at most: the weld is rigid (mjcf.WELD_IMPEDANCE), so the relative speed at capture is a
# plastic impact in the weld's first milliseconds, before any control step can act (about
# +0.04 of the force limit per 0.1 mm/s here: corner 2 gives 0.886, 0.924 and 1.042 at
# 0.10, 0.19 and 0.49 mm/s); the bundled SIM captures at 4e-8 m/s.
SHORT = {
    "approach": {"duration_s": 5.0},
    "capture": {"orientation_tolerance_deg": 1.0, "angular_velocity_tolerance_deg_s": 0.5,
                "velocity_tolerance_m_s": 0.0001},
    "simulation": {"duration_s": 7.4},
    "client": {"uncertainty": {"mass_rel": 0.2, "com_rel": 0.2}},
    "qp": {"force_model": "robust-set"},
}
CORNERS = [(m, cx, cy) for m in (-0.2, 0.2) for cx in (-0.2, 0.2) for cy in (-0.2, 0.2)]


@pytest.mark.slow
@pytest.mark.parametrize("corner", CORNERS)
def test_closed_loop_force_ratio_at_the_corners_of_a_mass_com_box(corner):
    """The plant's client at a corner of the mass x CoM (x, y: across the handle) box of
    +-20 %; the controller holds the nominal client and the set. Force and torque ratios
    (MuJoCo's weld wrench, the whole post-grasp phase) stay <= 1.03."""
    from orbitgrasp.studies.campaign import perturbed_client
    from orbitgrasp.mission import build_plant, run_mission

    sc = load_scenario("sim", SHORT)
    m, cx, cy = corner
    plant = build_plant(sc, client=perturbed_client(sc.client, {"mass_rel": m, "inertia_rel": [0, 0, 0], "com_rel": [cx, cy, 0]}))
    res = run_mission(sc, plant=plant)
    assert res.metrics["outcome"] == "captured"
    assert res.metrics["post_grasp_max_force_ratio"] <= 1.03, res.metrics["post_grasp_max_force_ratio"]
    assert res.metrics["post_grasp_max_torque_ratio"] <= 1.03, res.metrics["post_grasp_max_torque_ratio"]


def test_fig7c_names_the_sampled_span_and_sorts_many_samples(tmp_path):
    """Fig. 7 c of a +-40 % campaign says +-40 % (not the paper's 20 %), and 1000 samples are
    drawn as a sorted curve (a bar pair per sample would be unreadable)."""
    from matplotlib.figure import Figure

    from orbitgrasp.viz import fig7

    rng = np.random.default_rng(0)
    rows = [{"status": "ok", "sample": k, "mass_rel": float(rng.uniform(-0.4, 0.4)), "inertia_rel": list(rng.uniform(-0.4, 0.4, 3)),
             "com_rel": list(rng.uniform(-0.4, 0.4, 3)), "post_grasp_max_force_ratio": 0.8, "post_grasp_max_torque_ratio": 0.9}
            for k in range(1000)]
    assert 0.39 < fig7._max_relative(rows) <= 0.4
    titles, bars = [], []
    orig = Figure.subplots

    def spy(self, *a, **kw):
        axes = orig(self, *a, **kw)
        ax = axes[0]
        ax_set, ax_bar = ax.set, ax.bar
        ax.set = lambda **k: (titles.append(k.get("title", "")), ax_set(**k))[1]
        ax.bar = lambda *p, **k: (bars.append(1), ax_bar(*p, **k))[1]
        return axes

    Figure.subplots = spy
    try:
        out = fig7.fig_uncertainty(rows, tmp_path / "c.png")
    finally:
        Figure.subplots = orig
    assert out.exists() and not bars
    assert any("+-40 %" in t and "sorted, 1000 samples" in t for t in titles), titles
