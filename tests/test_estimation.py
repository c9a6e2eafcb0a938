"""The estimator feed of [sensors.flight] (sensing/feed.py) in the mission: what the controller
gets, both loops, the log's estimate columns and the sim_flight goals."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.errors import ScenarioError
from orbitgrasp.mission import build_plant, build_sensors, run_mission
from orbitgrasp.control.unified import UnifiedController
from orbitgrasp.scenario import load_scenario
from orbitgrasp.sensing.feed import FlightSensorModel, encoder_rate_sigma
from orbitgrasp.sensing.models import JointEncoders
from orbitgrasp.spatial import rotation_from_quat_xyzw


def _flight(sensors: dict | None = None, flight: dict | None = None):
    over = {"sensors": dict(sensors or {})}
    if flight:
        over["sensors"]["flight"] = flight
    return load_scenario("sim_flight", overrides=over)


def test_flight_sensing_refuses_the_white_noise_it_replaces():
    """The estimators give the base attitude and rate and the client state: white noise or a
    step delay on those as well is a scenario error naming the fields."""
    with pytest.raises(ScenarioError, match="client_position_noise_m"):
        _flight({"client_position_noise_m": 0.001})
    with pytest.raises(ScenarioError, match="delay_steps"):
        _flight({"delay_steps": 1})
    with pytest.raises(ScenarioError, match="unknown|extra|not permitted"):
        _flight(flight={"client_pose": {"rate": 5.0}})
    sc = _flight({"base_position_noise_m": 1e-4})  # what it does not replace still applies
    assert sc.spec.sensors.base_position_noise_m == 1e-4


def test_encoders_at_another_rate_than_the_control_rate_are_refused():
    sc = _flight(flight={"joint_encoders": {"rate_hz": 500.0}})
    ctrl = UnifiedController.from_scenario(sc)
    with pytest.raises(ScenarioError, match="joint_encoders"):
        build_sensors(sc, ctrl)


def test_encoder_rate_sigma_is_the_drive_s_rate_error():
    """The white rate sigma the feed gives the controller equals the spread of the encoder
    model's own filtered difference at rest (within 10 %)."""
    dt = 1e-3
    for enc in (JointEncoders(), JointEncoders(velocity_gear_ratio=100.0)):
        proc = enc.process(np.random.default_rng(3))
        v = np.array([s.values["velocity"] for k in range(20000) for s in proc.step(k * dt, np.full(7, 0.3))])
        assert abs(np.std(v[1000:]) / encoder_rate_sigma(enc, dt) - 1.0) < 0.1


def _feed(sc):
    ctrl = UnifiedController.from_scenario(sc)
    plant = build_plant(sc)
    feed = build_sensors(sc, ctrl)
    assert isinstance(feed, FlightSensorModel)
    m = plant.measure()
    feed.start(m)
    return ctrl, plant, feed, m


def test_the_controller_gets_the_estimates_not_the_truth():
    """After the pre-mission tracking the controller's client pose is the filter's (not the
    truth, but close to it), its base attitude is the attitude filter's mean (held error), and
    the filters converged from their wrong initial guesses."""
    sc = load_scenario("sim_flight")
    ctrl, plant, feed, m = _feed(sc)
    feed.sync(m)
    seen = feed.apply(m)
    est = feed.client.estimate(m.t, covariance=False)
    assert np.allclose(seen.client_position, est.position) and np.allclose(seen.client_twist, est.twist)
    dp = np.linalg.norm(seen.client_position - m.client_position)
    assert 1e-6 < dp < 2e-3
    R_seen, R_true = rotation_from_quat_xyzw(seen.base_quaternion), rotation_from_quat_xyzw(m.base_quaternion)
    R_est, _ = feed._base_mean(m.t)
    assert np.linalg.norm(pin.log3(R_seen.T @ R_est)) < 1e-9
    err = np.linalg.norm(pin.log3(R_seen.T @ R_true))
    assert 1e-8 < err < math.radians(100 / 3600)  # arcseconds, not the 1 deg initial sigma
    assert feed.counts["accepted"] > 80 and feed.star_counts["accepted"] > 40
    # the held mean between flushes is the attitude filter's own mean (gyro samples, trapezoid)
    for k in range(1, 40):
        m = plant.measure()
        m.t = 0.01 * k
        m.base_twist = m.base_twist + np.array([0, 0, 0, 0.02 * k, -0.01, 0.03])  # a base under angular acceleration
        feed.sync(m)
        R_mean, w_mean = feed._base_mean(m.t)
        feed._flush()
        a = feed.attitude.estimate(m.t, covariance=False)
        assert np.linalg.norm(pin.log3(R_mean.T @ a.rotation)) < 1e-12 and np.allclose(w_mean, a.angular_velocity)


@pytest.mark.slow
def test_both_mission_loops_fly_the_same_mission_with_flight_sensing():
    """The compiled loop applies the feed's rows (base estimate errors, encoder and tachometer
    noise) exactly as the Python loop does, and the client estimate it does not read in its plain
    steps does not change the mission."""
    sc = load_scenario("sim_flight")
    a = run_mission(sc, duration=3.0, loop="python")
    b = run_mission(sc, duration=3.0, loop="compiled")
    assert b.metrics["compiled_loop_steps"] > 2500
    from orbitgrasp.analysis.logschema import LOG_ENTRIES

    assert {e.name for e in LOG_ENTRIES if e.when == "[sensors.flight]"} <= set(b.log)  # the dictionary's flight columns
    for k in ("q", "base_quaternion", "joint_torque", "client_estimate_position", "base_estimate_attitude_error"):
        assert np.allclose(a.log[k], b.log[k], rtol=0, atol=1e-9, equal_nan=True), k
    quiet = run_mission(load_scenario("sim"), duration=3.0, loop="compiled")
    assert np.max(np.abs(quiet.log["joint_torque"] - b.log["joint_torque"])) > 1e-6  # the errors are really there


@pytest.mark.slow
def test_both_mission_loops_fly_the_same_capture_window_with_flight_sensing():
    """Through the capture window and the grasp: the compiled loop's window reads the client
    estimate the Python loop's controller gets (its hand-over reference), and takes the gyro's
    instants itself; both loops capture at the same step and log the same mission."""
    # a short approach; a latch tolerance on the relative rate tight enough for a window of about
    # 0.1 s (130 steps) that the compiled loop flies with the estimate's hand-over
    # (with T1's integral term of the friction remedy, docs/assumptions.md Sec. 20: both loops
    # evaluate it in the same core, csrc/integral.hpp)
    over = {"approach": {"duration_s": 4.0}, "capture": {"angular_velocity_tolerance_deg_s": 0.002, "window_s": 2.0},
            "gains": {"approach": {"K_Ie": [250.0, 250.0, 250.0, 50.0, 50.0, 50.0]}}}
    sc = load_scenario("sim_flight", overrides=over)
    assert sc.spec.gains.approach.K_Ie[0] > 0
    a = run_mission(sc, duration=6.0, loop="python")
    b = run_mission(sc, duration=6.0, loop="compiled")
    assert a.captured and b.captured and a.metrics["capture_time_s"] == b.metrics["capture_time_s"] > 4.05
    assert b.metrics["python_loop_steps"] < 20
    for k in ("q", "base_quaternion", "joint_torque", "client_estimate_position", "base_estimate_attitude_error",
              "base_estimate_gyro_bias"):
        assert np.allclose(a.log[k], b.log[k], rtol=0, atol=1e-9, equal_nan=True), k
    for k in ("client_estimate_position_error_m", "client_pose_updates", "star_tracker_updates"):
        assert a.metrics[k] == pytest.approx(b.metrics[k], abs=1e-12) if isinstance(a.metrics[k], float) else a.metrics[k] == b.metrics[k], k


@pytest.mark.slow
def test_sim_flight_meets_the_issue_goals():
    """sim_flight (issue 18): captured; approach end-effector errors <= 5 mm and 0.5 deg; the client
    estimate at capture within 2 mm and 0.2 deg and its logged error inside 3 sigma in >= 95 % of
    the components; post-grasp ratios <= 1.05; the stack settled."""
    sc = load_scenario("sim_flight")
    r = run_mission(sc, duration=40.0)
    m = r.metrics
    assert r.captured
    assert m["approach_max_ee_position_error_m"] <= 5e-3
    assert m["approach_max_ee_orientation_error_deg"] <= 0.5
    assert m["client_estimate_position_error_m"] <= 2e-3
    assert m["client_estimate_attitude_error_deg"] <= 0.2
    assert m["client_estimate_position_error_max_m"] >= m["client_estimate_position_error_m"]
    assert m["client_estimate_within_3sigma_fraction"] >= 0.95
    assert m["post_grasp_max_force_ratio"] <= 1.05 and m["post_grasp_max_torque_ratio"] <= 1.05
    assert m["post_grasp_stack_settled"]
    assert m["client_pose_updates"]["rejected"] > 0  # the outliers were there and were refused
    # the capture window (its hand-over reads the client estimate) and the gyro's instants are
    # the compiled loop's: Python takes the first step, the grasp and a few declined steps only
    assert m["python_loop_steps"] < 20 and m["capture_time_s"] > sc.approach_time + 0.5
    t, e = r.log["t"], r.log["client_estimate_position_error_m"]
    assert np.all(np.isnan(e[t > m["capture_time_s"] + 0.011]))  # no tracking after the grasp


def test_campaign_sensors_axis_flies_flight_sensing(tmp_path):
    """The campaign's sensors axis: "flight" cases fly [sensors.flight] (their metrics have the
    client estimate), "scenario" cases the scenario's own sensing; the ids differ."""
    from orbitgrasp.studies.campaign import cases, load_campaign, run_case, _base_overrides

    f = tmp_path / "c.toml"
    f.write_text('name = "s"\nscenario = "sim"\nduration_s = 1.0\n[vary]\nsensors = ["scenario", "flight"]\n')
    c = load_campaign(f)
    cs = cases(c)
    assert [p["sensors"] for p in cs] == ["scenario", "flight"] and cs[0]["id"] != cs[1]["id"]
    rows = [run_case(c.scenario_path, _base_overrides(c), p) for p in cs]
    assert all(r["status"] == "ok" for r in rows), rows
    assert rows[0].get("client_estimate_position_error_max_m") is None
    assert 0 < rows[1]["client_estimate_position_error_max_m"] < 2e-3
    bad = tmp_path / "b.toml"
    bad.write_text('name = "s"\nscenario = "sim"\n[vary]\nsensors = ["camera"]\n')
    with pytest.raises(ScenarioError, match="sensors"):
        load_campaign(bad)


def test_cli_summary_of_a_flight_run_shows_the_estimate_and_the_paper_column_it_extends():
    """``orbitgrasp run sim_flight``'s summary: the client estimate rows (at capture, max over the
    approach) and the paper's SIM column beside the run (hil_hardware: HIL); a scenario without
    flight sensing keeps its own column (none for sim_pulsed)."""
    from orbitgrasp.analysis.metrics import PAPER_TABLE_III
    from orbitgrasp.cli import run_meta, summary_table

    m = {"outcome": "captured", "captured": True, "approach_max_ee_position_error_m": 2.2e-4,
         "client_estimate_position_error_m": 4.6e-4, "client_estimate_attitude_error_deg": 0.051,
         "client_estimate_position_error_max_m": 8.1e-4, "client_estimate_attitude_error_max_deg": 0.1}
    for name, column in (("sim_flight", "sim"), ("hil_hardware", "hil"), ("sim", "sim"), ("sim_pulsed", "sim_pulsed")):
        sc = load_scenario(name)
        meta = run_meta(sc, m)
        assert meta["paper_column"] == column, name
        text = summary_table(m, sc.name, meta)
        row = next(ln for ln in text.splitlines() if ln.startswith("max EE position error, approach"))
        paper = PAPER_TABLE_III.get(column, {}).get("approach_max_ee_position_error_m")
        assert row.split()[-1] == ("-" if paper is None else f"{paper:.2e}" if paper < 1e-3 else f"{paper:.3g}"), (name, row)
        if name in ("sim_flight", "hil_hardware"):
            assert f"paper {column.upper()}" in text
    text = summary_table(m, "sim-flight", run_meta(load_scenario("sim_flight"), m))
    assert "client estimate error at capture, position" in text and "4.60e-04" in text and "8.10e-04" in text
    assert "its max over the approach, attitude" in text
    # the verdict: the paper's SIM column is ideal sensing, so no Table III claim for a flight run
    # extending SIM (2.2e-4 m is not a failure against SIM's 1.9e-5 m); hil_hardware against HIL
    assert "FAIL  approach EE position error <= Table III" not in text and "has no 'sim-flight' column" in text
    hil = summary_table(m, "hil_hardware", run_meta(load_scenario("hil_hardware"), m))
    assert "approach EE position error <= Table III" in hil and "has no 'hil_hardware' column" not in hil
    assert "client estimate" not in summary_table({"outcome": "captured", "captured": True}, "sim", {})
