"""Properties of the projected coordinates and their dynamics: eqs. (7) to (14), (23)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.control.coordinates import (
    dynamically_consistent_inverse,
    nullspace_bases,
    nullspace_inverse,
    projected_coordinates,
    task_jacobian,
    task_jacobian_inverse,
)
from orbitgrasp.control.decoupling import projected_dynamics
from orbitgrasp.model import build_servicer_model
from orbitgrasp.model.dynamics import ServicerDynamics

from conftest import random_state, six_joint_servicer


def rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.fixture(params=["approach", "post-grasp", "six-joint"])
def case(request, sim_models, hil):
    sm, sc, _ = sim_models
    if request.param == "approach":
        model = sm
    elif request.param == "post-grasp":
        model = sc
    else:
        model = build_servicer_model(six_joint_servicer(hil))
    rng = np.random.default_rng(10)
    q, v = random_state(model, rng)
    t = ServicerDynamics(model).evaluate(q, v)
    return model, q, v, t


def test_nullspace_bases_annihilate_their_jacobians(case):
    model, q, v, t = case
    n, r = model.n, model.r
    Ne, Nen = nullspace_bases(t.Je, n, r)
    JT = task_jacobian(t.Je, n, r)
    assert np.abs(t.Je @ Ne).max() < 1e-12
    assert np.abs(JT[: 6 + n] @ Nen).max() < 1e-14
    assert np.linalg.matrix_rank(Ne) == n + r
    np.testing.assert_allclose(task_jacobian_inverse(t.Je, n, r) @ JT, np.eye(model.nv), atol=1e-12)


def test_lambda_block_diagonal_and_structured_inverses(case):
    model, q, v, t = case
    n, r = model.n, model.r
    pc = projected_coordinates(t, n, r)
    np.testing.assert_allclose(pc.JN @ pc.JN_inv, np.eye(model.nv), atol=1e-10)
    L = pc.JN_inv.T @ t.M @ pc.JN_inv
    assert rel(L, pc.Lambda) < 1e-9  # block diagonal to 1e-9 relative
    # eq. (10) generic forms give the same rows and inverses
    Ne = pc.Ne
    Jbar_n = np.hstack([np.zeros((n, 6)), np.eye(n), np.zeros((n, r))]) @ Ne @ nullspace_inverse(Ne, t.M)
    assert rel(pc.Jbar_n, Jbar_n) < 1e-9
    Nen = Ne[:, n:]
    Jbar_r = np.hstack([np.zeros((r, 6 + n)), np.eye(r)]) @ Nen @ nullspace_inverse(Nen, t.M)
    assert rel(pc.Jbar_r, Jbar_r) < 1e-9
    assert rel(pc.JN_inv[:, :6], dynamically_consistent_inverse(t.Je, t.M)) < 1e-9
    assert rel(pc.JN_inv[:, 6 : 6 + n], dynamically_consistent_inverse(pc.Jbar_n, t.M)) < 1e-9


def test_eq23_wheel_row(case):
    model, q, v, t = case
    n, r = model.n, model.r
    pc = projected_coordinates(t, n, r)
    Mrr, Mbr = t.M[6 + n :, 6 + n :], t.M[:6, 6 + n :]
    expected = np.hstack([np.linalg.solve(Mrr, Mbr.T), np.zeros((r, n)), np.eye(r)])
    assert rel(pc.Jbar_r, expected) < 1e-12
    assert np.abs(pc.Jbar_r[:, :3]).max() < 1e-12  # M_br^T = [0, M_wr^T]


def test_dynamic_consistency_and_load_independence(sim_models):
    sm, sc, _ = sim_models
    rng = np.random.default_rng(11)
    q, v = random_state(sm, rng)
    ts = ServicerDynamics(sm).evaluate(q, v)
    tsc = ServicerDynamics(sc).evaluate(q, v)
    n, r = sm.n, sm.r
    Ne, _ = nullspace_bases(ts.Je, n, r)
    # load independence: N^T M_sc = N^T M_s
    assert rel(Ne.T @ tsc.M, Ne.T @ ts.M) < 1e-12
    pcs, pcsc = projected_coordinates(ts, n, r), projected_coordinates(tsc, n, r)
    assert rel(pcsc.Jbar_n, pcs.Jbar_n) < 1e-9
    assert rel(pcsc.Jbar_r, pcs.Jbar_r) < 1e-12
    assert rel(pcsc.Lambda_n, pcs.Lambda_n) < 1e-9
    # dynamic consistency: J_e M_sc^-1 N^{T+} = 0 for both nullspace tasks
    for Jbar in (pcsc.Jbar_n, pcsc.Jbar_r):
        X = ts.Je @ np.linalg.solve(tsc.M, Jbar.T)
        assert np.abs(X).max() < 1e-10 * np.abs(ts.Je @ np.linalg.solve(tsc.M, ts.Je.T)).max()


def test_task_dynamics_lower_block_triangular(case):
    model, q, v, t = case
    n, r = model.n, model.r
    pc = projected_coordinates(t, n, r)
    pd = projected_dynamics(t, pc, v)
    for A in (pd.Lambda_task, pd.mu_task):
        scale = np.abs(A).max()
        assert np.abs(A[:6, 6:]).max() < 1e-9 * scale
        assert np.abs(A[6 : 6 + n, 6 + n :]).max() < 1e-9 * scale
    # diagonal blocks as printed in eq. (14)
    assert rel(pd.Lambda_task[6 : 6 + n, 6 : 6 + n], pc.Lambda_n) < 1e-9
    assert rel(pd.mu_task[:6, :6], pd.mu[:6, :6]) < 1e-9


def test_coriolis_decoupling_is_power_preserving(case):
    model, q, v, t = case
    pc = projected_coordinates(t, model.n, model.r)
    pd = projected_dynamics(t, pc, v)
    power_scale = np.abs(pd.v_N) @ np.abs(pd.mu) @ np.abs(pd.v_N)
    assert abs(pd.v_N @ pd.F_mu) < 1e-10 * power_scale
    # and dLambda/dt = mu + mu^T (follows from dM/dt = C + C^T)
    h = 3e-5
    tp = ServicerDynamics(model).evaluate(pin.integrate(model.model, q, v * h), v)
    tm = ServicerDynamics(model).evaluate(pin.integrate(model.model, q, -v * h), v)
    dL = (projected_coordinates(tp, model.n, model.r).Lambda - projected_coordinates(tm, model.n, model.r).Lambda) / (2 * h)
    assert rel(pd.mu + pd.mu.T, dL) < 1e-6


def test_analytic_time_derivatives_match_finite_differences(case):
    model, q, v, t = case
    n, r = model.n, model.r
    pc = projected_coordinates(t, n, r)
    h = 3e-5
    tp = ServicerDynamics(model).evaluate(pin.integrate(model.model, q, v * h), v)
    pcp = projected_coordinates(tp, n, r)
    tm = ServicerDynamics(model).evaluate(pin.integrate(model.model, q, -v * h), v)
    pcm = projected_coordinates(tm, n, r)
    assert rel(pc.dJN, (pcp.JN - pcm.JN) / (2 * h)) < 1e-6
    assert rel(pc.dJN_inv, (pcp.JN_inv - pcm.JN_inv) / (2 * h)) < 1e-6
    assert rel(pc.dJT_inv, (pcp.JT_inv - pcm.JT_inv) / (2 * h)) < 1e-6


def test_nullspaces_well_defined_at_arm_singularity(sim):
    """Arm stretched (q = 0): J_m loses rank, the bases and the control stay finite."""
    sm = build_servicer_model(sim.servicer)
    q = sm.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(sm.n))
    v = np.random.default_rng(12).normal(size=sm.nv) * 0.1
    t = ServicerDynamics(sm).evaluate(q, v)
    assert np.linalg.matrix_rank(t.Je[:, 6 : 6 + sm.n], tol=1e-6) < 6  # singular arm
    pc = projected_coordinates(t, sm.n, sm.r)
    pd = projected_dynamics(t, pc, v)
    for A in (pc.JN, pc.JN_inv, pc.dJN, pd.mu, pd.Lambda_task, pd.mu_task):
        assert np.all(np.isfinite(A))
    assert np.linalg.cond(pc.JN) < 1e6
    np.testing.assert_allclose(pc.JN @ pc.JN_inv, np.eye(sm.nv), atol=1e-9)
