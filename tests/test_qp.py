"""The two QPs on their own (eqs. 19-22 and 23-25): constraints met and active, nominal when
nothing binds, fallbacks; and dynamic consistency of T2/T3 with respect to F_c."""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp.control.qp import ForceLimitQP, TorqueRedistributionQP
from orbitgrasp.spatial import exp_so3

F_MAX = np.array([10.0, 10.0, 10.0, 7.0, 7.0, 7.0])
BACKENDS = ["daqp", "proxsuite"]


def _force_problem(rng, scale):
    A = rng.normal(size=(6, 6)) * 0.05
    S = -(np.eye(6) + A)  # close to the first-order model
    f = rng.normal(size=6) * 0.5
    R = exp_so3(rng.normal(size=3))
    v_e = rng.normal(size=6) * 0.05
    Kdx = rng.normal(size=6) * 2.0
    F_nom = Kdx - 300.0 * v_e + rng.normal(size=6) * scale  # stiffness + damping + other terms
    return F_nom, S, f, R, v_e, Kdx


def _Fc_ee(x, S, f, R):
    Fc = S @ x + f
    return np.concatenate([R.T @ Fc[:3], R.T @ Fc[3:]])


@pytest.mark.parametrize("backend", BACKENDS)
def test_force_qp_returns_nominal_when_nothing_binds(backend):
    rng = np.random.default_rng(0)
    qp = ForceLimitQP(F_MAX, "full", backend)
    F_nom, S, f, R, _, Kdx = _force_problem(rng, 0.0)
    v_e = np.zeros(6)
    F_nom = 0.1 * rng.normal(size=6)
    res = qp.solve(F_nom, S, f * 0, R, v_e, Kdx * 0)
    assert res.ok and not res.active
    np.testing.assert_allclose(res.x, F_nom, atol=1e-7)


def test_force_qp_backends_agree_where_both_solve():
    """proxsuite 0.8 sometimes reports PRIMAL_INFEASIBLE on these feasible 6-variable problems
    (5 of 50 here with warm start); daqp solves all of them: daqp is the default backend."""
    rng = np.random.default_rng(1)
    a, b = ForceLimitQP(F_MAX, "full", "daqp"), ForceLimitQP(F_MAX, "full", "proxsuite")
    both = 0
    for _ in range(50):
        P = _force_problem(rng, 20.0)
        ra, rb = a.solve(*P), b.solve(*P)
        assert ra.ok
        if rb.ok:
            both += 1
            np.testing.assert_allclose(rb.x, ra.x, atol=1e-4 * (1 + np.abs(ra.x).max()))
    assert both >= 40


def test_force_qp_limits_the_interface_wrench():
    rng = np.random.default_rng(1)
    qp = ForceLimitQP(F_MAX, "full", "daqp")
    n_active = 0
    for _ in range(50):
        F_nom, S, f, R, v_e, Kdx = _force_problem(rng, 20.0)
        res = qp.solve(F_nom, S, f, R, v_e, Kdx)
        assert res.ok
        Fc = _Fc_ee(res.x, S, f, R)
        assert np.all(np.abs(Fc) <= F_MAX * (1 + 1e-6) + 1e-7)  # eq. (21)
        assert v_e @ (res.x - Kdx) <= 1e-7  # eq. (22)
        n_active += res.active
        if np.any(np.abs(_Fc_ee(F_nom, S, f, R)) > F_MAX * 1.01):
            assert res.active
    assert n_active > 25


def test_force_qp_first_order_model():
    qp = ForceLimitQP(F_MAX, "first-order")
    res = qp.solve(np.array([30.0, 0, 0, 0, 0, 20.0]), np.eye(6) * 5, np.ones(6) * 100, np.eye(3), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(res.x, [10.0, 0, 0, 0, 0, 7.0], atol=1e-7)  # F_c ~ -F'_e, S and f ignored


@pytest.mark.parametrize("backend", BACKENDS)
def test_force_qp_infeasible_falls_back_to_nominal(backend):
    qp = ForceLimitQP(F_MAX, "full", backend)
    F_nom = np.array([1.0, 2, 3, 0, 0, 0])
    f = np.array([100.0, 0, 0, 0, 0, 0])  # F_c = 0 * x + f: the box cannot hold
    res = qp.solve(F_nom, np.zeros((6, 6)), f, np.eye(3), np.zeros(6), np.zeros(6))
    assert not res.ok and qp.failures == 1
    np.testing.assert_array_equal(res.x, F_nom)


def _wheel_map(rng, n=7, r=4):
    """Jbar_r = [M_rr^-1 M_br^T, 0, I] of eq. (23) for a pyramid of wheels."""
    axes = np.array([[np.cos(a) * np.cos(0.5), np.sin(a) * np.cos(0.5), np.sin(0.5)] for a in np.pi / 4 + np.arange(r) * np.pi / 2])
    J = 0.12
    Jbar_r = np.zeros((r, 6 + n + r))
    Jbar_r[:, 3:6] = axes  # M_rr^-1 M_wr^T = axes (rotor inertia cancels)
    Jbar_r[:, 6 + n :] = np.eye(r)
    return Jbar_r, J


@pytest.mark.parametrize("backend", BACKENDS)
def test_torque_qp_approach_moves_base_torque_to_the_wheels(backend):
    rng = np.random.default_rng(2)
    n, r = 7, 4
    Jbar_r, _ = _wheel_map(rng)
    qp = TorqueRedistributionQP(n, r, np.full(3, 15.0), backend=backend)
    G = rng.normal(size=6 + n + r) * 3
    res = qp.solve(G, Jbar_r, 1.0, 0.0, np.zeros(r))
    Gamma = G + Jbar_r.T @ res.x
    assert res.ok
    np.testing.assert_allclose(Gamma[3:6], 0.0, atol=1e-6)  # thrusters spared
    np.testing.assert_allclose(Gamma[:3], G[:3])  # F'_r cannot touch the base force ...
    np.testing.assert_allclose(Gamma[6 : 6 + n], G[6 : 6 + n])  # ... nor the arm torques (eq. 23)


@pytest.mark.parametrize("backend", BACKENDS)
def test_torque_qp_post_grasp_thrusters_first_wheels_at_the_limit(backend):
    rng = np.random.default_rng(3)
    n, r = 7, 4
    Jbar_r, _ = _wheel_map(rng)
    qp = TorqueRedistributionQP(n, r, np.full(3, 15.0), backend=backend)
    # small demand: thrusters take it all, wheels do nothing (Q_tau_b = 0, Q_tau_r = I)
    G = np.zeros(6 + n + r)
    G[3:6] = [5.0, -3.0, 2.0]
    res = qp.solve(G, Jbar_r, 0.0, 1.0, np.zeros(r))
    Gamma = G + Jbar_r.T @ res.x
    assert res.ok and not res.active
    np.testing.assert_allclose(Gamma[6 + n :], 0.0, atol=1e-6)
    np.testing.assert_allclose(Gamma[3:6], G[3:6], atol=1e-6)
    # large demand: thrusters at their 15 Nm limit, wheels complement
    G[3:6] = [40.0, -3.0, 2.0]
    res = qp.solve(G, Jbar_r, 0.0, 1.0, np.zeros(r))
    Gamma = G + Jbar_r.T @ res.x
    assert res.ok and res.active
    assert Gamma[3] == pytest.approx(15.0, abs=1e-5)
    assert np.all(np.abs(Gamma[3:6]) <= 15.0 + 1e-6)
    assert np.linalg.norm(Gamma[6 + n :]) > 1.0


def test_torque_qp_infeasible_best_effort():
    rng = np.random.default_rng(4)
    n, r = 7, 4
    Jbar_r, _ = _wheel_map(rng)
    qp = TorqueRedistributionQP(n, r, np.full(3, 15.0), wheel_torque_max=np.full(r, 1.0))
    G = np.zeros(6 + n + r)
    G[3:6] = [100.0, 0.0, 0.0]  # far beyond 15 Nm + 4 x 1 Nm
    res = qp.solve(G, Jbar_r, 0.0, 1.0, np.zeros(r))
    assert not res.ok and qp.failures == 1
    Gamma = G + Jbar_r.T @ res.x
    assert np.all(np.abs(Gamma[6 + n :]) <= 1.0 + 1e-6)  # wheels within their motor limits
    assert Gamma[3] < 100.0 - 2.0  # and they took what they could
    assert np.all(np.isfinite(res.x))


def test_t2_and_t3_do_not_change_the_interaction_force(sim_models, sim):
    """Eq. (5) with Gamma and with Gamma + Jbar_n^T F_n + Jbar_r^T F_r: the same F_c (dynamic
    consistency, Sec. III-C1), so the QP of eqs. (19)-(22) needs only F'_e."""
    import pinocchio as pin

    from conftest import random_state
    from orbitgrasp.control.coordinates import projected_coordinates
    from orbitgrasp.model.dynamics import ClientDynamics, ServicerDynamics, client_state_from_ee, constraint_wrench
    from orbitgrasp.model.pinocchio_model import grasped_client_model

    sm, sc, ee_T_client = sim_models
    cm = grasped_client_model(sim.client, ee_T_client)
    rng = np.random.default_rng(21)
    for _ in range(5):
        q, v = random_state(sm, rng)
        ts = ServicerDynamics(sm).evaluate(q, v)
        pc = projected_coordinates(ServicerDynamics(sc).evaluate(q, v), sm.n, sm.r)  # post-grasp rows
        qc, vc = client_state_from_ee(pin.SE3(ts.ee_rotation, ts.ee_position), ts.Je @ v, ee_T_client)
        tc = ClientDynamics(cm).evaluate(qc, vc)
        Gamma = rng.normal(size=sm.nv) * 20
        F0 = constraint_wrench(ts, tc, Gamma, v, vc)
        G23 = pc.Jbar_n.T @ (rng.normal(size=sm.n) * 50) + pc.Jbar_r.T @ (rng.normal(size=sm.r) * 50)
        F1 = constraint_wrench(ts, tc, Gamma + G23, v, vc)
        assert np.abs(F1 - F0).max() < 1e-9 * np.abs(F0).max()
        # while the same amount of end-effector wrench does change it
        F2 = constraint_wrench(ts, tc, Gamma + ts.Je.T @ (rng.normal(size=6) * 50), v, vc)
        assert np.abs(F2 - F0).max() > 1e-3 * np.abs(F0).max()


def test_robust_force_model_meets_both_boxes():
    rng = np.random.default_rng(9)
    qp = ForceLimitQP(F_MAX, "robust")
    for _ in range(30):
        F_nom, S, f, R, v_e, Kdx = _force_problem(rng, 20.0)
        S = S * 0.6  # a client that takes only part of the wrench: the two models differ
        res = qp.solve(F_nom, S, f * 0.1, R, v_e, Kdx)
        assert res.ok
        assert np.all(np.abs(_Fc_ee(res.x, S, f * 0.1, R)) <= F_MAX * (1 + 1e-6) + 1e-7)  # full model
        assert np.all(np.abs(_Fc_ee(res.x, -np.eye(6), np.zeros(6), R)) <= F_MAX * (1 + 1e-6) + 1e-7)  # first order
