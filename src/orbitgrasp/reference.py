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

import math
from bisect import bisect_left
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .errors import ControllerInputError
from .spatial import cross3, log_so3, rotation_from_quat_xyzw, rotation_tuple_from_quat_xyzw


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


# Per-step arithmetic is done on plain floats: 3-vectors are 3-tuples, 3x3 matrices row-major
# 9-tuples. On arrays this small numpy's per-call overhead is many times the arithmetic. For the
# same reason FrameMotion is built with positional arguments (R, p, v, a) in the per-step code.
Vec = tuple[float, float, float]
Mat = tuple[float, ...]


def _mat(a: np.ndarray) -> Mat:
    """A 3x3 array as a row-major 9-tuple of floats."""
    return tuple(np.asarray(a, dtype=float).reshape(9).tolist())


def _vec(a: np.ndarray) -> Vec:
    """A 3-vector as a 3-tuple of floats."""
    x, y, z = np.asarray(a, dtype=float).tolist()
    return x, y, z


def _mv(m: Mat, x: Vec) -> Vec:
    """``M x``."""
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    x0, x1, x2 = x
    return m0 * x0 + m1 * x1 + m2 * x2, m3 * x0 + m4 * x1 + m5 * x2, m6 * x0 + m7 * x1 + m8 * x2


def _mm(a: Mat, b: Mat) -> Mat:
    """``A B``."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (
        a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8,
    )


def _cross(a: Vec, b: Vec) -> Vec:
    """``a x b``."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def _matrix(m: Mat) -> np.ndarray:
    """A row-major 9-tuple as a new 3x3 array."""
    return np.array(m).reshape(3, 3)


class ClientMotionPredictor:
    """Torque-free motion of the client from an estimate of its state at ``t0``.

    The CoM moves uniformly; the attitude follows Euler's equations
    ``I dw_b/dt = -w_b x I w_b`` (body axes), integrated once with DOP853 (rtol 1e-12) and read
    from its dense output. ``relative_motion``: in orbit (a free-falling world frame), a callable
    ``relative_motion(t0, p0, v0)`` returning an object whose ``state(t)`` gives the CoM's
    position, velocity and acceleration (world, SI), e.g.
    :class:`orbitgrasp.orbit.relative_motion.CWRelativeMotion` (Clohessy-Wiltshire), used instead
    of the uniform motion. ``grasp_rotation, grasp_translation`` place the grasp frame in the
    client body frame (CoM frame). Times in s, lengths in m, angles in rad.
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
        relative_motion=None,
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
        if self._sol.status != 0 or not np.all(np.isfinite(self._sol.y)):
            raise ControllerInputError(
                f"the client's free motion cannot be predicted over {horizon:g} s ({self._sol.message}): "
                "check its inertia and initial twist")
        self.horizon = horizon
        # The dense output, read per step without scipy's generic machinery (see _attitude):
        # segment k covers (ts[k], ts[k + 1]] and holds (t_old, h, rows), one row per state,
        # (F_6, ..., F_0, y_old) of scipy's Dop853DenseOutput.
        dense = self._sol.sol
        self._ts = dense.ts.tolist()
        self._segments = [
            (float(seg.t_old), float(seg.h), tuple(zip(*seg.F[::-1].tolist(), seg.y_old.tolist())))
            for seg in dense.interpolants
        ]
        self._segment = 0  # used by the last call: calls come in increasing time, so usually right
        # The constants as floats (_mat, _vec).
        self._I_f = _mat(self.I)
        self._neg_I_inv_f = _mat(-self.I_inv)
        self._R_cg_f = _mat(self.R_cg)
        self._p_cg_f = _vec(self.p_cg)
        self._p0_f = _vec(self.p0)
        self._v0_f = _vec(self.v0)
        self._com = None if relative_motion is None else relative_motion(self.t0, self.p0, self.v0)

    def _com_state(self, t: float) -> tuple[Vec, Vec, Vec]:
        """The CoM's position, velocity and acceleration (world, SI) at time t (s)."""
        if self._com is None:
            dt = t - self.t0
            (p0, p1, p2), v = self._p0_f, self._v0_f
            return (p0 + v[0] * dt, p1 + v[1] * dt, p2 + v[2] * dt), v, (0.0, 0.0, 0.0)
        p, v, a = self._com.state(t)
        return tuple(p.tolist()), tuple(v.tolist()), tuple(a.tolist())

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

    def _attitude(self, t: float) -> tuple[Mat, Vec, Vec]:
        """Client attitude ``R`` (row-major), angular velocity (rad/s) and acceleration (rad/s^2),
        world axes, at time t (s); held constant outside ``[t0, t0 + horizon]``."""
        tt = min(max(t - self.t0, 0.0), self.horizon)
        ts, k = self._ts, self._segment
        if not ts[k] < tt <= ts[k + 1]:  # else search, with OdeSolution's rule
            k = min(max(bisect_left(ts, tt) - 1, 0), len(self._segments) - 1)
            self._segment = k
        t_old, h, rows = self._segments[k]
        # Dop853DenseOutput's polynomial, same operations in the same order.
        x = (tt - t_old) / h
        x1 = 1 - x
        qx, qy, qz, qw, *w_b = [
            ((((((f6 * x + f5) * x1 + f4) * x + f3) * x1 + f2) * x + f1) * x1 + f0) * x + y_old
            for f6, f5, f4, f3, f2, f1, f0, y_old in rows
        ]
        R = rotation_tuple_from_quat_xyzw(qx, qy, qz, qw)
        dw_b = _mv(self._neg_I_inv_f, _cross(w_b, _mv(self._I_f, w_b)))  # Euler's equations
        return R, _mv(R, w_b), _mv(R, dw_b)

    def _grasp_state(self, t: float) -> tuple[Mat, Vec, Vec, Vec, Vec, Vec]:
        """Grasp frame at time t (s) as floats: ``R, p, v, w, dv/dt, dw/dt`` (world axes, SI)."""
        R_c, w, dw = self._attitude(t)
        r = _mv(R_c, self._p_cg_f)
        wr = _cross(w, r)
        dwr, wwr = _cross(dw, r), _cross(w, wr)
        if self._com is None:  # uniform motion (the common case: no per-step tuples)
            dt = t - self.t0
            (p0, p1, p2), (v0, v1, v2) = self._p0_f, self._v0_f
            a0 = a1 = a2 = 0.0
            p0, p1, p2 = p0 + v0 * dt, p1 + v1 * dt, p2 + v2 * dt
        else:
            (p0, p1, p2), (v0, v1, v2), (a0, a1, a2) = self._com_state(t)
        return (
            _mm(R_c, self._R_cg_f),
            (p0 + r[0], p1 + r[1], p2 + r[2]),
            (v0 + wr[0], v1 + wr[1], v2 + wr[2]),
            w,
            (a0 + dwr[0] + wwr[0], a1 + dwr[1] + wwr[1], a2 + dwr[2] + wwr[2]),
            dw,
        )

    def client(self, t: float) -> FrameMotion:
        """The client's CoM frame at time t (s)."""
        R, w, dw = self._attitude(t)
        p, v, a = self._com_state(t)
        return FrameMotion(_matrix(R), np.array(p), np.array(v + w), np.array(a + dw))

    def grasp(self, t: float) -> FrameMotion:
        """The grasp frame at time t (s): ``p_g = p_c + R_c p_cg``, same angular motion."""
        R, p, v, w, a, dw = self._grasp_state(t)
        return FrameMotion(_matrix(R), np.array(p), np.array(v + w), np.array(a + dw))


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
        # T_off rotates about the fixed unit axis n of phi0 by (1 - s) |phi0|: Rodrigues' formula
        # exp(theta S(n)) = cos(theta) I + sin(theta) S(n) + (1 - cos(theta)) n n^T.
        self._angle0 = float(np.linalg.norm(self.phi0))
        n = self.phi0 / self._angle0 if self._angle0 > 0.0 else np.zeros(3)
        self._axis = _vec(n)
        self._axis_outer = _mat(np.outer(n, n))
        self._p_off0_f = _vec(self.p_off0)  # as floats
        self._phi0_f = _vec(self.phi0)
        self._t_a2 = self.t_a**2

    def _offset_rotation(self, s: float) -> Mat:
        """``R_off = exp((1 - s) S(phi0))`` at the blend value s, row-major."""
        theta = (1 - s) * self._angle0
        c, sn = math.cos(theta), math.sin(theta)
        c1 = 1 - c
        n0, n1, n2 = self._axis
        o00, o01, o02, _, o11, o12, _, _, o22 = self._axis_outer
        return (
            c + c1 * o00, c1 * o01 - sn * n2, c1 * o02 + sn * n1,
            c1 * o01 + sn * n2, c + c1 * o11, c1 * o12 - sn * n0,
            c1 * o02 - sn * n1, c1 * o12 + sn * n0, c + c1 * o22,
        )

    def __call__(self, t: float) -> FrameMotion:
        """Desired end-effector pose, twist and acceleration at time t (s), world axes."""
        ta = self.t_a
        u = (t - self.t0) / ta
        if u >= 1.0:  # p(u) = u and s = 1: T_d = T_g(tau) with tau = t0 + t_a u (= t to rounding)
            return self.predictor.grasp(self.t0 + ta * u)
        tw, dtw, ddtw = time_warp(u)
        s, ds, dds = quintic_blend(u)
        dtau, ddtau = dtw, ddtw / ta
        ds, dds = ds / ta, dds / self._t_a2
        R, p, v, w, a, dw = self.predictor._grasp_state(self.t0 + ta * tw)
        # A(t) = T_g(tau(t)): chain rule.
        dtau2 = dtau**2
        wA = (w[0] * dtau, w[1] * dtau, w[2] * dtau)
        dwA = (dw[0] * dtau2 + w[0] * ddtau, dw[1] * dtau2 + w[1] * ddtau, dw[2] * dtau2 + w[2] * ddtau)
        vA = (v[0] * dtau, v[1] * dtau, v[2] * dtau)
        aA = (a[0] * dtau2 + v[0] * ddtau, a[1] * dtau2 + v[1] * ddtau, a[2] * dtau2 + v[2] * ddtau)
        # Offset in the grasp frame, shrinking to identity: p_off = (1 - s) p_off0, rotation
        # vector (1 - s) phi0 (about a fixed axis: body rate = space rate). World axes below:
        # q = R p_off0, e = R phi0.
        q, e = _mv(R, self._p_off0_f), _mv(R, self._phi0_f)
        oms = 1 - s
        r = (oms * q[0], oms * q[1], oms * q[2])  # R p_off
        dr = (-ds * q[0], -ds * q[1], -ds * q[2])  # R dp_off/dt
        ddr = (-dds * q[0], -dds * q[1], -dds * q[2])  # R d2p_off/dt2
        w_off = (-ds * e[0], -ds * e[1], -ds * e[2])  # R w_off
        dw_off = (-dds * e[0], -dds * e[1], -dds * e[2])  # R dw_off/dt
        wr, dwr, wdr, ww_off = _cross(wA, r), _cross(dwA, r), _cross(wA, dr), _cross(wA, w_off)
        wwr = _cross(wA, wr)
        return FrameMotion(
            _matrix(_mm(R, self._offset_rotation(s))),
            np.array((p[0] + r[0], p[1] + r[1], p[2] + r[2])),
            np.array((
                vA[0] + wr[0] + dr[0], vA[1] + wr[1] + dr[1], vA[2] + wr[2] + dr[2],
                wA[0] + w_off[0], wA[1] + w_off[1], wA[2] + w_off[2],
            )),
            np.array((
                aA[0] + dwr[0] + wwr[0] + 2 * wdr[0] + ddr[0],
                aA[1] + dwr[1] + wwr[1] + 2 * wdr[1] + ddr[1],
                aA[2] + dwr[2] + wwr[2] + 2 * wdr[2] + ddr[2],
                dwA[0] + ww_off[0] + dw_off[0], dwA[1] + ww_off[1] + dw_off[1], dwA[2] + ww_off[2] + dw_off[2],
            )),
        )


class JointTrajectory:
    """``q_d(t) = q0 + (q_g - q0) s((t - t0)/t_a)`` with the quintic ``s``; constant after ``t_a``."""

    def __init__(self, q0: np.ndarray, q_goal: np.ndarray, t_a: float, t0: float = 0.0):
        self.q0 = np.asarray(q0, dtype=float)
        self.dq = np.asarray(q_goal, dtype=float) - self.q0
        self.t_a = float(t_a)
        self.t0 = float(t0)
        self._t_a2 = self.t_a**2

    @property
    def goal(self) -> np.ndarray:
        return self.q0 + self.dq

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions (rad), velocities (rad/s) and accelerations (rad/s^2) at time t (s)."""
        u = (t - self.t0) / self.t_a
        if u <= 0.0 or u >= 1.0:  # at rest: s = 0 or 1, ds = dds = 0
            return (self.q0.copy() if u <= 0.0 else self.goal), np.zeros(self.q0.shape), np.zeros(self.q0.shape)
        s, ds, dds = quintic_blend(u)
        q = np.multiply(self.dq, s)
        q += self.q0
        return q, np.multiply(self.dq, ds / self.t_a), np.multiply(self.dq, dds / self._t_a2)


class CompiledApproach:
    """:class:`ApproachTrajectory` and :class:`JointTrajectory` evaluated by the compiled core
    (``orbitgrasp._core.ApproachReference``, csrc/reference.hpp): the same expressions in the same
    order, on the same numbers (scipy's dense-output segments of the predictor, the constants
    above), so both give the same references to rounding (``tests/test_reference.py``). The
    numpy/float classes above stay the readable reference (``core = "reference"``).

    Build it with :meth:`build`, which returns None when the core cannot evaluate these
    references (no core, a core without ``ApproachReference``, or a predictor whose orbital
    ``relative_motion`` is not :class:`~orbitgrasp.orbit.relative_motion.CWRelativeMotion`: that
    CoM motion stays in Python).
    """

    def __init__(self, core_module, traj: ApproachTrajectory, joints: JointTrajectory):
        pred = traj.predictor
        segments = pred._segments
        spec = dict(
            ts=pred._ts, t_old=[s[0] for s in segments], h=[s[1] for s in segments],
            coef=[c for s in segments for row in s[2] for c in row], t0=pred.t0, horizon=float(pred.horizon),
            I=pred._I_f, neg_I_inv=pred._neg_I_inv_f, R_cg=pred._R_cg_f, p_cg=pred._p_cg_f, p0=pred._p0_f,
            v0=pred._v0_f, t_a=traj.t_a, p_off0=traj._p_off0_f, phi0=traj._phi0_f, axis=traj._axis,
            axis_outer=traj._axis_outer, angle0=traj._angle0, q0=joints.q0.tolist(), dq=joints.dq.tolist(),
            joint_t0=joints.t0, joint_t_a=joints.t_a,
        )
        com = pred._com
        if com is not None:  # in orbit: the Clohessy-Wiltshire CoM motion (CWRelativeMotion.state)
            spec.update(com_n=com.n, com_t0=com.t0, com_R0=np.asarray(com.R0, float).ravel().tolist(),
                        com_x0=np.asarray(com.x0, float).tolist())
        if traj.t0 != pred.t0:
            raise ValueError("the approach trajectory and its predictor start at different times")
        self.t0, self.t_a, self.n = traj.t0, traj.t_a, joints.q0.shape[0]
        self._ref = core_module.ApproachReference(spec)

    @classmethod
    def build(cls, core_module, traj: ApproachTrajectory, joints: JointTrajectory) -> "CompiledApproach | None":
        """The compiled evaluation of these references, or None where it does not apply."""
        if core_module is None or not getattr(core_module, "HAS_REFERENCE", False):
            return None
        com = traj.predictor._com
        if com is not None:  # in orbit: the core knows the Clohessy-Wiltshire motion only
            from .orbit.relative_motion import CWRelativeMotion

            if type(com) is not CWRelativeMotion or not getattr(core_module, "REFERENCE_HAS_CW", False):
                return None
        return cls(core_module, traj, joints)

    def __call__(self, t: float) -> tuple[FrameMotion, np.ndarray, np.ndarray, np.ndarray]:
        """``(ApproachTrajectory(t), *JointTrajectory(t))`` at time t (s)."""
        R, p, v, a, q, dq, ddq = self._ref.at(float(t))
        return FrameMotion(R, p, v, a), q, dq, ddq

    def grasp(self, t: float) -> FrameMotion:
        """:meth:`ClientMotionPredictor.grasp` at time t (s)."""
        return FrameMotion(*self._ref.grasp(float(t)))

    def fill(self, times: np.ndarray, R: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray,
             q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> None:
        """The references at each of ``times`` (s) in one call, written into the C-ordered float
        arrays ``R (k, 3, 3), p (k, 3), v (k, 6), a (k, 6), q, dq, ddq (k, n)``."""
        self._ref.fill(np.ascontiguousarray(times, dtype=float), R, p, v, a, q, dq, ddq)
