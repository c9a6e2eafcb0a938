"""The two QPs pinned (issue 20): solutions of eqs. (19)-(22) and (23)-(25) equal those of an
independent solver (scipy's SLSQP on the problem written from the equations, not from the
class's matrices) and, for a small coupled case, a value worked out by hand; the constructors'
checks, the counters, the fallbacks and the solver wrapper.

The test's own statement of the problems:

* force QP: ``min (x - F_e)^T diag(1/F_c,max^2) (x - F_e)`` s.t. ``|R^T (S x + f)_lin|``,
  ``|R^T (S x + f)_ang| <= F_c,max`` (for every map k; at ``(1 - SET_MARGIN) F_c,max`` when K > 1)
  and ``v_e . (x - E K_Pe dx_e) <= 0``; ``"first-order"``: ``S = -I, f = 0``; ``"robust"``: the
  full box and the first-order box both.
* torque QP: ``min Q_tau_b |tb + Bt F|^2 + Q_tau_r |tw + F|^2`` (+ 1e-9 relative Tikhonov) s.t.
  ``|tb + Bt F| <= tau_b,max``, ``|tw_j + F_j| <= tau_r,max,j`` (finite ones) and
  ``|qdot_r + h (a0 + M_rr^-1 F)| <= w_max``; with ``Bt = Jbar_r[:, 3:6]^T``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from orbitgrasp.control.qp import FORCE_MODELS, DenseQP, ForceLimitQP, QPResult, TorqueRedistributionQP
from orbitgrasp.spatial import exp_so3

F_MAX = np.array([10.0, 6.0, 8.0, 7.0, 3.0, 5.0])  # unequal: a wrong weight or a swapped limit shows


def _assert_optimal(x, grad, rows, tol=1e-6):
    """``x`` is the minimizer of a convex quadratic with gradient ``grad(x)`` under the affine
    constraints ``A x + b >= 0`` (``rows``: pairs ``A, b``), by the KKT conditions (necessary and
    sufficient here): feasible, and the gradient a non-negative combination of the active rows'
    normals (NNLS), so no solver is trusted and none is needed."""
    A = np.vstack([np.atleast_2d(a) for a, _ in rows])
    b = np.concatenate([np.atleast_1d(c) for _, c in rows])
    scale = 1.0 + np.abs(b).max() + np.abs(A).max() * np.abs(x).max()
    slack = A @ x + b
    assert slack.min() >= -tol * scale, slack.min()
    act = slack <= tol * scale
    gr = grad(x)
    if act.any():
        lam, res = nnls(A[act].T, gr)
    else:
        res = np.linalg.norm(gr)
    assert res <= tol * (1.0 + np.linalg.norm(gr) + np.abs(A).max()), (res, np.linalg.norm(gr))


def _box(M, c, lim):
    """``|M x + c| <= lim`` as two affine rows ``>= 0``."""
    return [(-M, lim - c), (M, lim + c)]


def _force_check(model, x, F_e, S, f, R, v_e, sw, F_max=F_MAX):
    Q = 1.0 / F_max**2
    S, f = np.asarray(S, float), np.asarray(f, float)
    if model == "first-order":
        S, f = -np.eye(6), np.zeros(6)
    if S.ndim == 2:
        S, f = S[None], f[None]
    lim = F_max * (1 - ForceLimitQP.SET_MARGIN) if len(S) > 1 else F_max
    B = np.zeros((6, 6))
    B[:3, :3] = B[3:, 3:] = R.T  # world -> end-effector axes
    rows = [(-v_e[None], np.array([v_e @ sw]))]  # v_e . (x - E K dx) <= 0
    for Sk, fk in zip(S, f):
        rows += _box(B @ Sk, B @ fk, lim)
    if model == "robust":
        rows += _box(-B, np.zeros(6), F_max)
    _assert_optimal(x, lambda x: Q * (x - F_e), rows)


def _force_case(rng, K=1):
    S = -(np.eye(6) + rng.normal(size=(K, 6, 6)) * 0.1)
    f = rng.normal(size=(K, 6)) * 1.0
    R = exp_so3(rng.normal(size=3))
    v_e = rng.normal(size=6) * 0.05
    sw = rng.normal(size=6) * 2.0
    F_e = sw - 300.0 * v_e + rng.normal(size=6) * 15.0
    return F_e, (S[0], f[0]) if K == 1 else (S, f), R, v_e, sw


@pytest.mark.parametrize("model", FORCE_MODELS)
@pytest.mark.parametrize("backend", ["daqp", "proxsuite"])
def test_force_qp_equals_an_independent_solver(model, backend):
    rng = np.random.default_rng(30)
    qp = ForceLimitQP(F_MAX, model, backend)
    checked = active = 0
    for i in range(8):
        F_e, (S, f), R, v_e, sw = _force_case(rng, K=3 if model == "robust-set" else 1)
        if model == "robust":
            S = S * 0.6  # the two boxes differ
        res = qp.solve(F_e, S, f, R, v_e, sw)
        if not res.ok:  # (proxsuite 0.8 now and then: the nominal, counted; test_qp.py)
            assert backend == "proxsuite" and np.array_equal(res.x, F_e)
            continue
        _force_check(model, res.x, F_e, S, f, R, v_e, sw)
        checked += 1
        active += res.active
    # (the active flag reports the rows of eq. 21's maps, rows 0 .. 6K-1; with "robust" the
    # first-order guard binds here, and is not reported: see the issue note)
    assert checked >= 6 and (active >= 4 or model == "robust")
    assert qp.solves == 8 and qp.failures == 8 - checked


def test_force_qp_weighted_projection_by_hand():
    """One coupling row: v_e = (1, 1, 0, ...), E K dx = 0, F_e = (2, 3, 0, ...), S = -I, f = 0,
    R = I. The KKT conditions of min sum (x_i - F_i)^2 / Fmax_i^2 s.t. x1 + x2 <= 0 give
    x_i = F_i - lambda Fmax_i^2 with lambda = (F1 + F2) / (Fmax_1^2 + Fmax_2^2) = 5 / 136:
    x = (2 - 500/136, 3 - 180/136) = (-1.6765, 1.6765), both inside their boxes (10, 6)."""
    qp = ForceLimitQP(F_MAX)
    assert qp.model == "full"
    F_e = np.array([2.0, 3.0, 0, 0, 0, 0])
    v_e = np.array([1.0, 1.0, 0, 0, 0, 0])
    res = qp.solve(F_e, -np.eye(6), np.zeros(6), np.eye(3), v_e, np.zeros(6))
    lam = 5.0 / 136.0
    np.testing.assert_allclose(res.x, [2 - lam * 100, 3 - lam * 36, 0, 0, 0, 0], atol=1e-9)
    assert res.ok and not res.active  # eq. (22) binds, not the box of eq. (21)
    np.testing.assert_allclose(qp.Q, np.diag(1.0 / F_MAX**2), rtol=1e-15)
    # a box that binds through a rotation: R = 90 deg about z maps world x to ee y (limit 6)
    Rz = exp_so3(np.array([0, 0, np.pi / 2]))
    res = qp.solve(np.array([9.0, 0, 0, 0, 0, 0]), -np.eye(6), np.zeros(6), Rz, np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(res.x, [6.0, 0, 0, 0, 0, 0], atol=1e-9)
    assert res.active
    # with a constant part f: F_c = -x + f, |F_c,x| <= 10 with f_x = 4: x >= -6
    res = qp.solve(np.array([-9.0, 0, 0, 0, 0, 0]), -np.eye(6), np.array([4.0, 0, 0, 0, 0, 0]), np.eye(3), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(res.x, [-6.0, 0, 0, 0, 0, 0], atol=1e-9)
    assert res.active


def test_force_qp_active_at_the_boundary_and_the_set_margin():
    qp = ForceLimitQP(F_MAX, "robust-set")
    # two equal maps (K = 2): the limit is (1 - 0.005) F_c,max
    S, f = np.stack([-np.eye(6)] * 2), np.zeros((2, 6))
    res = qp.solve(np.array([20.0, 0, 0, 0, 0, 0]), S, f, np.eye(3), np.zeros(6), np.zeros(6))
    assert res.ok and res.active
    np.testing.assert_allclose(res.x[0], 10.0 * (1 - ForceLimitQP.SET_MARGIN), atol=1e-9)
    assert ForceLimitQP.SET_MARGIN == 0.005
    # one map in the set: the plain limit
    res = qp.solve(np.array([20.0, 0, 0, 0, 0, 0]), S[:1], f[:1], np.eye(3), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(res.x[0], 10.0, atol=1e-9)
    # just inside the margin-tightened limit: not active; on it: active
    inside = 10.0 * (1 - ForceLimitQP.SET_MARGIN) * (1 - 2e-6)
    res = qp.solve(np.array([inside, 0, 0, 0, 0, 0]), S, f, np.eye(3), np.zeros(6), np.zeros(6))
    assert res.ok and not res.active and res.x[0] == pytest.approx(inside, abs=1e-9)
    full = ForceLimitQP(F_MAX, "full")
    res = full.solve(np.array([10.0 * (1 - 2e-6), 0, 0, 0, 0, 0]), -np.eye(6), np.zeros(6), np.eye(3), np.zeros(6), np.zeros(6))
    assert res.ok and not res.active
    res = full.solve(np.array([10.0 * (1 - 0.5e-6), 0, 0, 0, 0, 0]), -np.eye(6), np.zeros(6), np.eye(3), np.zeros(6), np.zeros(6))
    assert res.ok and res.active  # within 1e-6 of the limit counts as on it


def test_force_qp_constructor_checks_and_sizes():
    with pytest.raises(ValueError, match=r"^F_c,max must be positive$"):
        ForceLimitQP(np.array([10.0, 10, 10, 7, 7, 0.0]))
    ForceLimitQP(np.full(6, 0.5))  # positive but below 1: valid
    with pytest.raises(ValueError) as exc:
        ForceLimitQP(F_MAX, "second-order")
    assert str(exc.value) == "force model must be one of 'full', 'first-order', 'robust', 'robust-set'"
    q = ForceLimitQP([10, 10, 10, 7, 7, 7])  # integers: kept as floats
    assert q.F_c_max.dtype == np.float64 and q.solves == 0 and q.failures == 0
    assert q._qp.nc == 7 and q._qp.nx == 6 and q._qp.backend == "daqp"
    assert ForceLimitQP(F_MAX, "robust")._qp.nc == 13
    assert ForceLimitQP(F_MAX, "full", "proxsuite")._qp.backend == "proxsuite"
    # robust-set with K maps uses a solver of 6K + 1 rows, made once and kept (its warm start)
    rs = ForceLimitQP(F_MAX, "robust-set")
    assert rs.qp_for_rows(7) is rs._qp
    a = rs.qp_for_rows(19)
    assert a is rs.qp_for_rows(19) and a.nc == 19 and a.nx == 6 and a.backend == "daqp"
    assert ForceLimitQP(F_MAX, "robust-set", "proxsuite").qp_for_rows(13).backend == "proxsuite"


@pytest.mark.parametrize("backend", ["daqp", "proxsuite"])
def test_force_qp_failure_returns_the_nominal_flagged(backend):
    qp = ForceLimitQP(F_MAX, "full", backend)
    F_nom = np.array([1.0, 2, 3, 0, 0, 0])
    res = qp.solve(F_nom, np.zeros((6, 6)), np.array([100.0, 0, 0, 0, 0, 0]), np.eye(3), np.zeros(6), np.zeros(6))
    assert res.ok is False and res.active is False and isinstance(res.iterations, int)
    np.testing.assert_array_equal(res.x, F_nom)
    assert res.x is not F_nom and qp.failures == 1 and qp.solves == 1
    res = qp.solve(np.array([30.0, 0, 0, 0, 0, 0]), -np.eye(6), np.zeros(6), np.eye(3), np.zeros(6), np.zeros(6))
    assert res.ok is True and res.active is True and isinstance(res.iterations, int) and res.iterations >= 1
    assert qp.failures == 1 and qp.solves == 2


def test_first_order_model_ignores_the_given_map():
    qp = ForceLimitQP(F_MAX, "first-order")
    S = np.eye(6) * 3.0
    res = qp.solve(np.array([30.0, -20.0, 0, 0, 0, 1.0]), S, np.ones(6) * 50, np.eye(3), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(res.x, [10.0, -6.0, 0, 0, 0, 1.0], atol=1e-9)
    assert res.ok and res.active
    # integer maps: taken as floats
    full = ForceLimitQP(F_MAX)
    res = full.solve(np.array([30.0, 0, 0, 0, 0, 0]), -np.eye(6, dtype=int), np.zeros(6, dtype=int), np.eye(3), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(res.x, [10.0, 0, 0, 0, 0, 0], atol=1e-9)


# ---------------------------------------------------------------- torque QP, eqs. (23)-(25)

N, R_W = 7, 4


def _wheel_map(tilt=0.5):
    axes = np.array([[np.cos(a) * np.cos(tilt), np.sin(a) * np.cos(tilt), np.sin(tilt)]
                     for a in np.pi / 4 + np.arange(R_W) * np.pi / 2])
    J = np.zeros((R_W, 6 + N + R_W))
    J[:, 3:6] = axes
    J[:, 6 + N:] = np.eye(R_W)
    return J


def _torque_check(x, G, J, Qb, Qr, tau_b_max, wt=None, speed=None):
    Bt = J[:, 3:6].T
    tb, tw = G[3:6], G[6 + N:]
    H = Qb * Bt.T @ Bt + Qr * np.eye(R_W)
    eps = TorqueRedistributionQP.TIKHONOV * (1 + np.max(np.diag(H)))
    rows = _box(Bt, tb, tau_b_max)
    if wt is not None:
        fin = np.isfinite(wt) & (wt < 1e8)
        rows += _box(np.eye(R_W)[fin], tw[fin], wt[fin])
    if speed is not None:
        wr, a0, Mrr, wmax, h = speed
        rows += _box(h * np.linalg.inv(Mrr), wr + h * a0, np.full(R_W, wmax))
    _assert_optimal(x, lambda F: Qb * Bt.T @ (tb + Bt @ F) + Qr * (tw + F) + eps * F, rows)


@pytest.mark.parametrize("backend", ["daqp"])  # (proxsuite 0.8 spins for minutes on some of these)
def test_torque_qp_equals_an_independent_solver(backend):
    """Post-grasp weights (Q_tau_b = 0.5, Q_tau_r = 1): a unique minimizer; with a finite limit on
    two of the four wheels (the others infinite or 1e9: no row) and the wheel-speed rows."""
    rng = np.random.default_rng(31)
    J = _wheel_map()
    wt = np.array([0.8, np.inf, 1.2, 1e9])
    qp = TorqueRedistributionQP(N, R_W, np.full(3, 6.0), wheel_torque_max=wt, backend=backend)
    assert list(qp.wheel_rows) == [0, 2] and qp._qp.nc == 5
    Mrr = np.diag([0.12, 0.1, 0.15, 0.11])
    active = checked = 0
    for i in range(10):
        G = rng.normal(size=6 + N + R_W) * 4.0
        G[3:6] *= 2.0
        # wheels near their speed limit (50-59 of 60 rad/s, either sign): the speed rows bind
        wr = rng.choice([-1.0, 1.0], R_W) * rng.uniform(50.0, 59.0, R_W)
        speed = (wr, rng.normal(size=R_W) * 2.0, Mrr, 60.0, 0.5) if i % 2 else None
        res = qp.solve(G, J, 0.5, 1.0, np.zeros(R_W), speed=speed)
        if not res.ok:
            continue
        _torque_check(res.x, G, J, 0.5, 1.0, np.full(3, 6.0), wt, speed)
        active += res.active
        checked += 1
    assert checked >= 6 and active >= 3
    assert qp.solves == 10 and qp.failures == 10 - checked
    # the speed rows made a solver of their own (5 + 4 rows), kept for its warm start
    assert set(qp._qps) == {9} and qp.qp_for_rows(9) is qp._qps[9] and qp.qp_for_rows(5) is qp._qp
    assert qp._qps[9].nx == R_W and qp._qps[9].backend == backend
    a = qp.qp_for_rows(11)
    assert qp.qp_for_rows(11) is a and a.nc == 11 and a.nx == R_W
    assert TorqueRedistributionQP(N, R_W, np.full(3, 1.0), backend="proxsuite").qp_for_rows(8).backend == "proxsuite"


def test_torque_qp_by_hand_one_wheel_per_axis():
    """Three wheels on the base axes (Bt = I), Q_tau_b = 1, Q_tau_r = 1: min |tb + F|^2 + |tw + F|^2
    gives F = -(tb + tw)/2 (up to the 1e-9 Tikhonov term), tau_b = (tb - tw)/2. With tb = (4, -2,
    6), tw = (0, 2, -2): F = (-2, 0, -2), tau_b = (2, -2, 4), tau_r = (-2, 2, -4)."""
    n, r = 1, 3
    J = np.zeros((r, 6 + n + r))
    J[:, 3:6] = np.eye(3)
    J[:, 6 + n:] = np.eye(3)
    G = np.zeros(6 + n + r)
    G[3:6] = [4.0, -2.0, 6.0]
    G[6 + n:] = [0.0, 2.0, -2.0]
    qp = TorqueRedistributionQP(n, r, np.full(3, 10.0))
    res = qp.solve(G, J, 1.0, 1.0, np.zeros(r))
    np.testing.assert_allclose(res.x, [-2.0, 0.0, -2.0], atol=1e-7)
    assert res.ok and not res.active and res.iterations >= 0
    # thrusters limited to 3 Nm: tau_b,z = 6 + F_z must be <= 3, F_z = -3; the others as before
    qp3 = TorqueRedistributionQP(n, r, np.full(3, 3.0))
    res = qp3.solve(G, J, 1.0, 1.0, np.zeros(r))
    np.testing.assert_allclose(res.x, [-2.0, 0.0, -3.0], atol=1e-7)
    assert res.ok and res.active and isinstance(res.iterations, int) and res.iterations >= 1
    # limits of 7 Nm: tau_b = (2, -2, 4) is inside (while tb - F = (6, -2, 8) would not be)
    res = TorqueRedistributionQP(n, r, np.full(3, 7.0)).solve(G, J, 1.0, 1.0, np.zeros(r))
    np.testing.assert_allclose(res.x, [-2.0, 0.0, -2.0], atol=1e-7)
    assert res.ok and not res.active
    # wheel z limited to 3.5 Nm: tau_r,z = -2 + F_z >= -3.5 cannot hold with F_z = -3 and tau_b,z
    # <= 3 needs F_z <= -3: F_z in [-1.5 - ..]: infeasible -> best effort within the wheel limits
    qpw = TorqueRedistributionQP(n, r, np.full(3, 3.0), wheel_torque_max=np.array([9.0, 9.0, 0.5]))
    res = qpw.solve(G, J, 1.0, 1.0, np.zeros(r))
    assert res.ok is False and res.active is True and qpw.failures == 1 and qpw.solves == 1
    assert isinstance(res.iterations, int) and res.iterations >= 1
    # best effort: min |tau_b|^2 s.t. |tw + F| <= wt: F_x = -4 (tau_b,x = 0), F_y = 2 (0),
    # F_z = -6 clipped to -2 - (-0.5) ... |(-2) + F_z| <= 0.5: F_z in [1.5, 2.5], nearest -6: 1.5
    np.testing.assert_allclose(res.x, [-4.0, 2.0, 1.5], atol=1e-6)


def test_torque_qp_approach_is_the_minimum_norm_solution():
    """Q_tau_r = 0 (approach): |tb + Bt F|^2 has a one-dimensional set of minimizers (4 wheels);
    the Tikhonov term picks the minimum-norm one, F = -pinv(Bt) tb."""
    J = _wheel_map()
    Bt = J[:, 3:6].T
    G = np.zeros(6 + N + R_W)
    G[3:6] = [3.0, -1.0, 2.0]
    G[6 + N:] = [5.0, -5.0, 1.0, 2.0]  # (no weight in the approach: must not matter)
    for scale in (1.0, 1e3):  # max diag H above 1
        qp = TorqueRedistributionQP(N, R_W, np.full(3, 1e3 * scale))
        res = qp.solve(G * scale, J, 1.0 * scale, 0.0, np.zeros(R_W))
        assert res.ok and not res.active
        np.testing.assert_allclose(res.x, -np.linalg.pinv(Bt) @ G[3:6] * scale, rtol=1e-6, atol=1e-9)


def _best_effort_check(x, G, J, box):
    """x minimizes |tau_b|^2 = |tb + Bt F|^2 (+ Tikhonov) within |F| <= box (the wheel rows)."""
    Bt = J[:, 3:6].T
    tb = G[3:6]
    eps = TorqueRedistributionQP.TIKHONOV * (1 + np.max(np.diag(Bt.T @ Bt)))
    _assert_optimal(x, lambda F: Bt.T @ (tb + Bt @ F) + eps * F, _box(np.eye(R_W), np.zeros(R_W), np.full(R_W, box)))


def test_torque_qp_best_effort_paths():
    """The torque QP infeasible (the thrusters' 1 Nm cannot hold 30 Nm with wheels of 0.5 Nm):
    the best effort min |tau_b|^2 within the wheel rows, nominal F'_r never used here."""
    J = _wheel_map()
    G = np.zeros(6 + N + R_W)
    G[3:6] = [30.0, -10.0, 5.0]
    G[6 + N:] = [0.1, -0.1, 0.05, 0.0]  # (tw: not in the best-effort objective, in the motor rows)
    nominal = np.array([0.1, 0.2, 0.3, 0.4])
    Mrr = np.eye(R_W) * 0.1

    def fresh():
        return TorqueRedistributionQP(N, R_W, np.full(3, 1.0), wheel_torque_max=np.full(R_W, 0.5))

    qp = fresh()
    res = qp.solve(G, J, 1.0, 0.0, nominal)
    assert not res.ok and res.active and qp.failures == 1 and qp.solves == 1
    Gm = G.copy()
    Gm[6 + N:] = 0.0
    # the motor rows |tw + F| <= 0.5: in F, a box shifted by -tw
    Bt = J[:, 3:6].T
    eps = TorqueRedistributionQP.TIKHONOV * (1 + np.max(np.diag(Bt.T @ Bt)))
    tw = G[6 + N:]
    _assert_optimal(res.x, lambda F: Bt.T @ (G[3:6] + Bt @ F) + eps * F, _box(np.eye(R_W), tw, np.full(R_W, 0.5)))
    assert qp._fallback is not None and qp._fallback.nc == R_W
    kept = qp._fallback
    qp.solve(G, J, 1.0, 0.0, nominal)
    assert qp._fallback is kept and qp.failures == 2  # the same rows: the same solver (its warm start)
    # speed rows that conflict with the motor limits (100 rad/s > 10 rad/s needs -9 Nm): the
    # motor rows are kept, the speed rows dropped
    qs = fresh()
    Gi = np.zeros(6 + N + R_W)
    Gi[3:6] = [1.5, 1.5, 0.0]  # (a best effort with wheels inside their limits: not a vertex)
    res = qs.solve(Gi, J, 1.0, 0.0, nominal, speed=(np.full(R_W, 100.0), np.zeros(R_W), Mrr, 10.0, 0.1))
    assert not res.ok and qs.failures == 1
    assert np.sum(np.abs(np.abs(res.x) - 0.5) > 1e-3) >= 1
    _best_effort_check(res.x, Gi, J, 0.5)
    assert qs._fallback.nc == 2 * R_W
    # speed rows tighter than the motor rows (|F| <= wmax M / h = 0.2): best effort within them
    qb = fresh()
    res = qb.solve(Gm, J, 1.0, 0.0, nominal, speed=(np.zeros(R_W), np.zeros(R_W), Mrr, 0.2, 0.1))
    assert not res.ok
    _best_effort_check(res.x, Gm, J, 0.2)
    # looser ones: the motor rows bind
    res = qb.solve(Gm, J, 1.0, 0.0, nominal, speed=(np.zeros(R_W), np.zeros(R_W), Mrr, 10.0, 0.1))
    _best_effort_check(res.x, Gm, J, 0.5)
    assert qb.failures == 2 and qb.solves == 2
    # speed rows only (no motor limits)
    qn = TorqueRedistributionQP(N, R_W, np.full(3, 1.0))
    res = qn.solve(Gm, J, 1.0, 0.0, nominal, speed=(np.zeros(R_W), np.zeros(R_W), Mrr, 0.2, 0.1))
    assert not res.ok
    _best_effort_check(res.x, Gm, J, 0.2)


def test_torque_qp_best_effort_without_wheel_rows_is_the_least_squares_fit():
    """No wheel rows at all: the fallback is the unconstrained min |tau_b|^2 (minimum norm)."""
    J = _wheel_map()
    Bt = J[:, 3:6].T
    qp = TorqueRedistributionQP(N, R_W, np.full(3, 1.0))
    G = np.zeros(6 + N + R_W)
    G[3:6] = [2.0, -1.0, 0.5]
    y = qp._best_effort(Bt, G[3:6], G[6 + N:], np.full(R_W, 7.0), np.zeros((0, R_W)), np.zeros(0), np.zeros(0))
    np.testing.assert_allclose(y, -np.linalg.pinv(Bt) @ G[3:6], rtol=1e-6, atol=1e-9)
    # a non-finite demand: the nominal (a copy)
    nominal = np.full(R_W, 7.0)
    G[3] = np.nan
    y = qp._best_effort(Bt, G[3:6], G[6 + N:], nominal, np.zeros((0, R_W)), np.zeros(0), np.zeros(0))
    np.testing.assert_array_equal(y, nominal)
    assert y is not nominal


def test_torque_qp_falls_back_to_the_nominal_when_even_the_wheel_rows_conflict():
    J = _wheel_map()
    qp = TorqueRedistributionQP(N, R_W, np.full(3, 1.0), wheel_torque_max=np.full(R_W, 0.5))
    G = np.zeros(6 + N + R_W)
    G[3:6] = [30.0, 0, 0]
    Bt = J[:, 3:6].T
    nominal = np.array([0.1, 0.2, 0.3, 0.4])
    C = np.vstack([np.eye(R_W), np.eye(R_W)])  # motor rows 0.5 and speed rows that exclude them
    l = np.concatenate([np.full(R_W, -0.5), np.full(R_W, 5.0)])
    u = np.concatenate([np.full(R_W, 0.5), np.full(R_W, 6.0)])
    y = qp._best_effort(Bt, G[3:6], G[6 + N:], nominal, C, l, u)
    assert np.all(np.abs(y) <= 0.5 + 1e-9)  # the motor rows kept, the speed rows dropped


def test_torque_qp_constructor():
    qp = TorqueRedistributionQP(N, R_W, [15, 15, 15], wheel_torque_max=[1, 2, 3, 4])
    assert qp.tau_b_max.dtype == np.float64 and qp.wheel_torque_max.dtype == np.float64
    assert list(qp.wheel_rows) == [0, 1, 2, 3] and qp._qp.nc == 7 and qp._qp.backend == "daqp"
    assert qp.solves == 0 and qp.failures == 0 and qp._qps == {} and qp._fallback is None
    big = TorqueRedistributionQP(N, R_W, np.full(3, 15.0), wheel_torque_max=np.array([1e8, 1e8 - 1, np.nan, np.inf]))
    assert list(big.wheel_rows) == [1]  # 1e8 and above (and NaN) mean "no limit"
    assert TorqueRedistributionQP(N, R_W, np.full(3, 1.0), backend="proxsuite")._qp.backend == "proxsuite"
    free = TorqueRedistributionQP(N, R_W, np.full(3, 1.0))
    assert free.wheel_torque_max.shape == (R_W,) and np.all(free.wheel_torque_max == np.inf) and free._qp.nc == 3
    pq = TorqueRedistributionQP(N, R_W, np.full(3, 1.0), wheel_torque_max=np.full(R_W, 0.5), backend="proxsuite")
    G = np.zeros(6 + N + R_W)
    G[3:6] = [30.0, -10.0, 5.0]
    res = pq.solve(G, _wheel_map(), 1.0, 0.0, np.zeros(R_W))
    assert not res.ok and pq._fallback.backend == "proxsuite"


# ---------------------------------------------------------------- the solver wrapper


@pytest.mark.parametrize("backend", ["daqp", "proxsuite"])
def test_dense_qp_solves_a_box_projection_and_warm_starts(backend):
    """min 1/2 |x - (3, -4)|^2 s.t. -1 <= x1 <= 1, x1 + x2 >= -2: x = (1, -3)."""
    qp = DenseQP(2, 2, backend)
    H, g = np.eye(2), -np.array([3.0, -4.0])
    C = np.array([[1.0, 0.0], [1.0, 1.0]])
    x, ok, it = qp.solve(H, g, C, np.array([-1.0, -2.0]), np.array([1.0, 1e20]))
    assert ok and isinstance(ok, bool) and isinstance(it, int) and it >= 1
    np.testing.assert_allclose(x, [1.0, -3.0], atol=1e-7)
    np.testing.assert_allclose(qp.warm_start, [1.0, -3.0], atol=1e-7)
    # again with other data (proxsuite: update, not init)
    x, ok, _ = qp.solve(H, -np.array([0.5, 0.5]), C, np.array([-1.0, -2.0]), np.array([1.0, 1e20]))
    assert ok
    np.testing.assert_allclose(x, [0.5, 0.5], atol=1e-7)
    np.testing.assert_allclose(qp.warm_start, [0.5, 0.5], atol=1e-7)
    # an infeasible problem leaves the warm start alone
    x, ok, _ = qp.solve(H, g, C, np.array([2.0, -2.0]), np.array([1.0, 1e20]))
    assert not ok
    np.testing.assert_allclose(qp.warm_start, [0.5, 0.5], atol=1e-7)


def test_dense_qp_takes_other_layouts_and_names_unknown_backends():
    qp = DenseQP(2, 2)
    assert qp.backend == "daqp" and qp.nx == 2 and qp.nc == 2
    H = np.asfortranarray(np.array([[2.0, 0.5], [0.5, 1.0]]))
    C = np.asfortranarray(np.array([[1.0, 0.0], [1.0, 1.0]]))
    x, ok, it = qp.solve(H, np.array([-1.0, -1.0]), C[:, :], np.array([-1.0, -2.0]), np.array([1.0, 1e20]))
    assert ok and it >= 0
    np.testing.assert_allclose(x, np.linalg.solve(H, [1.0, 1.0]), atol=1e-9)  # the unconstrained minimizer is inside
    ints = qp.solve(np.eye(2, dtype=int), np.array([-3, 4]), np.eye(2, dtype=int), np.array([-1, -1]), np.array([1, 1]))
    assert ints[1]
    np.testing.assert_allclose(ints[0], [1.0, -1.0], atol=1e-9)
    # a read-only, Fortran-ordered problem with a binding, asymmetric row: copied, not misread
    H2 = np.asfortranarray(np.array([[2.0, 0.5], [0.5, 1.0]]))
    C2 = np.asfortranarray(np.array([[1.0, 2.0], [0.0, 1.0]]))
    for a in (H2, C2):
        a.setflags(write=False)
    x, ok, _ = DenseQP(2, 2).solve(H2, np.array([-4.0, -4.0]), C2, np.array([-1e20, -1e20]), np.array([1.0, 1e20]))
    assert ok
    _assert_optimal(x, lambda z: H2 @ z + np.array([-4.0, -4.0]), [(-C2[:1], np.array([1.0]))], tol=1e-9)
    with pytest.raises(ValueError, match="unknown QP backend 'cvx'"):
        DenseQP(2, 2, "cvx")
    assert QPResult(np.zeros(1), True, False).iterations == 0


# ---- issue 20: the last qp survivors (the proxsuite branch, daqp's retry, the fallbacks' arguments)


class _RecordingProx:
    """Stands in for the proxsuite QP object: forwards everything, records init/update/solve."""

    def __init__(self, qp):
        self.__dict__["_qp"], self.__dict__["calls"] = qp, []

    def __getattr__(self, name):
        attr = getattr(self._qp, name)
        if name in ("init", "update", "solve"):
            def rec(*a, **kw):
                self.calls.append((name, tuple(sorted(kw))))
                return attr(*a, **kw)
            return rec
        return attr


def test_dense_qp_proxsuite_inits_once_then_updates_every_matrix_and_warm_starts():
    """proxsuite: a problem of nx variables, no equality rows and nc inequality rows; the first
    solve calls init, every later one update with all five arrays (H included: a changed Hessian
    is a changed problem), and from the second solve on the iterate starts from the last result."""
    import proxsuite

    qp = DenseQP(2, 2, "proxsuite")
    model = qp._qp.model
    assert (model.dim, model.n_eq, model.n_in) == (2, 0, 2)
    assert qp._qp.settings.initial_guess != proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    rec = qp._qp = _RecordingProx(qp._qp)
    C = np.array([[1.0, 0.0], [0.0, 1.0]])
    lo, hi = np.full(2, -10.0), np.full(2, 10.0)  # inactive: x = -H^-1 g
    x, ok, _ = qp.solve(np.eye(2), np.array([-1.0, -2.0]), C, lo, hi)
    assert ok
    np.testing.assert_allclose(x, [1.0, 2.0], atol=1e-6)
    assert qp._qp.settings.initial_guess == proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    x, ok, _ = qp.solve(4.0 * np.eye(2), np.array([-1.0, -2.0]), C, lo, hi)  # only H changed
    assert ok
    np.testing.assert_allclose(x, [0.25, 0.5], atol=1e-6)
    x, ok, _ = qp.solve(np.diag([1.0, 2.0]), np.array([-1.0, -2.0]), C, lo, hi)
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-6)
    names = [c[0] for c in rec.calls]
    assert names == ["init", "solve", "update", "solve", "update", "solve"]
    assert rec.calls[2][1] == ("C", "H", "g", "l", "u")


@pytest.mark.parametrize("which", ["g", "u", "l"])
def test_dense_qp_copies_a_read_only_vector_for_daqp(which):
    """daqp takes writable buffers only: a read-only g, u or l goes through the copy, and the
    result is that of the same problem with writable arrays."""
    H, C = np.eye(2), np.array([[1.0, 0.0], [1.0, 1.0]])
    arrs = {"g": -np.array([3.0, -4.0]), "l": np.array([-1.0, -2.0]), "u": np.array([1.0, 1e20])}
    arrs[which] = arrs[which].copy()
    arrs[which].setflags(write=False)
    x, ok, _ = DenseQP(2, 2).solve(H, arrs["g"], C, arrs["l"], arrs["u"])
    assert ok
    np.testing.assert_allclose(x, [1.0, -3.0], atol=1e-9)


def test_force_qp_failure_reports_the_solvers_iterations(monkeypatch):
    """A failed force QP returns the nominal F'_e, not ok, and the iterations the solver spent."""
    monkeypatch.setattr(DenseQP, "solve", lambda self, H, g, C, l, u: (np.full(self.nx, np.nan), False, 17))
    q = ForceLimitQP(F_MAX, "full")
    F_e = np.arange(1.0, 7.0)
    res = q.solve_problem(F_e, np.eye(6), np.zeros(6), np.eye(6), -np.ones(6), np.ones(6), np.zeros(6))
    assert not res.ok and res.iterations == 17 and q.failures == 1
    np.testing.assert_array_equal(res.x, F_e)


def test_torque_qp_nan_demand_returns_the_nominal_through_the_rotation():
    """A non-finite base-torque demand with no wheel rows: the QP fails, the best effort is not
    finite, and the result is the nominal F'_r (rotated into y and back: the same vector)."""
    J = _wheel_map()
    qp = TorqueRedistributionQP(N, R_W, np.full(3, 1.0))
    G = np.zeros(6 + N + R_W)
    G[3:6] = [np.nan, 1.0, 0.0]
    nominal = np.array([0.1, -0.2, 0.3, 0.4])
    res = qp.solve(G, J, 1.0, 0.0, nominal)
    assert not res.ok and qp.failures == 1
    np.testing.assert_allclose(res.x, nominal, atol=1e-12)


@pytest.mark.parametrize("a0", [5.0, -5.0])
def test_torque_qp_speed_rows_shift_with_the_free_acceleration(a0):
    """Speed rows |qdot_r + h (a0 + M_rr^-1 F'_r)| <= w_max with qdot_r = 0, h = 0.1 s,
    M_rr = 0.1 I, w_max = 1 rad/s: F'_r in [(-10 - a0) / 10, (10 - a0) / 10] per wheel. The
    wheel-torque objective wants F'_r = 2 (tw = -2, Q_tau_b = 0): the upper bound binds,
    F'_r = (10 - a0) / 10 = 0.5 for a0 = 5 and 1.5 for a0 = -5."""
    J = _wheel_map()
    qp = TorqueRedistributionQP(N, R_W, np.full(3, 1e6))
    G = np.zeros(6 + N + R_W)
    G[6 + N:] = -2.0
    speed = (np.zeros(R_W), np.full(R_W, a0), 0.1 * np.eye(R_W), 1.0, 0.1)
    res = qp.solve(G, J, 0.0, 1.0, np.zeros(R_W), speed=speed)
    assert res.ok
    np.testing.assert_allclose(res.x, np.full(R_W, (10.0 - a0) / 10.0), atol=1e-6)


def test_torque_qp_best_effort_keeps_the_motor_rows_and_their_optimum(monkeypatch):
    """Speed rows that exclude the motor rows: the best effort is the optimum of min |tau_b|^2
    within the motor rows alone (here an interior point: the wheels give all of tau_b); both fallback solvers are made with the
    QP's own backend."""
    import orbitgrasp.control.qp as qpmod

    made = []

    class Recording(DenseQP):
        def __init__(self, nx, nc, backend="daqp"):
            made.append((nc, backend))
            super().__init__(nx, nc, "daqp")  # (solved by daqp: proxsuite spins on the infeasible one)

    J = _wheel_map()
    Bt = J[:, 3:6].T
    G = np.zeros(6 + N + R_W)
    G[3:6] = [0.3, -0.2, 0.1]  # (within what the wheels' 0.5 Nm can give: an interior optimum)
    C = np.vstack([np.eye(R_W), np.eye(R_W)])
    l = np.concatenate([np.full(R_W, -0.5), np.full(R_W, 5.0)])
    u = np.concatenate([np.full(R_W, 0.5), np.full(R_W, 6.0)])
    for backend in ("daqp", "proxsuite"):
        made.clear()
        qp = TorqueRedistributionQP(N, R_W, np.full(3, 1.0), wheel_torque_max=np.full(R_W, 0.5), backend=backend)
        monkeypatch.setattr(qpmod, "DenseQP", Recording)
        y = qp._best_effort(Bt, G[3:6], G[6 + N:], np.zeros(R_W), C, l, u)
        monkeypatch.setattr(qpmod, "DenseQP", DenseQP)
        assert made == [(2 * R_W, backend), (R_W, backend)]
        assert np.all(np.abs(y) < 0.5 - 1e-3)
        np.testing.assert_allclose(G[3:6] + Bt @ y, 0.0, atol=1e-6)  # the thrusters need nothing
        _best_effort_check(y, G, J, 0.5)
