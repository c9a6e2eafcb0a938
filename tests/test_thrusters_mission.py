"""On/off thrusters in the mission (issue 17): the scenario wiring, the plant's actuators, both
mission loops, the pulse metrics, the shipped ``sim_pulsed`` scenario and the ``pulsed`` variant.
(The layouts, allocation and modulation alone: tests/test_actuation.py.)"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from orbitgrasp.actuation.pulsed import PulsedThrusters, _pulse_starts
from orbitgrasp.errors import ScenarioError, ThrusterLayoutError
from orbitgrasp.mission import build_plant, run_mission
from orbitgrasp.scenario import load_scenario

PULSED = {"servicer": {"thrusters": {"model": "pulsed", "layout": "sim"}}}


@pytest.fixture(scope="module")
def pulsed():
    return load_scenario("sim", PULSED)


# --------------------------------------------------------------------------------------------
# scenario wiring


def test_ideal_is_the_default_and_pulsed_needs_a_layout():
    s = load_scenario("sim")
    assert s.spec.servicer.thrusters.model == "ideal" and s.thruster_layout is None
    with pytest.raises(ScenarioError, match="servicer.thrusters.*needs a layout"):
        load_scenario("sim", {"servicer": {"thrusters": {"model": "pulsed"}}})
    with pytest.raises(ScenarioError, match="for model = 'pulsed'"):
        load_scenario("sim", {"servicer": {"thrusters": {"layout": "sim"}}})
    with pytest.raises(ScenarioError, match="servicer.thrusters.layout.*no 'nope'"):
        load_scenario("sim", {"servicer": {"thrusters": {"model": "pulsed", "layout": "nope"}}})


def test_the_hold_off_settings_go_together_and_only_with_pulsed_thrusters():
    s = load_scenario("sim_pulsed")
    t = s.spec.servicer.thrusters
    assert (t.post_grasp_hold_off_s, t.post_grasp_hold_off_fraction) == (2.0, 0.5)
    with pytest.raises(ScenarioError, match="go together"):
        load_scenario("sim_pulsed", {"servicer": {"thrusters": {"post_grasp_hold_off_s": None}}})
    with pytest.raises(ScenarioError, match="hold-off and the dump are for model = 'pulsed'"):
        load_scenario("sim", {"servicer": {"thrusters": {"post_grasp_hold_off_s": 5.0, "post_grasp_hold_off_fraction": 0.5}}})
    with pytest.raises(ScenarioError, match="post_grasp_hold_off_s"):
        load_scenario("sim_pulsed", {"servicer": {"thrusters": {"post_grasp_hold_off_s": 0.0}}})


def test_a_layout_table_in_the_scenario_and_its_errors():
    table = {"layout": "pods12", "max_force_N": 10.0, "min_on_time_s": 0.02, "valve_period_s": 0.1, "isp_s": 220.0}
    s = load_scenario("sim", {"servicer": {"thrusters": {"model": "pulsed", "layout": table}}})
    assert s.thruster_layout.count == 12 and np.all(s.thruster_layout.max_force == 10.0)
    # on the scenario's base: the pods sit 0.1 m out from its box
    assert np.max(np.abs(s.thruster_layout.positions[:, 0])) == pytest.approx(0.575 + 0.1)
    with pytest.raises(ScenarioError, match="servicer.thrusters.layout.max_force_N"):
        load_scenario("sim", {"servicer": {"thrusters": {"model": "pulsed", "layout": {**table, "max_force_N": -1.0}}}})
    # a valve period that is not a whole number of control periods
    s = load_scenario("sim", {"servicer": {"thrusters": {"model": "pulsed", "layout": {**table, "valve_period_s": 0.1005}}}})
    with pytest.raises(ThrusterLayoutError, match="whole number of control periods"):
        PulsedThrusters(s.thruster_layout, 0.001)


def test_an_unusable_layout_in_a_scenario_is_refused_with_exit_2(tmp_path, capsys):
    from orbitgrasp.cli import main

    # every thruster pushes +x: no force along -x (and more)
    p = tmp_path / "bad.toml"
    rows = "\n".join(
        f"[[servicer.thrusters.layout.thruster]]\nposition_m = [0.0, {y}, {z}]\ndirection = [1.0, 0.0, 0.0]\n"
        "max_force_N = 22.0\nmin_on_time_s = 0.02\nvalve_period_s = 0.1\nisp_s = 220.0\n"
        for y, z in ((1, 0), (-1, 0), (0, 1), (0, -1)))
    p.write_text(f'extends = "sim"\nname = "bad"\n[servicer.thrusters]\nmodel = "pulsed"\n'
                 f'[servicer.thrusters.layout]\nlayout = "custom"\n{rows}')
    with pytest.raises(ThrusterLayoutError) as e:
        load_scenario(p)
    assert e.value.axis == "-fx"
    assert main(["run", str(p), "--out", str(tmp_path / "run"), "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "-x" in err and "Traceback" not in err


def test_the_torque_qp_box_comes_from_the_layout(pulsed):
    from orbitgrasp.actuation import layout_torque_box
    from orbitgrasp.control.unified import UnifiedController

    lay = pulsed.thruster_layout
    box = pulsed.thruster_torque_box
    auth = lay.authority()
    force = 0.5 * np.array([min(auth[f"+f{a}"], auth[f"-f{a}"]) for a in "xyz"])
    np.testing.assert_allclose(box, layout_torque_box(lay, force))
    # a weak layout: its box (not [qp] tau_b_max_Nm) bounds eq. (25)
    weak = load_scenario("sim", {"servicer": {"thrusters": {"model": "pulsed", "layout": {
        "layout": "pods16", "max_force_N": 1.0, "min_on_time_s": 0.02, "valve_period_s": 0.1, "isp_s": 220.0}}}})
    ctrl = UnifiedController.from_scenario(weak)
    assert np.all(weak.thruster_torque_box < 15.0)
    np.testing.assert_allclose(ctrl.torque_qp.tau_b_max, weak.thruster_torque_box)


# --------------------------------------------------------------------------------------------
# the plant


@pytest.mark.parametrize("form", ["sites", "resultant"])
def test_each_thruster_pushes_along_its_axis_at_its_site(pulsed, form):
    """With valve i open alone, MuJoCo's actuator force on the base's free joint is column i of
    the layout's B (rotated to world axes for the force; torque in base axes), at any attitude:
    with one motor per thruster site ("sites") and with the six wrench motors ("resultant")."""
    plant = build_plant(pulsed, thruster_actuators=form)
    lay = pulsed.thruster_layout
    m, d = plant.model, plant.data
    assert m.nu == (lay.count if form == "sites" else 6)
    # a turned base: the force follows its axes
    plant.data.qpos[3:7] = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    mujoco.mj_forward(m, d)
    R = plant.base_pose()[0]
    for i in (0, 5, 11):
        u = np.zeros(lay.count)
        u[i] = lay.max_force[i]
        plant.set_thrust(u)
        mujoco.mj_forward(m, d)
        f_world, tau_base = d.qfrc_actuator[0:3], d.qfrc_actuator[3:6]
        np.testing.assert_allclose(R.T @ f_world, lay.B[:3, i] * u[i], atol=1e-9)
        # (the free joint's torque dofs: about the base origin, base axes, as B)
        np.testing.assert_allclose(tau_base, lay.B[3:, i] * u[i], atol=1e-9)
        np.testing.assert_allclose(plant.applied.base_force, lay.B[:3, i] * u[i])
        assert np.all(d.qfrc_actuator[6:] == 0.0)  # (nothing on the arm, the wheels, the client)


def test_the_resultant_form_flies_the_same_as_one_motor_per_site(pulsed):
    """The six wrench motors on the base site are the per-site motors, exactly: the same
    generalized force for random valve patterns, and the same trajectory over 300 RK4 steps of a
    turning, translating stack with the valves switching (to rounding: 1e-12 of the state)."""
    lay = pulsed.thruster_layout
    plants = [build_plant(pulsed, thruster_actuators=f) for f in ("sites", "resultant")]
    rng = np.random.default_rng(3)
    for p in plants:
        p.data.qvel[0:6] = [0.01, -0.02, 0.005, 0.05, -0.03, 0.08]  # (the base moving and turning)
        mujoco.mj_forward(p.model, p.data)
    for k in range(300):
        if k % 7 == 0:
            u = np.where(rng.random(lay.count) < 0.4, lay.max_force, 0.0)
            for p in plants:
                p.set_thrust(u)
        for p in plants:
            mujoco.mj_forward(p.model, p.data)
        a, b = (p.data.qfrc_actuator for p in plants)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))
        for p in plants:
            p.step()
    a, b = plants
    moved = np.abs(a.data.qvel[0:6] - [0.01, -0.02, 0.005, 0.05, -0.03, 0.08]).max()
    assert moved > 1e-3, moved  # (the thrusters changed the base's motion)
    np.testing.assert_allclose(b.data.qpos, a.data.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.data.qvel, a.data.qvel, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="thruster_actuators"):
        build_plant(pulsed, thruster_actuators="plumes")


def test_the_commanded_base_wrench_is_not_applied(pulsed):
    from orbitgrasp.ports import Command

    plant = build_plant(pulsed)
    plant.apply(Command(np.array([50.0, 0, 0]), np.array([0, 10.0, 0]), np.zeros(plant.n), np.zeros(plant.r)))
    assert np.all(plant.data.qfrc_applied[0:6] == 0.0)
    assert np.all(plant.applied.base_force == 0.0) and np.all(plant.applied.base_torque == 0.0)


# --------------------------------------------------------------------------------------------
# the mission


@pytest.fixture(scope="module")
def short_runs(pulsed):
    """SIM with the default layout through capture and 1.5 s after, both loops."""
    return {loop: run_mission(pulsed, duration=21.5, loop=loop) for loop in ("python", "compiled")}


@pytest.mark.slow
def test_both_loops_fly_the_same_pulsed_mission(short_runs):
    a, b = short_runs["python"], short_runs["compiled"]
    assert a.captured and b.captured
    assert a.metrics["mission_loop"] == "python" and b.metrics["mission_loop"] == "compiled"
    assert b.metrics["compiled_loop_steps"] > 0.9 * 21500
    assert set(a.log) == set(b.log)
    for name in a.log:
        x, y = a.log[name], b.log[name]
        if name == "saturated":
            assert np.mean(x != y) <= 0.002
            continue
        scale = max(float(np.max(np.abs(x))), 1e-12)
        # (the thrusters' impulse: per step in the Python loop, per block by the trapezoidal
        # rule in the compiled one: 1e-5 of the column)
        rtol = 1e-5 if name.startswith("impulse_") else 1e-8
        assert float(np.max(np.abs(x - y))) <= rtol * scale + 1e-12, name
    for key in ("thruster_pulses", "propellant_kg", "total_impulse_Ns", "valve_periods"):
        assert a.metrics[key] == pytest.approx(b.metrics[key], rel=1e-9), key


@pytest.mark.slow
def test_the_log_shows_what_the_valves_did(short_runs, pulsed):
    r = short_runs["compiled"]
    lay = pulsed.thruster_layout
    thrust = r.log["thrust"]
    assert thrust.shape[1] == lay.count
    # every thrust is 0 or f_max; the base wrench is B times it
    assert np.all((thrust == 0) | (thrust == lay.max_force))
    np.testing.assert_allclose(np.hstack([r.log["base_force"], r.log["base_torque"]]), thrust @ lay.B.T, atol=1e-9)
    assert r.metrics["thruster_pulses"] > 0 and r.metrics["propellant_kg"] > 0


@pytest.mark.slow
def test_thruster_impulses_close_the_momentum_balance(short_runs):
    """Between log rows the total linear and angular momentum change by the thrusters' impulse
    columns (the only external actuators): the plant applies what the log says."""
    log = short_runs["compiled"].log
    dP = np.diff(log["momentum_linear"], axis=0)
    dL = np.diff(log["momentum_angular"], axis=0)
    JP, JL = log["impulse_base_force"][1:], log["impulse_angular_com"][1:]
    assert np.abs(JP).max() > 0.1  # (the thrusters fired)
    # (the trapezoidal rule over the compiled loop's blocks: 1e-5 of the largest row)
    np.testing.assert_allclose(dP, JP, atol=1e-5 * np.abs(JP).max() + 1e-9)
    np.testing.assert_allclose(dL, JL, atol=1e-4 * np.abs(JL).max() + 1e-9)


@pytest.mark.slow
def test_pulse_metrics_are_what_the_periods_say(short_runs, pulsed):
    r = short_runs["compiled"]
    m = r.metrics
    lay = pulsed.thruster_layout
    assert m["thrusters"] == "pulsed"
    assert m["valve_periods"] == math.ceil(21.5 / lay.valve_period)
    # propellant = impulse / (Isp g0) with one Isp
    assert m["propellant_kg"] == pytest.approx(m["total_impulse_Ns"] / (220.0 * 9.80665), rel=1e-12)
    # the logged thrust integrates to the total impulse (rows every 10 ms, pulses whole ms:
    # within one row's impulse per pulse)
    dt_row = float(np.median(np.diff(r.log["t"])))
    logged = float(r.log["thrust"].sum()) * dt_row
    assert abs(logged - m["total_impulse_Ns"]) <= m["thruster_pulses"] * 22.0 * dt_row
    assert 0 < m["thruster_duty_cycle_mean"] <= m["thruster_duty_cycle_max"] <= 1


def test_the_post_grasp_hold_off_begins_after_a_quiet_time_and_raises_the_arming_level(pulsed):
    """set_hold_off: no pulse for quiet_s (from the call or the end of the last pulse) -> the
    arming level becomes the hold-off's from the next period start on; pulses before that restart
    the quiet time; after it, a command below the new level fires nothing, one above it fires."""
    lay = pulsed.thruster_layout  # (SIM's default layout: 0.1 s valve period)
    p = PulsedThrusters(lay, 0.001, 0.01)
    P, T = p.P, lay.valve_period
    p.set_deadband(0.1)
    p.set_hold_off(0, 0.5, 0.5)
    k = 0

    def period(force):
        nonlocal k
        p.new_period(k, k * 0.001, np.asarray(force, float), np.zeros(3))
        k += P
        return p.periods[-1][4]

    for _ in range(3):  # firing: the quiet time has not begun
        assert period([30.0, 0, 0]).any()
    fired_end = k - P + int(np.rint(p.periods[-1][4].max() / 0.001))
    while p.hold_off_time is None:
        assert not period([0.0, 0, 0]).any()
        assert k < 10 * P * 10
    # the first period that starts at least 0.5 s after the last pulse ended
    start = round(p.hold_off_time / 0.001)
    assert start >= fired_end + 500 and start - P < fired_end + 500
    # 8 N along x: two 4 N shares (18 % of f_max): armed at 10 % before, nothing now
    assert not any(period([8.0, 0, 0]).any() for _ in range(5))
    assert period([40.0, 0, 0]).any()  # (two 20 N shares: above 50 %)
    q = PulsedThrusters(lay, 0.001, 0.01)
    q.set_deadband(0.1)
    assert q.new_period(0, 0.0, np.array([8.0, 0, 0]), np.zeros(3)).any()  # (without the hold-off it fires)
    assert q.metrics(1.0)["thruster_hold_off_time_s"] is None
    assert p.metrics(k * 0.001)["thruster_hold_off_time_s"] == p.hold_off_time


def test_pulse_starts_count_contiguous_openings():
    T = 0.1
    tau = np.array([[0.1, 0.02, 0.0], [0.1, 0.0, 0.05], [0.03, 0.02, 0.1], [0.0, 0.0, 0.1]])
    s = _pulse_starts(tau, T)
    # thruster 0: one pulse held open into the third period; 1: two; 2: closed at 0.05 s of
    # period 1, so the opening of period 2 (held to the end) is a second pulse
    assert s.sum(axis=0).tolist() == [1, 2, 2]
    assert s[:, 0].tolist() == [True, False, False, False]


# --------------------------------------------------------------------------------------------
# the shipped scenario and its noisy twin (issue 17's goals)


@pytest.fixture(scope="module")
def shipped():
    return {name: run_mission(load_scenario(name)) for name in ("sim_pulsed", "hard/pulsed_noise")}


@pytest.mark.slow
def test_sim_pulsed_meets_the_goals(shipped):
    m = shipped["sim_pulsed"].metrics
    assert m["captured"] and m["thrusters"] == "pulsed"
    assert m["approach_max_ee_position_error_m"] <= 1e-4
    assert m["approach_max_ee_orientation_error_deg"] <= 1e-2
    assert m["post_grasp_max_force_ratio"] <= 1.03 and m["post_grasp_max_torque_ratio"] <= 1.03
    assert m["thruster_torque_period_max_Nm"] <= 15.0
    assert m["post_grasp_stack_settled"]
    assert m["propellant_kg"] > 0 and m["total_impulse_Ns"] > 0
    assert m["mission_loop"] == "compiled"


@pytest.mark.slow
def test_sim_pulsed_joints_settle_within_one_and_a_half_times_the_ideal(shipped):
    """With the momentum dump at the start of the post-grasp hold-off (docs/assumptions.md
    Sec. 15): the dump fired, left less than its tolerance, and no valve opened after it; so the
    coasting base carries no momentum around the held client and the joints stay settled (without
    the dump the transient's ~1 N s kept them above 0.1 deg/s to the end)."""
    m = shipped["sim_pulsed"].metrics
    assert m["thruster_hold_off_time_s"] is not None and m["thruster_pulses_per_s_at_rest"] == 0.0
    assert m["thruster_dump_rounds"] >= 1 and m["thruster_dump_residual_Ns"] <= 2 * 22.0 * 0.001
    end = m["thruster_dump_end_s"]
    assert end is not None and end < m["capture_time_s"] + 1.5 * 8.6  # (over before the joints must be settled)
    ideal = 8.6  # s: SIM with ideal thrusters (the README's table)
    assert m["post_grasp_settling_time_s"] is not None and m["post_grasp_settling_time_s"] <= 1.5 * ideal


@pytest.mark.slow
def test_both_loops_fly_the_same_momentum_dump(shipped):
    """The dump reads the measurement at valve-period starts in both mission loops: the Python
    loop's first 26 s (through the dump, t = 23.85 to 25.9 s) are the compiled loop's."""
    a = run_mission(load_scenario("sim_pulsed"), duration=26.0, loop="python")
    b = shipped["sim_pulsed"]
    assert a.metrics["mission_loop"] == "python" and a.metrics["thruster_dump_rounds"] >= 1
    assert a.metrics["thruster_dump_end_s"] == b.metrics["thruster_dump_end_s"]
    assert a.metrics["thruster_dump_residual_Ns"] == pytest.approx(b.metrics["thruster_dump_residual_Ns"], rel=1e-6)
    rows = len(a.log["t"])
    assert np.array_equal(a.log["t"], b.log["t"][:rows])
    assert np.array_equal(a.log["thrust"], b.log["thrust"][:rows])
    for key in ("base_twist", "dq", "q"):
        assert np.allclose(a.log[key], b.log[key][:rows], rtol=0, atol=1e-9), key


@pytest.mark.slow
def test_pulsed_with_sensor_noise_is_captured_and_quiet_at_rest(shipped):
    m = shipped["hard/pulsed_noise"].metrics
    assert m["captured"] and m["post_grasp_stack_settled"]
    assert m["thruster_pulses_per_s_at_rest"] is not None and m["thruster_pulses_per_s_at_rest"] <= 2.0
    assert m["thruster_dump_rounds"] >= 1 and m["post_grasp_settled"]  # (the dump on noisy measurements)


def test_the_pulsed_variant_takes_sim_pulsed_settings():
    from orbitgrasp.control.variants import pulsed_overrides
    from orbitgrasp.scenario import merge

    over = pulsed_overrides()
    assert over["servicer"]["thrusters"]["model"] == "pulsed" and "name" not in over
    s = load_scenario("hil", merge({}, over))
    assert s.thruster_layout is not None and s.spec.qp.post_grasp_Q_tau_b == 1.0
    # the pods on HIL's own base
    assert np.max(np.abs(s.thruster_layout.positions[:, 0])) == pytest.approx(s.servicer.base.half_extents[0] + 0.1)
