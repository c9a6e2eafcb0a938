"""Hard cases (issue 8): each is a bundled scenario file under data/scenarios/hard/ and a test
that flies it (shortened where the outcome is decided early) and checks its outcome."""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp.studies.campaign import perturbed_client
from orbitgrasp.mission import build_plant, run_mission
from orbitgrasp.scenario import bundled_scenario, load_scenario

pytestmark = pytest.mark.slow


def hard(name: str, **over):
    return load_scenario(bundled_scenario("hard/" + name), over or None)


def test_singularity_start_still_captures():
    r = run_mission(hard("singularity"), duration=24.0)
    m = r.metrics
    assert m["captured"] and m["controller_faults"] == 0
    assert m["approach_max_ee_position_error_m"] < 1e-4
    assert r.log["manipulability"][0] < 1e-6  # it really started singular


def test_tumbling_client_with_30_percent_errors_keeps_the_force_limits():
    sc = hard("tumbling")
    client = perturbed_client(sc.client, {"mass_rel": 0.3, "inertia_rel": [0.3, -0.3, 0.3], "com_rel": [0.3, -0.3, 0.3]})
    r = run_mission(sc, plant=build_plant(sc, client=client), duration=28.0)
    m = r.metrics
    assert m["captured"]
    assert m["post_grasp_max_force_ratio"] <= 1.10 and m["post_grasp_max_torque_ratio"] <= 1.10


def test_uncertain_client_keeps_the_limits_and_reports_its_identification():
    """The plant's client 20 % off (mass, moments, CoM 0.2 m off the handle axis): the robust
    force QP over the declared +-20 % set keeps both ratios <= 1.03 from the grasp on, in the
    compiled loop, and the estimator's errors are in the metrics."""
    r = run_mission(hard("uncertain_client"), duration=25.0)
    m = r.metrics
    assert m["captured"] and m["controller_faults"] == 0 and m["force_qp_failures"] == 0
    assert m["post_grasp_max_force_ratio"] <= 1.03 and m["post_grasp_max_torque_ratio"] <= 1.03
    assert m["mission_loop"] == "compiled" and m["compiled_loop_steps"] > 0.9 * (m["compiled_loop_steps"] + m["python_loop_steps"])
    assert m["client_id_samples"] > 250  # 100 Hz for about 3 s after the grasp
    assert m["client_id_mass_error_rel"] < 0.2 and m["client_id_com_error_m"] < 0.2
    assert m["client_id_time_s"] is None or m["client_id_time_s"] > 0


def test_sensor_noise_and_delay_degrade_boundedly():
    r = run_mission(hard("noise"), duration=28.0)
    m = r.metrics
    assert m["captured"] and m["controller_faults"] == 0
    assert m["approach_max_ee_position_error_m"] < 2e-3
    assert m["approach_max_ee_orientation_error_deg"] < 0.5
    assert m["post_grasp_max_force_ratio"] <= 1.10 and m["post_grasp_max_torque_ratio"] <= 1.10


def test_failed_thruster_axis_wheels_take_over():
    r = run_mission(hard("thruster_failure"))
    L, m = r.log, r.metrics
    post = L["post_grasp"] > 0.5
    assert m["captured"]
    assert np.abs(L["base_torque"][post, 0]).max() == 0.0  # nothing about base x after the grasp
    assert np.abs(L["wheel_torque"][post]).max() > 1.0  # the wheels took it
    assert m["post_grasp_settling_time_s"] is not None
    assert m["final_linear_momentum_Ns"] < 0.05 * m["post_grasp_peak_linear_momentum_Ns"]


def test_wheel_speed_limit_respected_and_thrusters_desaturate():
    sc = hard("wheel_saturation")
    r = run_mission(sc, duration=30.0)
    L, m = r.log, r.metrics
    limit = sc.servicer.wheels[0].speed_limit
    # within 2 %: a rotor whose motor gives no torque still changes its speed relative to an
    # accelerating base
    assert np.abs(L["wheel_speed"]).max() <= limit * 1.02
    assert m["approach_max_thruster_torque_Nm"] > 0.1  # thrusters took over from the saturated wheels
    assert m["captured"]


def test_missed_grasp_ends_with_no_capture_and_a_clean_result():
    r = run_mission(hard("missed_grasp"))
    m = r.metrics
    assert r.outcome == "no capture" and not m["captured"]
    assert m["post_grasp_settling_time_s"] is None and m["controller_faults"] == 0
    assert m["sim_time_s"] < 26.0  # ended at the end of the capture window
