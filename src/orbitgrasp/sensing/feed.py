"""The estimator feed: flight-like sensors and their filters between the plant and the controller
(scenario ``[sensors.flight]``).

What the controller gets, per quantity (frames of docs/conventions.md):

* **client pose and twist**: the estimate of :class:`~orbitgrasp.sensing.client_filter.ClientFilter`
  (error-state EKF, torque-free prediction with the *nominal* inertia), fed by the
  :class:`~orbitgrasp.sensing.models.ClientPoseSensor` (relative pose in B, its rate, latency,
  outliers and dropouts), each sample put into W with the base attitude *estimate* at the sample's
  time of validity and fused there (latency compensation); between samples the controller gets
  the filter's prediction at its own time (``estimate(t, covariance=False)``).
* **base attitude and angular velocity**: the estimate of
  :class:`~orbitgrasp.sensing.attitude_filter.AttitudeFilter` (star tracker plus gyro, bias
  estimated): ``R_WB^ = exp(S(e)) R_WB`` with the filter's error ``e`` (W axes), ``w^ = w_m - b^``.
* **joints, wheels, wrist F/T**: the encoder, tachometer and F/T models at the control rate as
  white noise on the sensing model's slots (:mod:`~orbitgrasp.sensing.noise`): joint angle
  ``sigma_q = sqrt(sigma_n^2 + Q^2 / 12)`` (noise and quantization ``Q``), joint rate the
  standard deviation of the drive's filtered backward difference (:func:`encoder_rate_sigma`),
  the F/T's constant offset drawn once plus its white noise.
* **base position and linear velocity**: not estimated here (the truth plus the white-noise
  fields of ``[sensors]``): the relative grasp needs only the base's attitude and rate, the base
  and client positions share the base's origin (a common offset cancels).

**Sample instants.** Everything the filters need happens at the sensors' sample and arrival
instants (:meth:`FlightSensorModel.next_event`); the mission loop calls :meth:`FlightSensorModel.sync`
there with the plant's truth. Between two such instants the errors of the base estimate are
held (zero-order hold of the *error*: over a gyro period of 10 ms the held error differs from the
filter's own propagation by the gyro noise times 10 ms, about 2e-6 rad), and written into the
sensing model's rows of "normals" with a unit sigma, so the compiled loop (csrc/loop.hpp) applies
them step by step exactly as the Python loop does (one stream, whichever loop takes a step).
Within a compiled block the gyro's instants are the compiled loop's (:meth:`loop_block`,
:meth:`loop_done`): it adds the gyro's errors, drawn ahead by
:class:`~orbitgrasp.sensing.models.GyroProcess`, to the true base rate, moves the attitude
filter's mean with the function the Python path calls too (:func:`attitude_mean_at_gyro`) and
holds the new errors; its blocks end only before the star tracker's and the pose sensor's
instants, where Python fuses what arrived (the loop's gyro samples included). The client
estimate is read by the controller in the approach's hand-over (the capture window: the compiled
loop gets the filter's prediction for each step of a block, :meth:`loop_block`) and in the steps
the Python loop takes (the first step, the grasp): the plain approach steps follow the approach
trajectory planned at the first step and the post-grasp steps the servicer's own state
(mission.py, fastloop.py).

**Before the mission** the servicer has been tracking the client for ``tracking_s``: the filter
starts at ``-tracking_s`` from the truth plus a draw from its initial covariance (a wrong initial
guess) and fuses the pose sensor's samples of the client's free motion (the plant's torque-free
motion run backwards from the initial state with the plant's inertia); the attitude filter
likewise, the base at rest. The grasp ends the client's tracking (the estimate is frozen).
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
import pinocchio as pin
from pydantic import Field

from ..control import compiled
from ..errors import ScenarioError
from ..schema import Strict
from ..spatial import rotation_from_quat_xyzw, quat_xyzw_from_rotation
from .attitude_filter import AttitudeFilter, AttitudeFilterSettings, AttitudeMeasurement, GyroSample
from .client_filter import ClientFilter, ClientFilterSettings, PoseMeasurement
from .models import ClientPoseSensor, Gyro, JointEncoders, StarTracker, WheelTachometers, WristForceTorque
from .noise import SensorModel

_EPS = 1e-9  # s: tolerance of the event instants against the plant clock


def attitude_mean_at_gyro_reference(t0: float, R, b, w_old, t_w, t: float, w_m) -> np.ndarray:
    """The attitude filter's mean ``R_WB^`` at a gyro sample ``w_m`` taken at ``t`` (s), from the
    mean ``R`` at ``t0`` with the held sample ``w_old`` (taken at ``t_w``; None or NaN: none) and
    the bias estimate ``b``: the held sample's prediction ``R exp((w_old - b)(t - t0))``
    (:meth:`AttitudeFilter._propagate`, the state only), then the trapezoid's correction
    ``R <- R exp((w_m - w_old)(t - t_w) / 2)`` (:meth:`AttitudeFilter._apply`). The numpy
    reference of the compiled ``Loop.attitude_mean_at_gyro`` (the one the feed calls when the
    core is built; ``tests/test_sensing.py`` checks them against each other)."""
    if t > t0:
        R = R @ pin.exp3((np.asarray(w_old) - b) * (t - t0))
    if t_w is not None and not math.isnan(t_w) and t > t_w:
        R = R @ pin.exp3(0.5 * (t - t_w) * (np.asarray(w_m) - w_old))
    return R


def attitude_mean_at_gyro(t0: float, R, b, w_old, t_w, t: float, w_m) -> np.ndarray:
    """:func:`attitude_mean_at_gyro_reference` through the compiled core when it is built (one
    implementation for both mission loops)."""
    core = compiled._core
    if core is not None and getattr(core, "HAS_FLIGHT", False):
        return core.Loop.attitude_mean_at_gyro(float(t0), R, b, w_old, math.nan if t_w is None else float(t_w), float(t), w_m)
    return attitude_mean_at_gyro_reference(t0, R, b, w_old, t_w, t, w_m)


class FlightSensingSpec(Strict):
    """``[sensors.flight]``: the flight-like sensor suite and its estimators (defaults in
    docs/assumptions.md, "Flight-like sensing")."""

    client_pose: ClientPoseSensor = ClientPoseSensor()
    star_tracker: StarTracker = StarTracker()
    # a space-grade fibre-optic gyro (ARW 0.01 deg/sqrt(h); models.py's 0.07 is a tactical-grade unit's)
    gyro: Gyro = Gyro(angle_random_walk_deg_rt_h=0.01)
    # the joint rate from the motor-side encoder through a 100:1 harmonic drive
    joint_encoders: JointEncoders = JointEncoders(velocity_gear_ratio=100.0)
    # the wheel drives read their speed at the control rate (the model's 100 Hz default is a
    # stand-alone tachometer's)
    wheel_tachometers: WheelTachometers = WheelTachometers(rate_hz=1000.0)
    wrist_ft: WristForceTorque = WristForceTorque()
    # RK4 steps of 50 ms: at the SIM's 0.05 rad/s spin |w| h = 0.0025 (the step error ~ (|w| h)^5)
    client_filter: ClientFilterSettings = ClientFilterSettings(max_step_s=0.05)
    # the log's estimate columns every row; their 3-sigma columns every this many rows (NaN between:
    # the covariance's propagation costs more than the mean's)
    covariance_log_every: Annotated[int, Field(ge=1, le=1000)] = 10
    attitude_filter: AttitudeFilterSettings = AttitudeFilterSettings()
    # how long the client was tracked before the mission starts (s)
    tracking_s: Annotated[float, Field(ge=0, le=600)] = 10.0
    seed: int = 0


def encoder_rate_sigma(enc: JointEncoders, dt: float) -> float:
    """1-sigma error (rad/s) of the encoder's rate at rest: with white angle errors ``n_k`` of
    sigma ``s`` (noise and quantization, ``sqrt(s_n^2 + Q^2 / 12)``) the drive's
    ``y_k = beta y_(k-1) + alpha (n_k - n_(k-1)) / dt`` (``beta = 1 - alpha``) is
    ``(alpha / dt) (n_k - alpha sum_(j>=1) beta^(j-1) n_(k-j))``, of variance
    ``(alpha s / dt)^2 (1 + alpha^2 / (1 - beta^2)) = (alpha s / dt)^2 2 / (2 - alpha)``; from a
    motor-side encoder ``s`` is divided by the gear ratio."""
    sigma = math.hypot(math.radians(enc.position_noise_deg), enc.quantum / math.sqrt(12.0)) / enc.velocity_gear_ratio
    alpha = 1.0 - math.exp(-2.0 * math.pi * enc.velocity_filter_hz * dt) if enc.velocity_filter_hz > 0 else 1.0
    return alpha * sigma / dt * math.sqrt(2.0 / (2.0 - alpha))


class FlightSensorModel(SensorModel):
    """The sensing model of ``[sensors.flight]`` (module docstring).

    ``spec``: the scenario's :class:`~orbitgrasp.scenario.SensorSpec` (its ``flight`` set);
    ``client_inertia``: the controller's nominal client inertia (3x3, kg m^2, C axes);
    ``true_client_inertia``: the plant's (only to run the client's motion before t = 0);
    ``control_period``: s; ``client_com``, ``true_client_com``: the nominal and the plant's CoM
    offset from the client frame (client axes, m; default 0): the client filter's guess of its
    CoM offset (``ClientFilterSettings.com_offset_sigma_m``) and the motion before t = 0.
    """

    def __init__(self, spec, n: int, r: int, client_inertia, true_client_inertia, control_period: float,
                 spec_source: str = "<scenario>", client_com=None, true_client_com=None):
        f = spec.flight
        self.flight, self.user_spec, self.dt = f, spec, float(control_period)
        for name, s in (("joint_encoders", f.joint_encoders), ("wheel_tachometers", f.wheel_tachometers),
                        ("wrist_ft", f.wrist_ft)):
            if abs(s.rate_hz * self.dt - 1.0) > 1e-9 or s.latency_s != 0.0:
                raise ScenarioError(spec_source, f"sensors.flight.{name}",
                                    f"sampled at the control rate ({1.0 / self.dt:g} Hz) without latency in this model; "
                                    f"got rate_hz = {s.rate_hz:g}, latency_s = {s.latency_s:g}")
        # the slots of the base attitude and rate carry the filter's error (unit sigma): the flag
        # that makes both loops apply an attitude slot is the spec's field (noise.py, loop.hpp)
        super().__init__(spec.model_copy(update={"base_attitude_noise_deg": 1.0, "base_rate_noise_deg_s": 1.0}), n, r)
        seeds = np.random.SeedSequence(f.seed).spawn(5)
        rng = [np.random.default_rng(s) for s in seeds]
        self.rng = rng[0]  # the control-rate rows
        T = f.tracking_s
        self.camera = f.client_pose.process(rng[1], t_start=-T)
        self.star = f.star_tracker.process(rng[2], t_start=-T)
        self.gyro = f.gyro.process(rng[3], t_start=-T)
        self._init_rng = rng[4]
        self._I_nominal = np.asarray(client_inertia, float)
        self._I_true = np.asarray(true_client_inertia, float)
        self._c_nominal = np.zeros(3) if client_com is None else np.asarray(client_com, float)
        self._c_true = np.zeros(3) if true_client_com is None else np.asarray(true_client_com, float)
        self.camera_covariance = f.client_pose.covariance()
        self.star_covariance = f.star_tracker.covariance()
        self.client: ClientFilter | None = None
        self.attitude: AttitudeFilter | None = None
        self._base_at: dict[float, tuple] = {}  # camera sample time -> (R_WB^, P_theta, p_WB)
        self.next_event = -math.inf
        # with the compiled loop (fastloop.py) the gyro's instants within its blocks are the loop's
        # (loop_block, loop_done): its blocks end only before the other sensors' instants
        self.loop_takes_gyro = False
        self.next_sync = -math.inf  # the next instant of a sensor other than the gyro
        self.tracking = True  # the client is tracked (until the grasp)
        self.counts = {"accepted": 0, "rejected": 0, "reinitialized": 0, "stale": 0}
        self.star_counts = {"accepted": 0, "rejected": 0}
        self.capture_errors: tuple[float, float] | None = None  # (m, deg) at the capture instant
        self._rows = 0  # log rows recorded

    # -- the control-rate rows --------------------------------------------------------------
    def _layout(self, n: int, r: int) -> None:
        super()._layout(n, r)
        s, f, ns = self.user_spec, self.flight, self.noise_slices
        white, const = np.zeros(self.K), np.zeros(self.K)
        enc, tach, ft = f.joint_encoders, f.wheel_tachometers, f.wrist_ft
        white[ns["base_position_noise_m"]] = s.base_position_noise_m
        white[ns["base_velocity_noise_m_s"]] = s.base_velocity_noise_m_s
        white[ns["joint_position_noise_deg"]] = math.hypot(math.radians(s.joint_position_noise_deg),
                                                            math.radians(enc.position_noise_deg), enc.quantum / math.sqrt(12.0))
        white[ns["joint_velocity_noise_deg_s"]] = math.hypot(math.radians(s.joint_velocity_noise_deg_s),
                                                              encoder_rate_sigma(enc, self.dt))
        white[ns["wheel_velocity_noise_rad_s"]] = math.hypot(s.wheel_velocity_noise_rad_s, tach.velocity_noise_rad_s)
        white[ns["force_noise_N"]] = math.hypot(s.force_noise_N, ft.force_noise_N)
        white[ns["torque_noise_Nm"]] = math.hypot(s.torque_noise_Nm, ft.torque_noise_Nm)
        bias_rng = np.random.default_rng(np.random.SeedSequence(f.seed).spawn(6)[5])
        const[ns["force_noise_N"]] = bias_rng.normal(0.0, ft.force_bias_N, 3)
        const[ns["torque_noise_Nm"]] = bias_rng.normal(0.0, ft.torque_bias_Nm, 3)
        self.white, self.const = white, const
        self.held = np.zeros(self.K)  # the base estimate's errors (attitude, rate)
        self._held_slots = np.r_[ns["base_attitude_noise_deg"], ns["base_rate_noise_deg_s"]]
        self.sigma = np.ones(self.K)
        self.block = np.empty((0, self.K))

    def reserve(self, rows: int) -> None:
        c = int(self.state[1])
        left = self.block.shape[0] - c
        if left >= rows:
            return
        fresh = self.rng.standard_normal((max(4096, rows - left), self.K)) * self.white + self.const
        fresh[:, self._held_slots] = self.held[self._held_slots]
        self.block = np.ascontiguousarray(np.concatenate([self.block[c:], fresh]))
        self.state[1] = 0

    def apply(self, m):
        out = super().apply(m)
        if self.client is not None:
            out.client_position, out.client_quaternion, out.client_twist = self._client_seen(m.t)
        return out

    def _client_seen(self, t: float):
        """What the controller sees of the client at ``t``: the client filter's prediction
        (position, quaternion, twist)."""
        e = self.client.estimate(max(t, self.client.t), covariance=False)
        return e.position, e.quaternion, e.twist

    # -- the compiled loop's blocks (fastloop.CompiledLoop.run) --------------------------------
    def loop_block(self, loop, times: np.ndarray, client: bool) -> None:
        """Hand the compiled loop what it needs for a block of steps at ``times`` (s): the gyro's
        instants among them with their errors (the loop adds the true rate and does
        :meth:`_gyro_instant` itself), the attitude filter's mean and the held errors; with
        ``client`` (the capture window: the hand-over reads the client) the client estimate of
        each step (the block ends before the pose sensor's next instant, so it is the filter's
        prediction, as :meth:`apply` gives it)."""
        g = self.gyro
        steps = []
        if self.loop_takes_gyro:
            k, rate, t0 = g._k, g.rate_hz, g.t_start
            i = int(np.searchsorted(times, t0 + k / rate - _EPS))
            while i < len(times):
                steps.append(i)
                k = max(k + 1, math.floor((times[i] - t0) * rate + _EPS) + 1)
                i = int(np.searchsorted(times, t0 + k / rate - _EPS))
        errors = np.ascontiguousarray(g.errors_ahead(len(steps))) if steps else np.zeros((0, 3))
        rows = np.zeros((0, 13))
        if client and self.client is not None:
            rows = np.array([np.concatenate(self._client_seen(t)) for t in times])
        t_m, R, b, w_m, t_w = self._mean
        self._loop_slots = [int(i) for i in self._held_slots]
        loop.set_flight(steps, errors, float(t_m), R, b, w_m, math.nan if t_w is None else float(t_w),
                        self._loop_slots, self.held[self._held_slots], rows)

    def loop_done(self, loop) -> None:
        """Take over what the compiled loop did at the gyro's instants (its samples for the
        attitude filter, the mean, the held errors) after a block."""
        times, rates, t_m, R, w_m, t_w, held = loop.flight_taken()
        if len(times) == 0:
            return
        self.gyro.advance(times)
        self._pending_gyro.extend(GyroSample(float(t), w.copy()) for t, w in zip(times, rates))
        self._mean = (float(t_m), np.array(R), self._mean[2], np.array(w_m), None if math.isnan(t_w) else float(t_w))
        self.held[self._held_slots] = held
        self._hold()
        self._schedule(float(times[-1]))

    # -- the sensor instants ----------------------------------------------------------------
    def steps_to_next_event(self, t: float) -> int:
        """Control steps from ``t`` until the next sensor instant (>= 1); with the compiled loop
        taking the gyro's instants, until the next instant of another sensor."""
        nxt = self.next_sync if self.loop_takes_gyro else self.next_event
        return max(1, math.ceil((nxt - t) / self.dt - 1e-6))

    def _hold(self) -> None:
        """The held errors into the rows of normals the steps up to the gyro's next instant (and
        two more) take (:meth:`apply` reads them there; the compiled loop writes its own into each
        row it takes; :meth:`reserve` gives fresh rows the held errors)."""
        if self.n is not None:
            c = int(self.state[1])
            rows = math.ceil(1.0 / (self.gyro.rate_hz * self.dt) - 1e-9) + 2
            self.block[c : c + rows, self._held_slots] = self.held[self._held_slots]

    def start(self, m) -> None:
        """Track the client and the base for ``tracking_s`` before the mission (module
        docstring); ``m``: the plant's true measurement at the start."""
        f, T, rng = self.flight, self.flight.tracking_s, self._init_rng
        t0 = -T
        R_WB = rotation_from_quat_xyzw(m.base_quaternion)
        # the client's free motion before t = 0: the reversed motion (w -> -w, v -> -v) run forward
        back = ClientFilter(self._I_true, 0.0, m.client_position, m.client_quaternion, -np.asarray(m.client_twist, float),
                            settings=f.client_filter.model_copy(update={"com_offset_sigma_m": 0.0}), com_offset=self._c_true)
        cam_times = [t0 + k / f.client_pose.rate_hz for k in range(int(math.floor(T * f.client_pose.rate_hz + 1e-9)) + 1)]
        truth = {}
        for t in sorted(cam_times, reverse=True):
            e = back.estimate(-t, covariance=False) if t < 0 else back.estimate(0.0, covariance=False)
            truth[round(t, 6)] = (e.position, e.rotation, -e.twist)
        p_s, R_s, tw_s = truth[round(t0, 6)] if truth else (m.client_position, rotation_from_quat_xyzw(m.client_quaternion),
                                                             np.asarray(m.client_twist, float))
        P0 = f.client_filter.initial_covariance()
        d = np.linalg.cholesky(P0) @ rng.standard_normal(12)
        R0 = R_s @ pin.exp3(-d[3:6])
        self.client = ClientFilter(self._I_nominal, t0, p_s - d[0:3], quat_xyzw_from_rotation(R0),
                                   np.concatenate([R0.T @ (R_s @ tw_s[:3] - d[6:9]), tw_s[3:] - d[9:12]]),
                                   settings=f.client_filter, com_offset=self._c_nominal)
        Pa = f.attitude_filter.initial_covariance()
        da = np.linalg.cholesky(Pa) @ rng.standard_normal(6)
        self.attitude = AttitudeFilter(f.gyro, f.star_tracker, t0, quat_xyzw_from_rotation(R_WB @ pin.exp3(-da[0:3])),
                                       settings=f.attitude_filter)  # bias guess 0 (its sigma covers the turn-on bias)
        self.next_event = t0
        self._pending_gyro: list[GyroSample] = []
        self._flush()
        zero = np.zeros(3)
        client = (p_s, R_s)
        while self.next_event < -_EPS:
            t = self.next_event
            if round(t, 6) in truth:  # (between samples the pose sensor takes none: any truth will do)
                p, R, _ = truth[round(t, 6)]
                client = (p, R)
            self._events(t, R_WB, m.base_position, zero, client)

    def sync(self, m) -> None:
        """The sensor instant at ``m.t``: every sensor sampled on the truth ``m`` (the plant's
        measurement), what arrives fused, the held base errors renewed."""
        R_WB = rotation_from_quat_xyzw(m.base_quaternion)
        if m.grasped:
            self.tracking = False
        client = (m.client_position, rotation_from_quat_xyzw(m.client_quaternion)) if self.tracking else None
        self._events(m.t, R_WB, m.base_position, np.asarray(m.base_twist[3:], float), client)
        R, w = self._base_mean(m.t)
        ns = self.noise_slices
        self.held[ns["base_attitude_noise_deg"]] = pin.log3(R @ R_WB.T)
        self.held[ns["base_rate_noise_deg_s"]] = w - m.base_twist[3:]
        self._hold()

    def _flush(self) -> None:
        """Hand the gyro samples taken since the last flush to the attitude filter (it needs them
        only when it fuses a star tracker sample or is asked for its covariance; in between the
        attitude is the filter's own mean propagation, :meth:`_base_mean`)."""
        for g in self._pending_gyro:
            self.attitude.gyro(g)
        self._pending_gyro.clear()
        x = self.attitude.x
        self._mean = (self.attitude.t, x.R, x.b, x.w_m, x.t_w)

    def _base_mean(self, t: float):
        """The attitude filter's mean at ``t`` (its prediction ``R exp((w_m - b^) h)`` from the held
        gyro sample): ``(R_WB^, w^)``."""
        t0, R, b, w_m, _ = self._mean
        w = w_m - b
        return (R @ pin.exp3(w * (t - t0)) if t > t0 else R), w

    def _gyro_instant(self, g: GyroSample) -> None:
        """A gyro sample: kept for the attitude filter (fused at the next :meth:`_flush`), and the
        filter's mean moved to it (:func:`attitude_mean_at_gyro`: its own steps)."""
        self._pending_gyro.append(g)
        t0, R, b, w_old, t_w = self._mean
        self._mean = (g.t, attitude_mean_at_gyro(t0, R, b, w_old, t_w, g.t, g.rate), b, g.rate, g.t)

    def _events(self, t, R_WB, p_WB, w_B, client) -> None:
        for s in self.gyro.step(t, w_B):
            self._gyro_instant(GyroSample(s.t, s.values["rate"]))
        for s in self.star.step(t, R_WB):
            self._flush()
            res = self.attitude.update(AttitudeMeasurement(s.t, rotation_from_quat_xyzw(s.values["quaternion"]),
                                                           self.star_covariance))
            if res.status in self.star_counts:
                self.star_counts[res.status] += 1
            self._flush()  # (the mean after the update)
        if client is not None:
            if self.camera.next_sample_time <= t + _EPS:
                self._flush()
                a = self.attitude.estimate(t, covariance=True)
                self._base_at[t] = (a.rotation, a.covariance[0:3, 0:3], np.asarray(p_WB, float).copy())
            p_WC, R_WC = client
            for s in self.camera.step(t, (R_WB.T @ (np.asarray(p_WC) - p_WB), R_WB.T @ R_WC)):
                R_B, P_th, p_B = self._base_at.pop(s.t)
                cov_b = np.zeros((6, 6))
                cov_b[0:3, 0:3] = 1e-14 * np.eye(3)  # the base position is the truth (module docstring)
                cov_b[3:6, 3:6] = P_th
                meas = PoseMeasurement.from_relative(s.t, s.values["position"], s.values["quaternion"], self.camera_covariance,
                                                     R_B, p_B, cov_b)
                res = self.client.update(meas)
                self.counts[res.status] = self.counts.get(res.status, 0) + 1
            for k in [k for k in self._base_at if k < t - self.camera.latency_s - 1.0]:
                del self._base_at[k]  # (samples lost to dropouts)
        self._schedule(t)

    def _schedule(self, t: float) -> None:
        """The next sensor instants after ``t`` (``next_event``: any sensor's; ``next_sync``: any
        but the gyro's)."""
        other = [self.star.next_event_time]
        if self.tracking:
            other.append(self.camera.next_event_time)
        self.next_sync = max(min(other), t + self.dt)
        self.next_event = max(min(self.gyro.next_event_time, self.next_sync), t + self.dt)

    # -- logs and metrics -------------------------------------------------------------------
    def errors(self, m, covariance: bool = True) -> dict:
        """Estimate, error and 3-sigma bounds of the client and base estimates at ``m.t``
        against the truth ``m`` (the log's columns; ``covariance=False``: the bounds NaN)."""
        c = self.client.estimate(max(m.t, self.client.t), covariance=covariance)
        R_true = rotation_from_quat_xyzw(m.client_quaternion)
        err = c.error(m.client_position, R_true, R_true @ m.client_twist[:3], m.client_twist[3:])
        sig3 = 3.0 * np.sqrt(np.diag(c.covariance)) if covariance else np.full(12, np.nan)
        if covariance:
            self._flush()
            a = self.attitude.estimate(max(m.t, self.attitude.t), covariance=True)
            R_B, b, sig_b = a.rotation, a.bias, 3.0 * np.sqrt(np.diag(a.covariance)[0:3])
        else:
            R_B, _ = self._base_mean(m.t)
            b, sig_b = self._mean[2], np.full(3, np.nan)
        da = pin.log3(R_B.T @ rotation_from_quat_xyzw(m.base_quaternion))
        return {
            "client_estimate_position": c.position, "client_estimate_quaternion": c.quaternion,
            "client_estimate_twist": c.twist, "client_estimate_error": err, "client_estimate_3sigma": sig3,
            "client_estimate_position_error_m": float(np.linalg.norm(err[0:3])),
            "client_estimate_attitude_error_deg": math.degrees(float(np.linalg.norm(err[3:6]))),
            "base_estimate_attitude_error": da, "base_estimate_attitude_3sigma": sig_b, "base_estimate_gyro_bias": b,
        }

    def record(self, rec, m) -> None:
        """The estimate columns of one log row (docs/log.md) against the truth ``m``; after the
        grasp none (NaN: the client is no longer tracked)."""
        if not self.tracking or m.grasped:
            return
        self._rows += 1
        for k, v in self.errors(m, covariance=(self._rows - 1) % self.flight.covariance_log_every == 0).items():
            rec.put(k, v)

    def mark_capture(self, m) -> None:
        """The client estimate's errors at the capture instant (truth ``m``, before the grasp)."""
        e = self.errors(m)
        self.capture_errors = (e["client_estimate_position_error_m"], e["client_estimate_attitude_error_deg"])

    def metrics(self, log: dict, capture_time: float | None) -> dict:
        """``client_estimate_*`` at capture (None without one) and their maxima over the approach
        (the log rows before the capture, or all rows without one); the fraction of the logged
        client error components inside their 3-sigma bounds while tracking; the filters' counts."""
        t = np.asarray(log.get("t", []), float)
        ep = np.asarray(log.get("client_estimate_position_error_m", np.full(len(t), np.nan)), float)
        ea = np.asarray(log.get("client_estimate_attitude_error_deg", np.full(len(t), np.nan)), float)
        sel = t <= capture_time if capture_time is not None else np.ones(len(t), bool)
        if "client_estimate_error" in log and sel.any():
            e, b = log["client_estimate_error"][sel], log["client_estimate_3sigma"][sel]
            has = np.isfinite(b).all(axis=1)
            frac = float(np.mean(np.abs(e[has]) <= b[has])) if has.any() else None
        else:
            frac = None
        cap = self.capture_errors if capture_time is not None else None
        mp = [float(np.nanmax(ep[sel]))] if sel.any() else []
        ma = [float(np.nanmax(ea[sel]))] if sel.any() else []
        if cap is not None:
            mp.append(cap[0])
            ma.append(cap[1])
        return {
            "client_estimate_position_error_m": None if cap is None else cap[0],
            "client_estimate_attitude_error_deg": None if cap is None else cap[1],
            "client_estimate_position_error_max_m": max(mp) if mp else None,
            "client_estimate_attitude_error_max_deg": max(ma) if ma else None,
            "client_estimate_within_3sigma_fraction": frac,
            "client_pose_updates": dict(self.counts),
            "star_tracker_updates": dict(self.star_counts),
        }
