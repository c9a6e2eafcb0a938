"""Client identification after the grasp (orbitgrasp.sensing.identification; issue 16).

The data are a prescribed, exciting rigid-body motion of a known client (a tumbling stack whose
rates and wrist velocity wobble at a few tenths of a hertz) and the wrist wrench computed from the
Newton-Euler equations at the client's CoM, independently of Pinocchio's regressor, plus the
scenario's F/T noise (hard/noise.toml: 0.2 N, 0.1 Nm) and a constant sensor bias.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.model.description import RigidBody, check_inertia
from orbitgrasp.scenario import load_scenario
from orbitgrasp.sensing.identification import (
    ClientIdentifier,
    is_consistent,
    log_cholesky_from_params,
    params_from_body,
    params_from_log_cholesky,
    pseudo_inertia,
)
from orbitgrasp.spatial import rotation_from_euler_xyz_deg

RATE = 1000.0  # Hz (the control rate; the F/T sensor is read every step)
NOISE = load_scenario("src/orbitgrasp/data/scenarios/hard/noise.toml").spec.sensors
BIAS = np.array([0.6, -0.4, 0.3, 0.15, -0.1, 0.08])

# The true client: the hard/tumbling.toml client (45, 70, 58.33 kg m^2) with its principal axes
# turned, its CoM off the handle axis, 1 m from the wrist.
R_TRUE = rotation_from_euler_xyz_deg([20.0, -35.0, 50.0])
TRUE = dict(mass=350.0, com=np.array([0.06, -0.09, 1.02]), inertia=R_TRUE @ np.diag([45.0, 70.0, 58.33]) @ R_TRUE.T)


def motion(t, w0=(0.02, 0.04, -0.03), w_amp=0.01, v_amp=0.005):
    """Body-axes twist ``[v_o; w]`` of the wrist and its derivative, for times ``t`` (N)."""
    t = np.asarray(t)[:, None]
    fw, pw = np.array([0.3, 0.45, 0.7]), np.array([0.0, 1.0, 2.0])
    fv, pv = np.array([0.35, 0.55, 0.8]), np.array([0.5, 1.5, 2.5])
    w = np.asarray(w0) + w_amp * np.sin(2 * np.pi * fw * t + pw)
    dw = w_amp * 2 * np.pi * fw * np.cos(2 * np.pi * fw * t + pw)
    v = v_amp * np.sin(2 * np.pi * fv * t + pv)
    dv = v_amp * 2 * np.pi * fv * np.cos(2 * np.pi * fv * t + pv)
    return np.hstack([v, w]), np.hstack([dv, dw])


def true_wrist_wrench(V, A, mass, com, inertia):
    """What the client exerts on the wrist (sensor axes, about its origin), from Newton-Euler at
    the CoM: ``f = m a_CoM``, ``tau_CoM = I dw + w x I w``; the negative, moved to the wrist."""
    out = np.empty_like(V)
    for k, (x, dx) in enumerate(zip(V, A)):
        v, w, dv, dw = x[:3], x[3:], dx[:3], dx[3:]
        v_c = v + np.cross(w, com)  # CoM velocity, body axes
        a_c = dv + np.cross(dw, com) + np.cross(w, v_c)  # classical CoM acceleration, body axes
        f = mass * a_c
        tau = inertia @ dw + np.cross(w, inertia @ w) + np.cross(com, f)  # about the wrist
        out[k] = -np.concatenate([f, tau])
    return out


def data(seconds=5.0, seed=0, noise=True, bias=True, **kw):
    t = np.arange(int(seconds * RATE)) / RATE
    V, A = motion(t, **kw)
    W = true_wrist_wrench(V, A, **TRUE)
    rng = np.random.default_rng(seed)
    if noise:
        W = W + rng.normal(0.0, 1.0, W.shape) * np.array([NOISE.force_noise_N] * 3 + [NOISE.torque_noise_Nm] * 3)
    if bias:
        W = W + BIAS
    return V, A, W


def errors(est):
    return (abs(est.mass - TRUE["mass"]) / TRUE["mass"], np.linalg.norm(est.com - TRUE["com"]),
            np.linalg.norm(est.inertia - TRUE["inertia"]) / np.linalg.norm(TRUE["inertia"]))


def nominal_prior():
    """The scenario's nominal client (SIM: 350 kg, 58.33 kg m^2 sphere-like), as grasped."""
    return dict(prior=RigidBody(350.0, np.zeros(3), np.eye(3) * 58.33), prior_T=pin.SE3(np.eye(3), np.array([0, 0, 1.0])))


def identifier(**kw):
    return ClientIdentifier(NOISE.force_noise_N, NOISE.torque_noise_Nm, **kw)


def test_the_regressor_reproduces_the_independent_newton_euler_wrench():
    V, A, W = data(1.0, noise=False, bias=False)
    pi = params_from_body(RigidBody(TRUE["mass"], np.zeros(3), TRUE["inertia"]), pin.SE3(np.eye(3), TRUE["com"]))
    ident = identifier(estimate_bias=False)
    for v, a, w in zip(V[::97], A[::97], W[::97]):
        assert np.allclose(ident.regressor(v, a) @ pi, w, atol=1e-10)


def test_log_cholesky_round_trip_and_consistency():
    pi = params_from_body(RigidBody(TRUE["mass"], np.zeros(3), TRUE["inertia"]), pin.SE3(np.eye(3), TRUE["com"]))
    assert is_consistent(pi)
    assert np.allclose(params_from_log_cholesky(log_cholesky_from_params(pi)), pi, rtol=1e-10)
    rng = np.random.default_rng(3)
    for _ in range(200):  # every theta is a rigid body
        p = params_from_log_cholesky(rng.normal(0, 2, 10))
        assert np.linalg.eigvalsh(pseudo_inertia(p))[0] > 0
    # a body that breaks the triangle inequality is not consistent
    bad = params_from_body(RigidBody(1.0, np.zeros(3), np.eye(3)))
    bad[4] = 3.0  # Ixx > Iyy + Izz
    assert not is_consistent(bad)


@pytest.mark.parametrize("seed", [0, 1])
def test_five_seconds_of_noisy_biased_data_meet_the_bounds(seed):
    """Issue 16: with the shipped F/T noise, 5 s after the grasp: mass within 2 %, CoM within
    1 cm, inertia within 5 % (Frobenius, relative); the bias is estimated, the estimate is
    confident."""
    V, A, W = data(5.0, seed=seed)
    ident = identifier(**nominal_prior())
    ident.update_batch(V, A, W)
    est = ident.estimate()
    em, ec, eI = errors(est)
    assert em < 0.02 and ec < 0.01 and eI < 0.05, (em, ec, eI)
    assert est.confident
    assert np.allclose(est.bias, BIAS, atol=0.05)
    # the stated standard deviations are honest: the errors are within 4 sigma
    assert em < 4 * est.mass_rel_std and ec < 4 * est.com_std_m + 1e-4 and eI < 4 * est.inertia_rel_std
    desc = est.to_client_description()
    check_inertia("estimate", desc.body.mass, desc.body.inertia)
    assert np.allclose(desc.grasp_translation, -est.com)


def test_every_intermediate_estimate_is_physically_consistent():
    V, A, W = data(1.0, seed=5)
    for prior in (nominal_prior(), {}):  # also without a prior: the LS vector is then often not a body
        ident = identifier(**prior)
        projected = 0
        k0 = 0
        for k in (1, 2, 3, 5, 10, 30, 100, 300, 1000):
            ident.update_batch(V[k0:k], A[k0:k], W[k0:k])
            k0 = k
            est = ident.estimate()
            projected += est.projected
            assert is_consistent(est.params)
            check_inertia("estimate", est.mass, est.inertia)
            assert np.all(np.isfinite(est.covariance))
        if not prior:
            assert projected > 0  # the projection was exercised


@pytest.mark.parametrize("case", ["still", "steady-spin"])
def test_insufficient_excitation_is_low_confidence(case):
    """A still stack, or one in steady spin about a fixed axis (constant body-frame twist: the
    regressor is constant, 6 equations for 16 unknowns), is reported as not confident."""
    if case == "still":
        kw = dict(w0=(0.0, 0.0, 0.0), w_amp=0.0, v_amp=0.0)
    else:
        kw = dict(w0=(0.0, 0.05, 0.0), w_amp=0.0, v_amp=0.0)
    V, A, W = data(5.0, seed=2, **kw)
    ident = identifier(**nominal_prior())
    ident.update_batch(V, A, W)
    est = ident.estimate()
    assert not est.confident
    assert is_consistent(est.params)


def test_confidence_grows_with_excitation_time():
    V, A, W = data(5.0, seed=4)
    ident = identifier(**nominal_prior())
    ident.update_batch(V[:20], A[:20], W[:20])
    early = ident.estimate()
    ident.update_batch(V[20:], A[20:], W[20:])
    late = ident.estimate()
    assert not early.confident and late.confident
    assert late.mass_rel_std < early.mass_rel_std and late.inertia_rel_std < early.inertia_rel_std


def test_the_flight_wrist_ft_model_with_its_default_noise_and_bias():
    """The same motion seen through the flight-like wrist F/T sensor of orbitgrasp.sensing.models
    (its documented default noise and a bias drawn once per run, at its 1 kHz clock)."""
    from orbitgrasp.sensing.models import WristForceTorque

    spec = WristForceTorque()
    t = np.arange(5000) / RATE
    V, A = motion(t)
    proc = spec.process(np.random.default_rng(11))
    s = proc.stream(t, true_wrist_wrench(V, A, **TRUE))
    ok = s.delivered
    Vs, As = motion(s.t[ok])
    ident = ClientIdentifier(spec.force_noise_N, spec.torque_noise_Nm, **nominal_prior())
    ident.update_batch(Vs, As, s.values["wrench"][ok])
    est = ident.estimate()
    em, ec, eI = errors(est)
    assert em < 0.02 and ec < 0.01 and eI < 0.05 and est.confident, (em, ec, eI)
    assert np.allclose(est.bias, proc.bias, atol=0.02)


# --------------------------------------------------------------------------------------------
# The mission's rows: the mean of the F/T readings over each 10 ms period (MeanRegressor)

def period_means(V, W, t, every=10):
    """What the mission hands over: at every ``every``-th reading the twist and the mean of the
    readings since the last hand-off (the first hand-off only starts the regressor)."""
    out = []
    for k in range(0, len(t), every):
        lo = max(k - every + 1, 0)
        out.append((t[k], V[k], W[lo:k + 1].mean(0), k + 1 - lo))
    return out


def mean_identifier(seed, seconds=5.0, **kw):
    from orbitgrasp.sensing.identification import MeanRegressor

    V, A, W = data(seconds, seed=seed, bias=False, **kw)
    t = np.arange(len(V)) / RATE
    ident = identifier(**nominal_prior())
    reg = MeanRegressor(ident, 0.0, 0.0)
    for row in period_means(V, W, t):
        reg.add(*row)
    return ident


def test_the_period_mean_rows_hold_exactly_for_the_true_client():
    """Noise-free: the mean rows with the true parameters reproduce the mean wrench (the mean
    acceleration is the twist's change over the period: no differentiation error). What is
    left is the half-reading offset between the readings' mean and the period (0.5 ms of a
    wrench changing by up to 60 N/s here: 0.25 % of it)."""
    from orbitgrasp.sensing.identification import MeanRegressor

    V, A, W = data(1.0, noise=False, bias=False)
    t = np.arange(len(V)) / RATE
    pi = params_from_body(RigidBody(TRUE["mass"], np.zeros(3), TRUE["inertia"]), pin.SE3(np.eye(3), TRUE["com"]))
    rows = []

    class Capture:
        def update_rows(self, Y, w, weight=1.0):
            rows.append((Y, w, weight))

    reg = MeanRegressor(Capture(), 0.0, 0.0)
    for row in period_means(V, W, t):
        reg.add(*row)
    assert len(rows) == 99 and all(r[2] == 10 for r in rows)
    res = np.array([w + Y @ pi for Y, w, _ in rows])
    scale = np.abs(np.array([w for _, w, _ in rows])).max(0)
    assert np.all(np.abs(res).max(0) < 2.5e-3 * scale), np.abs(res).max(0) / scale
    # ... and the settle time drops the first rows
    rows.clear()
    reg = MeanRegressor(Capture(), 0.0, 0.3)
    for row in period_means(V, W, t):
        reg.add(*row)
    assert len(rows) == 69  # the periods that start at 0.30 s or later


def test_period_means_at_100_hz_meet_the_bounds_with_the_information_of_1_khz():
    """The readings' mean over each 10 ms weighs as ten readings: 100 Hz hand-offs reach the
    issue's bounds, with about the standard deviations of all 1 kHz readings."""
    est = mean_identifier(0).estimate()
    em, ec, eI = errors(est)
    assert em < 0.02 and ec < 0.01 and eI < 0.05, (em, ec, eI)
    V, A, W = data(5.0, seed=0, bias=False)
    full = identifier(**nominal_prior())
    full.update_batch(V, A, W)
    ref = full.estimate()
    assert 0.8 < est.mass_rel_std / ref.mass_rel_std < 1.25
    assert 0.8 < est.inertia_rel_std / ref.inertia_rel_std < 1.25


def test_the_stated_standard_deviations_are_honest():
    """Consistency over 24 noise draws: the errors normalized by the stated 1-sigma have a mean
    square near 1 (chi-square, 24 draws: 0.4 to 1.8 holds with > 99 % probability for honest
    sigmas) for the mass and each CoM axis, and none beyond 4.5 sigma."""
    z = []
    for seed in range(24):
        est = mean_identifier(100 + seed, seconds=2.0)
        e = est.estimate()
        dm = (e.mass - TRUE["mass"]) / (e.mass_rel_std * e.mass)
        dc = (e.com - TRUE["com"]) / np.sqrt(np.diag(e.cov_mci)[1:4])
        z.append(np.concatenate([[dm], dc]))
    z = np.array(z)
    ms = (z**2).mean(0)
    assert np.all((ms > 0.4) & (ms < 1.8)), ms
    assert np.abs(z).max() < 4.5


def test_the_declared_set_is_the_prior_of_what_the_motion_does_not_excite():
    """A still stack tells nothing: with the declared +-20 % set as the prior the estimate stays
    the nominal client and its standard deviations are about the set's (a uniform bound w:
    w / sqrt 3)."""
    from orbitgrasp.model.uncertainty import ClientUncertainty

    u = ClientUncertainty(70.0, np.full(3, 11.666), np.full(3, 0.2), np.zeros(3))
    pr = nominal_prior()
    ident = ClientIdentifier(NOISE.force_noise_N, NOISE.torque_noise_Nm, prior_set=u, **pr)
    V, A, W = data(2.0, seed=3, bias=False, w0=(0.0, 0.0, 0.0), w_amp=0.0, v_amp=0.0)
    W = W - true_wrist_wrench(V, A, **TRUE)  # noise only: a still stack
    ident.update_batch(V, A, W)
    est = ident.estimate()
    assert not est.mass_com_ok and not est.confident
    assert abs(est.mass - 350.0) < 1.0 and np.allclose(est.com, [0, 0, 1.0], atol=5e-3)
    # (the moments' sigma comes out larger than the set's: the set's spread of the
    # parallel-axis term, first-order propagated to I_c, is counted in it: conservative)
    r = est.moment_std(np.eye(3)) / (11.666 / np.sqrt(3))
    assert np.all((r > 0.95) & (r < 1.5)), r
    assert np.allclose(est.com_std(np.eye(3)), 0.2 / np.sqrt(3), rtol=0.05)


def test_a_tared_bias_prior_is_used():
    """A tight bias prior (the tare before the grasp) pins the bias: its estimate stays at the
    prior's mean within the prior's sigma even from few samples."""
    V, A, W = data(0.5, seed=8, bias=False)
    b0 = np.array([0.01, -0.01, 0.0, 0.005, 0.0, 0.0])
    ident = identifier(bias_std=(0.006, 0.003), bias_mean=b0, **nominal_prior())
    ident.update_batch(V, A, W + b0)
    est = ident.estimate()
    assert np.allclose(est.bias, b0, atol=0.02)


def test_the_excitation_turns_about_the_center_with_consistent_rates():
    """The post-grasp reference's excitation: the center (the client's CoM) stays put, the
    twist and acceleration are the pose's derivatives (world axes), the amplitude is the
    declared one, and outside its window the reference is the base one."""
    from orbitgrasp.control.law import TaskReference
    from orbitgrasp.sensing.identification import Excitation

    R0, p0, n = rotation_from_euler_xyz_deg([17.0, -11.0, 57.0]), np.array([1.0, 2.0, 3.0]), 7
    base = TaskReference(R0, p0, np.zeros(6), np.zeros(6), np.zeros(n), np.zeros(n), np.zeros(n))
    lever = np.array([0.1, 0.0, 1.0])
    c = p0 + R0 @ lever
    exc = Excitation(base, c, 1.0, 4.0, 1e-3)
    assert exc(0.9) is base and exc(5.1) is base
    h, amp = 1e-4, 0.0
    for t in np.linspace(1.05, 4.95, 14):
        r, r1, r2 = exc(t), exc(t - h), exc(t + h)
        assert np.allclose(r.p_e + r.R_e @ lever, c, atol=1e-12)
        assert np.allclose(r.v_e[3:], pin.log3(r2.R_e @ r1.R_e.T) / (2 * h), atol=1e-7)
        assert np.allclose(r.v_e[:3], (r2.p_e - r1.p_e) / (2 * h), atol=1e-7)
        assert np.allclose(r.a_e, (r2.v_e - r1.v_e) / (2 * h), atol=1e-6)
        amp = max(amp, np.abs(pin.log3(R0.T @ r.R_e)).max())
    assert 0.5e-3 < amp <= 1e-3
