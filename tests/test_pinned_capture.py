"""The capture check at its boundaries (issue 20): the client placed and moved so that each of
the four relative errors is 0.9x, then 1.5x, its tolerance, measured by the plant itself; and the
plant's wrench conversion and actuation against values worked out by hand."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from orbitgrasp.ports import Command
from orbitgrasp.mission import build_plant, capture_tolerance
from orbitgrasp.plants.mujoco import CaptureCheck, CaptureTolerance
from orbitgrasp.scenario import load_scenario
from orbitgrasp.spatial import exp_so3

# the tolerances of the bundled scenario, set apart from each other so that a check comparing
# one error with another component's tolerance fails
TOL = {"position_tolerance_m": 0.004, "orientation_tolerance_deg": 3.0, "velocity_tolerance_m_s": 0.02,
       "angular_velocity_tolerance_deg_s": 0.5}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("sim", {"capture": TOL})


def test_the_scenario_tolerances_are_converted_to_si(scenario):
    tol = capture_tolerance(scenario)
    assert tol.position == pytest.approx(0.004, rel=1e-12)
    assert tol.orientation == pytest.approx(3.0 * math.pi / 180, rel=1e-12)
    assert tol.velocity == pytest.approx(0.02, rel=1e-12)
    assert tol.angular_velocity == pytest.approx(0.5 * math.pi / 180, rel=1e-12)


def place_client(plant, dp=np.zeros(3), rot=np.zeros(3), v=np.zeros(3), w=np.zeros(3)):
    """Servicer at rest; the client's grasp frame at the end effector's position + ``dp`` with
    orientation ``exp(rot) R_ee`` (world axes); the grasp point moving at ``v`` and the client
    turning at ``w`` (world axes)."""
    m, d = plant.model, plant.data
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    R_ee, p_ee = d.site_xmat[plant.ee_site].reshape(3, 3).copy(), d.site_xpos[plant.ee_site].copy()
    cl = plant.client_desc
    R_g = exp_so3(np.asarray(rot, float)) @ R_ee
    R_c = R_g @ cl.grasp_rotation.T
    p_g = p_ee + dp
    p_c = p_g - R_c @ cl.grasp_translation
    c, cd = plant.client_qpos, plant.client_dof
    d.qpos[c : c + 3] = p_c
    mujoco.mju_mat2Quat(d.qpos[c + 3 : c + 7], R_c.reshape(-1))
    w = np.asarray(w, float)
    # the client CoM velocity that gives the grasp point the velocity v: v_c = v - w x (p_g - p_c)
    d.qvel[cd : cd + 3] = np.asarray(v, float) - np.cross(w, p_g - p_c)
    d.qvel[cd + 3 : cd + 6] = R_c.T @ w  # MuJoCo: body axes
    mujoco.mj_forward(m, d)
    return plant.capture_check()


U = np.array([2.0, -1.0, 2.0]) / 3.0  # a unit direction


@pytest.mark.parametrize("which", ["position", "orientation", "velocity", "angular_velocity"])
def test_capture_check_at_09_and_15_times_each_tolerance(scenario, which):
    tol = capture_tolerance(scenario)
    plant = build_plant(scenario)
    limit = getattr(tol, which)
    for factor, inside in ((0.9, True), (1.5, False)):
        x = factor * limit * U
        kw = {"position": {"dp": x}, "orientation": {"rot": x}, "velocity": {"v": x}, "angular_velocity": {"w": x}}[which]
        chk = place_client(plant, **kw)
        measured = {"position": chk.position_error, "orientation": chk.orientation_error,
                    "velocity": chk.relative_speed, "angular_velocity": chk.relative_angular_speed}
        # the plant measures what was set, and nothing else
        for k, val in measured.items():
            assert val == pytest.approx(factor * limit if k == which else 0.0, rel=1e-6, abs=1e-9), (which, k)
        assert bool(chk.within(tol)) == inside, (which, factor)


def test_within_is_inclusive_and_checks_every_component():
    tol = CaptureTolerance(position=0.01, orientation=0.02, velocity=0.03, angular_velocity=0.04)
    lim = [0.01, 0.02, 0.03, 0.04]
    assert CaptureCheck(*lim).within(tol)  # exactly at every tolerance: inside
    assert CaptureCheck(*(0.9 * x for x in lim)).within(tol)
    for i in range(4):
        vals = [0.9 * x for x in lim]
        vals[i] = 1.5 * lim[i]
        assert not CaptureCheck(*vals).within(tol), i
        vals[i] = lim[i] * (1 + 1e-9)
        assert not CaptureCheck(*vals).within(tol), i


def test_defaults_equal_the_scenario_defaults():
    tol = CaptureTolerance()
    assert (tol.position, tol.orientation, tol.velocity, tol.angular_velocity) == pytest.approx(
        (0.01, math.radians(2.0), 0.01, math.radians(1.0)), rel=1e-12)


def test_interface_wrench_is_the_reaction_on_the_end_effector_in_its_axes(scenario):
    """The weld's constraint force on the client, moved to the end-effector point and negated,
    in end-effector axes: checked against the same numbers written out by hand."""
    plant = build_plant(scenario)
    assert np.array_equal(plant.interface_wrench(), np.zeros(6))  # no grasp, no wrench
    place_client(plant, dp=np.array([0.0, 0.0, 0.0]), w=np.array([0.0, 0.0, 0.0]))
    plant.close_grasp()
    rng = np.random.default_rng(3)
    for _ in range(20):
        plant.data.qfrc_applied[:] = 0.0
        plant.data.qfrc_applied[6:6 + plant.n] = rng.normal(size=plant.n) * 50.0
        plant.step()
    d = plant.data
    cd = plant.client_dof
    R_c = d.xmat[plant.client_id].reshape(3, 3)
    f = d.qfrc_constraint[cd : cd + 3].copy()
    tau = R_c @ d.qfrc_constraint[cd + 3 : cd + 6]
    r = d.xpos[plant.client_id] - d.site_xpos[plant.ee_site]
    R_e = d.site_xmat[plant.ee_site].reshape(3, 3)
    expected = -np.concatenate([R_e.T @ f, R_e.T @ (tau + np.cross(r, f))])
    F = plant.interface_wrench()
    assert np.abs(F).max() > 1.0  # the wrench is not trivially zero
    np.testing.assert_allclose(F, expected, rtol=1e-12, atol=1e-12)
    # measure() passes it on once grasped
    np.testing.assert_allclose(plant.measure().wrist_wrench, expected, rtol=1e-12, atol=1e-12)


def test_apply_clips_to_each_limit_and_maps_the_base_force_to_world_axes(scenario):
    plant = build_plant(scenario)
    n, r = plant.n, plant.r
    fl, tl = plant.force_limit, plant.torque_limit
    jl, wl = plant.joint_torque_limit, plant.wheel_torque_limit
    f = np.array([0.5, -2.0, 1.5]) * fl  # y and z beyond their limits
    tb = np.array([-3.0, 0.25, 0.0]) * tl
    tn = np.linspace(-2, 2, n) * jl
    tr = np.array([0.5, -1.5, 2.0, 0.1][:r]) * wl
    plant.apply(Command(f, tb, tn, tr))
    a = plant.applied
    np.testing.assert_allclose(a.base_force, np.clip(f, -fl, fl))
    np.testing.assert_allclose(a.base_torque, np.clip(tb, -tl, tl))
    np.testing.assert_allclose(a.joint_torques, np.clip(tn, -jl, jl))
    np.testing.assert_allclose(a.wheel_torques, np.clip(tr, -wl, wl))
    assert plant.saturated
    R = plant.data.xmat[plant.base_id].reshape(3, 3)
    q = plant.data.qfrc_applied
    np.testing.assert_allclose(q[0:3], R @ a.base_force, rtol=1e-12)
    np.testing.assert_allclose(q[3:6], a.base_torque, rtol=1e-12)
    np.testing.assert_allclose(q[plant.arm_dof], a.joint_torques, rtol=1e-12)
    np.testing.assert_allclose(q[plant.wheel_dof], a.wheel_torques, rtol=1e-12)
    assert np.count_nonzero(q) == np.count_nonzero(np.concatenate([R @ a.base_force, a.base_torque, a.joint_torques, a.wheel_torques]))
    # within the limits: applied as given, not saturated
    small = Command(0.5 * fl, 0.5 * tl, 0.5 * jl, 0.5 * wl)
    plant.apply(small)
    assert not plant.saturated
    np.testing.assert_array_equal(plant.applied.generalized(), small.generalized())


def test_a_wheel_at_its_speed_limit_gets_no_torque_that_speeds_it_up(scenario):
    sc = load_scenario("sim", {"capture": TOL, "servicer": {"wheels": {"speed_limit_rad_s": 10.0}}})
    plant = build_plant(sc)
    r = plant.r
    plant.data.qvel[plant.wheel_dof] = [10.0, -10.0, 9.0, 10.5][:r]
    cmd = Command(np.zeros(3), np.zeros(3), np.zeros(plant.n), np.array([1.0, 1.0, 1.0, -1.0][:r]))
    plant.apply(cmd)
    # wheel 1 at +limit pushed further: cut; wheel 2 at -limit pushed back: kept; wheel 3 below
    # the limit: kept; wheel 4 beyond +limit braked: kept
    np.testing.assert_array_equal(plant.applied.wheel_torques, [0.0, 1.0, 1.0, -1.0][:r])
    assert plant.saturated


def test_common_motion_is_no_relative_motion(scenario):
    """Servicer and client moving together (the base translating and turning, the client with
    the same rigid motion), the grasp frame turned 30 deg from the end effector: the relative
    speeds are zero in world axes, whatever the frames' orientations."""
    plant = build_plant(scenario)
    place_client(plant, rot=np.radians([0.0, 30.0, 10.0]))
    m, d = plant.model, plant.data
    u, w = np.array([0.05, -0.02, 0.03]), np.array([0.01, 0.02, -0.015])  # m/s, rad/s (world)
    R_b = d.xmat[plant.base_id].reshape(3, 3)
    d.qvel[0:3] = u  # MuJoCo: linear velocity of the base origin, world axes
    d.qvel[3:6] = R_b.T @ w  # angular, base axes
    mujoco.mj_forward(m, d)
    # the client as a rigid extension of the base: v_c = u + w x (p_c - p_b)
    p_b, p_c = d.xpos[plant.base_id], d.xpos[plant.client_id]
    R_c = d.xmat[plant.client_id].reshape(3, 3)
    cd = plant.client_dof
    d.qvel[cd : cd + 3] = u + np.cross(w, p_c - p_b)
    d.qvel[cd + 3 : cd + 6] = R_c.T @ w
    mujoco.mj_forward(m, d)
    chk = plant.capture_check()
    assert chk.relative_speed < 1e-12 and chk.relative_angular_speed < 1e-12
    assert chk.orientation_error == pytest.approx(np.linalg.norm(np.radians([0.0, 30.0, 10.0])), rel=1e-9)
    assert chk.position_error < 1e-12


def test_saturated_is_a_cut_beyond_rounding_not_a_command_at_its_bound(scenario):
    """``saturated`` (both loops): a component cut by more than SATURATION_RTOL of itself, at
    least 1 N or N m. A command the QPs hold at its bound, equal to it to rounding, is not one."""
    from orbitgrasp.plants.mujoco import SATURATION_RTOL

    plant = build_plant(scenario)
    tl = plant.torque_limit[0]
    zero3, zn, zr = np.zeros(3), np.zeros(plant.n), np.zeros(plant.r)
    for excess, saturated in ((0.0, False), (0.5 * SATURATION_RTOL, False), (0.9 * SATURATION_RTOL, False),
                              (1.5 * SATURATION_RTOL, True), (1e-6, True)):
        plant.apply(Command(zero3, np.array([tl * (1 + excess), 0.0, 0.0]), zn, zr))
        assert plant.saturated is saturated, excess
        assert plant.applied.base_torque[0] == tl  # clipped either way
    # below 1 N m the floor is absolute: a 1e-12 command cut to zero by a wheel at its speed
    # limit is no saturation, a 1e-8 one is
    plant.data.qvel[plant.wheel_dof[0]] = 2 * plant.wheel_speed_limit[0]
    for u, saturated in ((1e-12, False), (0.5e-9, False), (1e-9, False), (1.5e-9, True), (1e-8, True)):
        tr = zr.copy()
        tr[0] = u
        plant.apply(Command(zero3, zero3, zn, tr))
        assert plant.applied.wheel_torques[0] == 0.0 and plant.saturated is saturated, u


def test_apply_passes_the_clipped_command_and_wheel_angles_through_the_command_path(scenario):
    """The command path (set_actuators) gets the clipped ``[f_b; tau_b; tau_n; tau_r]`` and the
    wheel angles; what it returns is what acts."""
    plant = build_plant(scenario)
    n, r = plant.n, plant.r
    seen = {}

    def path(a, wheel_angles):
        seen["a"], seen["q"] = a.copy(), np.array(wheel_angles, copy=True)
        return 0.5 * a + 0.01

    plant.data.qpos[plant.model.jnt_qposadr[plant.model.dof_jntid[plant.wheel_dof]]] = np.arange(1, r + 1) * 0.3
    plant.command_path = path
    try:
        fl = plant.force_limit
        cmd = Command(np.array([2.0, 0.1, -0.2]) * fl, 0.1 * plant.torque_limit, 0.1 * plant.joint_torque_limit,
                      0.1 * plant.wheel_torque_limit)
        plant.apply(cmd)
    finally:
        plant.command_path = None
    G = cmd.generalized()
    clipped = G.copy()
    clipped[0] = fl[0]
    np.testing.assert_array_equal(seen["a"], clipped)
    np.testing.assert_allclose(seen["q"], np.arange(1, r + 1) * 0.3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(plant.applied.generalized(), 0.5 * clipped + 0.01, rtol=1e-15)
    q = plant.data.qfrc_applied
    np.testing.assert_allclose(q[plant.arm_dof], 0.5 * clipped[6 : 6 + n] + 0.01, rtol=1e-15)
    np.testing.assert_allclose(q[plant.wheel_dof], 0.5 * clipped[6 + n :] + 0.01, rtol=1e-15)


def test_apply_with_on_off_thrusters(scenario):
    """Pulsed thrusters: the base part of ``applied`` is the valves' wrench, whatever the command;
    the base dofs get nothing from apply (the thrust acts through the actuators), the motors get
    their torques; ``saturated`` is the valve period's flag or a motor at its limit."""
    sc = load_scenario("sim_pulsed", {"capture": TOL})
    plant = build_plant(sc)
    n, r = plant.n, plant.r
    m = plant.thrusters.B.shape[1]
    u = np.linspace(1.0, 9.0, m) ** 2 % 7.0  # (uneven: a wrench unlike the command)
    plant.set_thrust(u, saturated=False)
    W = plant.thrusters.B @ u
    assert abs(W[0]) > 1e-3 and np.count_nonzero(np.abs(W) > 1e-6) >= 5
    tn = np.linspace(0.1, 0.4, n) * plant.joint_torque_limit
    tr = np.linspace(-0.3, 0.2, r) * plant.wheel_torque_limit
    cmd = Command(np.array([1.0, 2.0, 3.0]), np.array([-1.0, 0.5, 0.25]), tn, tr)
    plant.apply(cmd)
    a = plant.applied
    np.testing.assert_array_equal(a.base_force, W[0:3])
    np.testing.assert_array_equal(a.base_torque, W[3:6])
    np.testing.assert_array_equal(a.joint_torques, tn)
    np.testing.assert_array_equal(a.wheel_torques, tr)
    assert plant.saturated is False
    q = plant.data.qfrc_applied
    np.testing.assert_array_equal(q[0:6], np.zeros(6))
    np.testing.assert_array_equal(q[plant.arm_dof], tn)
    np.testing.assert_array_equal(q[plant.wheel_dof], tr)
    # the first joint motor (index 6 of [f_b; tau_b; tau_n; tau_r]) at its limit: saturated
    tn2 = tn.copy()
    tn2[0] = 2.0 * plant.joint_torque_limit[0]
    plant.apply(Command(np.zeros(3), np.zeros(3), tn2, tr))
    assert plant.saturated is True
    assert plant.applied.joint_torques[0] == plant.joint_torque_limit[0]
    # the valve period's flag
    plant.set_thrust(u, saturated=True)
    plant.apply(Command(np.zeros(3), np.zeros(3), tn, tr))
    assert plant.saturated is True
