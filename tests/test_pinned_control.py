"""The control law at fixed states against values derived without either of its implementations
(issue 20): a mistake shared by the numpy reference path and the compiled core fails here.

The independent side is MuJoCo's multibody model of the same servicer (the plant's scene: its
own mass matrix ``mj_fullM`` and end-effector Jacobian ``mj_jacSite``, no Pinocchio), and the
paper's definitions in their generic form: nullspace bases from an SVD (``scipy.linalg.null_space``,
not the closed form of eq. 8), the M-weighted inverses of eq. (10) and the quaternion error from
scipy's rotations.

* At rest (v = 0) every Coriolis term vanishes and eq. (16) is ``Gamma = J_N^T F'`` with
  ``F' = Lambda J_N J_T^-1 [a_e; ddq_n; 0] + [E K_Pe dx_e + K_De dv_e; K_Pn dq_n + K_Dn ddq_n; 0]``:
  checked term by term against the controller's Gamma (torque QP off: the nominal law).
* Moving (v != 0), with the end effector exactly on its reference: the closed loop must give the
  end effector exactly the desired acceleration, whatever the nullspace motion (eq. 13: the
  decoupled T1 row ``Lambda_e dv_e/dt + mu_e v_e = F'_e``). MuJoCo applies the controller's
  Gamma and its forward dynamics give the acceleration; this checks the Coriolis decoupling of
  eq. (12) and the feed-forward terms of eqs. (14)-(15), in both paths.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg as sl
from scipy.spatial.transform import Rotation

from orbitgrasp import UnifiedController
from orbitgrasp.control.law import TaskReference
from orbitgrasp.mission import build_plant
from orbitgrasp.scenario import load_scenario, merge

CORES = ["reference", "compiled"]
SIM_OVERRIDES = {"qp": {"torque": False}, "gains": {"approach": {
    "K_Pe": [250.0, 180.0, 120.0, 60.0, 35.0, 15.0], "K_De": [200.0, 170.0, 150.0, 125.0, 110.0, 90.0],
    "K_Pn": [120.0, 110.0, 100.0, 90.0, 50.0, 45.0, 40.0], "K_Dn": [30.0, 28.0, 25.0, 20.0, 12.0, 10.0, 8.0]}}}


@pytest.fixture(scope="module")
def scenario():
    # the nominal law: the torque QP would redistribute F'_r (it does not change F'_e, F'_n);
    # anisotropic gains: with SIM's equal rotational stiffnesses E^T K eps = E K eps (S(eps) eps
    # = 0), so a transposed E would pass
    return load_scenario("sim", SIM_OVERRIDES)


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class MujocoTerms:
    """M, J_e and the conversions between MuJoCo's and the controller's velocity coordinates.

    Controller (Pinocchio, docs/conventions.md): ``v = [v_b (base axes), w_b (base axes), dq_n, dq_r]``;
    MuJoCo's free joint: linear velocity in world axes, so ``qvel_s = T v`` with
    ``T = diag(R_b, I, ...)`` and, by power, ``qfrc_s = T^-T Gamma = T Gamma``.
    """

    def __init__(self, plant):
        self.plant = plant
        self.idx = np.concatenate([np.arange(6), plant.arm_dof, plant.wheel_dof])

    def T(self):
        d = self.plant.data
        N = len(self.idx)
        T = np.eye(N)
        T[:3, :3] = d.xmat[self.plant.base_id].reshape(3, 3)
        return T

    def M(self):
        m, d = self.plant.model, self.plant.data
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        T = self.T()
        return T.T @ full[np.ix_(self.idx, self.idx)] @ T

    def J_e(self, data=None):
        m, d = self.plant.model, (data or self.plant.data)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, self.plant.ee_site)
        T = np.eye(len(self.idx))
        T[:3, :3] = d.xmat[self.plant.base_id].reshape(3, 3)
        return np.vstack([jp, jr])[:, self.idx] @ T

    def ee_pose(self):
        d = self.plant.data
        return d.site_xmat[self.plant.ee_site].reshape(3, 3).copy(), d.site_xpos[self.plant.ee_site].copy()

    def ee_twist(self):
        d = self.plant.data
        jp, jr = np.zeros((3, self.plant.model.nv)), np.zeros((3, self.plant.model.nv))
        mujoco.mj_jacSite(self.plant.model, d, jp, jr, self.plant.ee_site)
        return np.concatenate([jp @ d.qvel, jr @ d.qvel])

    def ee_acceleration(self, Gamma):
        """Apply Gamma (controller coordinates) and return the end effector's classical
        acceleration ``[dv/dt; dw/dt]`` (world axes): ``J qacc + dJ/dt qvel``, with ``dJ/dt`` by
        central differences along the motion."""
        m, d = self.plant.model, self.plant.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self.idx] = self.T() @ Gamma
        mujoco.mj_forward(m, d)
        qacc = d.qacc.copy()
        h = 1e-6
        Js = []
        for s in (h, -h):
            d2 = mujoco.MjData(m)
            d2.qpos[:] = d.qpos
            mujoco.mj_integratePos(m, d2.qpos, d.qvel, s)
            mujoco.mj_kinematics(m, d2)
            mujoco.mj_comPos(m, d2)
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d2, jp, jr, self.plant.ee_site)
            Js.append(np.vstack([jp, jr]))
        dJ = (Js[0] - Js[1]) / (2 * h)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, self.plant.ee_site)
        return np.vstack([jp, jr]) @ qacc + dJ @ d.qvel


def generic_extended_jacobian(Je, M, n, r):
    """J_N of eq. (9) from the generic definitions: any bases of the nullspaces (SVD) and the
    M-weighted inverse of eq. (10) (the projector ``N N^{M+}`` does not depend on the basis)."""
    N = 6 + n + r
    Jn = np.zeros((n, N))
    Jn[:, 6 : 6 + n] = np.eye(n)
    Jr = np.zeros((r, N))
    Jr[:, 6 + n :] = np.eye(r)
    Ne = sl.null_space(Je)
    Nen = sl.null_space(np.vstack([Je, Jn]))
    assert Ne.shape == (N, n + r) and Nen.shape == (N, r)

    def Mplus(B):
        return np.linalg.solve(B.T @ M @ B, B.T @ M)

    JN = np.vstack([Je, Jn @ Ne @ Mplus(Ne), Jr @ Nen @ Mplus(Nen)])
    JT = np.vstack([Je, Jn, Jr])
    return JN, JT


def _set_state(plant, sc, rng, moving: bool):
    plant.reset(sc.base_rotation0, sc.base_position0, sc.q0_arm + rng.uniform(-0.3, 0.3, plant.n),
                sc.client_rotation0, sc.client_position0, sc.client_twist0)
    d = plant.data
    if moving:
        d.qvel[0:3] = rng.normal(size=3) * 0.05
        d.qvel[3:6] = rng.normal(size=3) * 0.05
        d.qvel[plant.arm_dof] = rng.normal(size=plant.n) * 0.3
        d.qvel[plant.wheel_dof] = rng.normal(size=plant.r) * 20.0
    mujoco.mj_forward(plant.model, d)


@pytest.fixture(scope="module")
def no_wheels(scenario):
    """The same servicer without reaction wheels (r = 0: thrusters only)."""
    return load_scenario("sim", merge(SIM_OVERRIDES, {"servicer": {"wheels": {"count": 0}}}))


@pytest.mark.parametrize("core", CORES)
@pytest.mark.parametrize("seed, wheels", [(0, True), (1, True), (5, False)])
def test_gamma_at_rest_equals_the_law_derived_from_mujocos_model(scenario, no_wheels, core, seed, wheels):
    sc = scenario if wheels else no_wheels
    rng = np.random.default_rng(seed)
    plant = build_plant(sc)
    _set_state(plant, sc, rng, moving=False)
    mj = MujocoTerms(plant)
    n, r = plant.n, plant.r
    R, p = mj.ee_pose()
    # a reference off the current pose: up to 2 cm and 14 degrees, moving and accelerating
    R_d = Rotation.from_rotvec(rng.uniform(-1, 1, 3) * np.radians(8.0)).as_matrix() @ R
    p_d = p + rng.uniform(-0.02, 0.02, 3)
    ref = TaskReference(R_e=R_d, p_e=p_d, v_e=rng.normal(size=6) * 0.01, a_e=rng.normal(size=6) * 0.02,
                        q_n=plant.measure().joint_positions + rng.uniform(-0.05, 0.05, n), dq_n=rng.normal(size=n) * 0.02,
                        ddq_n=rng.normal(size=n) * 0.05)
    ctrl = UnifiedController.from_scenario(sc, core=core)
    assert ctrl.core == core
    ctrl.set_reference(lambda t: ref)
    cmd = ctrl.step(plant.measure())
    assert ctrl.info.fault in (None, ""), ctrl.info.fault
    Gamma = cmd.generalized()

    # the law of eqs. (15), (16) at v = 0, from MuJoCo's M and J_e
    M, Je = mj.M(), mj.J_e()
    JN, JT = generic_extended_jacobian(Je, M, n, r)
    JN_inv = np.linalg.inv(JN)
    Lam = JN_inv.T @ M @ JN_inv
    # the paper's pose error: quaternion (eta, eps) of R_d R^T with eta >= 0, E of eq. (15)
    x, y, z, w = Rotation.from_matrix(R_d @ R.T).as_quat()
    eta, eps = (w, np.array([x, y, z])) if w >= 0 else (-w, -np.array([x, y, z]))
    E = np.eye(6)
    E[3:, 3:] = eta * np.eye(3) + _skew(eps)
    dx = np.concatenate([p_d - p, eps])
    g = sc.gains_approach
    a_T = np.concatenate([ref.a_e, ref.ddq_n, np.zeros(r)])
    q_err = ref.q_n - plant.measure().joint_positions
    fb = np.concatenate([E @ (g.K_Pe * dx) + g.K_De * ref.v_e, g.K_Pn * q_err + g.K_Dn * ref.dq_n, np.zeros(r)])
    F = Lam @ JN @ np.linalg.solve(JT, a_T) + fb
    expected = JN.T @ F
    scale = np.abs(expected).max()
    assert scale > 1.0
    np.testing.assert_allclose(Gamma, expected, rtol=0, atol=1e-7 * scale)
    # and each term matters: without E, or with E transposed, the result is off
    for wrong in (np.eye(6), E.T):
        fb2 = fb.copy()
        fb2[:6] = wrong @ (g.K_Pe * dx) + g.K_De * ref.v_e
        assert np.abs(JN.T @ (Lam @ JN @ np.linalg.solve(JT, a_T) + fb2) - Gamma).max() > 1e-5 * scale


@pytest.mark.parametrize("core", CORES)
@pytest.mark.parametrize("seed", [2, 3, 4])
def test_moving_end_effector_on_its_reference_gets_exactly_the_desired_acceleration(scenario, core, seed):
    sc = scenario
    rng = np.random.default_rng(seed)
    plant = build_plant(sc)
    _set_state(plant, sc, rng, moving=True)
    mj = MujocoTerms(plant)
    n = plant.n
    R, p = mj.ee_pose()
    v_e = mj.ee_twist()
    assert np.abs(v_e).max() > 0.01  # really moving
    a_des = rng.normal(size=6) * 0.05
    m = plant.measure()
    # the joint task off its reference in position: it must not disturb the end effector
    # (hierarchy), and its own row of eq. (13) (lower block triangular Lambda', mu'; joint speeds
    # on their reference) gives Lambda'_nn (ddq_n - ddq_n^d) = K_Pn dq_n
    dq_off, dv_off = rng.uniform(-0.05, 0.05, n), np.zeros(n)
    ref = TaskReference(R_e=R, p_e=p, v_e=v_e, a_e=a_des, q_n=m.joint_positions + dq_off,
                        dq_n=m.joint_velocities + dv_off, ddq_n=rng.normal(size=n) * 0.2)
    ctrl = UnifiedController.from_scenario(sc, core=core)
    ctrl.set_reference(lambda t: ref)
    cmd = ctrl.step(m)
    assert ctrl.info.fault in (None, ""), ctrl.info.fault
    M, Je = mj.M(), mj.J_e()
    acc = mj.ee_acceleration(cmd.generalized())
    np.testing.assert_allclose(acc, a_des, rtol=0, atol=2e-6)
    JN, JT = generic_extended_jacobian(Je, M, n, plant.r)
    JN_inv = np.linalg.inv(JN)
    Lam_task = JN_inv.T @ M @ JN_inv @ JN @ np.linalg.inv(JT)  # Lambda' of eq. (14)
    sn = slice(6, 6 + n)
    g = sc.gains_approach
    ddq_expected = ref.ddq_n + np.linalg.solve(Lam_task[sn, sn], g.K_Pn * dq_off)
    ddq = plant.data.qacc[plant.arm_dof]
    np.testing.assert_allclose(ddq, ddq_expected, rtol=0, atol=1e-5 * np.abs(ddq_expected).max())
    # without the Coriolis decoupling of eq. (12) (or with its sign flipped) the end effector is
    # pushed off its path: the check above is sensitive to it
    G = cmd.generalized()
    JN, _ = generic_extended_jacobian(mj.J_e(), mj.M(), n, plant.r)
    # the decoupling term is what Gamma has beyond the nominal F' mapped through J_N^T; rather
    # than recomputing mu, perturb Gamma in the T1 direction by a comparable amount instead
    bump = np.abs(G).max() * 1e-3
    G2 = G + JN.T @ np.concatenate([np.full(6, bump), np.zeros(n + plant.r)])
    assert np.abs(mj.ee_acceleration(G2) - a_des).max() > 100 * 2e-6


def test_double_diagonalization_damping_against_commuting_matrices():
    """For Lambda and K with the same eigenvectors the damping is known in closed form:
    D = R diag(2 zeta sqrt(k_i lambda_i)) R^T, including a zero stiffness (no damping there)."""
    from orbitgrasp.control.law import double_diagonalization_damping

    R = Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix()
    lam, k = np.array([2.0, 3.0, 0.5]), np.array([0.0, 0.25, 4.0])
    Lam, K = R @ np.diag(lam) @ R.T, R @ np.diag(k) @ R.T
    for zeta in (0.7, np.array([0.5, 1.0, 2.0])):
        D = double_diagonalization_damping(Lam, K, zeta)
        # the generalized eigenvalues come sorted: k / lambda = 0, 1/12, 8
        z = np.broadcast_to(zeta, 3)
        expected = R @ np.diag(2 * z[[0, 1, 2]] * np.sqrt(k * lam)) @ R.T
        # the zero stiffness's generalized eigenvalue comes out at rounding level (~1e-16, the
        # LAPACK build decides its size and sign), and its square root at ~1e-8: that is the
        # tolerance of the zero-stiffness mode; the two others hold to 1e-12
        u0 = R[:, 0]
        assert abs(u0 @ D @ u0) <= 1e-7 * z[0]
        P = np.eye(3) - np.outer(u0, u0)
        np.testing.assert_allclose(P @ D @ P, P @ expected @ P, atol=1e-7)
        for i in (1, 2):
            np.testing.assert_allclose(R[:, i] @ D @ R[:, i], 2 * z[i] * np.sqrt(k[i] * lam[i]), rtol=1e-12)
        assert np.all(np.isfinite(D))


def test_projected_dynamics_fields_of_the_reference_path(scenario):
    """The numpy path's Lambda (eq. 11) equals the one from MuJoCo's model, and mu_bar is the
    block-diagonal part of mu (eq. 12)."""
    from orbitgrasp.control.coordinates import projected_coordinates
    from orbitgrasp.control.decoupling import block_diagonal_part, projected_dynamics

    sc = scenario
    rng = np.random.default_rng(8)
    plant = build_plant(sc)
    _set_state(plant, sc, rng, moving=True)
    ctrl = UnifiedController.from_scenario(sc, core="reference")
    q, v = ctrl.state(plant.measure())
    t = ctrl._dyn_s.evaluate(q, v)
    n, r = plant.n, plant.r
    pc = projected_coordinates(t, n, r)
    pd = projected_dynamics(t, pc, v)
    mj = MujocoTerms(plant)
    M = mj.M()
    JN, _ = generic_extended_jacobian(mj.J_e(), M, n, r)
    JN_inv = np.linalg.inv(JN)
    Lam = JN_inv.T @ M @ JN_inv
    np.testing.assert_allclose(pd.Lambda, Lam, atol=1e-8 * np.abs(Lam).max())
    np.testing.assert_allclose(pd.mu_bar, block_diagonal_part(pd.mu, n, r), atol=0)
    assert np.abs(pd.mu - pd.mu_bar).max() > 1e-3  # the coupling the decoupling removes is there
    np.testing.assert_allclose(pd.F_mu, (pd.mu - pd.mu_bar) @ pd.v_N, atol=1e-12)
