"""The nominal control law: eqs. (15) and (16), pose error with E, double-diagonalization damping.

eq. (15)::

    F' = Lambda' [dv_e^d/dt; ddq_n^d; 0] + mu' [v_e^d; dq_n^d; 0]
         + [E K_Pe Dx_e + K_De Dv_e;  K_Pn Dq_n + K_Dn Ddq_n;  0]

(``D`` = desired minus actual; in code ``TaskErrors.dx_e, dv_e, q_err, dq_err``.)

An optional integral term of T1 (issue 18; not in the paper) adds ``K_Ie xi`` to ``F'_e``, with
``xi_k = xi_(k-1) + dt Dx_e,k``: :class:`TaskIntegral` (the compiled core: csrc/integral.hpp).

Eq. (16), ``Gamma = J_N^T (F' + (mu - mu_bar) v_N)``, is assembled term by term in
:meth:`orbitgrasp.control.unified.UnifiedController.step`, where the QPs replace ``F'_e`` and
``F'_r``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..spatial import quaternion_error, skew


def pose_error(R_des: np.ndarray, p_des: np.ndarray, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End-effector pose error ``dx_e = [p_d - p; d_eps]`` and the matrix E of eq. (15).

    ``(d_eta, d_eps)`` is the unit quaternion of ``R_des R^T`` (world axes, ``d_eta >= 0``) and
    ``E = diag(I_3, d_eta I_3 + S(d_eps))`` [Caccavale et al. 1999]. Units: m and (dimensionless)
    quaternion vector part, i.e. ``sin(angle/2)`` times the axis.
    """
    eta, eps = quaternion_error(R_des, R)
    dx = np.concatenate([p_des - p, eps])
    E = np.eye(6)
    E[3:, 3:] = eta * np.eye(3) + skew(eps)
    return dx, E


def double_diagonalization_damping(Lambda: np.ndarray, K: np.ndarray, zeta) -> np.ndarray:
    """Damping matrix by double diagonalization [Albu-Schaeffer et al. 2003].

    Find ``Q`` with ``Lambda = Q^T Q`` and ``K = Q^T K0 Q`` (``K0`` diagonal), then
    ``D = Q^T diag(2 zeta_i sqrt(K0_i)) Q``: every modal coordinate of ``Lambda x'' + D x' + K x``
    gets the damping ratio ``zeta``. With the generalized eigenvectors ``K Phi = Lambda Phi
    diag(k0)``, ``Phi^T Lambda Phi = I``: ``Q = Phi^T Lambda`` and
    ``D = Lambda Phi diag(2 zeta sqrt(k0)) Phi^T Lambda``.
    """
    # generalized symmetric eigenproblem K phi = k0 Lambda phi, Phi^T Lambda Phi = I:
    # Q = Phi^-1 = Phi^T Lambda, so D = Lambda Phi diag(d0) Phi^T Lambda.
    k0, Phi = scipy.linalg.eigh(K, Lambda, check_finite=False)
    d0 = 2.0 * np.asarray(zeta) * np.sqrt(np.clip(k0, 0.0, None))
    B = Lambda @ Phi
    return (B * d0) @ B.T


@dataclass
class TaskReference:
    """Desired task state at one instant (eq. 15).

    ``R_e, p_e``: desired end-effector pose (world); ``v_e, a_e``: desired twist and its time
    derivative, ``[v; w]`` and ``[dv/dt; dw/dt]`` in world axes; ``q_n, dq_n, ddq_n``: desired joints.
    """

    R_e: np.ndarray
    p_e: np.ndarray
    v_e: np.ndarray
    a_e: np.ndarray
    q_n: np.ndarray
    dq_n: np.ndarray
    ddq_n: np.ndarray


@dataclass
class TaskErrors:
    """Errors of T1 and T2 at one step (desired minus actual): pose ``dx_e`` [m; quaternion vector
    part], twist ``dv_e``, joint positions ``q_err`` (rad) and joint speeds ``dq_err`` (rad/s)."""

    dx_e: np.ndarray
    dv_e: np.ndarray
    q_err: np.ndarray
    dq_err: np.ndarray
    E: np.ndarray


def task_errors(ref: TaskReference, R: np.ndarray, p: np.ndarray, v_e: np.ndarray, q_n, dq_n) -> TaskErrors:
    dx, E = pose_error(ref.R_e, ref.p_e, R, p)
    return TaskErrors(dx, ref.v_e - v_e, ref.q_n - q_n, ref.dq_n - dq_n, E)


def nominal_wrench(
    Lambda_task: np.ndarray,
    mu_task: np.ndarray,
    ref: TaskReference,
    err: TaskErrors,
    K_Pe: np.ndarray,
    K_De: np.ndarray,
    K_Pn: np.ndarray,
    K_Dn: np.ndarray,
    r: int,
) -> np.ndarray:
    """F' of eq. (15), stacked ``[F'_e (6); F'_n (n); F'_r (r)]``."""
    zr = np.zeros(r)
    a_T = np.concatenate([ref.a_e, ref.ddq_n, zr])
    v_T = np.concatenate([ref.v_e, ref.dq_n, zr])
    fb = np.concatenate([err.E @ (K_Pe @ err.dx_e) + K_De @ err.dv_e, K_Pn @ err.q_err + K_Dn @ err.dq_err, zr])
    return Lambda_task @ a_T + mu_task @ v_T + fb



class TaskIntegral:
    """The integral term of T1 added to eq. (15): ``F'_e += K_Ie xi``, ``xi_k = xi_(k-1) + dt dx_e,k``
    (backward Euler on the pose error ``dx_e = [p_d - p; d_eps]``; issue 18, not in the paper).

    What it is for: a joint friction torque (``[actuators.joint_friction]``) against the soft
    approach stiffness of Table II leaves a steady pose error of ``tau_f / K`` (millimetres); the
    integral removes it. ``K_I[0]``, ``K_I[1]``: the approach's and the post-grasp phase's
    diagonal gains (N/(m s), N m/s per unit of ``d_eps``); a phase whose gains are all zero has no
    term and no arithmetic (so a scenario without it is unchanged to the last digit). ``xi``
    restarts from zero when the phase changes (the grasp) and on :meth:`reset`. The compiled core
    evaluates the same equation (csrc/integral.hpp, ``Core.set_integral``); both are compared in
    ``tests/test_compiled.py``.
    """

    def __init__(self, K_approach, K_post, dt: float):
        self.K_I = (np.zeros(6) if K_approach is None else np.asarray(K_approach, float),
                    np.zeros(6) if K_post is None else np.asarray(K_post, float))
        self.dt = float(dt)
        self.reset()

    def on(self, post: bool) -> bool:
        return bool(np.any(self.K_I[int(post)] != 0.0))

    def reset(self) -> None:
        self.xi = np.zeros(6)
        self.phase = -1

    def add(self, post: bool, dx_e: np.ndarray, F_e: np.ndarray) -> None:
        """One control step: integrate ``dx_e`` and add ``K_Ie xi`` to ``F_e`` (T1's rows of F', in place)."""
        if not self.on(post):
            return
        if self.phase != int(post):
            self.xi = np.zeros(6)
            self.phase = int(post)
        self.xi = self.xi + self.dt * np.asarray(dx_e, float)
        F_e += self.K_I[int(post)] * self.xi
