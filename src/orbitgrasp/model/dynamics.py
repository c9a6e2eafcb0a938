"""Rigid-body terms of eqs. (1) to (6), evaluated with Pinocchio.

Nothing here is hand-derived: ``M`` comes from the CRBA, ``C`` from Pinocchio's Coriolis
matrix (which satisfies ``dM/dt = C + C^T``), ``J_e`` and ``dJ_e/dt`` from its frame Jacobians.

The end-effector twist is ``v_e = J_e v_s = [v; w]``: linear velocity of the end-effector origin
and angular velocity, both in world axes (Pinocchio's ``LOCAL_WORLD_ALIGNED``). The interaction
wrench ``F_c = [f; tau]`` is expressed the same way (world axes, about the end-effector origin), so
that ``J_e^T F_c`` is its generalized force (eq. 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .pinocchio_model import ClientModel, ServicerModel
from .uncertainty import ClientSet

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class RigidBodyTerms:
    """One evaluation of a model at ``(q, v)``: the inputs of the controller (Algorithm, Require).

    Attributes (``N = 6 + n + r``):
        M (N x N), C (N x N), Mdot = C + C^T, Je and dJe (6 x N), ee_rotation (3 x 3),
        ee_position (3), q, v.
    """

    M: np.ndarray
    C: np.ndarray
    Mdot: np.ndarray
    Je: np.ndarray
    dJe: np.ndarray
    ee_rotation: np.ndarray
    ee_position: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v: np.ndarray = field(default_factory=lambda: np.zeros(0))


class ServicerDynamics:
    """Workspace that evaluates :class:`RigidBodyTerms` of a :class:`ServicerModel`.

    The model is not modified; all scratch memory lives in this object's ``pin.Data``.
    """

    def __init__(self, servicer: ServicerModel):
        self.servicer = servicer
        self.data = servicer.model.createData()
        nv = servicer.nv
        self.terms = RigidBodyTerms(
            M=np.zeros((nv, nv)),
            C=np.zeros((nv, nv)),
            Mdot=np.zeros((nv, nv)),
            Je=np.zeros((6, nv)),
            dJe=np.zeros((6, nv)),
            ee_rotation=np.eye(3),
            ee_position=np.zeros(3),
        )

    def evaluate(self, q: np.ndarray, v: np.ndarray) -> RigidBodyTerms:
        """M_s (or M_sc), C, dM/dt, J_e and dJ_e/dt at (q, v)."""
        model, data, t = self.servicer.model, self.data, self.terms
        pin.crba(model, data, q)
        M = data.M
        t.M[:] = np.triu(M) + np.triu(M, 1).T
        t.C[:] = pin.computeCoriolisMatrix(model, data, q, v)
        t.Mdot[:] = t.C + t.C.T
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.updateFramePlacement(model, data, self.servicer.ee_frame)
        t.Je[:] = pin.getFrameJacobian(model, data, self.servicer.ee_frame, LWA)
        t.dJe[:] = pin.getFrameJacobianTimeVariation(model, data, self.servicer.ee_frame, LWA)
        oMf = data.oMf[self.servicer.ee_frame]
        t.ee_rotation[:] = oMf.rotation
        t.ee_position[:] = oMf.translation
        t.q = q
        t.v = v
        return t

    def ee_placement(self, q: np.ndarray) -> pin.SE3:
        """Forward kinematics of the end effector (world)."""
        pin.framesForwardKinematics(self.servicer.model, self.data, q)
        return pin.SE3(self.data.oMf[self.servicer.ee_frame])


@dataclass
class ClientTerms:
    """The client's terms of eq. (2): M_c, C_c (6 x 6, client frame at its CoM), J_c, dJ_c/dt.

    ``J_c`` maps the client's velocity ``v_c`` (local, at its CoM) to the grasp frame's twist in
    world axes (``LOCAL_WORLD_ALIGNED``); it is invertible.
    """

    M: np.ndarray
    C: np.ndarray
    Jc: np.ndarray
    dJc: np.ndarray
    grasp_rotation: np.ndarray
    grasp_position: np.ndarray


class ClientDynamics:
    """Workspace that evaluates :class:`ClientTerms` at a client state ``(q_c, v_c)``."""

    def __init__(self, client: ClientModel):
        self.client = client
        self.data = client.model.createData()

    def evaluate(self, q: np.ndarray, v: np.ndarray) -> ClientTerms:
        model, data = self.client.model, self.data
        pin.crba(model, data, q)
        M = np.triu(data.M) + np.triu(data.M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, v).copy()
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.updateFramePlacement(model, data, self.client.grasp_frame)
        Jc = pin.getFrameJacobian(model, data, self.client.grasp_frame, LWA).copy()
        dJc = pin.getFrameJacobianTimeVariation(model, data, self.client.grasp_frame, LWA).copy()
        oMg = data.oMf[self.client.grasp_frame]
        return ClientTerms(M, C, Jc, dJc, np.array(oMg.rotation), np.array(oMg.translation))


def client_state_from_ee(world_T_ee: pin.SE3, v_e: np.ndarray, ee_T_client: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    """Client ``(q_c, v_c)`` rigidly attached to the end effector (eq. 4, ``v_c = J_c^-1 v_e``):
    pose from ``ee_T_client``, local twist of the client CoM from the end-effector twist ``v_e``
    (world axes)."""
    world_T_client = world_T_ee * ee_T_client
    Rc = world_T_client.rotation
    r = world_T_client.translation - world_T_ee.translation
    w = v_e[3:]
    qc = np.concatenate([world_T_client.translation, pin.Quaternion(Rc).coeffs()])
    vc = np.concatenate([Rc.T @ (v_e[:3] + np.cross(w, r)), Rc.T @ w])
    return qc, vc


def constraint_wrench(
    s: RigidBodyTerms, c: ClientTerms, Gamma: np.ndarray, v_s: np.ndarray, v_c: np.ndarray
) -> np.ndarray:
    """Interaction wrench F_c of a rigid grasp, eq. (5).

    ``F_c = (A M^-1 A^T)^-1 [A M^-1 ([Gamma; 0] - C [v_s; v_c]) + dA/dt [v_s; v_c]]`` with
    ``A = [-J_e, J_c]``, ``M = diag(M_s, M_c)``, ``C = diag(C_s, C_c)``. ``s`` must hold the
    *servicer-only* terms (``M_s, C_s``). Returns ``[f; tau]`` acting on the end effector, world
    axes, about the end-effector origin (N, Nm).
    """
    Ms_inv_JeT = np.linalg.solve(s.M, s.Je.T)
    Mc_inv_JcT = np.linalg.solve(c.M, c.Jc.T)
    AMA = s.Je @ Ms_inv_JeT + c.Jc @ Mc_inv_JcT
    b_s = np.linalg.solve(s.M, Gamma - s.C @ v_s)
    b_c = np.linalg.solve(c.M, -c.C @ v_c)
    rhs = -s.Je @ b_s + c.Jc @ b_c - s.dJe @ v_s + c.dJc @ v_c
    return np.linalg.solve(AMA, rhs)


def constraint_wrench_map(
    s: RigidBodyTerms, c: ClientTerms, Gamma_other: np.ndarray, v_s: np.ndarray, v_c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F_c as an affine map of the end-effector wrench F'_e: ``F_c = S F'_e + f`` (eq. 19).

    With ``Gamma = J_e^T F'_e + Gamma_other`` in eq. (5):
    ``S = -(I + Lambda_ee Lambda_cc^-1)^-1`` (the minus sign: F_c is the client's reaction on the
    end effector) and ``f = F_c(Gamma_other)``, which holds the Coriolis/centrifugal terms
    ``f(v_s, v_c)`` of eq. (19) and whatever else ``Gamma_other`` carries (for the unified
    controller: Gamma_mu; Gamma_T2 and Gamma_T3 contribute nothing by dynamic consistency).
    """
    Lee_inv = s.Je @ np.linalg.solve(s.M, s.Je.T)
    Lcc_inv = c.Jc @ np.linalg.solve(c.M, c.Jc.T)
    S = -np.linalg.solve(Lee_inv + Lcc_inv, Lee_inv)
    f = constraint_wrench(s, c, Gamma_other, v_s, v_c)
    return S, f


def combined_inertia_eq6(s: RigidBodyTerms, c: ClientTerms) -> np.ndarray:
    """``M_sc = M_s + J_e^T J_c^-T M_c J_c^-1 J_e`` (eq. 6): a cross-check of the combined tree."""
    X = np.linalg.solve(c.Jc, s.Je)
    return s.M + X.T @ c.M @ X


def constraint_wrench_maps(
    s: RigidBodyTerms, Gamma_other: np.ndarray, v_s: np.ndarray, ee_T_client: pin.SE3, bodies
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (19) for several candidate clients at once: ``F_c = S_k F'_e + f_k`` for each body.

    ``bodies``: a :class:`~orbitgrasp.model.uncertainty.ClientSet` or
    :class:`~orbitgrasp.model.description.RigidBody` objects in the client's body
    frame, which sits at ``ee_T_client`` in the end-effector frame (the grasp), so a body's
    ``com`` is its CoM offset from the nominal one. Returns ``S`` (K x 6 x 6) and ``f`` (K x 6),
    world axes, about the end-effector origin, like :func:`constraint_wrench_map` (which it
    equals for the nominal body; ``tests/test_qp.py``).

    Closed form of eq. (5) for a single rigid client: with the end-effector twist ``[v; w]``,
    ``r`` the CoM from the end-effector origin and ``I_w`` the inertia about the CoM (world
    axes), the wrench the end effector applies to the client (``-F_c``) is
    ``M_o [a_o; dw] + h`` (classical accelerations of the end-effector origin), with
    ``M_o = [[m I, -m [r]x], [m [r]x, I_w - m [r]x^2]]`` and
    ``h = [m w x (w x r); w x I_w w + m r x (w x (w x r))]``. The servicer side gives
    ``[a_o; dw] = L (F'_e + F_c) + a_s``, ``L = J_e M_s^-1 J_e^T`` (= Lambda_ee^-1),
    ``a_s = J_e M_s^-1 (Gamma_other - C_s v_s) + dJ_e v_s``, so
    ``F_c = -(L + M_o^-1)^-1 (L F'_e + a_s + M_o^-1 h)`` (``M_o^-1`` is ``Lambda_cc^-1``).
    """
    MinvJT = np.linalg.solve(s.M, s.Je.T)
    L = s.Je @ MinvJT
    a_s = s.Je @ np.linalg.solve(s.M, Gamma_other - s.C @ v_s) + s.dJe @ v_s
    w = s.Je[3:] @ v_s
    R_c = s.ee_rotation @ ee_T_client.rotation  # client body axes -> world
    p_c = s.ee_rotation @ ee_T_client.translation  # nominal CoM from the end-effector origin
    cs = ClientSet.of(bodies)
    m = cs.masses
    r = p_c + cs.coms @ R_c.T  # (K, 3)
    Iw = R_c @ cs.inertias @ R_c.T  # (K, 3, 3)
    K = len(cs)
    Sr = np.zeros((K, 3, 3))
    Sr[:, 0, 1], Sr[:, 0, 2], Sr[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    Sr[:, 1, 0], Sr[:, 2, 0], Sr[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    Mo = np.zeros((K, 6, 6))
    Mo[:, :3, :3] = m[:, None, None] * np.eye(3)
    Mo[:, :3, 3:] = -m[:, None, None] * Sr
    Mo[:, 3:, :3] = m[:, None, None] * Sr
    Mo[:, 3:, 3:] = Iw - m[:, None, None] * Sr @ Sr
    ac = np.cross(w, np.cross(w, r))  # centripetal acceleration of each CoM
    h = np.empty((K, 6))
    h[:, :3] = m[:, None] * ac
    h[:, 3:] = np.cross(w, Iw @ w) + m[:, None] * np.cross(r, ac)
    Moinv = np.linalg.inv(Mo)
    Kmat = L[None] + Moinv
    rhs = np.concatenate([np.broadcast_to(L, (K, 6, 6)), (a_s[None] + np.einsum("kij,kj->ki", Moinv, h))[..., None]], axis=2)
    sol = np.linalg.solve(Kmat, rhs)
    return -sol[:, :, :6], -sol[:, :, 6]
