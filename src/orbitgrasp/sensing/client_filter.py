"""Client state estimator: an error-state (multiplicative) EKF on the client's pose and twist.

**State** (frames of docs/conventions.md): the client attitude ``R = R_WC`` (on SO(3)), its
angular velocity ``w`` in client axes (rad/s), the CoM position ``p`` in W (m), the CoM
velocity ``v`` in W (m/s), and ``c``, the CoM's offset from the *tracked frame* (the frame the
pose sensor sees: the client body frame, ``Measurement.client_position``) in client axes (m).
The tracked frame is at ``p_o = p - R c`` and moves with ``v_o = v - R (w x c)``; the filter's
inputs (initial guess) and outputs (:class:`ClientEstimate`) are the tracked frame's, as
``Measurement`` has them (twist ``[R^T v_o; w]``). Why: a client whose CoM is not where its
frame says (the uncertainty campaign's CoM offsets) makes the tracked frame swing on a circle
of radius ``|c|``, which a filter that takes it for the CoM (``dv/dt = 0``) rejects.
``c`` is constant; its prior is the nominal offset with ``com_offset_sigma_m`` per axis (0, the
default: the CoM taken as known, ``c`` fixed at its guess and the filter the 12-state one).

**Error state** (15): ``dx = [dp; dtheta; dv; dw; dc]`` with ``p = p^ + dp``, ``R = R^ exp(dtheta)``
(a right, i.e. client-axes, perturbation), ``v = v^ + dv``, ``w = w^ + dw``, ``c = c^ + dc``; the
covariance ``P`` is that of ``dx``.

**Prediction**: torque-free rigid body with the nominal inertia ``I`` (client axes, about the CoM):

    dR/dt = R S(w),   I dw/dt = -w x I w,   dp/dt = v,   dv/dt = 0,

plus white angular and linear acceleration noise of densities ``q_alpha`` (rad^2/s^3) and
``q_a`` (m^2/s^3), which stand for what the model leaves out (inertia errors, outgassing, the
servicer's plume). Integrated in steps of at most ``max_step_s`` by a Runge-Kutta-Munthe-Kaas
scheme of order 4: ``R(t + h) = R(t) exp(theta(h))`` with ``theta(0) = 0``,

    d theta/dt = J_r(theta)^-1 w,   dw/dt = -I^-1 (w x I w)

integrated together by classical RK4 (``J_r^-1`` is Pinocchio's ``Jlog3(exp3(theta))``). The
error dynamics ``d(dx)/dt = F dx + G n`` have

    F = [[0, 0, I, 0], [0, -S(w), 0, I], [0, 0, 0, 0], [0, 0, 0, A(w)]],
    A(w) = I^-1 (S(I w) - S(w) I)   (the Jacobian of Euler's equations),

and the transition matrix ``Phi`` of one step is integrated by the same RK4 stages
(``dPhi/dt = F(w(t)) Phi``). Per step ``P <- Phi P Phi^T + Q`` with, for each (position,
velocity) pair, ``q [[h^3/3, h^2/2], [h^2/2, h]]`` (exact for the pair ``(p, v)``; for
``(theta, w)`` it neglects the rotation of the error within one step, ``|w| h << 1``).

**Update** with a pose measurement ``(p_m, R_m)`` of the tracked frame in W, noise covariance
``Sigma`` of ``[n_p (W); n_theta (client axes, right perturbation)]``: residual
``r = [p_m - (p^ - R^ c^); log(R^T R_m)]``; with ``X = R^T R_m``,
``log(exp(dtheta) X) ~ log X + Jlog3(X) X^T dtheta`` and ``log(X exp(n)) ~ log X + Jlog3(X) n``, and
``R c ~ R^ c^ - R^ S(c^) dtheta + R^ dc``, so
``H = [[I, R^ S(c^), 0, 0, -R^], [0, Jlog3(X) X^T, 0, 0, 0]]`` and the residual's noise covariance
is ``G Sigma G^T``, ``G = diag(I, Jlog3(X))``. The gated update is
:func:`~orbitgrasp.sensing.kalman.kalman_update` (chi-square gate on the NIS, 6 degrees of
freedom). The correction is injected (``R^ <- R^ exp(dtheta)``, the rest added) and the
covariance reset to the new error, ``dtheta+ = J_r(dtheta) (dtheta - dtheta^)``, i.e.
``P <- J P J^T`` with ``J = diag(I, Jexp3(dtheta), I, I, I)``. The estimate's covariance
(tracked frame, 12x12) is ``T P T^T`` with ``dp_o = dp + R S(c) dtheta - R dc``,
``dv_o = dv + R S(w x c) dtheta + R S(c) dw - R S(w) dc``.

**Delays**: measurements are fused at their time of validity and the history is re-run
(:mod:`~orbitgrasp.sensing.delayed`); :meth:`ClientFilter.estimate` propagates the posterior to
any later time (the controller's), so the latency is compensated by the model's prediction.
**Dropouts**: nothing is fused and the covariance of :meth:`ClientFilter.estimate` grows with
the prediction. **Outliers**: rejected by the gate and counted (``rejected``); after
``max_consecutive_rejections`` rejections in a row the filter assumes that *it* is wrong rather
than the sensor, resets the pose from the measurement (its covariance from the measurement's,
the twist kept) and logs a warning.

**Library**: the SO(3) exponential, logarithm and their Jacobians are Pinocchio's (``pin.exp3``,
``pin.log3``, ``pin.Jexp3``, ``pin.Jlog3``), the project's rigid-body library already; the
Kalman algebra is numpy/scipy (Cholesky of ``S``, ``scipy.stats.chi2`` for the gate). A generic
filtering package (filterpy's EKF, for example) was not used: its update is additive on a vector
state (``x <- x + K y``), which is wrong on SO(3), and it has no delayed-measurement handling, so
it would have taken only the three lines of :func:`~orbitgrasp.sensing.kalman.kalman_update`
while adding a dependency.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field

from ..errors import EstimatorError
from ..spatial import cross3, quat_xyzw_from_rotation, rotation_from_quat_xyzw, skew
from .delayed import DelayedFusionFilter
from .kalman import UpdateResult, check_covariance, check_rotation, check_vector, gate_threshold, kalman_update

log = logging.getLogger(__name__)

P_, TH, V_, W_, C_ = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)  # blocks of the error state
_I3, _I6 = np.eye(3), np.eye(6)
NX = 15  # error-state size


class ClientFilterSettings(BaseModel):
    """Tuning of :class:`ClientFilter` (data, ready for a scenario's estimator section)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    angular_acceleration_noise_rad_s2_rt_hz: Annotated[float, Field(ge=0)] = 1e-5
    linear_acceleration_noise_m_s2_rt_hz: Annotated[float, Field(ge=0)] = 1e-5
    gate_probability: Annotated[float, Field(gt=0.5, lt=1)] = 0.9999
    max_consecutive_rejections: Annotated[int, Field(ge=1)] = 10
    history_s: Annotated[float, Field(ge=0, le=60)] = 1.0
    max_step_s: Annotated[float, Field(gt=0, le=1)] = 0.01
    initial_position_sigma_m: Annotated[float, Field(gt=0)] = 0.05
    initial_attitude_sigma_deg: Annotated[float, Field(gt=0)] = 5.0
    initial_velocity_sigma_m_s: Annotated[float, Field(gt=0)] = 0.01
    initial_rate_sigma_deg_s: Annotated[float, Field(gt=0)] = 1.0
    # the CoM's offset from the tracked frame (client axes): 1 sigma per axis of its prior about
    # the nominal offset (0: known, not estimated)
    com_offset_sigma_m: Annotated[float, Field(ge=0, le=10)] = 0.0

    def initial_covariance(self) -> np.ndarray:
        """Diagonal 12x12 covariance of ``[dp; dtheta; dv; dw]`` from the initial sigmas (the
        initial guess's; the CoM offset's prior, ``com_offset_sigma_m``, is added by the filter)."""
        return np.diag([self.initial_position_sigma_m**2] * 3 + [math.radians(self.initial_attitude_sigma_deg) ** 2] * 3
                       + [self.initial_velocity_sigma_m_s**2] * 3 + [math.radians(self.initial_rate_sigma_deg_s) ** 2] * 3)


@dataclass(frozen=True)
class PoseMeasurement:
    """A client pose valid at ``t`` (s): CoM ``position`` in W (m), attitude ``rotation`` ``R_WC``,
    and the 6x6 ``covariance`` of its error ``[n_p (W); n_theta (client axes)]`` (m^2, rad^2)."""

    t: float
    position: np.ndarray
    rotation: np.ndarray
    covariance: np.ndarray

    @classmethod
    def from_relative(cls, t: float, position_rel: np.ndarray, quaternion_rel: np.ndarray, covariance_rel: np.ndarray,
                      base_rotation: np.ndarray, base_position: np.ndarray, base_covariance: np.ndarray | None = None):
        """World pose from a relative one (:class:`~orbitgrasp.sensing.models.ClientPoseSensor`):
        ``p = p_WB + R_WB p_BC``, ``R = R_WB R_BC``, with ``covariance_rel`` of
        ``[n_p (B axes); n_theta (C axes)]`` and, if given, ``base_covariance`` of the base pose's
        error ``[dp_B (W); dtheta_B (B axes)]``. Linearized: ``dp = dp_B - R_WB S(p_BC) dtheta_B +
        R_WB n_p`` and ``dtheta = R_BC^T dtheta_B + n_theta``."""
        R_B = check_rotation(base_rotation, "base rotation")
        p_B = check_vector(base_position, 3, "base position")
        p_rel = check_vector(position_rel, 3, "relative client position")
        R_rel = rotation_from_quat_xyzw(check_vector(quaternion_rel, 4, "relative client quaternion"))
        Sr = check_covariance(covariance_rel, 6, "relative pose covariance")
        J = np.zeros((6, 6))
        J[0:3, 0:3], J[3:6, 3:6] = R_B, np.eye(3)
        cov = J @ Sr @ J.T
        if base_covariance is not None:
            Sb = check_covariance(base_covariance, 6, "base pose covariance")
            Jb = np.zeros((6, 6))
            Jb[0:3, 0:3], Jb[0:3, 3:6], Jb[3:6, 3:6] = np.eye(3), -R_B @ skew(p_rel), R_rel.T
            cov = cov + Jb @ Sb @ Jb.T
        return cls(float(t), p_B + R_B @ p_rel, R_B @ R_rel, 0.5 * (cov + cov.T))


@dataclass(frozen=True)
class ClientEstimate:
    """The estimate at ``t`` (s): pose, ``velocity`` (W) and ``angular_velocity`` (client axes),
    and the 12x12 ``covariance`` of ``[dp (W); dtheta (client axes); dv (W); dw (client axes)]``."""

    t: float
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    covariance: np.ndarray
    com_offset: np.ndarray | None = None  # the CoM's offset estimate from the tracked frame (client axes)

    @property
    def quaternion(self) -> np.ndarray:
        """``(x, y, z, w)`` of ``R_WC``, ``w >= 0``."""
        return quat_xyzw_from_rotation(self.rotation)

    @property
    def twist(self) -> np.ndarray:
        """``[v; w]`` of the CoM in client axes (``Measurement.client_twist``)."""
        return np.concatenate([self.rotation.T @ self.velocity, self.angular_velocity])

    def error(self, position, rotation, velocity, angular_velocity) -> np.ndarray:
        """The 12-vector ``[dp; dtheta; dv; dw]`` from this estimate to the given truth
        (``R_true = R exp(dtheta)``), in the coordinates of ``covariance``."""
        return np.concatenate([np.asarray(position) - self.position, pin.log3(self.rotation.T @ np.asarray(rotation)),
                               np.asarray(velocity) - self.velocity, np.asarray(angular_velocity) - self.angular_velocity])


@dataclass
class _State:
    R: np.ndarray
    w: np.ndarray
    p: np.ndarray
    v: np.ndarray
    P: np.ndarray
    rejections: int  # consecutive
    c: np.ndarray  # the CoM's offset from the tracked frame, client axes


class ClientFilter(DelayedFusionFilter):
    """Error-state EKF of the client's free motion (module docstring).

    ``inertia``: the nominal 3x3 inertia about the CoM, client axes (kg m^2). The initial guess
    at ``t0`` (s): ``position`` (W, m), ``quaternion`` ``(x, y, z, w)`` of ``R_WC``, ``twist``
    ``[v; w]`` in client axes (as ``Measurement.client_twist``), all of the tracked frame;
    ``covariance`` (12x12, of ``[dp; dtheta; dv; dw]``) defaults to
    ``settings.initial_covariance()``; ``com_offset``: the guess of the CoM's offset from the
    tracked frame (client axes, m; default 0), of sigma ``settings.com_offset_sigma_m``.
    """

    def __init__(self, inertia, t0: float, position, quaternion, twist, covariance=None,
                 settings: ClientFilterSettings = ClientFilterSettings(), com_offset=None):
        super().__init__(t0, settings.history_s)
        I = check_covariance(inertia, 3, "client inertia")  # symmetric positive definite
        self.settings = settings
        self.I, self.I_inv = I, np.linalg.inv(I)
        self._neg_I_inv = -self.I_inv
        R = rotation_from_quat_xyzw(check_vector(quaternion, 4, "initial client quaternion"))
        tw = check_vector(twist, 6, "initial client twist")
        P12 = settings.initial_covariance() if covariance is None else check_covariance(covariance, 12, "initial client covariance")
        P0 = np.zeros((NX, NX))
        P0[:12, :12] = P12
        P0[C_, C_] = settings.com_offset_sigma_m**2 * _I3
        c = np.zeros(3) if com_offset is None else check_vector(com_offset, 3, "client CoM offset").copy()
        p_o, w = check_vector(position, 3, "initial client position"), tw[3:].copy()
        # the CoM from the tracked frame: p = p_o + R c, v = v_o + R (w x c)
        self.x = _State(R, w, p_o + R @ c, R @ (tw[:3] + cross3(w, c)), P0, 0, c)
        self.gate = gate_threshold(6, settings.gate_probability)
        self.q_alpha = settings.angular_acceleration_noise_rad_s2_rt_hz**2
        self.q_a = settings.linear_acceleration_noise_m_s2_rt_hz**2
        self.accepted = self.rejected = self.reinitialized = 0

    # -- the public API ----------------------------------------------------------------------
    def update(self, measurement: PoseMeasurement) -> UpdateResult:
        """Fuse a pose measurement at its time of validity ``measurement.t`` (which may lie up to
        ``settings.history_s`` before the latest one)."""
        m = measurement
        check_vector(m.position, 3, "measured client position")
        check_rotation(m.rotation, "measured client rotation")
        check_covariance(m.covariance, 6, "measured client pose covariance")
        return self._process(m)

    def estimate(self, t: float | None = None, covariance: bool = True) -> ClientEstimate:
        """The estimate at ``t`` (s, default: the latest measurement's time), predicted from the
        posterior; ``t`` must not lie before the latest fused measurement. With
        ``covariance=False`` only the state is predicted (what a controller needs every step;
        about ten times cheaper) and the returned covariance is the posterior's, at ``self.t``."""
        x = self.x if t is None or t == self.t else self._extrapolated(t, covariance)
        R, c, w = x.R, x.c, x.w
        wc = cross3(w, c)
        T = np.zeros((12, NX))  # [dp_o; dtheta; dv_o; dw] from dx (module docstring)
        T[0:12, 0:12] = np.eye(12)
        if c.any() or x.P[C_, C_].any():
            T[P_, TH], T[P_, C_] = R @ skew(c), -R
            T[V_, TH], T[V_, W_], T[V_, C_] = R @ skew(wc), R @ skew(c), -R @ skew(w)
            P = T @ x.P @ T.T
        else:  # (the CoM at the tracked frame and known: the 12-state filter's blocks as they are)
            P = x.P[:12, :12].copy()
        return ClientEstimate(self.t if t is None else float(t), x.p - R @ c, R.copy(), x.v - R @ wc, w.copy(),
                              0.5 * (P + P.T), c.copy())

    # -- DelayedFusionFilter -----------------------------------------------------------------
    def _snapshot(self):
        x = self.x
        return _State(x.R, x.w, x.p, x.v, x.P, x.rejections, x.c)  # arrays are replaced, never written in place

    def _restore(self, state):
        self.x = _State(state.R, state.w, state.p, state.v, state.P, state.rejections, state.c)

    def _propagate(self, t: float, covariance: bool = True) -> None:
        T = t - self.t
        n = max(1, math.ceil(T / self.settings.max_step_s - 1e-9))
        h = T / n
        x = self.x
        R, w, P = x.R, x.w, x.P
        if covariance:
            Q = self._process_noise(h)
            Phi = np.eye(NX)
            Phi[P_, V_] = h * _I3
        for _ in range(n):
            R, w, Phi_rot = self._rkmk4(R, w, h, covariance)
            if covariance:
                Phi[3:6, 3:6], Phi[3:6, 9:12], Phi[9:12, 9:12] = Phi_rot[0:3, 0:3], Phi_rot[0:3, 3:6], Phi_rot[3:6, 3:6]
                P = Phi @ P @ Phi.T + Q
        self.x = _State(R, w, x.p + x.v * T, x.v, 0.5 * (P + P.T) if covariance else P, x.rejections, x.c)

    def _apply(self, m: PoseMeasurement) -> UpdateResult:
        x = self.x
        X = x.R.T @ m.rotation
        Jl = pin.Jlog3(X)
        Rc = x.R @ x.c
        r = np.concatenate([m.position - (x.p - Rc), pin.log3(X)])
        H = np.zeros((6, NX))
        H[0:3, P_] = np.eye(3)
        H[0:3, TH] = x.R @ skew(x.c)
        H[0:3, C_] = -x.R
        H[3:6, TH] = Jl @ X.T
        G = np.eye(6)
        G[3:6, 3:6] = Jl
        dx, P, nis = kalman_update(x.P, H, r, G @ m.covariance @ G.T, self.gate)
        if dx is None:
            self.rejected += 1
            x.rejections += 1
            if x.rejections < self.settings.max_consecutive_rejections:
                return UpdateResult(m.t, "rejected", nis, self.gate)
            return self._reinitialize(m, nis)
        self.accepted += 1
        dth = dx[TH]
        J = np.eye(NX)
        J[TH, TH] = pin.Jexp3(dth)
        self.x = _State(x.R @ pin.exp3(dth), x.w + dx[W_], x.p + dx[P_], x.v + dx[V_], J @ P @ J.T, 0, x.c + dx[C_])
        return UpdateResult(m.t, "accepted", nis, self.gate)

    # -- pieces ------------------------------------------------------------------------------
    def _reinitialize(self, m: PoseMeasurement, nis: float) -> UpdateResult:
        x = self.x
        P = x.P.copy()
        P[0:6, :] = 0.0
        P[:, 0:6] = 0.0
        P[0:6, 0:6] = m.covariance
        self.reinitialized += 1
        log.warning("client filter: %d pose measurements in a row outside the gate (last NIS %.3g > %.3g) at t = %.3f s; "
                    "pose reset from the measurement", x.rejections, nis, self.gate, m.t)
        self.x = _State(m.rotation.copy(), x.w, m.position + m.rotation @ x.c, x.v, P, 0, x.c)
        return UpdateResult(m.t, "reinitialized", nis, self.gate)

    def _euler(self, w: np.ndarray) -> np.ndarray:
        """``dw/dt = -I^-1 (w x I w)`` (rad/s^2, client axes)."""
        return self._neg_I_inv @ cross3(w, self.I @ w)

    def _F_rot(self, w: np.ndarray) -> np.ndarray:
        """The (dtheta, dw) block of F: ``[[-S(w), I], [0, A(w)]]`` (the (dp, dv) block is constant)."""
        F = np.zeros((6, 6))
        F[0:3, 0:3] = -skew(w)
        F[0:3, 3:6] = _I3
        F[3:6, 3:6] = self.I_inv @ (skew(self.I @ w) - skew(w) @ self.I)
        return F

    def _rkmk4(self, R: np.ndarray, w: np.ndarray, h: float, transition: bool = True):
        """One RKMK4 step of the attitude and Euler's equations; with ``transition``, also the
        (dtheta, dw) block of the transition matrix by the same stages (else ``None``)."""
        k1w = self._euler(w)
        w2 = w + 0.5 * h * k1w
        k2t, k2w = pin.Jlog3(pin.exp3(0.5 * h * w)) @ w2, self._euler(w2)
        w3 = w + 0.5 * h * k2w
        k3t, k3w = pin.Jlog3(pin.exp3(0.5 * h * k2t)) @ w3, self._euler(w3)
        w4 = w + h * k3w
        k4t, k4w = pin.Jlog3(pin.exp3(h * k3t)) @ w4, self._euler(w4)
        theta = h / 6.0 * (w + 2 * k2t + 2 * k3t + k4t)  # k1t = Jlog3(I) w = w
        w_new = w + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
        Phi = None
        if transition:  # dPhi/dt = F(w(t)) Phi, Phi(0) = I
            K1 = self._F_rot(w)
            K2 = self._F_rot(w2) @ (_I6 + 0.5 * h * K1)
            K3 = self._F_rot(w3) @ (_I6 + 0.5 * h * K2)
            K4 = self._F_rot(w4) @ (_I6 + h * K3)
            Phi = _I6 + h / 6.0 * (K1 + 2 * K2 + 2 * K3 + K4)
        return R @ pin.exp3(theta), w_new, Phi

    def _process_noise(self, h: float) -> np.ndarray:
        Q = np.zeros((NX, NX))
        for q, a, b in ((self.q_a, P_, V_), (self.q_alpha, TH, W_)):
            Q[a, a] = q * h**3 / 3.0 * np.eye(3)
            Q[a, b] = Q[b, a] = q * h**2 / 2.0 * np.eye(3)
            Q[b, b] = q * h * np.eye(3)
        return Q

