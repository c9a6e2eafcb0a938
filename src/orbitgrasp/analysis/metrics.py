"""Table III metrics of a run, computed from its time series.

Units are SI unless the key says ``deg``. See :func:`compute_metrics` for every key.
"""

from __future__ import annotations

import math

import numpy as np

SETTLING_SPEED = math.radians(0.1)  # rad/s, Table III: every joint below 0.1 deg/s

PAPER_TABLE_III = {
    "sim": {
        "approach_max_ee_position_error_m": 1.9e-5,
        "approach_max_ee_orientation_error_deg": 2.3e-2,
        "approach_max_joint_tracking_error_deg": 6.7e-2,
        "post_grasp_settling_time_s": 45.0,
    },
    "hil": {
        "approach_max_ee_position_error_m": 1.1e-2,
        "approach_max_ee_orientation_error_deg": 1.5,
        "approach_max_joint_tracking_error_deg": 2.95,
        "post_grasp_settling_time_s": 43.0,
    },
}


def _peak(log, name, mask) -> float:
    col = log.get(f"peak_{name}")
    if col is None:
        col = log.get(name)
        if col is None:
            return float("nan")
        col = np.abs(col).max(axis=-1) if col.ndim > 1 else col
    return float(np.max(col[mask])) if np.any(mask) else float("nan")


STACK_RATE = math.radians(0.01)  # rad/s: the grasped stack at rest (client angular rate, inertial frame)
STACK_SPEED = 1e-3  # m/s: and its CoM speed
SETTLING_HOLD = 5.0  # s: a settled quantity must stay below its threshold at least this long before the end


def settled_since(t: np.ndarray, above: np.ndarray, t0: float, hold: float = SETTLING_HOLD) -> float | None:
    """The settling instant of a quantity that holds to the end of the run.

    ``above[i]`` says whether row ``i`` is at or above its threshold. The settling time is the
    first instant after ``t0`` after which every row stays below until the end, measured from
    ``t0``: ``t[last row above + 1] - t0`` (0 if no row after ``t0`` is above). It is ``None``
    (not settled within the run) if the last row is above, if there is no row after ``t0``, or if
    the quantity stayed below for less than ``hold`` seconds before the end (a gap between two
    excursions is not evidence of rest).
    """
    post = t >= t0
    if not np.any(post):
        return None
    idx = np.flatnonzero(above & post)
    if len(idx) == 0:
        start = t0
    elif idx[-1] == len(t) - 1:
        return None
    else:
        start = float(t[idx[-1] + 1])
    if t[-1] - start < hold - 1e-9:
        return None
    return float(start - t0)


def settling_time(t: np.ndarray, dq: np.ndarray, t_grasp: float, threshold: float = SETTLING_SPEED,
                  hold: float = SETTLING_HOLD) -> float | None:
    """Time after ``t_grasp`` from which every joint speed stays below ``threshold`` until the end
    (Table III's criterion, :func:`settled_since`); ``None`` if that never happens in the run."""
    return settled_since(t, np.any(np.abs(dq) >= threshold, axis=1), t_grasp, hold)


def stack_settling_time(t: np.ndarray, client_twist: np.ndarray, t_grasp: float, rate: float = STACK_RATE,
                        speed: float = STACK_SPEED, hold: float = SETTLING_HOLD) -> float | None:
    """Time after ``t_grasp`` from which the grasped stack is at rest until the end: the client's
    angular rate below ``rate`` and its CoM speed below ``speed``, both relative to the inertial
    frame (norms of the local twist ``[v; w]``, the same in any axes); ``None`` if never."""
    w = np.linalg.norm(client_twist[:, 3:6], axis=1)
    v = np.linalg.norm(client_twist[:, 0:3], axis=1)
    return settled_since(t, (w >= rate) | (v >= speed), t_grasp, hold)


def compute_metrics(
    log: dict[str, np.ndarray],
    F_c_max: np.ndarray,
    captured: bool,
    capture_time: float | None = None,
    capture_position_error: float | None = None,
    capture_relative_speed: float | None = None,
    wall_time: float = float("nan"),
) -> dict:
    """Metrics of a run (the keys of ``metrics.json``).

    Approach metrics are maxima over the approach phase, post-grasp ones over the post-grasp
    phase (``post_grasp`` column > 0.5); interaction forces are the ground truth ``F_c`` of the
    plant, in end-effector axes, relative to ``F_c_max`` component-wise.
    """
    t = log["t"]
    post = log["post_grasp"] > 0.5
    appr = ~post
    F = np.abs(log["F_c"]) / np.asarray(F_c_max)
    m = {
        "approach_max_ee_position_error_m": _peak(log, "ee_position_error_m", appr),
        "approach_max_ee_orientation_error_deg": math.degrees(_peak(log, "ee_orientation_error_rad", appr)),
        "approach_max_joint_tracking_error_deg": math.degrees(
            float(np.max(log["peak_joint_error_rad"][appr])) if "peak_joint_error_rad" in log and appr.any()
            else float(np.max(np.abs(log["q_des"] - log["q"])[appr])) if appr.any() else float("nan")
        ),
        "approach_max_thruster_torque_Nm": _peak(log, "thruster_torque_Nm", appr) if "peak_thruster_torque_Nm" in log
        else float(np.max(np.abs(log["base_torque"][appr]))) if appr.any() else float("nan"),
        "captured": bool(captured),
        "capture_time_s": float(capture_time) if capture_time is not None else None,
        "capture_position_error_m": capture_position_error,
        "capture_relative_speed_m_s": capture_relative_speed,
    }
    if captured and post.any():
        t_g = float(capture_time) if capture_time is not None else float(t[post][0])
        m["post_grasp_settling_time_s"] = settling_time(t, log["dq"], t_g)
        m["post_grasp_settled"] = m["post_grasp_settling_time_s"] is not None
        m["post_grasp_stack_settling_time_s"] = (stack_settling_time(t, log["client_twist"], t_g)
                                                 if "client_twist" in log else None)
        m["post_grasp_stack_settled"] = m["post_grasp_stack_settling_time_s"] is not None
        body = np.linalg.norm(log["momentum_angular"] - log["momentum_wheels"], axis=1)
        m["post_grasp_peak_body_angular_momentum_Nms"] = float(body[post].max())
        m["final_body_angular_momentum_Nms"] = float(body[-1])
        m["final_body_momentum_fraction"] = float(body[-1] / body[post].max()) if body[post].max() > 0 else 0.0
        if "peak_force_ratio" in log:
            m["post_grasp_max_force_ratio"] = float(np.max(log["peak_force_ratio"][post]))
            m["post_grasp_max_torque_ratio"] = float(np.max(log["peak_torque_ratio"][post]))
        else:
            m["post_grasp_max_force_ratio"] = float(np.max(F[post, :3]))
            m["post_grasp_max_torque_ratio"] = float(np.max(F[post, 3:]))
        m["post_grasp_max_thruster_torque_Nm"] = float(np.max(np.abs(log["base_torque"][post])))
        if "peak_thruster_torque_Nm" in log:
            m["post_grasp_max_thruster_torque_Nm"] = float(np.max(log["peak_thruster_torque_Nm"][post]))
        lin = np.linalg.norm(log["momentum_linear"][post], axis=1)
        m["post_grasp_peak_linear_momentum_Ns"] = float(lin.max())
    else:
        for k in ("post_grasp_settling_time_s", "post_grasp_max_force_ratio", "post_grasp_max_torque_ratio",
                  "post_grasp_max_thruster_torque_Nm", "post_grasp_peak_linear_momentum_Ns",
                  "post_grasp_stack_settling_time_s", "post_grasp_peak_body_angular_momentum_Nms",
                  "final_body_momentum_fraction"):
            m[k] = None
        m["post_grasp_settled"] = m["post_grasp_stack_settled"] = False
    m["final_linear_momentum_Ns"] = float(np.linalg.norm(log["momentum_linear"][-1]))
    m["final_angular_momentum_Nms"] = float(np.linalg.norm(log["momentum_angular"][-1]))
    m["final_wheel_momentum_Nms"] = float(np.linalg.norm(log["momentum_wheels"][-1]))
    if "final_body_angular_momentum_Nms" not in m:
        m["final_body_angular_momentum_Nms"] = float(np.linalg.norm(log["momentum_angular"][-1] - log["momentum_wheels"][-1]))
    if "manipulability" in log and appr.any():
        m["approach_min_manipulability"] = float(np.min(log["manipulability"][appr]))
        m["approach_final_manipulability"] = float(log["manipulability"][appr][-1])
    m["min_base_client_distance_m"] = float(np.min(log["base_client_distance_m"])) if "base_client_distance_m" in log else None
    m["sim_time_s"] = float(t[-1]) if len(t) else 0.0
    m["wall_time_s"] = float(wall_time)
    m["realtime_factor"] = m["sim_time_s"] / wall_time if wall_time and wall_time > 0 else None
    return m
