"""The mission in MuJoCo: capture detection, phase switch, ground truth vs eq. (5), metrics.

The short tests fly a coarse variant (fast approach, slow client); the ``slow`` ones fly the
bundled SIM and HIL missions end to end and check Table III's bounds (issue 3 and 4).
"""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp.analysis.metrics import compute_metrics, settling_time
from orbitgrasp.mission import build_plant, run_mission
from orbitgrasp.plants.mujoco import CaptureTolerance
from orbitgrasp.scenario import load_scenario

COARSE = {
    "initial": {"client_spin_rate_deg_s": 0.5},
    "approach": {"duration_s": 5.0},
    "capture": {"position_tolerance_m": 0.005, "orientation_tolerance_deg": 1.0, "velocity_tolerance_m_s": 0.005, "angular_velocity_tolerance_deg_s": 0.5},
    "simulation": {"duration_s": 7.0, "log_every": 5},
}


@pytest.fixture(scope="module")
def coarse_run():
    return run_mission(load_scenario("sim", COARSE), record_poses=True)


def test_coarse_mission_captures_and_switches_phase(coarse_run):
    r = coarse_run
    assert r.captured and r.outcome == "captured"
    assert r.metrics["capture_time_s"] == pytest.approx(5.0, abs=0.01)
    post = r.log["post_grasp"] > 0.5
    assert post.any() and (~post).any()
    # phase flag switches exactly once, at the capture
    assert np.count_nonzero(np.diff(post.astype(int))) == 1
    assert r.log["t"][post][0] >= r.metrics["capture_time_s"] - 1e-9
    assert set(r.snapshots) == {"start", "grasp", "end"}
    assert r.metrics["force_qp_solves"] > 0


def test_ground_truth_wrench_matches_the_estimate_of_eq5(coarse_run):
    """After the grasp transient, the weld's constraint wrench equals eq. (5)'s estimate."""
    L = coarse_run.log
    t_g = coarse_run.metrics["capture_time_s"]
    late = (L["t"] > t_g + 0.5)  # the soft weld (20 ms time constant) has settled
    Fc, est = L["F_c"][late], L["F_c_estimate"][late]
    assert np.abs(Fc).max() > 1e-3
    assert np.abs(Fc - est).max() < 0.05 * np.abs(Fc).max() + 1e-3


def test_weld_holds_the_grasp(coarse_run):
    sc = load_scenario("sim", COARSE)
    plant = build_plant(sc)
    plant.close_grasp()
    for _ in range(200):
        plant.step()
    dp, dr = plant.weld_violation()
    assert dp < 1e-4 and dr < 1e-4  # the client stays where it was grasped


def test_capture_detection_tolerances(sim):
    plant = build_plant(sim)
    chk = plant.capture_check()
    assert chk.position_error == pytest.approx(np.linalg.norm(np.subtract(sim.spec.initial.client_grasp_position_m, sim.spec.initial.ee_position_m)))
    assert not chk.within(CaptureTolerance())
    assert chk.within(CaptureTolerance(position=1.0, orientation=1.0, velocity=1.0, angular_velocity=1.0))


def test_missed_grasp_ends_with_no_capture():
    sc = load_scenario("sim", {**COARSE, "capture": {"position_tolerance_m": 1e-9, "window_s": 0.5}})
    r = run_mission(sc)
    assert not r.captured and r.outcome == "no capture"
    assert r.metrics["post_grasp_settling_time_s"] is None
    assert r.metrics["sim_time_s"] < 6.0


def test_metrics_on_a_synthetic_log():
    t = np.arange(0, 12.0, 0.01)  # (settled from 6.5 s: 5.5 s held, more than SETTLING_HOLD)
    post = (t >= 4.0).astype(float)
    n = 3
    dq = np.zeros((len(t), n))
    dq[(t >= 4.0) & (t < 6.5), 1] = np.radians(0.5)  # joint 2 moves until 6.5 s
    F_c = np.zeros((len(t), 6))
    F_c[t >= 4.0, 0] = 12.0  # 1.2 x 10 N
    F_c[t >= 4.0, 4] = -3.5  # 0.5 x 7 Nm
    log = {
        "t": t, "post_grasp": post, "q": np.zeros((len(t), n)), "q_des": np.zeros((len(t), n)), "dq": dq,
        "ee_position_error_m": np.where(t < 4, 1e-5, 1.0), "ee_orientation_error_rad": np.where(t < 4, np.radians(0.01), 1.0),
        "base_torque": np.where((t < 4)[:, None], 0.5, 14.0) * np.ones((len(t), 3)), "F_c": F_c,
        "momentum_linear": np.ones((len(t), 3)), "momentum_angular": np.zeros((len(t), 3)), "momentum_wheels": np.zeros((len(t), 3)),
    }
    m = compute_metrics(log, np.array([10, 10, 10, 7, 7, 7.0]), True, 4.0, 1e-6, 1e-7, wall_time=2.0)
    assert m["approach_max_ee_position_error_m"] == pytest.approx(1e-5)
    assert m["approach_max_ee_orientation_error_deg"] == pytest.approx(0.01)
    assert m["approach_max_thruster_torque_Nm"] == pytest.approx(0.5)
    assert m["post_grasp_max_thruster_torque_Nm"] == pytest.approx(14.0)
    assert m["post_grasp_settling_time_s"] == pytest.approx(2.5, abs=0.011)
    assert m["post_grasp_max_force_ratio"] == pytest.approx(1.2)
    assert m["post_grasp_max_torque_ratio"] == pytest.approx(0.5)
    assert m["final_linear_momentum_Ns"] == pytest.approx(np.sqrt(3))
    assert m["realtime_factor"] == pytest.approx(11.99 / 2.0)
    # never settling: None
    dq2 = dq.copy()
    dq2[-1, 0] = 1.0
    assert settling_time(t, dq2, 4.0) is None


# ----------------------------------------------------------------------------------------------
# The bundled missions end to end (minutes each): Table III bounds of issues 3 and 4.


# sim_run: the whole SIM mission, flown once per test run (tests/conftest.py)


@pytest.mark.slow
def test_sim_mission_meets_table_iii_bounds(sim_run):
    m = sim_run.metrics
    assert m["captured"]
    assert m["approach_max_ee_position_error_m"] <= 1e-4
    assert m["approach_max_ee_orientation_error_deg"] <= 5e-2
    assert m["approach_max_joint_tracking_error_deg"] <= 1e-1
    assert m["post_grasp_settling_time_s"] is not None and m["post_grasp_settling_time_s"] <= 90.0
    assert m["post_grasp_max_force_ratio"] <= 1.03 and m["post_grasp_max_torque_ratio"] <= 1.03
    assert m["post_grasp_max_thruster_torque_Nm"] <= 15.0 + 1e-9


@pytest.mark.slow
def test_sim_mission_momentum_and_redistribution(sim_run):
    L, m = sim_run.log, sim_run.metrics
    post = L["post_grasp"] > 0.5
    # approach: base torques fully redistributed to the wheels
    assert m["approach_max_thruster_torque_Nm"] < 1e-6
    # post-grasp: linear momentum damped below 1 % of its post-grasp peak, residual angular
    # momentum kept by the wheels
    assert m["final_linear_momentum_Ns"] < 0.01 * m["post_grasp_peak_linear_momentum_Ns"]
    assert abs(m["final_wheel_momentum_Nms"] - m["final_angular_momentum_Nms"]) < 0.02 * m["final_angular_momentum_Nms"]
    # the base synchronizes its spin with the client before capture
    w_base = L["base_twist"][~post][-1, 3:]
    w_client = L["client_twist"][~post][-1, 3:]
    assert np.linalg.norm(w_base) > 0.8 * np.linalg.norm(w_client)


def test_plant_step_equals_mj_step_and_divergence_is_an_error(sim):
    """plant.step() skips mj_step's redundant first stages: same state bit for bit; a state that
    is no longer finite raises instead of MuJoCo's silent reset."""
    import mujoco

    from orbitgrasp.errors import PlantDivergedError

    a, b = build_plant(sim), build_plant(sim)
    rng = np.random.default_rng(1)
    for k in range(200):
        if k == 100:
            a.close_grasp(), b.close_grasp()
        f = rng.normal(size=a.model.nv)
        a.data.qfrc_applied[:] = f
        b.data.qfrc_applied[:] = f
        a.step()
        mujoco.mj_step(b.model, b.data)
        mujoco.mj_forward(b.model, b.data)
        assert np.array_equal(a.data.qpos, b.data.qpos) and np.array_equal(a.data.qvel, b.data.qvel)
    a.data.qvel[0] = np.nan
    with pytest.raises(PlantDivergedError, match="not finite"):
        a.step()


def test_a_diverged_plant_ends_the_mission_and_keeps_the_log(sim):
    plant = build_plant(sim)

    def poison(t, t_end):
        if t >= 1.0:
            plant.data.qvel[0] = np.nan

    r = run_mission(sim, plant=plant, duration=2.0, progress=poison)
    assert r.outcome == "plant diverged"
    assert 0.9 <= r.log["t"][-1] <= 1.0 + 1e-9 and np.all(np.isfinite(r.log["base_position"]))
