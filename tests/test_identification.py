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
