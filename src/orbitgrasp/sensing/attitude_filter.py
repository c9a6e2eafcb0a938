"""Base attitude filter: a multiplicative EKF with a star tracker and a rate gyro, gyro bias
estimated (the classical MEKF of spacecraft attitude determination).

**State**: the base attitude ``R = R_WB`` and the gyro bias ``b`` (B axes, rad/s).
**Error state** (6): ``dx = [dtheta; db]``, ``R = R^ exp(dtheta)`` (base axes), ``b = b^ + db``.

**Gyro model** (:class:`~orbitgrasp.sensing.models.Gyro`): ``w_m = w + b + n_v``, ``n_v`` white of
density ``sigma_v^2 = N^2`` (angle random walk, rad^2/s), ``db/dt = n_u`` of density
``sigma_u^2`` = :meth:`~orbitgrasp.sensing.models.Gyro.bias_drift_density` (rate random walk
plus the bias instability seen as a random walk).

**Prediction** between gyro samples (each sample is held until the next, and when the next one
comes the interval is corrected to the trapezoid, ``R <- R exp((w_k - w_(k-1)) h / 2)``): with
``w^ = w_m - b^`` constant over ``h``, exactly ``R <- R exp(w^ h)``, and the error transition
``dtheta(h) = exp(-S(w^) h) dtheta(0) - h J_r(w^ h) db`` (``J_r`` is Pinocchio's ``Jexp3``), i.e.

    Phi = [[exp3(-w^ h), -h Jexp3(w^ h)], [0, I]],
    Q = [[sigma_v^2 h + sigma_u^2 h^3 / 3, -sigma_u^2 h^2 / 2], [-sigma_u^2 h^2 / 2, sigma_u^2 h]]

(Farrenkopf's discrete noise, to first order in ``|w^| h``).

**Update** with a star tracker attitude ``R_m = R exp(n)``, ``n ~ N(0, Sigma)`` (B axes,
:meth:`~orbitgrasp.sensing.models.StarTracker.covariance`): ``r = log(R^T R_m)``,
``H = [Jlog3(X) X^T, 0]`` with ``X = R^T R_m``, noise ``Jlog3(X) Sigma Jlog3(X)^T``, gated
(3 degrees of freedom) and injected as in :mod:`~orbitgrasp.sensing.client_filter`.

Star tracker samples arrive late (``latency_s``) and are fused at their time of validity by
re-running the gyro samples since then (:mod:`~orbitgrasp.sensing.delayed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field

from ..errors import EstimatorError
from ..spatial import quat_xyzw_from_rotation, rotation_from_quat_xyzw
from .delayed import DelayedFusionFilter
from .kalman import UpdateResult, check_covariance, check_rotation, check_vector, gate_threshold, kalman_update
from .models import DEG_PER_HOUR, Gyro, StarTracker

TH, B_ = slice(0, 3), slice(3, 6)


class AttitudeFilterSettings(BaseModel):
    """Tuning of :class:`AttitudeFilter` (data, ready for a scenario's estimator section)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    gate_probability: Annotated[float, Field(gt=0.5, lt=1)] = 0.9999
    history_s: Annotated[float, Field(ge=0, le=60)] = 1.0
    initial_attitude_sigma_deg: Annotated[float, Field(gt=0)] = 1.0
    initial_bias_sigma_deg_h: Annotated[float, Field(gt=0)] = 10.0

    def initial_covariance(self) -> np.ndarray:
        return np.diag([math.radians(self.initial_attitude_sigma_deg) ** 2] * 3
                       + [(self.initial_bias_sigma_deg_h * DEG_PER_HOUR) ** 2] * 3)


@dataclass(frozen=True)
class GyroSample:
    """A gyro rate ``rate`` (B axes, rad/s) valid at ``t`` (s); held until the next sample."""

    t: float
    rate: np.ndarray


@dataclass(frozen=True)
class AttitudeMeasurement:
    """A star tracker attitude ``rotation`` (``R_WB``) valid at ``t`` (s), noise covariance
    ``covariance`` (3x3, rad^2, B axes, right perturbation)."""

    t: float
    rotation: np.ndarray
    covariance: np.ndarray


@dataclass(frozen=True)
class AttitudeEstimate:
    """Base attitude ``rotation`` (``R_WB``), gyro ``bias`` and bias-corrected ``angular_velocity``
    (B axes, rad/s) at ``t`` (s), and the 6x6 ``covariance`` of ``[dtheta; db]``."""

    t: float
    rotation: np.ndarray
    bias: np.ndarray
    angular_velocity: np.ndarray
    covariance: np.ndarray

    @property
    def quaternion(self) -> np.ndarray:
        return quat_xyzw_from_rotation(self.rotation)

    def attitude_error(self, rotation) -> np.ndarray:
        """``dtheta`` (rad, B axes) with ``R_true = R exp(dtheta)``."""
        return pin.log3(self.rotation.T @ np.asarray(rotation))


@dataclass
class _State:
    R: np.ndarray
    b: np.ndarray
    w_m: np.ndarray  # the held gyro sample
    P: np.ndarray
    t_w: float | None = None  # its time


class AttitudeFilter(DelayedFusionFilter):
    """MEKF (module docstring). ``gyro`` and ``star_tracker`` are the sensor models whose noise
    the filter assumes; the initial guess at ``t0`` is ``quaternion`` ``(x, y, z, w)`` of
    ``R_WB`` and ``bias`` (rad/s, default 0)."""

    def __init__(self, gyro: Gyro, star_tracker: StarTracker, t0: float, quaternion, bias=None, covariance=None,
                 settings: AttitudeFilterSettings = AttitudeFilterSettings()):
        super().__init__(t0, settings.history_s)
        self.settings = settings
        self.star_tracker_covariance = star_tracker.covariance()
        self.sigma_v2 = gyro.arw**2
        self.sigma_u2 = gyro.bias_drift_density()
        R = rotation_from_quat_xyzw(check_vector(quaternion, 4, "initial base quaternion"))
        b = np.zeros(3) if bias is None else check_vector(bias, 3, "initial gyro bias").copy()
        P0 = settings.initial_covariance() if covariance is None else check_covariance(covariance, 6, "initial attitude covariance")
        self.x = _State(R, b, b.copy(), P0)  # until the first gyro sample: at rest (w^ = 0)
        self.gate = gate_threshold(3, settings.gate_probability)
        self.accepted = self.rejected = 0

    def gyro(self, sample: GyroSample) -> None:
        """Feed a gyro sample (its time of validity may lie up to ``history_s`` back)."""
        check_vector(sample.rate, 3, "gyro rate")
        self._process(sample)

    def update(self, measurement: AttitudeMeasurement) -> UpdateResult:
        """Fuse a star tracker attitude at its time of validity."""
        check_rotation(measurement.rotation, "star tracker rotation")
        check_covariance(measurement.covariance, 3, "star tracker covariance")
        return self._process(measurement)

    def estimate(self, t: float | None = None, covariance: bool = True) -> AttitudeEstimate:
        """The estimate at ``t`` (s, default: the latest event's), propagated with the last gyro
        sample (``covariance=False``: the covariance is the posterior's)."""
        x = self.x if t is None or t == self.t else self._extrapolated(t, covariance)
        return AttitudeEstimate(self.t if t is None else float(t), x.R.copy(), x.b.copy(), x.w_m - x.b, x.P.copy())

    # -- DelayedFusionFilter -----------------------------------------------------------------
    def _snapshot(self):
        x = self.x
        return _State(x.R, x.b, x.w_m, x.P, x.t_w)

    def _restore(self, s):
        self.x = _State(s.R, s.b, s.w_m, s.P, s.t_w)

    def _propagate(self, t: float, covariance: bool = True) -> None:
        h = t - self.t
        x = self.x
        phi = (x.w_m - x.b) * h
        R = x.R @ pin.exp3(phi)
        if not covariance:  # (the state only: what the controller needs between events)
            self.x = _State(R, x.b, x.w_m, x.P, x.t_w)
            return
        Phi = np.eye(6)
        Phi[TH, TH] = pin.exp3(-phi)
        Phi[TH, B_] = -h * pin.Jexp3(phi)
        sv, su = self.sigma_v2, self.sigma_u2
        q_tt, q_tb, q_bb = sv * h + su * h**3 / 3.0, -su * h**2 / 2.0, su * h
        Q = np.zeros((6, 6))
        i = np.arange(3)
        Q[i, i], Q[i, i + 3], Q[i + 3, i], Q[i + 3, i + 3] = q_tt, q_tb, q_tb, q_bb
        P = Phi @ x.P @ Phi.T + Q
        self.x = _State(R, x.b, x.w_m, 0.5 * (P + P.T), x.t_w)

    def _apply(self, event):
        x = self.x
        if isinstance(event, GyroSample):
            w_new = np.asarray(event.rate, dtype=float).copy()
            # the interval just propagated with the held sample w_old: the trapezoid's correction
            # R <- R exp((w_new - w_old) h / 2) (second order in h; without it a base under
            # angular acceleration a is left a h / 2 behind, tens of arcsec on the HIL stack)
            h = event.t - x.t_w if x.t_w is not None else 0.0
            R = x.R @ pin.exp3(0.5 * h * (w_new - x.w_m)) if h > 0.0 else x.R
            self.x = _State(R, x.b, w_new, x.P, float(event.t))
            return None
        if not isinstance(event, AttitudeMeasurement):
            raise EstimatorError(f"attitude filter: unknown event {type(event).__name__}")
        X = x.R.T @ event.rotation
        Jl = pin.Jlog3(X)
        H = np.zeros((3, 6))
        H[:, TH] = Jl @ X.T
        dx, P, nis = kalman_update(x.P, H, pin.log3(X), Jl @ event.covariance @ Jl.T, self.gate)
        if dx is None:
            self.rejected += 1
            return UpdateResult(event.t, "rejected", nis, self.gate)
        self.accepted += 1
        J = np.eye(6)
        J[TH, TH] = pin.Jexp3(dx[TH])
        self.x = _State(x.R @ pin.exp3(dx[TH]), x.b + dx[B_], x.w_m, J @ P @ J.T, x.t_w)
        return UpdateResult(event.t, "accepted", nis, self.gate)
