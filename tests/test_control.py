"""Closed loop on an ideal plant (eq. 1 integrated with Pinocchio): convergence and hierarchy."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg as sl

from orbitgrasp import ControllerInputError, UnifiedController
from orbitgrasp.control.coordinates import projected_coordinates
from orbitgrasp.control.law import TaskReference, double_diagonalization_damping, pose_error
from orbitgrasp.spatial import exp_so3, rotation_angle

_spec = importlib.util.spec_from_file_location(
    "pinocchio_plant", Path(__file__).resolve().parents[1] / "examples" / "pinocchio_plant.py"
)
example = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(example)


def _fly(scenario, ee_offset, joint_offset, T=1.5, dt=1e-3, lyapunov=False):
    """Hold a fixed reference offset from the initial state; return T1 and T2 error histories
    (and, with ``lyapunov``, V_2 = 1/2 dq^T Lambda_nn dq + 1/2 q~^T K_Pn q~ of eq. 17, eps = 0)."""
    ctrl = UnifiedController.from_scenario(scenario)
    sm = ctrl.model
    q0 = sm.configuration(scenario.base_position0, pin.Quaternion(scenario.base_rotation0).coeffs(), scenario.q0_arm)
    plant = example.PinocchioPlant(sm.model, q0, np.zeros(sm.nv))
    ee0 = ctrl._dyn_s.ee_placement(q0)
    ref = TaskReference(
        R_e=exp_so3(ee_offset[3:]) @ ee0.rotation, p_e=ee0.translation + ee_offset[:3], v_e=np.zeros(6), a_e=np.zeros(6),
        q_n=scenario.q0_arm + joint_offset, dq_n=np.zeros(sm.n), ddq_n=np.zeros(sm.n),
    )
    ctrl.set_reference(lambda t: ref)
    client = (scenario.client_position0, pin.Quaternion(scenario.client_rotation0).coeffs(), scenario.client_twist0)
    e1, e2, V2 = [], [], []
    K = np.asarray(ctrl.config.approach.K_Pn)
    for k in range(int(T / dt)):
        m = plant.measurement(k * dt, sm.n, client)
        cmd = ctrl.step(m)
        if lyapunov:
            q, v = ctrl.state(m)
            pc = projected_coordinates(ctrl._dyn_s.evaluate(q, v), sm.n, sm.r)
            dq, qe = m.joint_velocities, ctrl.info.joint_error
            V2.append(0.5 * dq @ pc.Lambda_n @ dq + 0.5 * qe @ (K * qe))
        plant.step(cmd.generalized(), dt)
        e1.append([ctrl.info.position_error, ctrl.info.orientation_error])
        e2.append(np.abs(ctrl.info.joint_error).max())
    if lyapunov:
        return np.array(e1), np.array(e2), np.array(V2)
    return np.array(e1), np.array(e2)


def test_errors_decay_and_t2_does_not_disturb_t1(sim):
    ee_off = np.array([0.02, -0.01, 0.015, 0.02, -0.03, 0.01])
    j_off = np.radians([3.0, -2.0, 2.0, 3.0, -3.0, 2.0, 4.0])
    e1_both, e2_both = _fly(sim, ee_off, j_off)
    e1_only, e2_only = _fly(sim, ee_off, np.zeros(7))
    # T1 and T2 errors decay from their offsets
    # (orientation: K_Pe/K_De = 50/125 on the quaternion vector part, a ~5 s time constant)
    assert e1_both[-1, 0] < 0.2 * e1_both[0, 0] and e1_both[-1, 1] < 0.85 * e1_both[0, 1]
    assert np.all(np.diff(e1_both[100:, 1]) < 1e-12)  # monotone after the first 0.1 s
    # hierarchy: the joint-task offset leaves the end-effector error history (nearly) unchanged;
    # what remains comes from Lambda_ee(q), mu_ee(q) seen along another configuration path.
    assert np.abs(e1_both - e1_only).max() < 1e-2 * e1_only.max()
    assert e2_both.max() > 3 * e2_only.max()  # and T2 really was excited


def test_joint_task_converges_in_the_nullspace(sim):
    """T2 alone (T1 at its reference): V_2 of eq. (17) decreases monotonically (its slowest
    modes have periods of ~40 s: the base moves in the nullspace), the end effector stays put."""
    j_off = np.radians([3.0, -2.0, 2.0, 3.0, -3.0, 2.0, 4.0])
    e1, e2, V2 = _fly(sim, np.zeros(6), j_off, T=4.0, lyapunov=True)
    assert np.all(np.diff(V2) <= 1e-9 * V2[0])
    assert V2[-1] < 0.8 * V2[0]
    assert e1[:, 0].max() < 1e-6 and e1[:, 1].max() < 1e-6


def test_dd_damping_gives_the_damping_ratio():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(7, 7))
    Lam = A @ A.T + 7 * np.eye(7)
    K = np.diag(rng.uniform(10, 100, size=7))
    D = double_diagonalization_damping(Lam, K, 0.7)
    np.testing.assert_allclose(D, D.T, atol=1e-10)
    # modal coordinates of Lambda x'' + D x' + K x = 0: each mode has damping ratio 0.7
    k0, Phi = sl.eigh(K, Lam)
    d0 = np.diag(Phi.T @ D @ Phi)
    np.testing.assert_allclose(d0 / (2 * np.sqrt(k0)), 0.7, rtol=1e-9)
    off = Phi.T @ D @ Phi - np.diag(d0)
    assert np.abs(off).max() < 1e-9 * np.abs(d0).max()


def test_pose_error_sign_and_E():
    R = exp_so3(np.array([0.1, -0.2, 0.3]))
    R_des = exp_so3(np.array([0.0, 0.0, 0.05])) @ R  # desired: 0.05 rad further about world z
    dx, E = pose_error(R_des, np.ones(3), R, np.zeros(3))
    np.testing.assert_allclose(dx[:3], 1.0)
    np.testing.assert_allclose(dx[3:], [0, 0, np.sin(0.025)], atol=1e-12)
    np.testing.assert_allclose(E[3:, 3:], np.cos(0.025) * np.eye(3) + np.array([[0, -np.sin(0.025), 0], [np.sin(0.025), 0, 0], [0, 0, 0]]), atol=1e-12)
    assert rotation_angle(R_des @ R.T) == pytest.approx(0.05)


def test_bad_measurements_are_rejected(sim):
    from orbitgrasp.mission import build_plant

    plant = build_plant(sim)
    ctrl = UnifiedController.from_scenario(sim, strict=True)
    m = plant.measure()
    m.base_twist = m.base_twist.copy()
    m.base_twist[2] = np.nan
    with pytest.raises(ControllerInputError, match="base_twist"):
        ctrl.step(m)
    m = plant.measure()
    m.base_quaternion = m.base_quaternion * 1.1
    with pytest.raises(ControllerInputError, match="unit quaternion"):
        ctrl.step(m)
    m = plant.measure()
    m.joint_positions = m.joint_positions[:5]
    with pytest.raises(ControllerInputError, match="joint_positions"):
        ctrl.step(m)


def test_guard_holds_the_safe_command_and_reports_the_fault(sim):
    from orbitgrasp.mission import build_plant

    plant = build_plant(sim)
    ctrl = UnifiedController.from_scenario(sim)  # not strict: never raises on bad input
    good = ctrl.step(plant.measure())
    assert ctrl.faults == 0 and np.all(np.isfinite(good.generalized()))
    m = plant.measure()
    m.joint_velocities = np.full(7, 0.1)
    m.base_position = np.array([np.nan, 0.0, 0.0])
    cmd = ctrl.step(m)
    assert ctrl.faults == 1 and "base_position" in ctrl.info.fault
    np.testing.assert_array_equal(cmd.base_force, 0.0)
    np.testing.assert_array_equal(cmd.base_torque, 0.0)
    np.testing.assert_array_equal(cmd.wheel_torques, 0.0)
    np.testing.assert_allclose(cmd.joint_torques, -0.1)  # joints damped
    m = plant.measure()
    m.client_quaternion = np.array([0.0, 0.0, 0.0, 2.0])
    ctrl.step(m)
    assert ctrl.faults == 2 and "unit quaternion" in ctrl.info.fault
    ctrl.step(plant.measure())  # good again: back to the controller
    assert ctrl.faults == 2 and ctrl.info.fault == ""


def test_controller_runs_on_six_joints_three_wheels(hil):
    """Nothing assumes n = 7 or r = 4: the controller flies a 6-joint arm with 3 wheels."""
    import dataclasses

    from conftest import six_joint_servicer

    desc = six_joint_servicer(hil)
    sc = dataclasses.replace(hil, servicer=desc, q0_arm=hil.q0_arm[:6], q_grasp=hil.q_grasp[:6],
                             gains_approach=dataclasses.replace(hil.gains_approach, K_Pn=hil.gains_approach.K_Pn[:6], dd_scale=hil.gains_approach.dd_scale[:6]),
                             gains_post=dataclasses.replace(hil.gains_post, K_Pn=hil.gains_post.K_Pn[:6], K_Dn=hil.gains_post.K_Dn[:6]))
    e1, e2 = _fly(sc, np.array([0.01, 0, 0, 0, 0.02, 0]), np.radians([2, 0, 0, 2, 0, 2.0]), T=1.0)
    assert np.all(np.isfinite(e1)) and e1[-1, 0] < 0.5 * e1[0, 0] and e1[-1, 1] < 0.5 * e1[0, 1]
    assert np.all(np.isfinite(e2)) and e2.max() < 3 * e2[0]
