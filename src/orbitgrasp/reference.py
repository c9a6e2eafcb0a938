"""Reference trajectories of the approach phase (Sec. IV).

* :class:`ClientMotionPredictor`: the client's free (torque-free) rigid-body motion from an
  estimate of its state, and the grasp frame's pose, twist and acceleration along it.
* :class:`ApproachTrajectory`: the desired end-effector trajectory. It starts at rest at the
  initial end-effector pose and arrives on the moving grasp frame at ``t_a`` with the grasp
  frame's velocity and acceleration: ``T_d(t) = T_g(tau(t)) T_off(s(t))`` where

  - ``tau(t)`` is a time warp, ``tau = t_a p(t/t_a)``, ``p(u) = 6u^3 - 8u^4 + 3u^5``
    (``p(0) = p'(0) = p''(0) = 0``, ``p(1) = p'(1) = 1``, ``p''(1) = 0``): the client's motion
    is followed with zero velocity at the start and full velocity at ``t_a``;
  - ``T_off`` is the initial offset of the end effector in the grasp frame, shrunk to identity by
    the quintic ``s(u) = 10u^3 - 15u^4 + 6u^5`` (position linearly, rotation about a fixed axis).

  So the reference has zero velocity and acceleration at ``t = 0`` (the servicer starts at rest)
  and continuous position, velocity and acceleration everywhere. For ``t >= t_a``: ``T_d = T_g(t)``.
* :class:`JointTrajectory`: quintic from the initial to the grasp posture over ``[0, t_a]``.

All outputs are world-frame: pose ``(R, p)``, twist ``[v; w]``, acceleration ``[dv/dt; dw/dt]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .spatial import cross3, exp_so3, log_so3, rotation_from_quat_xyzw


def quintic_blend(u: float) -> tuple[float, float, float]:
    """``s(u) = 10u^3 - 15u^4 + 6u^5`` and its first two derivatives (u clipped to [0, 1])."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    return (
        u**3 * (10 - 15 * u + 6 * u * u),
        30 * u * u * (1 - u) ** 2,
        60 * u * (1 - u) * (1 - 2 * u),
    )


def time_warp(u: float) -> tuple[float, float, float]:
    """``p(u) = 6u^3 - 8u^4 + 3u^5`` (and p', p''); for ``u >= 1``: ``p = u`` (identity)."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return u, 1.0, 0.0
    return (
        u**3 * (6 - 8 * u + 3 * u * u),
        u * u * (18 - 32 * u + 15 * u * u),
        u * (36 - 96 * u + 60 * u * u),
    )


@dataclass
class FrameMotion:
    """Pose, twist and acceleration of a frame (world axes)."""

    R: np.ndarray
    p: np.ndarray
    v: np.ndarray  # [linear velocity of the origin; angular velocity]
    a: np.ndarray  # time derivative of v


class ClientMotionPredictor:
    """Torque-free motion of the client from an estimate of its state at ``t0``.

    The CoM moves uniformly; the attitude follows Euler's equations
    ``I dw_b/dt = -w_b x I w_b`` (body axes), integrated once with DOP853 (rtol 1e-12) and read
    from its dense output. ``grasp_rotation, grasp_translation`` place the grasp frame in the
    client body frame (CoM frame).
    """

    def __init__(
        self,
        inertia: np.ndarray,
        grasp_rotation: np.ndarray,
        grasp_translation: np.ndarray,
        t0: float,
        position: np.ndarray,
        quat_xyzw: np.ndarray,
        twist_local: np.ndarray,
        horizon: float,
    ):
        self.I = np.asarray(inertia, dtype=float)
        self.I_inv = np.linalg.inv(self.I)
        self.R_cg = np.asarray(grasp_rotation, dtype=float)
        self.p_cg = np.asarray(grasp_translation, dtype=float)
        self.t0 = float(t0)
        R0 = rotation_from_quat_xyzw(quat_xyzw)
        self.p0 = np.asarray(position, dtype=float)
        self.v0 = R0 @ np.asarray(twist_local[:3], dtype=float)
        w0 = np.asarray(twist_local[3:], dtype=float)
        x0 = np.concatenate([np.asarray(quat_xyzw, dtype=float), w0])
        self._sol = solve_ivp(
            self._rhs, (0.0, max(horizon, 1e-3)), x0, method="DOP853", rtol=1e-12, atol=1e-13, dense_output=True
        )
        self.horizon = horizon

    def _euler(self, w: np.ndarray) -> np.ndarray:
        return -self.I_inv @ cross3(w, self.I @ w)

    def _rhs(self, _t, x):
        qx, qy, qz, qw = x[:4]
        w = x[4:]
        # dq/dt = 1/2 q (x) [w; 0] for a body-frame angular velocity (scalar-last quaternion).
        dq = 0.5 * np.array(
            [
                qw * w[0] + qy * w[2] - qz * w[1],
                qw * w[1] + qz * w[0] - qx * w[2],
                qw * w[2] + qx * w[1] - qy * w[0],
                -(qx * w[0] + qy * w[1] + qz * w[2]),
            ]
        )
        return np.concatenate([dq, self._euler(w)])

    def client(self, t: float) -> FrameMotion:
        """The client's CoM frame at time t."""
        tt = min(max(t - self.t0, 0.0), self.horizon)
        x = self._sol.sol(tt)
        q = x[:4] / np.linalg.norm(x[:4])
        R = rotation_from_quat_xyzw(q)
        w_b = x[4:]
        dt = t - self.t0
        return FrameMotion(
            R=R,
            p=self.p0 + self.v0 * dt,
            v=np.concatenate([self.v0, R @ w_b]),
            a=np.concatenate([np.zeros(3), R @ self._euler(w_b)]),
        )

    def grasp(self, t: float) -> FrameMotion:
        """The grasp frame at time t: ``p_g = p_c + R_c p_cg``, same angular motion."""
        c = self.client(t)
        r = c.R @ self.p_cg
        w, dw = c.v[3:], c.a[3:]
        v = c.v[:3] + cross3(w, r)
        a = c.a[:3] + cross3(dw, r) + cross3(w, cross3(w, r))
        return FrameMotion(R=c.R @ self.R_cg, p=c.p + r, v=np.concatenate([v, w]), a=np.concatenate([a, dw]))


class ApproachTrajectory:
    """Desired end-effector motion of the approach (see the module docstring)."""

    def __init__(self, predictor: ClientMotionPredictor, R0: np.ndarray, p0: np.ndarray, t_a: float):
        if t_a <= 0.0:
            raise ValueError("approach time must be > 0")
        self.predictor = predictor
        self.t_a = float(t_a)
        self.t0 = predictor.t0
        g0 = predictor.grasp(self.t0)
        self.p_off0 = g0.R.T @ (np.asarray(p0) - g0.p)
        self.phi0 = log_so3(g0.R.T @ np.asarray(R0))

    def __call__(self, t: float) -> FrameMotion:
        u = (t - self.t0) / self.t_a
        tw, dtw, ddtw = time_warp(u)
        s, ds, dds = quintic_blend(u)
        ta = self.t_a
        tau, dtau, ddtau = self.t0 + ta * tw, dtw, ddtw / ta
        ds, dds = ds / ta, dds / ta**2
        g = self.predictor.grasp(tau)
        # A(t) = T_g(tau(t)): chain rule.
        wA = g.v[3:] * dtau
        dwA = g.a[3:] * dtau**2 + g.v[3:] * ddtau
        vA = g.v[:3] * dtau
        aA = g.a[:3] * dtau**2 + g.v[:3] * ddtau
        # Offset in the grasp frame, shrinking to identity.
        p_off = (1 - s) * self.p_off0
        dp_off = -ds * self.p_off0
        ddp_off = -dds * self.p_off0
        R_off = exp_so3((1 - s) * self.phi0)
        w_off = -ds * self.phi0  # rotation about the fixed axis phi0: body rate = space rate
        dw_off = -dds * self.phi0
        r = g.R @ p_off
        dr_rel = g.R @ dp_off
        p = g.p + r
        v = vA + cross3(wA, r) + dr_rel
        a = aA + cross3(dwA, r) + cross3(wA, cross3(wA, r)) + 2 * cross3(wA, dr_rel) + g.R @ ddp_off
        w = wA + g.R @ w_off
        dw = dwA + cross3(wA, g.R @ w_off) + g.R @ dw_off
        return FrameMotion(R=g.R @ R_off, p=p, v=np.concatenate([v, w]), a=np.concatenate([a, dw]))


class JointTrajectory:
    """``q_d(t) = q0 + (q_g - q0) s((t - t0)/t_a)`` with the quintic ``s``; constant after ``t_a``."""

    def __init__(self, q0: np.ndarray, q_goal: np.ndarray, t_a: float, t0: float = 0.0):
        self.q0 = np.asarray(q0, dtype=float)
        self.dq = np.asarray(q_goal, dtype=float) - self.q0
        self.t_a = float(t_a)
        self.t0 = float(t0)

    @property
    def goal(self) -> np.ndarray:
        return self.q0 + self.dq

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, ds, dds = quintic_blend((t - self.t0) / self.t_a)
        return self.q0 + s * self.dq, ds / self.t_a * self.dq, dds / self.t_a**2 * self.dq
