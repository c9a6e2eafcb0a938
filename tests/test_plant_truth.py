"""Issue 14: the plant and the metrics tell the truth (contact, clearance, joint limits, settling
that holds to the end, the stack at rest, a log that balances, model error, every arm flies)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from orbitgrasp.analysis.logio import read_log, write_log
from orbitgrasp.analysis.metrics import settled_since, settling_time, stack_settling_time
from orbitgrasp.control.unified import UnifiedController
from orbitgrasp.errors import GainError, ScenarioError
from orbitgrasp.mission import build_plant, run_mission
from orbitgrasp.scenario import load_scenario

# ----------------------------------------------------------------------------------------------
# Settling definitions on synthetic logs


def _t():
    return np.arange(0.0, 30.0, 0.01)


def test_settles_and_holds():
    t = _t()
    dq = np.zeros((len(t), 2))
    dq[(t >= 10) & (t < 14.0), 0] = math.radians(0.5)
    assert settling_time(t, dq, 10.0) == pytest.approx(4.0, abs=0.011)


def test_settles_then_leaves_is_the_last_entry():
    t = _t()
    dq = np.zeros((len(t), 2))
    dq[(t >= 10) & (t < 12.0), 0] = math.radians(0.5)
    dq[(t >= 18) & (t < 19.0), 1] = -math.radians(0.5)  # leaves again: settled only from 19 s
    assert settling_time(t, dq, 10.0) == pytest.approx(9.0, abs=0.011)


def test_never_settles_or_settles_too_late_is_none():
    t = _t()
    dq = np.full((len(t), 2), math.radians(0.5))
    assert settling_time(t, dq, 10.0) is None  # never below
    dq[t >= 29.97, :] = 0.0  # below for the last 30 ms only: no evidence of rest
    assert settling_time(t, dq, 10.0) is None
    dq[t >= 24.0, :] = 0.0  # below for 6 s (> SETTLING_HOLD): settled
    assert settling_time(t, dq, 10.0) == pytest.approx(14.0, abs=0.011)
    # intermittent excursions (12.5 % of rows, as with noise) until the end: never settled
    above = (np.arange(len(t)) % 8 == 0) & (t >= 10)
    assert settled_since(t, above, 10.0) is None


def test_stack_settling_uses_both_rate_and_speed():
    t = _t()
    tw = np.zeros((len(t), 6))
    tw[:, 4] = np.where(t < 15.0, math.radians(0.05), math.radians(0.005))  # below 0.01 deg/s from 15 s
    tw[:, 0] = np.where(t < 20.0, 2e-3, 5e-4)  # below 1 mm/s from 20 s
    assert stack_settling_time(t, tw, 10.0) == pytest.approx(10.0, abs=0.011)
    tw[-1, 2] = 0.01  # moving at the end: not settled
    assert stack_settling_time(t, tw, 10.0) is None


# ----------------------------------------------------------------------------------------------
# Load-time posture checks, [plant.client], joint limits, the sampling-check message


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_overlapping_bodies_are_refused_naming_both(tmp_path):
    # a client box so large that it swallows part of the base at t = 0 (0.375 m deep)
    p = _write(tmp_path, "overlap.toml", 'extends = "sim"\nname = "overlap"\n[client]\n'
               "mass_kg = 350.0\nprincipal_moi_kg_m2 = [1458.0, 1458.0, 1458.0]\nhalf_extents_m = [2.5, 2.5, 2.5]\n"
               "grasp_position_m = [0.0, 0.0, -2.6]\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert "initial posture" in msg and "client" in msg and "inside each other" in msg
    assert any(b in msg for b in ("base", "link")), msg
    r = subprocess.run([sys.executable, "-m", "orbitgrasp.cli", "run", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert "client" in line and "inside each other" in line and "Traceback" not in r.stderr
    # clear at t = 0 (1.8 cm) but 0.15 m inside each other at the grasp
    p = _write(tmp_path, "overlap_at_grasp.toml", 'extends = "sim"\nname = "overlap2"\n[client]\n'
               "mass_kg = 350.0\nprincipal_moi_kg_m2 = [58.33, 58.33, 58.33]\nhalf_extents_m = [1.0, 1.0, 1.0]\n"
               "grasp_position_m = [0.0, 0.0, -1.05]\n")
    with pytest.raises(ScenarioError, match="grasp posture base and client are 0.150 m inside each other"):
        load_scenario(p)


def test_plant_client_changes_the_plant_only(tmp_path):
    p = _write(tmp_path, "model_error.toml", 'extends = "sim"\nname = "model_error"\n'
               "[plant.client]\nmass_kg = 420.0\ncom_offset_m = [0.0, 0.02, 0.0]\n")
    sc = load_scenario(p)
    assert sc.client.body.mass == 350.0 and np.allclose(sc.client.body.com, 0.0)
    assert sc.plant_client.body.mass == 420.0 and np.allclose(sc.plant_client.body.com, [0, 0.02, 0])
    np.testing.assert_allclose(sc.plant_client.body.inertia, sc.client.body.inertia)
    plant = build_plant(sc)
    cid = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "client")
    assert plant.model.body_mass[cid] == pytest.approx(420.0)
    np.testing.assert_allclose(plant.model.body_ipos[cid], [0, 0.02, 0])
    ctrl = UnifiedController.from_scenario(sc)
    assert ctrl.client_desc.body.mass == 350.0
    # without the table the plant's client is the controller's
    nominal = load_scenario("sim")
    assert nominal.plant_client.body.mass == nominal.client.body.mass
    np.testing.assert_array_equal(nominal.plant_client.body.inertia, nominal.client.body.inertia)
    np.testing.assert_array_equal(nominal.plant_client.body.com, nominal.client.body.com)


def test_a_bad_plant_client_is_refused(tmp_path):
    p = _write(tmp_path, "bad.toml", 'extends = "sim"\nname = "bad"\n[plant.client]\nprincipal_moi_kg_m2 = [1.0, 1.0, 10.0]\n')
    with pytest.raises(ScenarioError, match="plant.client"):
        load_scenario(p)


def test_joint_limits_are_enforced_and_reported():
    sc = load_scenario("sim")
    plant = build_plant(sc)
    q0 = plant.data.qpos[plant.arm_qpos].copy()
    upper = plant.joint_upper[0]
    from orbitgrasp.ports import Command

    cmd = Command(np.zeros(3), np.zeros(3), np.zeros(plant.n), np.zeros(plant.r))
    cmd.joint_torques[0] = plant.joint_torque_limit[0]  # drive joint 1 into its upper limit
    peak = -np.inf
    for _ in range(6000):
        plant.apply(cmd)
        plant.step()
        peak = max(peak, plant.data.qpos[plant.arm_qpos[0]])
    q = plant.data.qpos[plant.arm_qpos]
    assert q[0] > q0[0] + 1.0  # it moved all the way ...
    assert peak <= upper + 0.05 and q[0] <= upper + 0.005  # ... and the limit held (a stiff soft constraint)
    hit = plant.limit_hits[plant.joint_names[0]]
    assert hit["side"] == "upper" and hit["steps"] > 0 and hit["first_t_s"] < 6.0


def test_sampling_check_names_the_largest_damping(tmp_path):
    p = _write(tmp_path, "light.toml", 'extends = "sim_lwr4"\nname = "light"\n[gains.approach]\n'
               "K_Pe = [250.0, 250.0, 250.0, 50.0, 50.0, 50.0]\nK_De = [200.0, 200.0, 200.0, 125.0, 125.0, 125.0]\n"
               "K_Pn = [120.0, 120.0, 100.0, 100.0, 50.0, 40.0, 40.0]\nK_Dn = { damping_ratio = 0.7 }\n")
    sc = load_scenario(p)
    with pytest.raises(GainError) as exc:
        run_mission(sc, duration=0.01)
    msg = str(exc.value)
    assert "largest K_De" in msg
    bound = json.loads(msg.split("below ")[1].split(" (")[0])
    assert len(bound) == 6 and bound[3] < 125.0  # the rotational damping must come down
    from orbitgrasp.studies.tune import analyse, format_report

    text = format_report(analyse(sc, step_duration=1.0, impulse_duration=1.0, samples=64))
    assert "largest K_De at this period" in text


# ----------------------------------------------------------------------------------------------
# A collision ends the mission, with its log


def test_an_approach_into_the_client_ends_in_collision(tmp_path):
    # the grasp frame 0.1 m inside the client's -z face: the tool hits the client box on the way.
    # (posture_min_clearance_m = -1 lets such a scenario load: the check would refuse it.)
    text = ('extends = "sim"\nname = "into_client"\n[client]\nmass_kg = 350.0\n'
            "principal_moi_kg_m2 = [58.33, 58.33, 58.33]\nhalf_extents_m = [0.5, 0.5, 0.5]\n"
            "grasp_position_m = [0.0, 0.0, -0.4]\n[contact]\nposture_min_clearance_m = -1.0\n")
    sc = load_scenario(_write(tmp_path, "into.toml", text))
    r = run_mission(sc, duration=25.0)
    m = r.metrics
    assert m["outcome"] == "collision" and not m["captured"]
    c = m["collision"]
    assert "client" in c["bodies"] and c["penetration_m"] > 0 and c["contact_impulse_Ns"] >= 0
    assert m["min_clearance_m"] < 0
    t = r.log["t"]
    assert t[-1] == pytest.approx(c["t_s"], abs=0.011)  # the log runs up to the contact
    assert np.all(np.diff(t) > 0) and t[-1] < 25.0
    # ... and continues with on_collision = "continue"
    sc2 = load_scenario(_write(tmp_path, "into2.toml", text + 'on_collision = "continue"\n'))
    r2 = run_mission(sc2, duration=c["t_s"] + 0.5)
    assert r2.metrics["outcome"] != "collision" and r2.metrics["collision"] is not None
    assert r2.log["t"][-1] > c["t_s"] + 0.4 and r2.metrics["contact_steps"] > 0


def _grasp_error(log, i, grasp_position):
    """|p_ee - p_grasp| at log row i, for a handle at ``grasp_position`` (client frame)."""
    from orbitgrasp.spatial import rotation_from_quat_xyzw

    R = rotation_from_quat_xyzw(log["client_quaternion"][i])
    return float(np.linalg.norm(log["ee_position"][i] - (log["client_position"][i] + R @ np.asarray(grasp_position))))


@pytest.mark.slow
def test_the_tool_hitting_the_handle_far_from_the_grasp_pose_is_a_collision(tmp_path):
    """The tool-handle pair is exempt only within the grasp envelope: with the plant's handle
    0.1 m longer than the controller's, the tool meets the bar before the planned grasp; with a
    5 cm envelope that is outside it: outcome collision (tool / handle), in both loops alike.
    With the default 15 cm envelope the same contact is the grasp's (exempt): the rule, not the
    geometry, decides. The nominal SIM, whose tool enters the handle 8.5 cm from the grasp frame,
    captures (test_sim_clearance_and_stack_at_rest)."""
    text = ('extends = "sim"\nname = "long_handle"\n[plant.client]\ngrasp_position_m = [0.0, 0.0, -1.1]\n'
            "[contact]\nposture_min_clearance_m = -1.0\n")
    sc = load_scenario(_write(tmp_path, "long_handle.toml", text + "grasp_envelope_m = 0.05\n"))
    runs = [run_mission(sc, duration=20.0, loop=loop) for loop in ("compiled", "python")]
    for r in runs:
        m = r.metrics
        assert m["outcome"] == "collision" and not m["captured"]
        c = m["collision"]
        assert "handle" in c["geoms"] and set(c["geoms"]) & {"tool", "finger1", "finger2"}
        assert _grasp_error(r.log, -1, [0.0, 0.0, -1.1]) > 0.05
        assert m["min_clearance_m"] < 0 and "handle" in m["min_clearance_pair"]
    assert runs[0].metrics["collision"]["t_s"] == pytest.approx(runs[1].metrics["collision"]["t_s"], abs=1e-9)
    assert runs[0].metrics["python_loop_steps"] <= 2
    # the row of the contact: the controller's columns are those of the step that met it in both
    # loops (the compiled block's last step, not the last step at which a block stopped)
    for col in ("t", "ee_position", "ee_position_des", "F_e", "joint_torque"):
        np.testing.assert_allclose(runs[0].log[col][-1], runs[1].log[col][-1], atol=1e-8, err_msg=col)
    r = run_mission(load_scenario(_write(tmp_path, "default.toml", text)), duration=20.0)
    assert r.metrics["collision"] is None and r.metrics["outcome"] != "collision"


@pytest.mark.slow
def test_a_joint_resting_at_its_limit_stays_in_the_compiled_loop():
    """SIM with joint 4's lower limit at 125 deg (the approach drives it from 132 to 115 deg): the
    joint rests at its limit for most of the run; both loops report the same hit, and the
    compiled loop keeps the steps (it counted every step at the limit once handing them to Python)."""
    sc = load_scenario("sim")
    hits = {}
    for loop in ("compiled", "python"):
        plant = build_plant(sc)
        jid = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_JOINT, plant.joint_names[3])
        plant.model.jnt_range[jid, 0] = plant.joint_lower[3] = math.radians(125.0)
        r = run_mission(sc, plant=plant, duration=12.0, loop=loop)
        hits[loop] = r.metrics["joint_limit_hits"]
        if loop == "compiled":
            assert r.metrics["python_loop_steps"] <= 2
    (a,), (b,) = hits["compiled"], hits["python"]
    assert a["joint"] == b["joint"] == sc.servicer.arm.joints[3].name and a["side"] == b["side"] == "lower"
    assert a["steps"] == b["steps"] >= 0.95 * (12.0 - a["first_t_s"]) / 0.001  # at the limit from then on
    assert a["first_t_s"] == pytest.approx(b["first_t_s"], abs=1e-9)


# ----------------------------------------------------------------------------------------------
# SIM and HIL end to end: clearance, the stack at rest, the momentum balance from log.parquet


# sim_run: the whole SIM mission, flown once per test run (tests/conftest.py)


@pytest.mark.slow
def test_sim_clearance_and_stack_at_rest(sim_run):
    m = sim_run.metrics
    assert m["captured"] and m["collision"] is None and m["joint_limit_hits"] == []
    assert m["min_clearance_m"] >= 0.05
    assert m["post_grasp_settled"] and m["post_grasp_stack_settled"]
    assert m["final_body_angular_momentum_Nms"] <= 0.01 * m["post_grasp_peak_body_angular_momentum_Nms"]


@pytest.mark.slow
def test_sim_momentum_balance_from_the_log(sim_run, tmp_path):
    path = tmp_path / "log.parquet"
    write_log(path, sim_run.log, {"scenario": "sim"})
    log = read_log(path)
    log = log[0] if isinstance(log, tuple) else log
    P, L = log["momentum_linear"], log["momentum_angular"]
    dP = np.diff(P, axis=0)
    dL = np.diff(L, axis=0)
    JP, JL = log["impulse_base_force"][1:], log["impulse_angular_com"][1:]
    peak_P = np.linalg.norm(P, axis=1).max()
    peak_L = np.linalg.norm(L, axis=1).max()
    assert np.abs(dP - JP).max() <= 1e-4 * peak_P
    assert np.abs(dL - JL).max() <= 1e-4 * peak_L
    # summed over the run too (no drift)
    assert np.linalg.norm((P[-1] - P[0]) - JP.sum(axis=0)) <= 1e-4 * peak_P
    assert np.linalg.norm((L[-1] - L[0]) - JL.sum(axis=0)) <= 1e-4 * peak_L


@pytest.mark.slow
def test_hil_stack_at_rest():
    m = run_mission(load_scenario("hil")).metrics
    assert m["captured"] and m["collision"] is None
    assert m["post_grasp_settled"] and m["post_grasp_stack_settled"]
    assert m["final_body_angular_momentum_Nms"] <= 0.01 * m["post_grasp_peak_body_angular_momentum_Nms"]


@pytest.mark.slow
def test_sim_lwr4_flies():
    m = run_mission(load_scenario("sim_lwr4"), duration=45.0).metrics
    assert m["captured"] and m["collision"] is None and m["joint_limit_hits"] == []
    assert m["post_grasp_settled"] and m["post_grasp_stack_settled"]
    assert m["min_clearance_m"] >= 0.04
