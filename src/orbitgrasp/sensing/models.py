"""Flight-like sensor models as data: what each sensor measures, how often, how late, how badly.

Each model is a frozen pydantic object (ready to become a table of the scenario's ``[sensors]``
section: unknown keys are rejected, angles are in degrees or arcseconds at this edge only, the
defaults are documented in ``docs/assumptions.md``, Sec. "Flight-like sensing") with a
``process(rng)`` method that returns an online :class:`~orbitgrasp.sensing.sampling.SensorProcess`:
feed it the true signal at the plant's times (``step(t, truth)``) and it returns the measurements
that arrive at that time, or run it over a whole signal (``stream(times, truths)``). All draws come
from the caller's :class:`numpy.random.Generator`.

Noise figures are 1 sigma, per axis. Frames (docs/conventions.md): W world, B base, C client
(CoM, principal axes), E end effector. Rotations ``R_XY`` map Y's vectors to X.

| model | truth given to ``step`` | measurement ``values`` |
| --- | --- | --- |
| :class:`ClientPoseSensor` | ``(p_BC, R_BC)``: client CoM in B (m), client attitude relative to B | ``position`` (3, m, B axes), ``quaternion`` (x, y, z, w) of ``R_BC`` |
| :class:`StarTracker` | ``R_WB`` | ``quaternion`` of ``R_WB`` |
| :class:`Gyro` | ``w_B``: base angular velocity, B axes (rad/s) | ``rate`` (3, rad/s); ``bias_true`` (3, rad/s, ground truth for logs and tests only) |
| :class:`BaseNavigation` | ``(p_WB, v_WB)``: base origin and its velocity, W (m, m/s) | ``position``, ``velocity`` (W) |
| :class:`JointEncoders` | ``q`` (n, rad) | ``position`` (n, rad, quantized), ``velocity`` (n, rad/s) |
| :class:`WheelTachometers` | ``qdot_r`` (r, rad/s) | ``velocity`` (r, rad/s) |
| :class:`WristForceTorque` | ``F``: ``[f; tau]`` on the end effector, E axes (N, N m) | ``wrench`` (6) |
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import Field, field_validator, model_validator

from ..errors import SensorInputError
from ..schema import Strict as _Model
from ..schema import Vec3
from ..spatial import exp_so3, quat_xyzw_from_rotation
from .sampling import SensorProcess, dropout_transition

ARCSEC = math.pi / (180.0 * 3600.0)  # rad per arcsecond
DEG_PER_HOUR = math.pi / (180.0 * 3600.0)  # rad/s per deg/h (numerically equal to ARCSEC)
DEG_PER_ROOT_HOUR = math.pi / 180.0 / 60.0  # rad/sqrt(s) per deg/sqrt(h): sqrt(3600 s) = 60

Rate = Annotated[float, Field(gt=0, le=100_000)]
Latency = Annotated[float, Field(ge=0, le=10)]
Sigma = Annotated[float, Field(ge=0)]
Probability = Annotated[float, Field(ge=0, lt=1)]


def _as(truth, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(truth, dtype=float)
    if a.shape != shape:
        raise SensorInputError(f"{what}: expected shape {shape}, got {a.shape}")
    return a


def random_rotation_vector(rng: np.random.Generator, angle: float) -> np.ndarray:
    """A rotation vector of norm ``angle`` (rad) about a uniformly random axis."""
    u = rng.normal(size=3)
    return angle * u / np.linalg.norm(u)


# --------------------------------------------------------------------------- client relative pose


class ClientPoseSensor(_Model):
    """Visual (or lidar) relative pose estimator of the client, mounted on the base.

    Measurement at time of validity ``t``: ``p = p_BC + n_p``, ``R = R_BC exp(n_theta)``, with
    ``n_p ~ N(0, sigma_p^2 I)`` (B axes) and ``n_theta ~ N(0, sigma_theta^2 I)`` (client axes, a
    right perturbation). With probability ``outlier_probability`` the sample is an outlier: a
    position error of ``outlier_position_m`` and an attitude error of ``outlier_attitude_deg``,
    each about a uniformly random direction, on top of the noise. Dropouts: see
    :mod:`~orbitgrasp.sensing.sampling` (bursts of ``dropout_burst_samples`` on average, e.g. an
    occlusion or a lost track).
    """

    rate_hz: Rate = 10.0
    latency_s: Latency = 0.1
    position_noise_m: Sigma = 0.002
    attitude_noise_deg: Sigma = 0.2
    outlier_probability: Probability = 0.01
    outlier_position_m: Sigma = 0.05
    outlier_attitude_deg: Sigma = 5.0
    dropout_probability: Probability = 0.05
    dropout_burst_samples: Annotated[float, Field(ge=1, le=1e6)] = 5.0

    @model_validator(mode="after")
    def _dropouts_possible(self):
        try:
            dropout_transition(self.dropout_probability, self.dropout_burst_samples)
        except SensorInputError as e:
            raise ValueError(str(e)) from None
        return self

    def covariance(self) -> np.ndarray:
        """6x6 noise covariance of ``[n_p (B axes); n_theta (C axes)]`` (m^2, rad^2)."""
        s_p, s_t = self.position_noise_m, math.radians(self.attitude_noise_deg)
        return np.diag([s_p**2] * 3 + [s_t**2] * 3)

    def process(self, rng: np.random.Generator, t_start: float = 0.0) -> "ClientPoseProcess":
        return ClientPoseProcess(self, rng, t_start)


class ClientPoseProcess(SensorProcess):
    def __init__(self, spec: ClientPoseSensor, rng, t_start):
        super().__init__(spec.rate_hz, spec.latency_s, rng, t_start=t_start,
                         dropout_probability=spec.dropout_probability, dropout_burst_samples=spec.dropout_burst_samples)
        self.spec = spec

    def _measure(self, t, dt, truth):
        s, rng = self.spec, self.rng
        p = _as(truth[0], (3,), "client pose sensor: p_BC")
        R = _as(truth[1], (3, 3), "client pose sensor: R_BC")
        n_p = rng.normal(0.0, s.position_noise_m, 3)
        n_t = rng.normal(0.0, math.radians(s.attitude_noise_deg), 3)
        outlier = bool(rng.random() < s.outlier_probability)
        d_p = random_rotation_vector(rng, s.outlier_position_m)  # drawn always: same noise with or without outliers
        d_t = random_rotation_vector(rng, math.radians(s.outlier_attitude_deg))
        if outlier:
            n_p, n_t = n_p + d_p, n_t + d_t
        return {"position": p + n_p, "quaternion": quat_xyzw_from_rotation(R @ exp_so3(n_t))}, outlier


# --------------------------------------------------------------------------------- star tracker


class StarTracker(_Model):
    """Star tracker on the base: ``R = R_WB exp(n)``, ``n ~ N(0, Sigma)`` in B axes with
    ``Sigma = sigma_c^2 (I - b b^T) + sigma_r^2 b b^T``: ``sigma_c`` across the boresight ``b``
    (unit vector, B axes), ``sigma_r`` about it (a tracker resolves the roll about its boresight
    several times worse)."""

    rate_hz: Rate = 5.0
    latency_s: Latency = 0.05
    cross_boresight_noise_arcsec: Sigma = 6.0
    about_boresight_noise_arcsec: Sigma = 40.0
    boresight_axis: Vec3 = [0.0, 0.0, -1.0]

    @field_validator("boresight_axis")
    @classmethod
    def _unit(cls, v):
        n = math.sqrt(sum(x * x for x in v))
        if not n > 1e-9:
            raise ValueError("the boresight axis must be a non-zero vector")
        return [x / n for x in v]

    def covariance(self) -> np.ndarray:
        """3x3 covariance of the attitude noise ``n`` (rad^2, B axes)."""
        b = np.asarray(self.boresight_axis)
        sc, sr = self.cross_boresight_noise_arcsec * ARCSEC, self.about_boresight_noise_arcsec * ARCSEC
        return sc**2 * (np.eye(3) - np.outer(b, b)) + sr**2 * np.outer(b, b)

    def process(self, rng: np.random.Generator, t_start: float = 0.0) -> "StarTrackerProcess":
        return StarTrackerProcess(self, rng, t_start)


class StarTrackerProcess(SensorProcess):
    def __init__(self, spec: StarTracker, rng, t_start):
        super().__init__(spec.rate_hz, spec.latency_s, rng, t_start=t_start)
        self.spec = spec
        self._L = np.linalg.cholesky(spec.covariance() + 1e-30 * np.eye(3))

    def _measure(self, t, dt, truth):
        R = _as(truth, (3, 3), "star tracker: R_WB")
        n = self._L @ self.rng.normal(size=3)
        return {"quaternion": quat_xyzw_from_rotation(R @ exp_so3(n))}, False


# ----------------------------------------------------------------------------------------- gyro


class Gyro(_Model):
    """Three-axis rate gyro on the base (B axes), sampled at ``rate_hz``:

    ``w_m = w_B + b + n``, ``n ~ N(0, N^2 / dt)`` (angle random walk ``N``, rad/sqrt(s)), with the
    bias ``b = b_0 + b_rw + b_gm``:

    * ``b_0 ~ N(0, sigma_0^2 I)``, drawn once (turn-on bias, ``initial_bias_deg_h``);
    * ``b_rw``: rate random walk ``K`` (rad/s/sqrt(s)), ``b_rw(t + dt) = b_rw(t) + N(0, K^2 dt)``;
    * ``b_gm``: bias instability ``B`` (rad/s) as a first-order Gauss-Markov process of
      correlation time ``tau``: ``b_gm(t + dt) = e^(-dt/tau) b_gm(t) + sqrt(1 - e^(-2 dt/tau)) B w``,
      stationary from the start.

    Datasheet units at this edge: ``N`` in deg/sqrt(h), ``K`` in deg/h/sqrt(h), ``B`` and
    ``sigma_0`` in deg/h.
    """

    rate_hz: Rate = 100.0
    latency_s: Latency = 0.0
    angle_random_walk_deg_rt_h: Sigma = 0.07
    rate_random_walk_deg_h_rt_h: Sigma = 0.0
    bias_instability_deg_h: Sigma = 1.0
    bias_correlation_time_s: Annotated[float, Field(gt=0)] = 300.0
    initial_bias_deg_h: Sigma = 3.0

    @property
    def arw(self) -> float:
        """Angle random walk ``N``, rad/sqrt(s)."""
        return self.angle_random_walk_deg_rt_h * DEG_PER_ROOT_HOUR

    @property
    def rrw(self) -> float:
        """Rate random walk ``K``, rad/s/sqrt(s) (deg/h/sqrt(h) = DEG_PER_HOUR / 60 rad/s/sqrt(s))."""
        return self.rate_random_walk_deg_h_rt_h * DEG_PER_HOUR / 60.0

    def bias_drift_density(self) -> float:
        """Spectral density (rad^2/s^3) of a random walk that a filter can use for the whole bias
        drift: ``K^2 + 2 B^2 / tau`` (a Gauss-Markov process of variance ``B^2`` and correlation
        time ``tau`` grows by ``2 B^2 dt / tau`` per short step ``dt``)."""
        B = self.bias_instability_deg_h * DEG_PER_HOUR
        return self.rrw**2 + 2.0 * B**2 / self.bias_correlation_time_s

    def process(self, rng: np.random.Generator, t_start: float = 0.0) -> "GyroProcess":
        return GyroProcess(self, rng, t_start)


class GyroProcess(SensorProcess):
    """The gyro's errors (bias plus noise, independent of the truth) are drawn ahead in blocks of
    :data:`GYRO_BLOCK` samples at the nominal period ``1 / rate_hz`` (the bias walks and the
    noise density use it; the samples are taken at the plant's times, see
    :mod:`~orbitgrasp.sensing.sampling`), so that the compiled mission loop can add them to the
    true rate itself at the gyro's instants (:meth:`errors_ahead`, :meth:`advance`;
    sensing/feed.py); ``rate = w_B + errors[k]`` for sample ``k`` either way."""

    def __init__(self, spec: Gyro, rng, t_start):
        super().__init__(spec.rate_hz, spec.latency_s, rng, t_start=t_start)
        self.spec = spec
        self._b0 = rng.normal(0.0, spec.initial_bias_deg_h * DEG_PER_HOUR, 3)
        self._b_rw = np.zeros(3)
        self._b_gm = rng.normal(0.0, spec.bias_instability_deg_h * DEG_PER_HOUR, 3)
        self._drawn = 0  # samples drawn so far
        self._bias = np.empty((0, 3))  # the true bias of the samples drawn and not yet taken
        self._err = np.empty((0, 3))  # their errors (bias + noise)
        self._cursor = 0  # the next sample's row in _bias / _err

    @property
    def bias(self) -> np.ndarray:
        """The true bias (rad/s, B axes) of the latest sample (before the first: the turn-on bias
        plus the bias instability's initial value)."""
        return self._bias[self._cursor - 1].copy() if self._cursor > 0 else self._b0 + self._b_rw + self._b_gm

    def _draw(self, m: int) -> None:
        """Draw the errors of the next ``m`` samples (the stream continues where it was)."""
        s, dt = self.spec, 1.0 / self.spec.rate_hz
        z = self.rng.standard_normal((m, 3, 3))
        move = np.ones((m, 1))
        if self._drawn == 0:  # the bias moves between samples, not before the first
            move[0] = 0.0
        rw = self._b_rw + np.cumsum(move * s.rrw * math.sqrt(dt) * z[:, 0], axis=0)
        phi = math.exp(-dt / s.bias_correlation_time_s)
        B = s.bias_instability_deg_h * DEG_PER_HOUR
        gm = np.empty((m, 3))
        g = self._b_gm
        for k in range(m):  # the first-order Gauss-Markov recursion
            if move[k, 0]:
                g = phi * g + math.sqrt(1.0 - phi * phi) * B * z[k, 1]
            gm[k] = g
        self._b_rw, self._b_gm = rw[-1].copy(), gm[-1].copy()
        bias = self._b0 + rw + gm
        err = bias + (s.arw / math.sqrt(dt)) * z[:, 2]
        self._bias = np.concatenate([self._bias[self._cursor:], bias])
        self._err = np.concatenate([self._err[self._cursor:], err])
        self._cursor = 0
        self._drawn += m

    def errors_ahead(self, m: int) -> np.ndarray:
        """The errors (rad/s, (m, 3)) of the next ``m`` samples, without taking them."""
        if self._err.shape[0] - self._cursor < m:
            self._draw(max(GYRO_BLOCK, m))
        return self._err[self._cursor : self._cursor + m]

    def _take(self) -> tuple[np.ndarray, np.ndarray]:
        self.errors_ahead(1)
        k = self._cursor
        self._cursor += 1
        return self._err[k], self._bias[k]

    def _measure(self, t, dt, truth):
        w = _as(truth, (3,), "gyro: w_B")
        e, b = self._take()
        return {"rate": w + e, "bias_true": b.copy()}, False

    def advance(self, times) -> None:
        """The samples at ``times`` (s, increasing: the due instants' plant times) were taken by
        the compiled loop (their rate: the truth plus :meth:`errors_ahead`): the process moves
        past them as :meth:`step` would have (this sensor has no latency and no dropouts)."""
        if self.latency_s != 0.0 or self.history is not None:
            raise SensorInputError("gyro: advance() is for a sensor without latency, outside stream()")
        for t in times:
            t = float(t)
            if (self._t_last is not None and t <= self._t_last) or t < self.next_sample_time - 1e-9:
                raise SensorInputError(f"gyro: a sample at t = {t} s is not the next due one")
            self._t_last = self._t_prev_sample = t
            self._take()
            self.n_samples += 1
            self._k = max(self._k + 1, math.floor((t - self.t_start) * self.rate_hz + 1e-9) + 1)


GYRO_BLOCK = 1024  # gyro samples whose errors are drawn at a time


# ---------------------------------------------------------------------------- base navigation


class BaseNavigation(_Model):
    """Base position and velocity in W (e.g. relative GNSS navigation or a rendezvous navigation
    filter): ``p = p_WB + n_p``, ``v = v_WB + n_v``, white."""

    rate_hz: Rate = 1.0
    latency_s: Latency = 0.2
    position_noise_m: Sigma = 0.05
    velocity_noise_m_s: Sigma = 0.001

    def covariance(self) -> np.ndarray:
        """6x6 covariance of ``[n_p; n_v]`` (m^2, m^2/s^2)."""
        return np.diag([self.position_noise_m**2] * 3 + [self.velocity_noise_m_s**2] * 3)

    def process(self, rng: np.random.Generator, t_start: float = 0.0) -> "BaseNavigationProcess":
        return BaseNavigationProcess(self, rng, t_start)


class BaseNavigationProcess(SensorProcess):
    def __init__(self, spec: BaseNavigation, rng, t_start):
        super().__init__(spec.rate_hz, spec.latency_s, rng, t_start=t_start)
        self.spec = spec

    def _measure(self, t, dt, truth):
        p = _as(truth[0], (3,), "base navigation: p_WB")
        v = _as(truth[1], (3,), "base navigation: v_WB")
        s, rng = self.spec, self.rng
        return {"position": p + rng.normal(0.0, s.position_noise_m, 3),
                "velocity": v + rng.normal(0.0, s.velocity_noise_m_s, 3)}, False


# ------------------------------------------------------------------------------ joint encoders


class JointEncoders(_Model):
    """Arm joint encoders: ``q_m = Q round((q + n) / Q)`` with the quantum ``Q = 2 pi / 2^bits``
    and white noise ``n``; the velocity is what a drive computes from them, the backward
    difference ``(q_m(t) - q_m(t - dt)) / dt`` through a first-order low-pass of cut-off ``f_c``
    (``y += alpha (x - y)``, ``alpha = 1 - exp(-2 pi f_c dt)``; ``f_c = 0``: no filter). The first
    sample's velocity is 0 (no previous position). With ``velocity_gear_ratio`` ``N > 1`` the
    velocity is differenced from the motor-side encoder instead (same resolution and noise on the
    motor shaft, so ``Q / N`` and ``sigma / N`` in joint angle; its own noise draws)."""

    rate_hz: Rate = 1000.0
    latency_s: Latency = 0.0
    resolution_bits: Annotated[int, Field(ge=8, le=32)] = 20
    position_noise_deg: Sigma = 0.0003
    velocity_filter_hz: Sigma = 100.0
    velocity_gear_ratio: Annotated[float, Field(ge=1, le=10_000)] = 1.0

    @property
    def quantum(self) -> float:
        """One count, rad."""
        return 2.0 * math.pi / 2**self.resolution_bits

    def process(self, rng: np.random.Generator, t_start: float = 0.0) -> "JointEncoderProcess":
        return JointEncoderProcess(self, rng, t_start)


class JointEncoderProcess(SensorProcess):
    def __init__(self, spec: JointEncoders, rng, t_start):
        super().__init__(spec.rate_hz, spec.latency_s, rng, t_start=t_start)
        self.spec = spec
        self._q_prev: np.ndarray | None = None
        self._v = None

    def _measure(self, t, dt, truth):
        s = self.spec
        q = np.asarray(truth, dtype=float)
        if q.ndim != 1 or (self._q_prev is not None and q.shape != self._q_prev.shape):
            raise SensorInputError(f"joint encoders: expected a fixed-size 1-D array of joint angles, got shape {q.shape}")
        Q = s.quantum
        q_m = Q * np.round((q + self.rng.normal(0.0, math.radians(s.position_noise_deg), q.shape)) / Q)
        if s.velocity_gear_ratio != 1.0:  # the velocity from the motor-side encoder
            Nr = s.velocity_gear_ratio
            q_v = Q / Nr * np.round((q + self.rng.normal(0.0, math.radians(s.position_noise_deg) / Nr, q.shape)) / (Q / Nr))
        else:
            q_v = q_m
        if self._q_prev is None:
            self._v = np.zeros_like(q_m)
        else:
            x = (q_v - self._q_prev) / dt
            alpha = 1.0 - math.exp(-2.0 * math.pi * s.velocity_filter_hz * dt) if s.velocity_filter_hz > 0 else 1.0
            self._v = self._v + alpha * (x - self._v)
        self._q_prev = q_v
        return {"position": q_m, "velocity": self._v.copy()}, False


# --------------------------------------------------------------------------- wheel tachometers


class WheelTachometers(_Model):
    """Reaction-wheel speed (relative to the base): ``qdot_m = qdot_r + n``, white."""

    rate_hz: Rate = 100.0
    latency_s: Latency = 0.0
    velocity_noise_rad_s: Sigma = 0.01

    def process(self, rng: np.random.Generator, t_start: float = 0.0) -> "WheelTachometerProcess":
        return WheelTachometerProcess(self, rng, t_start)


class WheelTachometerProcess(SensorProcess):
    def __init__(self, spec: WheelTachometers, rng, t_start):
        super().__init__(spec.rate_hz, spec.latency_s, rng, t_start=t_start)
        self.spec = spec

    def _measure(self, t, dt, truth):
        w = np.asarray(truth, dtype=float)
        if w.ndim != 1:
            raise SensorInputError(f"wheel tachometers: expected a 1-D array of wheel rates, got shape {w.shape}")
        return {"velocity": w + self.rng.normal(0.0, self.spec.velocity_noise_rad_s, w.shape)}, False


# ------------------------------------------------------------------------------- wrist F/T


class WristForceTorque(_Model):
    """Six-axis force-torque sensor at the wrist (E axes): ``F_m = F + b + n`` with white noise
    ``n`` and a constant offset ``b ~ N(0, diag(sigma_bf^2 I, sigma_bt^2 I))`` drawn once per run
    (what remains after taring: temperature drift, hysteresis)."""

    rate_hz: Rate = 1000.0
    latency_s: Latency = 0.0
    force_noise_N: Sigma = 0.06
    torque_noise_Nm: Sigma = 0.002
    force_bias_N: Sigma = 0.5
    torque_bias_Nm: Sigma = 0.02

    def process(self, rng: np.random.Generator, t_start: float = 0.0) -> "WristForceTorqueProcess":
        return WristForceTorqueProcess(self, rng, t_start)


class WristForceTorqueProcess(SensorProcess):
    def __init__(self, spec: WristForceTorque, rng, t_start):
        super().__init__(spec.rate_hz, spec.latency_s, rng, t_start=t_start)
        self.spec = spec
        s = spec
        self.bias = np.concatenate([rng.normal(0.0, s.force_bias_N, 3), rng.normal(0.0, s.torque_bias_Nm, 3)])
        self._sigma = np.array([s.force_noise_N] * 3 + [s.torque_noise_Nm] * 3)

    def _measure(self, t, dt, truth):
        F = _as(truth, (6,), "wrist F/T: [f; tau]")
        return {"wrench": F + self.bias + self._sigma * self.rng.normal(size=6)}, False


# ------------------------------------------------------------------------------- the whole suite


class FlightSensors(_Model):
    """The servicer's flight-like sensor suite (every model with its documented defaults)."""

    client_pose: ClientPoseSensor = ClientPoseSensor()
    star_tracker: StarTracker = StarTracker()
    gyro: Gyro = Gyro()
    base_navigation: BaseNavigation = BaseNavigation()
    joint_encoders: JointEncoders = JointEncoders()
    wheel_tachometers: WheelTachometers = WheelTachometers()
    wrist_ft: WristForceTorque = WristForceTorque()
    seed: int = 0

    def processes(self, t_start: float = 0.0) -> dict[str, SensorProcess]:
        """One online process per sensor, each with its own generator spawned from ``seed`` (so
        that changing one sensor's rate does not change another's noise)."""
        names = ["client_pose", "star_tracker", "gyro", "base_navigation", "joint_encoders", "wheel_tachometers", "wrist_ft"]
        seeds = np.random.SeedSequence(self.seed).spawn(len(names))
        return {n: getattr(self, n).process(np.random.default_rng(s), t_start) for n, s in zip(names, seeds)}
