"""Flight-like sensing: sensor models (rate, latency, dropouts, noise) and the estimators (the
client's error-state EKF with latency compensation and an outlier gate, the base MEKF)."""

from __future__ import annotations

import math

import numpy as np
import pydantic
import pytest

from orbitgrasp.errors import EstimatorError, SensorInputError
from orbitgrasp.reference import ClientMotionPredictor
from orbitgrasp.sensing import (
    AttitudeFilter,
    BaseNavigation,
    AttitudeMeasurement,
    ClientFilter,
    ClientFilterSettings,
    ClientPoseSensor,
    FlightSensors,
    Gyro,
    GyroSample,
    JointEncoders,
    PoseMeasurement,
    StarTracker,
    WheelTachometers,
    WristForceTorque,
    consistency,
)
from orbitgrasp.sensing.models import DEG_PER_HOUR
from orbitgrasp.spatial import exp_so3, quat_xyzw_from_rotation, rotation_from_quat_xyzw

# An asymmetric client in a non-principal-axis tumble (its angular velocity nutates in body axes).
INERTIA = np.diag([300.0, 360.0, 200.0])
W0 = np.radians([4.0, 1.5, 6.0])
R_WB = exp_so3([0.1, 0.2, -0.3])  # the base, fixed here: the client pose sensor sits on it
P_WB = np.array([2.0, 0.0, 1.0])


def tumbling_client(duration, w0=W0, v_client=(0.01, -0.005, 0.002)):
    """Truth ``t -> (p, R, v, w)`` (W, W, client axes) from the project's own torque-free
    predictor (DOP853, rtol 1e-12): an integrator independent of the filter's RKMK4."""
    q0 = quat_xyzw_from_rotation(exp_so3([0.3, -0.2, 0.5]))
    pred = ClientMotionPredictor(INERTIA, np.eye(3), np.zeros(3), 0.0, np.array([1.0, -0.5, 2.0]), q0,
                                 np.r_[v_client, w0], duration + 1.0)

    def truth(t):
        m = pred.client(t)
        return m.p, m.R, m.v[:3], m.R.T @ m.v[3:]

    return truth


def relative(p, R):
    """The client pose in the base frame, what the pose sensor sees."""
    return R_WB.T @ (p - P_WB), R_WB.T @ R


def world_measurement(sample, spec, t=None):
    v = sample.values
    return PoseMeasurement.from_relative(sample.t if t is None else t, v["position"], v["quaternion"], spec.covariance(), R_WB, P_WB)


def wrong_filter(truth, rng, settings=ClientFilterSettings()):
    """A filter whose initial guess is off by a draw from its own initial covariance."""
    p, R, v, w = truth(0.0)
    e = rng.multivariate_normal(np.zeros(12), settings.initial_covariance())
    guess_R = R @ exp_so3(-e[3:6])  # R_true = R_guess exp(e_theta)
    return ClientFilter(INERTIA, 0.0, p - e[0:3], quat_xyzw_from_rotation(guess_R),
                        np.r_[guess_R.T @ (v - e[6:9]), w - e[9:12]], settings=settings), e


def track(f, proc, truth, spec, steps, dt=0.05, covariance=True):
    """Feed the pose sensor's samples of ``truth`` to filter ``f`` every ``dt`` for ``steps``
    steps; returns the times, the estimate errors and (with ``covariance``) the covariances."""
    times, errors, covs = [], [], []
    for k in range(1, steps + 1):
        t = dt * k
        p, R, v, w = truth(t)
        for smp in proc.step(t, relative(p, R)):
            f.update(world_measurement(smp, spec))
        e = f.estimate(t, covariance=covariance)
        times.append(t)
        errors.append(e.error(p, R, v, w))
        if covariance:
            covs.append(e.covariance)
    return np.array(times), np.array(errors), np.array(covs)


def run_client(spec, seed, duration, plant_dt=0.01, ignore_delay=False, truth=None):
    """Fly the pose sensor and the filter over a tumble; returns the filter and, at every plant
    step from 0.1 s on, ``(t, estimate error, covariance)`` and, at each arrival, the arrival time,
    the estimate's, the delayed measurement's attitude errors (rad) and position errors (m)."""
    truth = truth or tumbling_client(duration)
    rng = np.random.default_rng(seed)
    f, e0 = wrong_filter(truth, rng)
    proc = spec.process(rng)
    rows, arrivals = [], []
    for k in range(1, int(round(duration / plant_dt)) + 1):
        t = k * plant_dt
        p, R, v, w = truth(t)
        for s in proc.step(t, relative(p, R)):
            m = world_measurement(s, spec, t if ignore_delay else None)
            f.update(m)
            est = f.estimate(t)
            arrivals.append((t, np.linalg.norm(est.error(p, R, v, w)[3:6]), np.linalg.norm(math_log(m.rotation.T @ R)),
                             np.linalg.norm(p - est.position), np.linalg.norm(p - m.position)))
        if t >= 0.1 - 1e-9:
            est = f.estimate(t)
            rows.append((t, est.error(p, R, v, w), est.covariance))
    return f, e0, rows, np.array(arrivals)


def math_log(R):
    import pinocchio as pin

    return pin.log3(R)


# ------------------------------------------------------------------------------ client filter


def test_client_filter_converges_on_a_tumbling_client_and_is_consistent():
    """Three runs of 20 s, each from a wrong guess drawn from the initial covariance. Consistency:
    each of the 12 error components inside its 3-sigma bound in >= 95 % of the samples of the runs
    (a consistent filter: 99.7 %; the errors are correlated in time, so one run alone can spend a
    few seconds near a bound), every run >= 95 % over all its components, and the mean NEES near
    its 12 degrees of freedom (a too pessimistic covariance would pass the 3-sigma test alone)."""
    spec = ClientPoseSensor()  # the defaults: 10 Hz, 100 ms, 2 mm / 0.2 deg, 1 % outliers, 5 % dropouts
    errors, covs = [], []
    for seed in (0, 1, 2):
        f, e0, rows, _ = run_client(spec, seed, duration=20.0, plant_dt=0.05)
        err, cov = np.array([r[1] for r in rows]), np.array([r[2] for r in rows])
        assert consistency(err, cov)[1].mean() >= 0.95
        # converged from the wrong guess: the last 5 s within 2 mm and 0.2 deg (the goals)
        late = err[np.array([r[0] for r in rows]) >= 15.0]
        assert np.linalg.norm(late[:, 0:3], axis=1).max() < 2e-3
        assert np.degrees(np.linalg.norm(late[:, 3:6], axis=1).max()) < 0.2
        assert np.linalg.norm(late[-1, 3:6]) < 0.05 * np.linalg.norm(e0[3:6])
        assert f.accepted > 150 and f.reinitialized == 0
        errors.append(err)
        covs.append(cov)
    nees, inside = consistency(np.concatenate(errors), np.concatenate(covs))
    assert inside.min() >= 0.95, inside
    assert 8.0 < nees.mean() < 16.0, nees.mean()


def test_client_filter_stays_consistent_with_an_inertia_error_when_its_process_noise_covers_it():
    """The plant's client has inertia errors of +10, -10, +5 % against the filter's nominal one;
    an angular acceleration noise of 1e-3 rad/s^2/sqrt(Hz) (docs/assumptions.md) keeps the filter
    consistent (the default 1e-5, tuned for a known inertia, does not: see the second run)."""
    I_true = INERTIA * np.diag([1.1, 0.9, 1.05])
    q0 = quat_xyzw_from_rotation(exp_so3([0.3, -0.2, 0.5]))
    pred = ClientMotionPredictor(I_true, np.eye(3), np.zeros(3), 0.0, np.array([1.0, -0.5, 2.0]), q0, np.r_[0.01, -0.005, 0.002, W0], 21.0)

    def truth(t):
        m = pred.client(t)
        return m.p, m.R, m.v[:3], m.R.T @ m.v[3:]

    spec = ClientPoseSensor()
    inside = {}
    for q in (1e-3, 1e-5):
        rng = np.random.default_rng(0)
        f, _ = wrong_filter(truth, rng, ClientFilterSettings(angular_acceleration_noise_rad_s2_rt_hz=q))
        _, errors, covs = track(f, spec.process(rng), truth, spec, 400)
        inside[q] = consistency(errors, covs)[1].min()
    assert inside[1e-3] >= 0.95 and inside[1e-5] < 0.8, inside


def test_client_filter_estimates_the_offset_of_the_com_from_the_tracked_frame():
    """The pose sensor sees the client frame, whose CoM is 11 cm away (the uncertainty campaign's
    CoM offsets): the frame swings on a circle about the CoM. With the offset in the state
    (``com_offset_sigma_m``) the filter converges within the 30 s a mission tracks the client
    (the frame within 2 mm / 0.2 deg from 30 s on, the offset to 1 cm at 40 s); taking the frame
    for the CoM (sigma 0) it rejects the samples and resets, as the flight campaign's samples did.
    Not asserted, measured: while the offset converges the filter is overconfident in the
    velocity (the worst component inside its 3-sigma bound in 59 % of the samples over 40 s;
    docs/assumptions.md)."""
    c_true = np.array([0.08, -0.05, 0.06])
    q0 = quat_xyzw_from_rotation(exp_so3([0.3, -0.2, 0.5]))
    pred = ClientMotionPredictor(INERTIA, np.eye(3), np.zeros(3), 0.0, np.array([1.0, -0.5, 2.0]), q0,
                                 np.r_[0.01, -0.005, 0.002, W0], 41.0)

    def truth(t):  # the tracked frame: p_o = p - R c, v_o = v - R (w x c) (W; w in client axes)
        m = pred.client(t)
        w = m.R.T @ m.v[3:]
        return m.p - m.R @ c_true, m.R, m.v[:3] - m.R @ np.cross(w, c_true), w

    spec = ClientPoseSensor()
    out = {}
    for sigma in (0.1, 0.0):
        rng = np.random.default_rng(4)
        f, _ = wrong_filter(truth, rng, ClientFilterSettings(com_offset_sigma_m=sigma))
        times, errors, _ = track(f, spec.process(rng), truth, spec, 800, covariance=False)
        out[sigma] = (f, errors, times >= 30.0, f.estimate(times[-1], covariance=False).com_offset)
    f, err, late, c_est = out[0.1]
    assert np.linalg.norm(err[late, 0:3], axis=1).max() < 2e-3
    assert np.degrees(np.linalg.norm(err[late, 3:6], axis=1).max()) < 0.2
    assert np.linalg.norm(c_est - c_true) < 0.01, c_est
    assert f.reinitialized == 0
    f0 = out[0.0][0]
    assert f0.rejected > 20 * max(f.rejected, 1) or f0.reinitialized > 0, (f0.rejected, f.rejected, f0.reinitialized)


def test_the_state_only_prediction_equals_the_full_one():
    f, _ = _converged_filter()
    t = f.t + 0.137
    a, b = f.estimate(t), f.estimate(t, covariance=False)
    np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-15)
    np.testing.assert_allclose(b.angular_velocity, a.angular_velocity, atol=1e-15)
    np.testing.assert_allclose(b.position, a.position, atol=1e-15)
    np.testing.assert_array_equal(b.covariance, f.estimate().covariance)
    # increasing calls continue from the cached prediction and agree with one long step
    c = [f.estimate(f.t + 0.001 * k, covariance=False) for k in range(1, 138)][-1]
    np.testing.assert_allclose(c.rotation, a.rotation, atol=1e-12)


def test_latency_compensation_beats_the_delayed_measurement_and_a_filter_that_ignores_the_delay():
    # a fast tumble (10 deg/s) and a translating client: 100 ms of latency is 1 deg and 5 mm
    w0 = np.radians([6.0, 2.0, 8.0])
    truth = tumbling_client(12.0, w0=w0, v_client=(0.05, 0.0, -0.01))
    spec = ClientPoseSensor(latency_s=0.1, outlier_probability=0.0, dropout_probability=0.0)
    _, _, _, comp = run_client(spec, 5, 12.0, plant_dt=0.01, truth=truth)
    _, _, _, naive = run_client(spec, 5, 12.0, plant_dt=0.01, ignore_delay=True, truth=truth)
    late = comp[:, 0] >= 4.0  # after convergence
    att_est, att_meas, pos_est, pos_meas = (np.median(comp[late, i]) for i in (1, 2, 3, 4))
    att_naive, pos_naive = np.median(naive[late, 1]), np.median(naive[late, 3])
    # the delayed measurement itself is off by about the motion over the latency
    assert np.degrees(att_meas) > 0.8 and pos_meas > 4e-3
    assert att_est < att_meas / 5 and pos_est < pos_meas / 5
    assert att_est < att_naive / 5 and pos_est < pos_naive / 5


def _converged_filter(seed=3):
    spec = ClientPoseSensor(outlier_probability=0.0, dropout_probability=0.0)
    f, _, _, _ = run_client(spec, seed, 6.0, plant_dt=0.1)
    return f, spec


def test_an_outlier_is_rejected_and_flagged_and_leaves_the_state_unchanged():
    f, spec = _converged_filter()
    truth = tumbling_client(8.0)
    t = f.t + 0.1
    p, R, v, w = truth(t)
    before = f.estimate(t)
    bad = PoseMeasurement(t, p + np.array([0.03, -0.03, 0.02]), R @ exp_so3(np.radians([3.0, 0.0, -3.0])), np.diag([4e-6] * 3 + [math.radians(0.2) ** 2] * 3))
    res = f.update(bad)
    assert res.status == "rejected" and not res.accepted and res.nis > res.gate
    after = f.estimate(t)
    np.testing.assert_array_equal(after.position, before.position)
    np.testing.assert_array_equal(after.rotation, before.rotation)
    np.testing.assert_array_equal(after.covariance, before.covariance)
    # a good measurement right after it is accepted
    t2 = t + 0.1
    p, R, v, w = truth(t2)
    assert f.update(PoseMeasurement(t2, p, R, bad.covariance)).status == "accepted"


def test_the_gate_rejects_the_injected_outliers_of_a_stream():
    spec = ClientPoseSensor(outlier_probability=0.1, dropout_probability=0.0)
    truth = tumbling_client(20.0)
    rng = np.random.default_rng(11)
    f, _ = wrong_filter(truth, rng)
    proc = spec.process(rng)
    flags = []
    for k in range(1, 401):
        t = 0.05 * k
        p, R, _, _ = truth(t)
        for s in proc.step(t, relative(p, R)):
            flags.append((s.outlier, f.update(world_measurement(s, spec)).accepted))
    flags = np.array(flags)
    n_out = flags[:, 0].sum()
    assert n_out >= 10
    assert not np.any(flags[:, 0] & flags[:, 1])  # no outlier got in
    assert np.mean(flags[~flags[:, 0], 1]) > 0.99  # and nearly every good sample did


def test_dropout_prediction_grows_the_covariance_and_the_filter_recovers():
    f, spec = _converged_filter()
    t0 = f.t
    traces = [np.trace(f.estimate(t0 + dt).covariance[:6, :6]) for dt in (0.0, 0.5, 1.0, 2.0, 4.0)]
    assert all(b > a for a, b in zip(traces, traces[1:]))
    truth = tumbling_client(12.0)
    t = t0 + 4.0
    p, R, v, w = truth(t)
    pred_err = f.estimate(t).error(p, R, v, w)
    assert np.linalg.norm(pred_err[0:3]) < 5e-3  # the torque-free prediction bridges a 4 s dropout
    res = f.update(PoseMeasurement(t, p, R, spec.covariance()))
    assert res.status == "accepted"


def test_a_lost_filter_reinitializes_its_pose_after_consecutive_rejections():
    truth = tumbling_client(5.0)
    p, R, v, w = truth(0.0)
    tight = ClientFilterSettings(initial_position_sigma_m=1e-4, initial_attitude_sigma_deg=0.01, max_consecutive_rejections=3)
    f = ClientFilter(INERTIA, 0.0, p + 0.2, quat_xyzw_from_rotation(R), np.r_[R.T @ v, w], settings=tight)
    spec = ClientPoseSensor()
    statuses = []
    for k in range(1, 5):
        t = 0.1 * k
        p, R, _, _ = truth(t)
        statuses.append(f.update(PoseMeasurement(t, p, R, spec.covariance())).status)
    assert statuses == ["rejected", "rejected", "reinitialized", "accepted"]
    assert np.linalg.norm(f.estimate().position - p) < 1e-3


def test_a_measurement_older_than_the_history_is_stale_and_not_fused():
    f, spec = _converged_filter()
    before = f.estimate()
    res = f.update(PoseMeasurement(f.t - 5.0, before.position + 0.1, before.rotation, spec.covariance()))
    assert res.status == "stale" and not res.accepted
    np.testing.assert_array_equal(f.estimate().position, before.position)


def test_client_filter_rejects_malformed_input():
    truth = tumbling_client(1.0)
    p, R, v, w = truth(0.0)
    with pytest.raises(EstimatorError):
        ClientFilter(INERTIA, 0.0, [np.nan, 0, 0], quat_xyzw_from_rotation(R), np.r_[v, w])
    with pytest.raises(EstimatorError):
        ClientFilter(-INERTIA, 0.0, p, quat_xyzw_from_rotation(R), np.r_[v, w])
    f = ClientFilter(INERTIA, 0.0, p, quat_xyzw_from_rotation(R), np.r_[v, w])
    with pytest.raises(EstimatorError):
        f.update(PoseMeasurement(0.1, p, 2.0 * R, np.eye(6)))
    with pytest.raises(EstimatorError):
        f.update(PoseMeasurement(0.1, p, R, -np.eye(6)))
    f.update(PoseMeasurement(0.2, p, R, 1e-6 * np.eye(6)))
    with pytest.raises(EstimatorError):
        f.estimate(0.1)  # before the latest measurement


def test_relative_to_world_measurement_carries_the_base_uncertainty():
    spec = ClientPoseSensor()
    p_rel, R_rel = np.array([0.0, 0.0, 1.5]), exp_so3([0.1, 0.0, 0.0])
    Sb = np.diag([1e-6] * 3 + [math.radians(0.1) ** 2] * 3)
    m0 = PoseMeasurement.from_relative(0.0, p_rel, quat_xyzw_from_rotation(R_rel), spec.covariance(), R_WB, P_WB)
    m1 = PoseMeasurement.from_relative(0.0, p_rel, quat_xyzw_from_rotation(R_rel), spec.covariance(), R_WB, P_WB, Sb)
    np.testing.assert_allclose(m0.position, P_WB + R_WB @ p_rel)
    np.testing.assert_allclose(m0.rotation, R_WB @ R_rel, atol=1e-15)
    # 0.1 deg of base attitude error at 1.5 m range: 2.6 mm more position sigma across the line of sight
    extra = np.sqrt(np.linalg.eigvalsh(m1.covariance[:3, :3] - m0.covariance[:3, :3]).max() - 1e-6)
    assert extra == pytest.approx(1.5 * math.radians(0.1), rel=1e-6)
    # Monte Carlo check of the linearized map
    rng = np.random.default_rng(0)
    d = []
    for _ in range(4000):
        e = rng.multivariate_normal(np.zeros(6), Sb)
        R_B = R_WB @ exp_so3(e[3:])
        d.append(np.r_[P_WB + e[:3] + R_B @ p_rel - m0.position, math_log(m0.rotation.T @ R_B @ R_rel)])
    np.testing.assert_allclose(np.cov(np.array(d).T), m1.covariance - m0.covariance, atol=3e-7 * 6, rtol=0.1)


def test_two_pose_sensors_of_different_latency_fuse_as_if_in_time_order():
    """A camera (150 ms) and a lidar (30 ms): their samples arrive out of the order of their
    times of validity; the re-run history gives the estimate of fusing them in time order."""
    truth = tumbling_client(4.0)
    cam, lidar = ClientPoseSensor(rate_hz=10, latency_s=0.15), ClientPoseSensor(rate_hz=7, latency_s=0.03)
    rng = np.random.default_rng(9)
    pc, pl = cam.process(rng), lidar.process(rng, t_start=0.013)
    arrivals = []
    for k in range(1, 401):
        t = 0.01 * k
        p, R, _, _ = truth(t)
        for proc, spec in ((pc, cam), (pl, lidar)):
            arrivals += [world_measurement(s, spec) for s in proc.step(t, relative(p, R))]
    in_order = sorted(arrivals, key=lambda m: m.t)
    assert [m.t for m in arrivals] != [m.t for m in in_order]  # they do arrive out of order
    a, _ = wrong_filter(truth, np.random.default_rng(1))
    b, _ = wrong_filter(truth, np.random.default_rng(1))
    for m in in_order:
        a.update(m)
    for m in arrivals:
        b.update(m)
    assert b.replayed_events > 0
    ea, eb = a.estimate(4.0), b.estimate(4.0)
    np.testing.assert_allclose(eb.position, ea.position, atol=1e-12)
    np.testing.assert_allclose(eb.rotation, ea.rotation, atol=1e-12)
    np.testing.assert_allclose(eb.angular_velocity, ea.angular_velocity, atol=1e-13)
    np.testing.assert_allclose(eb.covariance, ea.covariance, rtol=1e-8, atol=1e-18)


# ---------------------------------------------------------------------------- attitude filter


def run_attitude(seed, duration=60.0, plant_dt=0.002, star_tracker=StarTracker(), gyro=Gyro(initial_bias_deg_h=10.0)):
    rng = np.random.default_rng(seed)
    gp, sp = gyro.process(rng), star_tracker.process(rng)
    R = exp_so3([0.2, 0.1, -0.4])

    def w_true(t):
        return np.array([0.01 * math.sin(0.1 * t), 0.02, -0.005 * math.cos(0.2 * t)])

    f = AttitudeFilter(gyro, star_tracker, 0.0, quat_xyzw_from_rotation(R @ exp_so3(rng.normal(0.0, math.radians(1.0), 3))))
    rows = []
    for k in range(1, int(round(duration / plant_dt)) + 1):
        t = k * plant_dt
        R = R @ exp_so3(w_true(t - plant_dt / 2) * plant_dt)
        for s in gp.step(t, w_true(t)):
            f.gyro(GyroSample(s.t, s.values["rate"]))
        for s in sp.step(t, R):
            assert f.update(AttitudeMeasurement(s.t, rotation_from_quat_xyzw(s.values["quaternion"]), star_tracker.covariance())).accepted
        if k % 50 == 0:
            e = f.estimate(t)
            rows.append((t, np.r_[e.attitude_error(R), gp.bias - e.bias], e.covariance))
    return f, gp, rows


@pytest.mark.parametrize("seed", [0, 1])
def test_base_attitude_filter_stays_within_its_bounds_and_the_bias_converges(seed):
    gyro = Gyro(initial_bias_deg_h=10.0)
    f, gp, rows = run_attitude(seed, gyro=gyro)
    errors = np.array([r[1] for r in rows])
    covs = np.array([r[2] for r in rows])
    _, inside = consistency(errors, covs)
    assert inside.min() >= 0.95, inside
    b0 = gp.bias
    assert np.linalg.norm(b0) > 5 * DEG_PER_HOUR  # a bias worth estimating ...
    assert np.linalg.norm(errors[-1, 3:]) < 0.2 * np.linalg.norm(b0)  # ... estimated to 20 % in 60 s
    assert np.sqrt(np.diag(covs[-1])[3:]).max() < 0.1 * np.sqrt(np.diag(covs[0])[3:]).min()
    # attitude to a few arcsec across the boresight after convergence
    assert np.degrees(np.linalg.norm(errors[len(errors) // 2:, :3], axis=1).max()) * 3600 < 60


def test_late_star_tracker_samples_give_the_same_estimate_as_in_order_fusion():
    """The re-propagation is exact: a star tracker sample fused late (after the gyro samples of
    its latency) gives the estimate that fusing it in time order gives."""
    gyro, st = Gyro(), StarTracker(latency_s=0.05)
    rng = np.random.default_rng(4)
    events = [GyroSample(0.01 * k, rng.normal(0, 0.01, 3)) for k in range(1, 201)]
    star = [AttitudeMeasurement(0.2 * k, exp_so3(rng.normal(0, 1e-4, 3)), st.covariance()) for k in range(1, 10)]
    a = AttitudeFilter(gyro, st, 0.0, [0, 0, 0, 1])
    b = AttitudeFilter(gyro, st, 0.0, [0, 0, 0, 1])
    for e in sorted(events + star, key=lambda e: (e.t, isinstance(e, AttitudeMeasurement))):
        (a.update if isinstance(e, AttitudeMeasurement) else a.gyro)(e)
    pending = list(star)
    for g in events:
        b.gyro(g)
        while pending and pending[0].t + 0.05 <= g.t + 1e-12:
            b.update(pending.pop(0))
    ea, eb = a.estimate(2.0), b.estimate(2.0)
    assert b.replayed_events > 0
    np.testing.assert_allclose(eb.rotation, ea.rotation, atol=1e-12)
    np.testing.assert_allclose(eb.bias, ea.bias, atol=1e-15)
    np.testing.assert_allclose(eb.covariance, ea.covariance, rtol=1e-9, atol=1e-20)


# ------------------------------------------------------------------------------ sensor streams


def test_pose_stream_honours_rate_latency_dropouts_and_noise():
    spec = ClientPoseSensor(rate_hz=20.0, latency_s=0.07, dropout_probability=0.2, dropout_burst_samples=3.0,
                            outlier_probability=0.05)
    T, dt = 1000.0, 0.01
    times = np.arange(0, int(T / dt) + 1) * dt  # from the sensor's first sample instant, t_start = 0
    p, R = np.array([0.1, 0.2, 1.5]), exp_so3([0.2, 0.0, 0.1])
    s = spec.process(np.random.default_rng(0)).stream(times, [(p, R)] * len(times))
    n = len(s.t)
    assert abs(n - T * spec.rate_hz) <= 1
    np.testing.assert_allclose(np.diff(s.t), 1.0 / spec.rate_hz, atol=1e-9)
    d = s.delivered
    np.testing.assert_allclose(s.t_arrival[d] - s.t[d], 0.07, atol=dt + 1e-9)  # on the plant's 10 ms clock
    assert np.all(s.t_arrival[d] - s.t[d] >= 0.07 - 1e-9)
    # dropouts: the lost fraction of a Markov chain with lag-1 correlation rho = 1 - a - b
    a, b = 0.2 / (3.0 * 0.8), 1.0 / 3.0
    rho = 1.0 - a - b
    sd = math.sqrt(0.2 * 0.8 / n * (1 + rho) / (1 - rho))
    assert abs(s.dropped.mean() - 0.2) < 5 * sd
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, s.dropped.astype(int), 0])))[::2]  # lengths of the lost bursts
    assert runs.mean() == pytest.approx(3.0, rel=0.1)
    assert not np.any(d & s.dropped)
    in_flight = ~d & ~s.dropped  # kept but not yet arrived: only within the latency of the end
    assert np.all(s.t[in_flight] > T - 0.07 - 1e-9)
    # outliers and noise
    assert abs(s.outlier.mean() - 0.05) < 5 * math.sqrt(0.05 * 0.95 / n)
    good = d & ~s.outlier
    err = s.values["position"][good] - p
    np.testing.assert_allclose(err.std(axis=0), spec.position_noise_m, rtol=0.05)
    big = np.linalg.norm(s.values["position"][d & s.outlier] - p, axis=1)
    assert np.all(big > 0.05 - 5 * 0.002)
    ang = np.array([np.linalg.norm(math_log(R.T @ rotation_from_quat_xyzw(q))) for q in s.values["quaternion"][good]])
    assert np.sqrt(np.mean(ang**2) / 3) == pytest.approx(math.radians(spec.attitude_noise_deg), rel=0.05)


def test_streams_are_reproducible_from_a_seed_and_differ_between_seeds():
    spec = ClientPoseSensor()
    times = np.arange(1, 501) * 0.01
    truth = [(np.zeros(3), np.eye(3))] * len(times)
    a = spec.process(np.random.default_rng(7)).stream(times, truth)
    b = spec.process(np.random.default_rng(7)).stream(times, truth)
    c = spec.process(np.random.default_rng(8)).stream(times, truth)
    np.testing.assert_array_equal(a.values["position"], b.values["position"])
    assert not np.allclose(np.nan_to_num(a.values["position"]), np.nan_to_num(c.values["position"]))
    samples = a.samples()
    assert len(samples) == a.delivered.sum()
    assert all(s.t_arrival >= s.t + spec.latency_s - 1e-9 for s in samples)
    assert [s.t_arrival for s in samples] == sorted(s.t_arrival for s in samples)


def test_gyro_noise_and_bias_follow_the_datasheet_figures():
    g = Gyro(rate_hz=100.0, angle_random_walk_deg_rt_h=0.1, rate_random_walk_deg_h_rt_h=5.0,
             bias_instability_deg_h=0.0, initial_bias_deg_h=20.0)
    times = np.arange(1, 30_001) * 0.01  # 300 s
    s = g.process(np.random.default_rng(1)).stream(times, [np.zeros(3)] * len(times))
    n = s.values["rate"] - s.values["bias_true"]
    np.testing.assert_allclose(n.std(axis=0), g.arw / math.sqrt(0.01), rtol=0.02)
    db = np.diff(s.values["bias_true"], axis=0)
    np.testing.assert_allclose(db.std(axis=0), g.rrw * math.sqrt(0.01), rtol=0.02)
    # Gauss-Markov bias instability: stationary with the given sigma and correlation time
    g2 = Gyro(rate_hz=10.0, bias_instability_deg_h=2.0, bias_correlation_time_s=1.0, initial_bias_deg_h=0.0)
    t2 = np.arange(1, 30_001) * 0.1  # 3000 correlation times
    b = g2.process(np.random.default_rng(2)).stream(t2, [np.zeros(3)] * len(t2)).values["bias_true"]
    np.testing.assert_allclose(b.std(axis=0), 2.0 * DEG_PER_HOUR, rtol=0.1)
    lag = 10  # 1 s = tau: correlation 1/e
    corr = np.mean([np.corrcoef(b[:-lag, i], b[lag:, i])[0, 1] for i in range(3)])
    assert corr == pytest.approx(math.exp(-1.0), abs=0.05)


def test_encoders_tachometers_and_wrist_ft():
    enc = JointEncoders(resolution_bits=16, position_noise_deg=0.0, velocity_filter_hz=0.0)
    times = np.arange(1, 1001) * 0.001
    rate = np.array([0.1, -0.2])
    s = enc.process(np.random.default_rng(0)).stream(times, [rate * t for t in times])
    q = s.values["position"]
    np.testing.assert_allclose(q / enc.quantum, np.round(q / enc.quantum), atol=1e-9)  # quantized
    assert np.abs(q - rate * times[:, None]).max() <= enc.quantum / 2 + 1e-12
    # the backward difference averages to the true rate over the run
    np.testing.assert_allclose(s.values["velocity"][1:].mean(axis=0), rate, rtol=0.02)
    tach = WheelTachometers(rate_hz=100.0, velocity_noise_rad_s=0.02)
    st = tach.process(np.random.default_rng(1)).stream(np.arange(1, 20001) * 0.01, [np.full(4, 50.0)] * 20000)
    assert len(st.t) == 20000
    np.testing.assert_allclose(st.values["velocity"].std(axis=0), 0.02, rtol=0.05)
    ft = WristForceTorque()
    proc = ft.process(np.random.default_rng(2))
    F = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    sf = proc.stream(np.arange(1, 20001) * 0.001, [F] * 20000)
    w = sf.values["wrench"]
    sigma = np.array([ft.force_noise_N] * 3 + [ft.torque_noise_Nm] * 3)
    assert np.all(np.abs(w.mean(axis=0) - (F + proc.bias)) < 5 * sigma / math.sqrt(20000))
    np.testing.assert_allclose(w.std(axis=0), [ft.force_noise_N] * 3 + [ft.torque_noise_Nm] * 3, rtol=0.05)
    assert np.all(np.abs(proc.bias) > 0)


def test_sensor_models_are_validated_data():
    FlightSensors.model_validate({"client_pose": {"rate_hz": 15, "latency_s": 0.05}, "seed": 3})
    with pytest.raises(pydantic.ValidationError):
        FlightSensors.model_validate({"client_pose": {"rate": 15}})  # unknown key
    with pytest.raises(pydantic.ValidationError):
        ClientPoseSensor(dropout_probability=0.9, dropout_burst_samples=1.0)  # impossible chain
    with pytest.raises(pydantic.ValidationError):
        StarTracker(boresight_axis=[0, 0, 0])
    with pytest.raises(pydantic.ValidationError):
        Gyro(rate_hz=0.0)
    procs = FlightSensors().processes()
    assert set(procs) == {"client_pose", "star_tracker", "gyro", "base_navigation", "joint_encoders", "wheel_tachometers", "wrist_ft"}


def test_sensor_process_rejects_bad_truth_and_time():
    p = StarTracker().process(np.random.default_rng(0))
    with pytest.raises(SensorInputError):
        p.step(0.0, np.full((3, 3), np.nan))
    p = StarTracker().process(np.random.default_rng(0))
    p.step(0.5, np.eye(3))
    with pytest.raises(SensorInputError):
        p.step(0.5, np.eye(3))  # time must increase
    with pytest.raises(SensorInputError):
        Gyro().process(np.random.default_rng(0)).step(0.0, np.zeros(4))


def test_star_tracker_noise_has_its_anisotropic_covariance_and_base_navigation_its_noise():
    st = StarTracker(rate_hz=10.0, boresight_axis=[1.0, 1.0, 0.0])
    R = exp_so3([0.3, -0.1, 0.2])
    times = np.arange(0, 5000) * 0.1
    s = st.process(np.random.default_rng(0)).stream(times, [R] * len(times))
    n = np.array([math_log(R.T @ rotation_from_quat_xyzw(q)) for q in s.values["quaternion"]])
    C = np.cov(n.T)
    np.testing.assert_allclose(C, st.covariance(), atol=0.06 * st.covariance().max())
    b = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    assert math.sqrt(b @ C @ b) == pytest.approx(40.0 * math.pi / 180 / 3600, rel=0.05)
    nav = BaseNavigation()
    t = np.arange(0, 20001) * 0.05
    sn = nav.process(np.random.default_rng(1)).stream(t, [(np.ones(3), np.zeros(3))] * len(t))
    assert len(sn.t) == 1001 and np.all(sn.delivered[:-1]) and not sn.delivered[-1]  # 1 Hz; the last one still in flight
    d = sn.delivered
    np.testing.assert_allclose(sn.t_arrival[d] - sn.t[d], 0.2, atol=1e-9)
    np.testing.assert_allclose(sn.values["position"].std(axis=0), nav.position_noise_m, rtol=0.1)
    np.testing.assert_allclose(sn.values["velocity"].std(axis=0), nav.velocity_noise_m_s, rtol=0.1)


def test_encoder_velocity_filter_settles_on_the_true_rate():
    enc = JointEncoders()  # 20 bit, 100 Hz low-pass
    times = np.arange(0, 2000) * 0.001
    rate = np.array([0.3, -0.05, 0.0])
    v = enc.process(np.random.default_rng(0)).stream(times, [rate * t for t in times]).values["velocity"]
    late = v[200:]  # after 20 time constants of the 100 Hz filter (1.6 ms)
    np.testing.assert_allclose(late.mean(axis=0), rate, atol=2e-3)
    # the count noise of the difference, Q / dt = 6e-3 rad/s, is reduced by the filter
    assert late.std(axis=0).max() < enc.quantum / 0.001


def test_sensing_demo_runs_and_rejects_a_bad_scenario(capsys):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("sensing_demo", Path(__file__).resolve().parents[1] / "examples" / "sensing_demo.py")
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    assert demo.main(["no-such-scenario"]) == 2
    assert capsys.readouterr().err.startswith("error: ")
    from orbitgrasp.scenario import load_scenario

    f, rows, n_out, n_rej = demo.fly_client(load_scenario("sim"), ClientPoseSensor(), ClientFilterSettings(), 0, dt=0.05)
    err = rows[-1][1]
    assert np.linalg.norm(err[:3]) < 2e-3 and np.degrees(np.linalg.norm(err[3:6])) < 0.2
    assert n_rej == n_out


def test_gyro_errors_drawn_ahead_are_the_samples_errors_and_advance_moves_past_them():
    """The compiled loop adds ``errors_ahead`` to the true rate itself: a process that
    ``advance``s past those samples and one that ``step``s through them give the same later
    samples (the stream does not depend on which loop took a gyro instant)."""
    g = Gyro(rate_hz=100.0, rate_random_walk_deg_h_rt_h=5.0)
    a, b = g.process(np.random.default_rng(4), t_start=-1.0), g.process(np.random.default_rng(4), t_start=-1.0)
    w = np.array([0.01, -0.02, 0.03])
    times = -1.0 + 0.001 * np.arange(1, 3001)  # the plant's 1 kHz clock
    ahead = a.errors_ahead(2000).copy()  # (more than a block: 1024)
    taken = [s for t in times[:1500] for s in a.step(t, w)]
    got = [s.values["rate"] for s in taken]
    np.testing.assert_allclose(np.array(got) - w, ahead[: len(got)], atol=1e-15)
    b.advance([s.t for s in taken])
    rest_a = [s.values["rate"] for t in times[1500:] for s in a.step(t, w)]
    rest_b = [s.values["rate"] for t in times[1500:] for s in b.step(t, w)]
    assert len(rest_a) == len(rest_b) == 301 - len(got) > 100
    np.testing.assert_array_equal(rest_a, rest_b)
    with pytest.raises(SensorInputError, match="next due"):
        b.advance([times[-1]])  # (already past it)


def test_attitude_mean_at_gyro_compiled_matches_its_numpy_reference():
    """The feed's base attitude mean at a gyro instant: the compiled core's and the numpy
    reference agree (held-sample prediction, trapezoid correction, no held sample yet), and the
    mean is the attitude filter's own mean after the same gyro samples."""
    from orbitgrasp.control import compiled
    from orbitgrasp.sensing.feed import attitude_mean_at_gyro_reference

    core = compiled._core
    if core is None or not getattr(core, "HAS_FLIGHT", False):
        pytest.skip("orbitgrasp._core is not built with the flight feed")
    rng = np.random.default_rng(7)
    for t_w in (None, 0.3):
        R, b, w_old, w_m = exp_so3(rng.normal(size=3)), rng.normal(0, 1e-4, 3), rng.normal(0, 0.05, 3), rng.normal(0, 0.05, 3)
        ref = attitude_mean_at_gyro_reference(0.3, R, b, w_old, t_w, 0.31, w_m)
        c = core.Loop.attitude_mean_at_gyro(0.3, R, b, w_old, math.nan if t_w is None else t_w, 0.31, w_m)
        np.testing.assert_allclose(c, ref, atol=1e-15)
        assert np.linalg.norm(ref - R) > 1e-4  # (it moved)
    gyro, st = Gyro(), StarTracker()
    f = AttitudeFilter(gyro, st, 0.0, [0, 0, 0, 1], bias=[1e-5, -2e-5, 0.0])
    mean = (0.0, np.eye(3), np.array([1e-5, -2e-5, 0.0]), np.array([1e-5, -2e-5, 0.0]), None)
    for k in range(1, 30):
        w = np.array([0.02 * math.sin(0.3 * k), 0.01, -0.03])
        f.gyro(GyroSample(0.01 * k, w))
        t0, R, bb, w_old, t_w = mean
        mean = (0.01 * k, core.Loop.attitude_mean_at_gyro(t0, R, bb, w_old, math.nan if t_w is None else t_w, 0.01 * k, w),
                bb, w, 0.01 * k)
    np.testing.assert_allclose(mean[1], f.estimate(0.29, covariance=False).rotation, atol=1e-14)
