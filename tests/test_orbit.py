"""The orbital environment: gravity-gradient torque against its analytic value and against the
exact point-mass field; Clohessy-Wiltshire against a numerical two-body integration; [orbit]."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from orbitgrasp.orbit import (
    CENTRAL_BODIES, OrbitSpec, cw_propagate, gravity_gradient_torque, hill_frame, mean_motion, relative_state_hill,
)

MU = CENTRAL_BODIES["earth"].mu
R_LEO = CENTRAL_BODIES["earth"].radius + 500e3


@pytest.mark.parametrize("theta_deg", [0.0, 10.0, 30.0, 45.0, 80.0])
def test_gravity_gradient_pitch_torque_is_the_analytic_value(theta_deg):
    """A body rotated by theta about the orbit normal from the local vertical in a circular orbit:
    tau = 3 mu / (2 R^3) (I_x - I_y) sin(2 theta) about the normal (z), zero about the other axes."""
    I = np.diag([1200.0, 450.0, 900.0])  # kg m^2 (principal, body axes)
    th = math.radians(theta_deg)
    R_WB = Rotation.from_euler("z", th).as_matrix()  # world: x radial, y along-track, z normal
    tau = gravity_gradient_torque(MU, np.array([R_LEO, 0.0, 0.0]), I, rotation=R_WB)
    expected = 3 * MU / (2 * R_LEO**3) * (I[0, 0] - I[1, 1]) * math.sin(2 * th)
    np.testing.assert_allclose(tau, [0.0, 0.0, expected], rtol=1e-12, atol=1e-18)
    # the torque turns the axis of least inertia (y) towards the vertical: with I_x > I_y, towards
    # larger theta (the body's -y axis is sin(theta) along the radial direction)
    if theta_deg != 0.0:
        assert tau[2] > 0


def test_gravity_gradient_equals_the_exact_field_on_point_masses():
    """Six point masses with a known inertia, any attitude: the summed exact point-mass torques
    equal the formula to the order of (size / R) neglected by it."""
    rng = np.random.default_rng(3)
    m, a = np.array([10.0, 10.0, 4.0, 4.0, 7.0, 7.0]), np.array([2.0, 1.0, 3.0])
    pts = np.array([[a[0], 0, 0], [-a[0], 0, 0], [0, a[1], 0], [0, -a[1], 0], [0, 0, a[2]], [0, 0, -a[2]]])
    I = sum(mi * (p.dot(p) * np.eye(3) - np.outer(p, p)) for mi, p in zip(m, pts))
    for _ in range(5):
        R_WB = Rotation.random(random_state=rng).as_matrix()
        r_cm = rng.normal(size=3)
        r_cm *= R_LEO / np.linalg.norm(r_cm)
        tau_world = np.zeros(3)
        for mi, p in zip(m, pts):
            rho = R_WB @ p
            ri = r_cm + rho
            tau_world += np.cross(rho, -MU * mi * ri / np.linalg.norm(ri) ** 3)
        tau = gravity_gradient_torque(MU, r_cm, I, rotation=R_WB)
        np.testing.assert_allclose(R_WB @ tau, tau_world, rtol=0, atol=1e-5 * np.abs(tau_world).max())
        assert np.abs(tau_world).max() > 1e-6  # a torque worth comparing


def test_gravity_gradient_rejects_a_zero_distance():
    with pytest.raises(ValueError):
        gravity_gradient_torque(MU, np.zeros(3), np.eye(3))


def _two_body(t, y):
    r = y[:3]
    return np.concatenate([y[3:], -MU * r / np.linalg.norm(r) ** 3])


def test_clohessy_wiltshire_matches_two_body_integration():
    """Chief in a 500 km circular orbit, deputy 2 m away drifting at cm/s: over 5 minutes the CW
    prediction matches the numerically integrated relative motion to a small fraction of the
    drift; a straight-line (inertial free drift) prediction does not."""
    orbit = OrbitSpec(altitude_m=500e3, inclination_deg=51.6, raan_deg=20.0, true_anomaly_deg=35.0)
    r_c, v_c = orbit.state_vectors()
    n = mean_motion(MU, orbit.semi_major_axis)
    rho0 = np.array([1.2, -1.5, 0.4, 0.01, -0.004, 0.006])  # Hill frame, m and m/s
    R0 = hill_frame(r_c, v_c)
    omega = np.cross(r_c, v_c) / r_c.dot(r_c)
    dr = R0 @ rho0[:3]
    r_d, v_d = r_c + dr, v_c + R0 @ rho0[3:] + np.cross(omega, dr)
    np.testing.assert_allclose(relative_state_hill(r_c, v_c, r_d, v_d), rho0, atol=1e-12)
    T = 300.0
    ts = np.linspace(0.0, T, 7)
    opts = dict(t_eval=ts, rtol=1e-12, atol=1e-9, method="DOP853")
    chief = solve_ivp(_two_body, (0, T), np.concatenate([r_c, v_c]), **opts)
    deputy = solve_ivp(_two_body, (0, T), np.concatenate([r_d, v_d]), **opts)
    for k, t in enumerate(ts):
        truth = relative_state_hill(chief.y[:3, k], chief.y[3:, k], deputy.y[:3, k], deputy.y[3:, k])
        cw = cw_propagate(rho0, n, t)
        straight = R0 @ (rho0[:3] + t * rho0[3:])  # inertial straight line, in the initial Hill axes ...
        straight = hill_frame(chief.y[:3, k], chief.y[3:, k]).T @ (straight + 0.0)  # ... seen in today's
        drift = np.linalg.norm(truth[:3] - rho0[:3])
        assert np.linalg.norm(cw[:3] - truth[:3]) <= 1e-6 + 1e-6 * drift, (t, cw, truth)
        assert np.linalg.norm(cw[3:] - truth[3:]) <= 1e-8
        if t == T:
            assert np.linalg.norm(straight - truth[:3]) > 100 * np.linalg.norm(cw[:3] - truth[:3])


def test_orbit_spec_validates():
    o = OrbitSpec.model_validate({"altitude_m": 500e3, "inclination_deg": 51.6, "epoch": "2026-03-01T12:00:00Z"})
    r, v = o.state_vectors()
    assert abs(np.linalg.norm(r) - R_LEO) < 1e-6
    assert abs(np.linalg.norm(v) - math.sqrt(MU / R_LEO)) < 1e-9  # circular speed
    assert abs(np.dot(r, v)) < 1e-6 * np.linalg.norm(r) * np.linalg.norm(v)
    assert abs(o.period - 2 * math.pi * math.sqrt(R_LEO**3 / MU)) < 1e-9
    for bad in ({}, {"altitude_m": 5e5, "semi_major_axis_m": 7e6}, {"semi_major_axis_m": 6e6},
                {"altitude_m": 5e5, "eccentricity": 1.2}, {"altitude_m": 5e5, "central_body": "mars"},
                {"altitude_m": 5e5, "epoch": "yesterday"}, {"altitude_m": 5e5, "typo": 1}):
        with pytest.raises(ValidationError):
            OrbitSpec.model_validate(bad)


def test_keplerian_state_at_a_later_time_matches_integration():
    o = OrbitSpec(altitude_m=700e3, eccentricity=0.05, inclination_deg=30.0, raan_deg=40.0,
                  argument_of_periapsis_deg=60.0, true_anomaly_deg=100.0)
    r0, v0 = o.state_vectors()
    T = 2000.0
    sol = solve_ivp(_two_body, (0, T), np.concatenate([r0, v0]), rtol=1e-12, atol=1e-6, method="DOP853")
    r, v = o.state_vectors(T)
    np.testing.assert_allclose(r, sol.y[:3, -1], atol=1e-3)
    np.testing.assert_allclose(v, sol.y[3:, -1], atol=1e-6)
    assert np.linalg.norm(r - r0) > 1e6  # (it did move)


def test_orbit_spec_refuses_non_finite_numbers():
    """[orbit] is a strict schema like every other (orbitgrasp.schema.Strict): NaN and inf refused."""
    import pydantic

    from orbitgrasp.orbit.config import OrbitSpec

    for bad in (float("inf"), float("nan")):
        with pytest.raises(pydantic.ValidationError, match="finite"):
            OrbitSpec(altitude_m=bad)


def test_cw_in_the_free_falling_frame_matches_two_body_integration():
    """The approach's prediction in orbit (CWRelativeMotion): a client 2 m from the origin of the
    free-falling, non-rotating frame W (the reference orbit's point), moving at cm/s. Over the 20 s
    of SIM's approach the CW position, velocity and acceleration in W match the two-body
    integration to a small fraction of the tidal drift, which the uniform motion misses."""
    from orbitgrasp.orbit import CWRelativeMotion

    orbit = OrbitSpec(altitude_m=500e3, inclination_deg=51.6, true_anomaly_deg=10.0)
    t0, T = 1.5, 21.5
    p0, v0 = np.array([0.9, -1.3, 1.6]), np.array([0.01, -0.02, 0.005])
    r_ref0, v_ref0 = orbit.state_vectors(t0)
    sol = solve_ivp(_two_body, (t0, T), np.concatenate([r_ref0 + p0, v_ref0 + v0]), rtol=1e-13, atol=1e-10,
                    method="DOP853", dense_output=True)
    cw = CWRelativeMotion(orbit, t0, p0, v0)
    for t in np.linspace(t0, T, 5):
        y = sol.sol(t)
        r_ref, v_ref = orbit.state_vectors(t)
        truth_p, truth_v = y[:3] - r_ref, y[3:] - v_ref
        truth_a = -MU * y[:3] / np.linalg.norm(y[:3]) ** 3 + MU * r_ref / np.linalg.norm(r_ref) ** 3
        p, v, a = cw.state(t)
        uniform = p0 + v0 * (t - t0)
        tidal = np.linalg.norm(truth_p - uniform)
        if t == T:
            assert tidal > 5e-4  # the drift being predicted (m): 0.87 mm for SIM's client
        assert np.linalg.norm(p - truth_p) <= 1e-3 * tidal + 1e-9, t
        np.testing.assert_allclose(v, truth_v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a, truth_a, rtol=0, atol=1e-3 * np.linalg.norm(truth_a))


def test_the_client_predictor_follows_the_relative_motion_it_is_given():
    """ClientMotionPredictor with relative_motion: the CoM (and the grasp frame with it) on the CW
    path instead of the straight line; the attitude is the same. Without it: the straight line."""
    import functools

    from orbitgrasp.orbit import CWRelativeMotion
    from orbitgrasp.reference import ClientMotionPredictor

    orbit = OrbitSpec(altitude_m=500e3, inclination_deg=51.6)
    I = np.diag([58.0, 60.0, 62.0])
    args = (I, np.eye(3), np.array([0.0, 0.0, -1.0]), 0.0, np.array([0.5, -1.0, 2.0]), np.array([0.0, 0.0, 0.0, 1.0]),
            np.array([0.01, 0.0, 0.0, 0.0, 0.05, 0.0]), 30.0)
    plain = ClientMotionPredictor(*args)
    orbiting = ClientMotionPredictor(*args, relative_motion=functools.partial(CWRelativeMotion, orbit))
    cw = CWRelativeMotion(orbit, 0.0, np.array([0.5, -1.0, 2.0]), np.array([0.01, 0.0, 0.0]))
    t = 20.0
    a, b = plain.grasp(t), orbiting.grasp(t)
    p, v, acc = cw.state(t)
    np.testing.assert_allclose(b.R, a.R, atol=1e-15)
    np.testing.assert_allclose(b.p - a.p, p - (np.array([0.5, -1.0, 2.0]) + t * np.array([0.01, 0, 0])),
                               atol=1e-12)
    np.testing.assert_allclose(orbiting.client(t).p, p, atol=1e-12)
    np.testing.assert_allclose(orbiting.client(t).a[:3], acc, atol=1e-15)
    assert np.linalg.norm(b.p - a.p) > 1e-4


def test_the_compiled_reference_follows_the_cw_motion_of_the_float_code():
    """In orbit the compiled approach reference (csrc/reference.hpp, CWRelativeMotion's closed form
    in C++) gives the float classes' grasp frame and approach reference to 1e-12 over the approach
    and after it; a relative motion of another kind stays in Python (None)."""
    import functools

    from orbitgrasp.control import compiled
    from orbitgrasp.orbit import CWRelativeMotion
    from orbitgrasp.reference import ApproachTrajectory, ClientMotionPredictor, CompiledApproach, JointTrajectory

    core = compiled._core
    if core is None or not getattr(core, "REFERENCE_HAS_CW", False):
        pytest.skip("orbitgrasp._core without the CW reference (rebuild: python setup.py build_ext --inplace)")
    orbit = OrbitSpec(altitude_m=500e3, inclination_deg=51.6)
    pred = ClientMotionPredictor(np.diag([58.0, 60.0, 62.0]), np.eye(3), np.array([0.0, 0.0, -1.0]), 0.3,
                                 np.array([0.5, -1.0, 2.0]), np.array([0.0, 0.0, 0.0, 1.0]),
                                 np.array([0.01, 0.0, 0.0, 0.0, 0.05, 0.0]), 40.0,
                                 relative_motion=functools.partial(CWRelativeMotion, orbit))
    tr = ApproachTrajectory(pred, np.eye(3), np.array([0.4, 0.2, 1.0]), 20.0)
    jt = JointTrajectory(np.zeros(7), np.ones(7), 20.0, 0.3)
    ca = CompiledApproach.build(core, tr, jt)
    assert ca is not None
    worst = 0.0
    for t in np.linspace(0.3, 35.0, 97):
        f, c, g = tr(t), ca(t)[0], ca.grasp(t)
        e = pred.grasp(t)
        for a, b in ((f.R, c.R), (f.p, c.p), (f.v, c.v), (f.a, c.a), (e.R, g.R), (e.p, g.p), (e.v, g.v), (e.a, g.a)):
            worst = max(worst, float(np.abs(a - b).max()))
    assert worst <= 1e-12
    # (the test can fail: without the CW motion the reference is off by the tidal drift)
    straight = ClientMotionPredictor(np.diag([58.0, 60.0, 62.0]), np.eye(3), np.array([0.0, 0.0, -1.0]), 0.3,
                                     np.array([0.5, -1.0, 2.0]), np.array([0.0, 0.0, 0.0, 1.0]),
                                     np.array([0.01, 0.0, 0.0, 0.0, 0.05, 0.0]), 40.0)
    assert np.abs(straight.grasp(20.0).p - ca.grasp(20.0).p).max() > 1e-5


def test_the_compiled_gravity_gradient_batch_is_the_formula():
    """csrc/orbit.hpp (the Basilisk plant's torques in one call) gives gravity_gradient_torque's
    torques of each body (principal inertia, its rotation) in world and body-frame axes, writes the
    latter to the given addresses, and refuses a body at the central body's centre."""
    from orbitgrasp.control import compiled

    batch = getattr(compiled._core, "gravity_gradient_batch", None)
    if batch is None:
        pytest.skip("orbitgrasp._core without gravity_gradient_batch (rebuild: python setup.py build_ext --inplace)")
    rng = np.random.default_rng(5)
    nb, bodies = 6, np.array([1, 2, 4, 5])
    mu, r_ref = 3.986004418e14, np.array([4.1e6, -3.2e6, 4.4e6])
    xipos = rng.normal(size=(nb, 3))
    ximat = Rotation.random(nb, random_state=7).as_matrix().reshape(nb, 9)
    principal = rng.uniform(1.0, 300.0, size=(len(bodies), 3))
    iframe = Rotation.random(len(bodies), random_state=8).as_matrix()
    world, site = np.zeros((len(bodies), 3)), np.zeros((len(bodies), 3))
    out = [np.zeros(3) for _ in bodies]
    peak = batch(mu, r_ref, xipos, ximat, bodies, principal, iframe, world, site, [o.ctypes.data for o in out])
    for k, b in enumerate(bodies):
        Ri = ximat[b].reshape(3, 3)
        tau_p = gravity_gradient_torque(mu, r_ref + xipos[b], np.diag(principal[k]), Ri)
        np.testing.assert_allclose(world[k], Ri @ tau_p, rtol=1e-12, atol=1e-12 * np.abs(tau_p).max())
        np.testing.assert_allclose(site[k], iframe[k] @ tau_p, rtol=1e-12, atol=1e-12 * np.abs(tau_p).max())
        np.testing.assert_array_equal(out[k], site[k])
    assert peak == pytest.approx(np.linalg.norm(world, axis=1).max(), rel=1e-12)
    with pytest.raises(ValueError, match="positive and finite"):
        batch(mu, -xipos[1], xipos, ximat, bodies[:1], principal[:1], iframe[:1], world[:1], site[:1], [])
