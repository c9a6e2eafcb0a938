"""Table III metrics pinned to hand-computed values on synthetic logs with known, non-zero errors
(issue 20): every metric equals the number worked out below, in the unit its key names.

Not pinned here: the post-grasp settling time (its definition is issue 14's).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbitgrasp.analysis.metrics import compute_metrics

F_C_MAX = np.array([10.0, 10.0, 10.0, 7.0, 7.0, 7.0])  # N, Nm


def synthetic_log(peaks: bool) -> dict:
    """11 samples at 1 Hz, approach for t < 4 s, post-grasp from 4 s; 3 joints.

    With ``peaks`` the log has the ``peak_*`` columns of a mission log (maxima over the control
    steps since the previous row); they differ from the sampled columns, so a metric that reads
    the wrong one gives another number.
    """
    t = np.arange(11.0)
    post = (t >= 4.0).astype(float)
    n = 3
    q = np.full((11, n), 0.4)  # rad; q_des - q is the error, not q_des + q
    q_des = q.copy()
    q_des[1, 2] -= 0.003  # rad: |q_des - q| = 0.003 rad = 0.171887 deg (approach)
    q_des[2, 0] += 0.002
    q_des[6, 1] += 0.5  # post-grasp: must not count
    ee_pos = np.array([1e-5, 3e-5, -2e-5, 0.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0])  # m
    ee_rot = np.array([0.0, 0.004, 0.002, 0.001, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0])  # rad
    base_torque = np.zeros((11, 3))
    base_torque[2] = [0.1, -0.7, 0.2]  # approach: max |.| 0.7 Nm
    base_torque[5] = [3.0, 1.0, -14.5]  # post-grasp: max |.| 14.5 Nm
    F_c = np.zeros((11, 6))
    F_c[1, 0] = 50.0  # approach: must not count
    F_c[5] = [-12.0, 3.0, 0.0, 0.5, -4.9, 1.0]  # |f| / 10 = 1.2; |tau| / 7 = 0.7
    F_c[7] = [0.0, 9.0, 0.0, 9.1, 0.0, 2.1]  # tau_x / 7 = 1.3: a torque, not a force
    lin = np.zeros((11, 3))
    lin[5] = [3.0, 4.0, 0.0]  # 5 N s, the post-grasp peak
    lin[1] = [30.0, 0.0, 0.0]  # approach: must not count
    lin[-1] = [0.0, 0.6, 0.8]  # 1 N s at the end
    ang = np.zeros((11, 3))
    ang[-1] = [2.0, 0.0, 0.0]
    wheels = np.zeros((11, 3))
    wheels[-1] = [1.0, 2.0, 2.0]  # 3 N m s
    log = {
        "t": t, "post_grasp": post, "q": q, "q_des": q_des, "dq": np.zeros((11, n)),
        "ee_position_error_m": ee_pos, "ee_orientation_error_rad": ee_rot, "base_torque": base_torque,
        "F_c": F_c, "momentum_linear": lin, "momentum_angular": ang, "momentum_wheels": wheels,
        "manipulability": np.array([0.3, 0.2, 0.25, 0.26, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01]),
        "base_client_distance_m": np.array([2.0, 1.5, 0.4, 0.3, 0.35, 0.5, 0.6, 0.6, 0.6, 0.6, 0.6]),
    }
    if peaks:
        log["peak_ee_position_error_m"] = ee_pos * 2.0  # approach max 6e-5 m
        log["peak_ee_orientation_error_rad"] = ee_rot * 2.0  # approach max 0.008 rad
        pj = np.full(11, 0.001)
        pj[3] = 0.005  # rad, approach max 0.286479 deg
        pj[8] = 1.0
        log["peak_joint_error_rad"] = pj
        pt = np.full(11, 0.2)
        pt[0] = 0.9  # Nm, approach max
        pt[9] = 15.5  # Nm, post-grasp max
        log["peak_thruster_torque_Nm"] = pt
        pf = np.zeros(11)
        pf[[1, 6]] = [3.0, 1.03]  # approach value must not count
        log["peak_force_ratio"] = pf
        ptr = np.zeros(11)
        ptr[[2, 10]] = [4.0, 0.97]
        log["peak_torque_ratio"] = ptr
    return log


def test_metrics_of_a_log_without_peak_columns_equal_the_hand_computed_values():
    m = compute_metrics(synthetic_log(False), F_C_MAX, True, 4.0, 2e-3, 3e-3, wall_time=4.0)
    assert m["approach_max_ee_position_error_m"] == pytest.approx(3e-5, rel=1e-12)
    assert m["approach_max_ee_orientation_error_deg"] == pytest.approx(0.004 * 180 / math.pi, rel=1e-12)
    assert m["approach_max_ee_orientation_error_deg"] == pytest.approx(0.229183, rel=1e-5)
    assert m["approach_max_joint_tracking_error_deg"] == pytest.approx(0.003 * 180 / math.pi, rel=1e-12)
    assert m["approach_max_joint_tracking_error_deg"] == pytest.approx(0.171887, rel=1e-5)
    assert m["approach_max_thruster_torque_Nm"] == pytest.approx(0.7, rel=1e-12)
    assert m["captured"] is True and m["capture_time_s"] == 4.0
    assert m["capture_position_error_m"] == 2e-3 and m["capture_relative_speed_m_s"] == 3e-3
    assert m["post_grasp_max_force_ratio"] == pytest.approx(1.2, rel=1e-12)
    assert m["post_grasp_max_torque_ratio"] == pytest.approx(1.3, rel=1e-12)
    assert m["post_grasp_max_thruster_torque_Nm"] == pytest.approx(14.5, rel=1e-12)
    assert m["post_grasp_peak_linear_momentum_Ns"] == pytest.approx(5.0, rel=1e-12)
    assert m["final_linear_momentum_Ns"] == pytest.approx(1.0, rel=1e-12)
    assert m["final_angular_momentum_Nms"] == pytest.approx(2.0, rel=1e-12)
    assert m["final_wheel_momentum_Nms"] == pytest.approx(3.0, rel=1e-12)
    assert m["approach_min_manipulability"] == pytest.approx(0.2, rel=1e-12)
    assert m["approach_final_manipulability"] == pytest.approx(0.26, rel=1e-12)
    assert m["min_base_client_distance_m"] == pytest.approx(0.3, rel=1e-12)
    assert m["sim_time_s"] == 10.0 and m["wall_time_s"] == 4.0
    assert m["realtime_factor"] == pytest.approx(2.5, rel=1e-12)
    # faster than realtime or slower: sim time over wall time
    assert compute_metrics(synthetic_log(False), F_C_MAX, True, 4.0, wall_time=0.5)["realtime_factor"] == pytest.approx(20.0)


def test_the_settling_time_is_taken_from_the_capture_time_or_the_first_post_grasp_sample():
    """Whatever the definition of settling (issue 14), compute_metrics measures it from the
    capture time given, or from the first post-grasp sample."""
    from orbitgrasp.analysis.metrics import settling_time

    log = synthetic_log(False)
    log["dq"][:, 0] = np.where(log["t"] < 5.0, 1.0, 0.0)  # rad/s: moving until 5 s (then at rest for the 5 s hold)
    t = log["t"]
    m = compute_metrics(log, F_C_MAX, True, 3.5)
    assert m["post_grasp_settling_time_s"] == settling_time(t, log["dq"], 3.5)
    m = compute_metrics(log, F_C_MAX, True, None)
    assert m["post_grasp_settling_time_s"] == settling_time(t, log["dq"], 4.0)
    assert settling_time(t, log["dq"], 4.0) != settling_time(t, log["dq"], 5.0)


def test_metrics_of_a_mission_log_read_its_peak_columns():
    m = compute_metrics(synthetic_log(True), F_C_MAX, True, 4.0, 2e-3, 3e-3, wall_time=4.0)
    assert m["approach_max_ee_position_error_m"] == pytest.approx(6e-5, rel=1e-12)
    assert m["approach_max_ee_orientation_error_deg"] == pytest.approx(0.458366, rel=1e-5)
    assert m["approach_max_joint_tracking_error_deg"] == pytest.approx(0.286479, rel=1e-5)
    assert m["approach_max_thruster_torque_Nm"] == pytest.approx(0.9, rel=1e-12)
    assert m["post_grasp_max_thruster_torque_Nm"] == pytest.approx(15.5, rel=1e-12)
    assert m["post_grasp_max_force_ratio"] == pytest.approx(1.03, rel=1e-12)
    assert m["post_grasp_max_torque_ratio"] == pytest.approx(0.97, rel=1e-12)


def test_vector_error_columns_count_their_largest_component():
    log = synthetic_log(False)
    e = np.zeros((11, 3))
    e[2] = [1e-4, -7e-4, 2e-4]  # m
    e[6] = [0.0, 9.0, 0.0]  # post-grasp
    log["ee_position_error_m"] = e
    m = compute_metrics(log, F_C_MAX, True, 4.0)
    assert m["approach_max_ee_position_error_m"] == pytest.approx(7e-4, rel=1e-12)


def test_a_missed_capture_has_no_post_grasp_metrics_and_no_wall_time_no_rate():
    log = synthetic_log(False)
    log["post_grasp"] = np.zeros(11)
    m = compute_metrics(log, F_C_MAX, False, None, None, None)
    for k in ("post_grasp_settling_time_s", "post_grasp_max_force_ratio", "post_grasp_max_torque_ratio",
              "post_grasp_max_thruster_torque_Nm", "post_grasp_peak_linear_momentum_Ns"):
        assert m[k] is None, k
    assert m["captured"] is False and m["capture_time_s"] is None
    # every sample is approach now: the maxima take the later samples too
    assert m["approach_max_ee_position_error_m"] == pytest.approx(5.0)
    assert m["approach_max_thruster_torque_Nm"] == pytest.approx(14.5)
    assert m["approach_final_manipulability"] == pytest.approx(0.01)
    assert m["realtime_factor"] is None and math.isnan(m["wall_time_s"])
    # captured but the log ends at the capture (no post-grasp sample): no post-grasp numbers either
    m2 = compute_metrics(log, F_C_MAX, True, 10.0)
    assert m2["post_grasp_max_force_ratio"] is None


def test_a_log_without_approach_samples_reports_nan_not_zero():
    log = synthetic_log(False)
    log["post_grasp"] = np.ones(11)
    m = compute_metrics(log, F_C_MAX, True, 0.0, wall_time=0.0)
    assert math.isnan(m["approach_max_ee_position_error_m"])
    assert math.isnan(m["approach_max_ee_orientation_error_deg"])
    assert math.isnan(m["approach_max_joint_tracking_error_deg"])
    assert math.isnan(m["approach_max_thruster_torque_Nm"])
    assert "approach_min_manipulability" not in m
    assert m["realtime_factor"] is None
    # a log without the optional columns
    for k in ("manipulability", "base_client_distance_m", "ee_position_error_m"):
        log.pop(k)
    m = compute_metrics(log, F_C_MAX, True, 0.0)
    assert m["min_base_client_distance_m"] is None and math.isnan(m["approach_max_ee_position_error_m"])
    # the first post-grasp sample is the capture when no capture time is given
    m = compute_metrics(synthetic_log(False), F_C_MAX, True, None)
    assert m["post_grasp_max_force_ratio"] == pytest.approx(1.2)


def test_stack_settling_is_read_from_the_client_twist_of_the_log():
    """compute_metrics' stack settling: the client's twist of the log (angular rate and CoM speed,
    both), from the capture time; 1 Hz rows, the hold of 5 s."""
    log = synthetic_log(False)
    tw = np.zeros((11, 6))
    tw[:5, 4] = 1e-3  # rad/s (0.057 deg/s > 0.01 deg/s) until 4 s: moving; at rest from 5 s
    log["client_twist"] = tw
    m = compute_metrics(log, F_C_MAX, True, 4.0)
    assert m["post_grasp_stack_settling_time_s"] == pytest.approx(1.0, abs=1e-12)  # 5 s, from 4 s
    tw[:, 4] = 0.0
    tw[:5, 1] = 2e-3  # m/s (> 1 mm/s) until 4 s: the speed alone keeps it moving
    m = compute_metrics(log, F_C_MAX, True, 4.0)
    assert m["post_grasp_stack_settling_time_s"] == pytest.approx(1.0, abs=1e-12)
    tw[:, 1] = 0.0
    assert compute_metrics(log, F_C_MAX, True, 4.0)["post_grasp_stack_settling_time_s"] == 0.0
    del log["client_twist"]
    assert compute_metrics(log, F_C_MAX, True, 4.0)["post_grasp_stack_settling_time_s"] is None


def _body_momentum_log(scale: float = 1.0) -> dict:
    """The synthetic log with the body's angular momentum h - h_wheels known: 10 N m s in the
    approach (must not count), 5 N m s at 6 s (the post-grasp peak; h + h_wheels there is 3),
    0 at 9 s and 3 N m s at the end (h = (2, 0, 0), h_wheels = (1, 2, 2); h + h_wheels: sqrt 17)."""
    log = synthetic_log(False)
    log["momentum_angular"][1] = [10.0, 0.0, 0.0]
    log["momentum_angular"][6] = [0.0, 4.0, 0.0]
    log["momentum_wheels"][6] = [0.0, -1.0, 0.0]
    log["momentum_angular"] *= scale
    log["momentum_wheels"] *= scale
    return log


@pytest.mark.parametrize("scale", [1.0, 0.1])
def test_body_angular_momentum_metrics_equal_the_hand_computed_values(scale):
    m = compute_metrics(_body_momentum_log(scale), F_C_MAX, True, 4.0)
    assert m["post_grasp_peak_body_angular_momentum_Nms"] == pytest.approx(5.0 * scale, rel=1e-12)
    assert m["final_body_angular_momentum_Nms"] == pytest.approx(3.0 * scale, rel=1e-12)
    assert m["final_body_momentum_fraction"] == pytest.approx(0.6, rel=1e-12)  # 3 / 5, in N m s / N m s


def test_body_momentum_fraction_of_a_still_stack_is_zero_and_the_settled_flags():
    log = synthetic_log(False)
    log["momentum_angular"][:] = 0.0
    log["momentum_wheels"][:] = 0.0
    m = compute_metrics(log, F_C_MAX, True, 4.0)
    assert m["final_body_momentum_fraction"] == 0.0 and m["post_grasp_peak_body_angular_momentum_Nms"] == 0.0
    # dq = 0: settled at once; no client_twist column: the stack's settling unknown, not settled
    assert m["post_grasp_settling_time_s"] == 0.0 and m["post_grasp_settled"] is True
    assert m["post_grasp_stack_settling_time_s"] is None and m["post_grasp_stack_settled"] is False
    log["client_twist"] = np.zeros((11, 6))
    m = compute_metrics(log, F_C_MAX, True, 4.0)
    assert m["post_grasp_stack_settling_time_s"] == 0.0 and m["post_grasp_stack_settled"] is True
    # never settling: dq moving to the end
    log["dq"][:, 0] = 1.0
    m = compute_metrics(log, F_C_MAX, True, 4.0)
    assert m["post_grasp_settling_time_s"] is None and m["post_grasp_settled"] is False


def test_a_missed_capture_has_no_body_momentum_peak_and_is_not_settled():
    log = _body_momentum_log()
    log["momentum_angular"][9] = [0.0, 0.0, 7.0]  # (the row before the last: must not count)
    log["post_grasp"] = np.zeros(11)
    log["client_twist"] = np.zeros((11, 6))
    m = compute_metrics(log, F_C_MAX, False, None)
    for k in ("post_grasp_stack_settling_time_s", "post_grasp_peak_body_angular_momentum_Nms", "final_body_momentum_fraction"):
        assert k in m and m[k] is None, k
    assert m["post_grasp_settled"] is False and m["post_grasp_stack_settled"] is False
    assert m["final_body_angular_momentum_Nms"] == pytest.approx(3.0, rel=1e-12)  # |h - h_wheels| at the end


def test_settled_since_hold_boundaries():
    """The hold is measured with a 1e-9 s tolerance: a span of exactly hold - 1e-9 s at rest
    counts, 4 s of rest before the end of a log with a 5 s hold does not."""
    from orbitgrasp.analysis.metrics import settled_since

    assert settled_since(np.array([0.0, 5.0 - 1e-9]), np.array([False, False]), 0.0, 5.0) == 0.0
    t = np.arange(11.0)
    above = t < 6.0  # at rest from 6 s: 4 s to the end
    assert settled_since(t, above, 0.0, 5.0) is None
    assert settled_since(t, above, 0.0, 4.0) == 6.0


def test_settling_thresholds_are_inclusive_and_the_hold_is_passed_on():
    from orbitgrasp.analysis.metrics import SETTLING_SPEED, STACK_RATE, STACK_SPEED, settling_time, stack_settling_time

    t = np.arange(11.0)
    dq = np.zeros((11, 2))
    dq[:3, 1] = SETTLING_SPEED  # exactly on the threshold: still moving, until 2 s
    assert settling_time(t, dq, 0.0) == 3.0
    assert settling_time(t, dq, 0.0, hold=8.0) is None  # 7 s of rest < 8 s
    tw = np.zeros((11, 6))
    tw[:3, 3] = STACK_RATE  # the x rate on its threshold until 2 s
    assert stack_settling_time(t, tw, 0.0) == 3.0 and stack_settling_time(t, tw, 0.0, hold=8.0) is None
    tw[:] = 0.0
    tw[:3, 2] = STACK_SPEED  # the z speed on its threshold
    assert stack_settling_time(t, tw, 0.0) == 3.0
    # a rate below a (custom) rate threshold but above the speed threshold is not a speed
    tw[:] = 0.0
    tw[:, 3] = 0.01
    assert stack_settling_time(t, tw, 0.0, rate=1.0, speed=1e-3) == 0.0
