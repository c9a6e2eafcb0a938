"""Gain-tuning analysis (paper Sec. IV, footnote 3): linearized closed loops of T1 and T2."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import brentq

from orbitgrasp.studies import tune
from orbitgrasp.control.law import TaskReference, double_diagonalization_damping
from orbitgrasp.control.unified import PhaseGains, UnifiedController, check_sampling_stability, config_from_scenario
from orbitgrasp.model.dynamics import ServicerDynamics
from orbitgrasp.model.pinocchio_model import build_servicer_model

from conftest import six_joint_servicer

SAMPLES = 401  # coarse time grids: the tests check modes and metrics, not pictures


@pytest.fixture(scope="module")
def sim_report(sim):
    return tune.analyse(sim, samples=SAMPLES)


@pytest.fixture(scope="module")
def hil_report(hil):
    return tune.analyse(hil, samples=SAMPLES)


@pytest.mark.parametrize("which", ["sim_report", "hil_report"])
def test_approach_t2_modes_all_have_the_dd_damping_ratio(which, request):
    rp = request.getfixturevalue(which)
    for cfg in tune.CONFIGURATIONS:
        ta = rp.get("approach", cfg, "T2")
        assert len(ta.modes) == rp.n
        np.testing.assert_allclose([m.zeta for m in ta.modes], 0.7, atol=1e-8)
        assert all(not m.overdamped for m in ta.modes)
        # the modes are sorted by frequency
        assert all(a.w_n <= b.w_n for a, b in zip(ta.modes, ta.modes[1:]))


def test_sim_slowest_joint_mode_is_the_slow_base_motion(sim_report):
    # Lambda_nn is large (moving a joint with the end effector held moves the whole base):
    # the slowest T2 mode of the approach is ~0.15 rad/s (a ~40 s period).
    w = sim_report.get("approach", "initial", "T2").modes[0].w_n
    assert 0.1 < w < 0.2


@pytest.mark.parametrize("which", ["sim_report", "hil_report"])
def test_post_grasp_lambda_nn_is_load_independent(which, request):
    rp = request.getfixturevalue(which)
    for cfg in tune.CONFIGURATIONS:
        L_app = rp.get("approach", cfg, "T2").Lambda
        L_post = rp.get("post-grasp", cfg, "T2").Lambda
        np.testing.assert_allclose(L_post, L_app, rtol=1e-9, atol=1e-9 * np.abs(L_app).max())
        assert rp.load_independence[cfg] < 1e-9
        # ... while the client does change the end-effector inertia
        Le_app = rp.get("approach", cfg, "T1").Lambda
        Le_post = rp.get("post-grasp", cfg, "T1").Lambda
        assert np.linalg.eigvalsh(Le_post).max() > 10 * np.linalg.eigvalsh(Le_app).max()


def test_sim_approach_t1_sampling_ratio(sim, sim_report):
    for cfg in tune.CONFIGURATIONS:
        rho = sim_report.get("approach", cfg, "T1").rho
        assert 0 < rho < 2
    # the same number as the controller's own start-up check (free wheels: a 1e-5 difference)
    sm = build_servicer_model(sim.servicer)
    q = sm.configuration(sim.base_position0, pin.Quaternion(sim.base_rotation0).coeffs(), sim.q0_arm)
    terms = ServicerDynamics(sm).evaluate(q, np.zeros(sm.nv))
    rho_ctrl = check_sampling_stability(terms, sim.gains_approach.K_De, sim.spec.simulation.control_period_s, "approach")
    assert sim_report.get("approach", "initial", "T1").rho == pytest.approx(rho_ctrl, rel=1e-3)


def test_critically_damped_toy_step_matches_the_analytic_response():
    m, k = 2.0, 8.0
    w = math.sqrt(k / m)
    d = 2.0 * math.sqrt(k * m)  # zeta = 1
    sr = tune.step_response([[m]], [[d]], [[k]], duration=10.0, samples=4001)
    t = sr.t
    y = 1.0 - (1.0 + w * t) * np.exp(-w * t)
    np.testing.assert_allclose(sr.x[:, 0, 0], y, atol=1e-10)
    np.testing.assert_allclose(sr.error[:, 0, 0], 1.0 - y, atol=1e-10)
    f = lambda tt, lev: 1.0 - (1.0 + w * tt) * math.exp(-w * tt) - lev
    t10, t90 = brentq(f, 1e-9, 10, args=(0.1,)), brentq(f, 1e-9, 10, args=(0.9,))
    assert sr.rise_time[0] == pytest.approx(t90 - t10, rel=1e-4)
    assert sr.overshoot_pct[0] == pytest.approx(0.0, abs=1e-9)
    t_s = brentq(f, 1e-9, 10, args=(0.98,))
    assert sr.settling_time[0] == pytest.approx(t_s, rel=1e-4)
    (mode,) = tune.quadratic_modes([[m]], [[d]], [[k]])
    assert mode.w_n == pytest.approx(w, rel=1e-6) and mode.zeta == pytest.approx(1.0, abs=1e-6)


def test_toy_impulse_and_underdamped_step():
    # impulse of the critically damped toy: x = t exp(-w t), peak 1/(w e) at t = 1/w, F(0) = d
    m, k = 2.0, 8.0
    w, d = 2.0, 8.0
    ir = tune.impulse_response([[m]], [[d]], [[k]], duration=20.0, samples=8001)
    np.testing.assert_allclose(ir.x[:, 0, 0], ir.t * np.exp(-w * ir.t), atol=1e-10)
    assert ir.peak_displacement[0] == pytest.approx(1.0 / (w * math.e), rel=1e-5)
    assert ir.peak_time[0] == pytest.approx(1.0 / w, abs=5e-3)
    assert ir.peak_force[0] == pytest.approx(d, rel=1e-9)
    # an under-damped step: overshoot exp(-pi zeta / sqrt(1 - zeta^2))
    zeta = 0.3
    sr = tune.step_response([[1.0]], [[2 * zeta * 3.0]], [[9.0]], duration=10.0, samples=20001)
    assert sr.overshoot_pct[0] == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-5)
    (mode,) = tune.quadratic_modes([[1.0]], [[2 * zeta * 3.0]], [[9.0]])
    assert mode.w_n == pytest.approx(3.0) and mode.zeta == pytest.approx(zeta)


def test_overdamped_pairs_of_a_proportional_system_are_recovered():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 5))
    Lam = A @ A.T + 5 * np.eye(5)
    K = np.diag(rng.uniform(5, 50, size=5))
    zetas = np.array([0.5, 1.5, 2.0, 3.0, 0.9])
    D = double_diagonalization_damping(Lam, K, zetas)
    modes = tune.quadratic_modes(Lam, D, K)
    w_ref = np.sqrt(np.sort(np.real(np.linalg.eigvals(np.linalg.solve(Lam, K)))))
    np.testing.assert_allclose([m.w_n for m in modes], w_ref, rtol=1e-8)
    # DD gives its i-th mode (by increasing stiffness, i.e. frequency) the ratio zetas[i]
    np.testing.assert_allclose([m.zeta for m in modes], zetas, rtol=1e-7)
    for md in modes:
        assert md.overdamped == (md.zeta > 1)
        if md.overdamped:
            assert md.shape_match > 0.999
            s1, s2 = (p.real for p in md.poles)
            assert s1 * s2 == pytest.approx(md.w_n**2) and -(s1 + s2) == pytest.approx(2 * md.zeta * md.w_n)


def test_report_text_names_every_phase_configuration_and_task(sim_report, hil_report):
    for rp in (sim_report, hil_report):
        text = tune.format_report(rp)
        assert f"scenario '{rp.scenario}'" in text
        for phase in tune.PHASES:
            for cfg in tune.CONFIGURATIONS:
                assert f"== {phase} | {cfg} configuration" in text
        assert text.count("T1 end effector:") == 4 and text.count("T2 joints:") == 4
        assert text.count("rho = dt * max eig") == 8
        for label in tune.T1_LABELS + tuple(f"q{i + 1}" for i in range(rp.n)):
            assert f"| {label} " in text
        assert "load independence" in text


def test_any_number_of_joints(hil, tmp_path):
    """A 6-joint arm (no n = 7 anywhere): T2 is 6x6, DD still gives 0.7, the figure draws."""
    n = 6
    servicer = six_joint_servicer(hil)

    def cut(g):
        return dataclasses.replace(g, K_Pn=g.K_Pn[:n], K_Dn=None if g.K_Dn is None else g.K_Dn[:n],
                                   dd_scale=g.dd_scale[:n])

    sc = dataclasses.replace(hil, servicer=servicer, q0_arm=hil.q0_arm[:n], q_grasp=hil.q_grasp[:n],
                             gains_approach=cut(hil.gains_approach), gains_post=cut(hil.gains_post))
    rp = tune.analyse(sc, samples=201)
    assert rp.n == n
    for cfg in tune.CONFIGURATIONS:
        ta = rp.get("approach", cfg, "T2")
        assert ta.Lambda.shape == (n, n) and len(ta.modes) == n and ta.step.x.shape[1:] == (n, n)
        np.testing.assert_allclose([m.zeta for m in ta.modes], 0.7, atol=1e-8)
    assert "| q6 " in tune.format_report(rp) and "| q7 " not in tune.format_report(rp)
    path = tune.fig_tune(rp, tmp_path / "tune.png")
    assert path.is_file() and path.stat().st_size > 10_000


def test_linearization_matches_the_nonlinear_closed_loop(hil):
    """A 0.01 rad joint step under the HIL post-grasp T2 gains (explicit K_Dn plus the base
    damping projected into the end-effector nullspace), flown for 1 s by the real controller on
    the wheels-locked servicer and an ideal plant (eq. 1 with RK4), follows the linear model."""
    spec = importlib.util.spec_from_file_location(
        "pinocchio_plant", Path(__file__).resolve().parents[1] / "examples" / "pinocchio_plant.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)

    g = hil.gains_post
    gains = PhaseGains(K_Pe=hil.gains_approach.K_Pe, K_De=hil.gains_approach.K_De, K_Pn=g.K_Pn, K_Dn=g.K_Dn,
                       dd_ratio=g.dd_ratio, dd_scale=g.dd_scale, base_damping=g.base_damping)
    cfg = dataclasses.replace(config_from_scenario(hil), approach=gains)
    ctrl = UnifiedController(hil.servicer.with_wheels_locked(), hil.client, cfg)
    sm = ctrl.model
    q0 = sm.configuration(hil.base_position0, pin.Quaternion(hil.base_rotation0).coeffs(), hil.q0_arm)
    plant = example.PinocchioPlant(sm.model, q0, np.zeros(sm.nv))
    ee0 = ctrl._dyn_s.ee_placement(q0)
    amp, axis = 0.01, 1
    j_off = np.zeros(sm.n)
    j_off[axis] = amp
    ref = TaskReference(R_e=ee0.rotation, p_e=ee0.translation, v_e=np.zeros(6), a_e=np.zeros(6),
                        q_n=hil.q0_arm + j_off, dq_n=np.zeros(sm.n), ddq_n=np.zeros(sm.n))
    ctrl.set_reference(lambda t: ref)
    client = (hil.client_position0, pin.Quaternion(hil.client_rotation0).coeffs(), hil.client_twist0)
    dt, T = 1e-3, 1.0
    Q = []
    for k in range(int(round(T / dt)) + 1):
        Q.append(plant.q[7 : 7 + sm.n] - hil.q0_arm)
        plant.step(ctrl.step(plant.measurement(k * dt, sm.n, client)).generalized(), dt)
    t = np.arange(len(Q)) * dt

    ta = tune.analyse(hil, samples=11).get("post-grasp", "initial", "T2")
    sr = tune.step_response(ta.Lambda, ta.D, ta.K, duration=T, samples=len(t))
    pred = amp * np.array([np.interp(t, sr.t, sr.x[:, j, axis]) for j in range(sm.n)]).T
    Q = np.array(Q)
    assert np.abs(Q).max() > 0.05 * amp  # it moved
    assert np.abs(Q - pred).max() < 1e-3 * amp  # measured: 2e-4 (the nonlinearity of a 0.01 rad step)
