"""Scenario validation pinned field by field, unit conversions pinned to their values, and the
wheel axes against ``elevation_deg`` (issue 20).

Every geometric and physical field of a scenario has a bad value here that must be rejected with
one :class:`~orbitgrasp.errors.ScenarioError` naming that field; every bundled scenario and every
fuzzed file that loads satisfies :func:`scenario_invariants.assert_physically_possible`.
"""

from __future__ import annotations

import glob
import math
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from scenario_invariants import assert_physically_possible

from orbitgrasp.actuation import layout_torque_box, load_layout, parse_layout
from orbitgrasp.errors import ScenarioError
from orbitgrasp.mission import build_plant
from orbitgrasp.scenario import PULSED_FORCE_SHARE, bundled_scenario, load_scenario, merge, parse_scenario
from orbitgrasp.spatial import rotation_from_euler_xyz_deg

SIM = tomllib.loads(bundled_scenario("sim").read_text())
SIM_DIR = bundled_scenario("sim").parent
SEVEN = [0.0] * 7


def _bad(over: dict, field: str, match: str) -> None:
    """``match``: a part of the message (pydantic's wording), or, for orbitgrasp's own messages,
    ``"=text"`` (the whole of what was expected) or ``"^text"`` (how it begins)."""
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(merge(SIM, over), "bad.toml", SIM_DIR)
    assert exc.value.field.startswith(field), exc.value.field
    if match.startswith("="):
        assert exc.value.field == field and exc.value.expected == match[1:], str(exc.value)
    elif match.startswith("^"):
        assert exc.value.field == field and exc.value.expected.startswith(match[1:]), str(exc.value)
    else:
        assert match in str(exc.value), str(exc.value)
    assert str(exc.value).startswith("bad.toml: ") and "\n" not in str(exc.value)


W = {"servicer": {"wheels": {}}}

BAD_FIELDS = [
    # base
    ({"servicer": {"base": {"mass_kg": 0.0}}}, "servicer.base.mass_kg", "greater than 0"),
    ({"servicer": {"base": {"principal_moi_kg_m2": [1.0, 1.0, 3.0]}}}, "servicer.base.principal_moi_kg_m2",
     "=principal moments [1. 1. 3.] violate the triangle inequality I1 + I2 >= I3"),
    ({"servicer": {"base": {"principal_moi_kg_m2": [1.0, 0.0, 1.0]}}}, "servicer.base.principal_moi_kg_m2", "positive definite"),
    ({"servicer": {"base": {"principal_moi_kg_m2": [1.0, 1.0]}}}, "servicer.base.principal_moi_kg_m2", "at least 3"),
    ({"servicer": {"base": {"half_extents_m": [0.5, 0.0, 0.5]}}}, "servicer.base.half_extents_m", "=positive numbers"),
    ({"servicer": {"base": {"half_extents_m": [0.5, 0.5, -0.5]}}}, "servicer.base.half_extents_m", "=positive numbers"),
    ({"servicer": {"base": {"half_extents_m": [0.5, 0.5, 0.5, 0.5]}}}, "servicer.base.half_extents_m", "at most 3"),
    # arm mount
    ({"servicer": {"arm": {"mount": {"position_m": [0.0, 0.6]}}}}, "servicer.arm.mount.position_m", "at least 3"),
    ({"servicer": {"arm": {"mount": {"euler_xyz_deg": [0.0, float("inf"), 0.0]}}}}, "servicer.arm.mount.euler_xyz_deg", "finite"),
    ({"servicer": {"arm": {"file": "arms/nope.urdf"}}}, "servicer.arm.file", "not found"),
    # wheels
    ({"servicer": {"wheels": {"count": -1}}}, "servicer.wheels.count", "greater than or equal to 0"),
    ({"servicer": {"wheels": {"count": 65}}}, "servicer.wheels.count", "less than or equal to 64"),
    ({"servicer": {"wheels": {"elevation_deg": float("nan")}}}, "servicer.wheels.elevation_deg", "finite"),
    ({"servicer": {"wheels": {"radius_m": -0.1}}}, "servicer.wheels.radius_m", "greater than or equal to 0"),
    ({"servicer": {"wheels": {"offset_m": -0.1}}}, "servicer.wheels.offset_m", "greater than or equal to 0"),
    ({"servicer": {"wheels": {"height_m": float("inf")}}}, "servicer.wheels.height_m", "finite"),
    ({"servicer": {"wheels": {"mass_kg": 0.0}}}, "servicer.wheels.mass_kg", "greater than 0"),
    ({"servicer": {"wheels": {"axial_inertia_kg_m2": 0.0}}}, "servicer.wheels.axial_inertia_kg_m2", "greater than 0"),
    ({"servicer": {"wheels": {"transverse_inertia_kg_m2": -0.07}}}, "servicer.wheels.transverse_inertia_kg_m2", "greater than 0"),
    ({"servicer": {"wheels": {"axial_inertia_kg_m2": 1.0, "transverse_inertia_kg_m2": 0.1}}}, "servicer.wheels",
     "=principal moments [0.1 0.1 1. ] violate the triangle inequality I1 + I2 >= I3"),
    ({"servicer": {"arm": {"ee_frame": "nope"}}}, "servicer.arm.file", "no frame named 'nope' (the end-effector)"),
    ({"servicer": {"wheels": {"torque_limit_Nm": 0.0}}}, "servicer.wheels.torque_limit_Nm", "greater than 0"),
    ({"servicer": {"wheels": {"speed_limit_rad_s": -1.0}}}, "servicer.wheels.speed_limit_rad_s", "greater than 0"),
    ({"servicer": {"wheels": {"layout": "custom", "wheel": []}}}, "servicer.wheels", "needs"),
    ({"servicer": {"wheels": {"layout": "custom", "wheel": [{"axis": [0.0, 0.0, 0.0], "position_m": [0.0, 0.0, 0.0]}]}}},
     "servicer.wheels.wheel.0.axis", "zero vector"),
    ({"servicer": {"wheels": {"layout": "custom", "wheel": [{"axis": [0.0, 1.0], "position_m": [0.0, 0.0, 0.0]}]}}},
     "servicer.wheels.wheel.0.axis", "at least 3"),
    ({"servicer": {"wheels": {"layout": "tetrahedron"}}}, "servicer.wheels.layout", "pyramid"),
    # thrusters
    ({"servicer": {"thrusters": {"force_limit_N": [10.0, -1.0, 10.0]}}}, "servicer.thrusters.force_limit_N", "greater than or equal to 0"),
    ({"servicer": {"thrusters": {"torque_limit_Nm": [-15.0, 15.0, 15.0]}}}, "servicer.thrusters.torque_limit_Nm", "greater than or equal to 0"),
    ({"servicer": {"thrusters": {"torque_limit_Nm": [15.0, 15.0]}}}, "servicer.thrusters.torque_limit_Nm", "at least 3"),
    # client
    ({"client": {"mass_kg": 0.0}}, "client.mass_kg", "greater than 0"),
    ({"client": {"mass_kg": float("inf")}}, "client.mass_kg", "finite"),
    ({"client": {"principal_moi_kg_m2": [1.0, 1.0, 3.0]}}, "client.principal_moi_kg_m2", "triangle"),
    ({"client": {"principal_moi_kg_m2": [-1.0, 1.0, 1.0]}}, "client.principal_moi_kg_m2",
     "=inertia must be positive definite, principal moments [-1.  1.  1.]"),
    ({"client": {"half_extents_m": [0.5, 0.0, 0.5]}}, "client.half_extents_m", "=positive numbers"),
    ({"client": {"half_extents_m": [-0.5, 0.5, 0.5]}}, "client.half_extents_m", "=positive numbers"),
    ({"client": {"grasp_position_m": [0.0, float("nan"), 0.0]}}, "client.grasp_position_m", "finite"),
    ({"client": {"grasp_euler_xyz_deg": [0.0, 0.0]}}, "client.grasp_euler_xyz_deg", "at least 3"),
    # initial state
    ({"initial": {"joint_angles_deg": [90.0, 60.0]}}, "initial.joint_angles_deg", "=7 angles, one per arm joint (got 2)"),
    ({"initial": {"joint_angles_deg": [90.0, 60.0, 0.0, 179.0, 90.0, -90.0, 50.0]}}, "initial.joint_angles_deg[3]", "=an angle within the joint limits [-175.0, 175.0] deg of joint4"),
    ({"initial": {"ee_position_m": [1.0, 2.0]}}, "initial.ee_position_m", "at least 3"),
    ({"initial": {"ee_euler_xyz_deg": [0.0, float("nan"), 0.0]}}, "initial.ee_euler_xyz_deg", "finite"),
    ({"initial": {"client_grasp_position_m": [100.0, 0.0, 0.0]}}, "initial.client_grasp_position_m", "^a grasp point the servicer can reach (it is "),
    ({"initial": {"client_grasp_euler_xyz_deg": [0.0, 0.0, 0.0, 0.0]}}, "initial.client_grasp_euler_xyz_deg", "at most 3"),
    ({"initial": {"client_spin_rate_deg_s": -1.0}}, "initial.client_spin_rate_deg_s", "greater than or equal to 0"),
    ({"initial": {"client_spin_axis": [0.0, 0.0, 0.0]}}, "initial.client_spin_axis", "zero vector"),
    ({"initial": {"client_velocity_m_s": [0.0, float("inf"), 0.0]}}, "initial.client_velocity_m_s", "finite"),
    # approach
    ({"approach": {"duration_s": 0.0}}, "approach.duration_s", "greater than 0"),
    ({"approach": {"grasp_joint_angles_deg": [0.0] * 6}}, "approach.grasp_joint_angles_deg", "=7 angles (got 6)"),
    ({"approach": {"grasp_joint_angles_deg": [0.0, 0.0, 0.0, 500.0, 0.0, 0.0, 0.0]}}, "approach.grasp_joint_angles_deg[3]", "=an angle within the joint limits"),
    ({"approach": {"safe_joint_angles_deg": [0.0] * 8}}, "approach.safe_joint_angles_deg", "=7 angles (got 8)"),
    ({"approach": {"safe_joint_angles_deg": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -500.0]}}, "approach.safe_joint_angles_deg[6]", "=an angle within the joint limits"),
    # capture
    ({"capture": {"position_tolerance_m": 0.0}}, "capture.position_tolerance_m", "greater than 0"),
    ({"capture": {"orientation_tolerance_deg": -2.0}}, "capture.orientation_tolerance_deg", "greater than 0"),
    ({"capture": {"velocity_tolerance_m_s": 0.0}}, "capture.velocity_tolerance_m_s", "greater than 0"),
    ({"capture": {"angular_velocity_tolerance_deg_s": 0.0}}, "capture.angular_velocity_tolerance_deg_s", "greater than 0"),
    ({"capture": {"window_s": 0.0}}, "capture.window_s", "greater than 0"),
    # gains
    ({"gains": {"approach": {"K_Pe": [-1.0, 1.0, 1.0, 1.0, 1.0, 1.0]}}}, "gains.approach.K_Pe", "=non-negative diagonal entries (a positive semi-definite gain)"),
    ({"gains": {"post_grasp": {"K_De": [1.0, 1.0, 1.0, 1.0, 1.0, -1.0]}}}, "gains.post_grasp.K_De", "=non-negative diagonal entries (a positive semi-definite gain)"),
    ({"gains": {"approach": {"K_Pe": [1.0] * 5}}}, "gains.approach.K_Pe", "at least 6"),
    ({"gains": {"approach": {"K_Pn": [1.0, 2.0]}}}, "gains.approach.K_Pn", "=7 entries, one per arm joint (got 2)"),
    ({"gains": {"post_grasp": {"K_Pn": [1.0] * 6 + [-1.0]}}}, "gains.post_grasp.K_Pn", "=non-negative entries"),
    ({"gains": {"approach": {"K_Dn": [1.0] * 6 + [-1.0]}}}, "gains.approach.K_Dn", "=7 non-negative entries or a table {damping_ratio, scale}"),
    ({"gains": {"approach": {"K_Dn": [1.0] * 6}}}, "gains.approach.K_Dn", "=7 non-negative entries or a table {damping_ratio, scale}"),
    ({"gains": {"post_grasp": {"K_Dn": {"damping_ratio": 0.0}}}}, "gains.post_grasp.K_Dn", "greater than 0"),
    ({"gains": {"post_grasp": {"K_Dn": {"damping_ratio": 0.7, "scale": [1.0] * 6 + [0.0]}}}}, "gains.post_grasp.K_Dn.scale", "=7 positive entries"),
    ({"gains": {"post_grasp": {"K_Dn": {"damping_ratio": 0.7, "scale": [1.0] * 6}}}}, "gains.post_grasp.K_Dn.scale", "=7 positive entries"),
    ({"gains": {"approach": {"base_damping": [0.0] * 5 + [-1.0]}}}, "gains.approach.base_damping", "=non-negative entries"),
    # QPs
    ({"qp": {"F_c_max": [10.0, 10.0, 10.0, 7.0, 7.0, float("nan")]}}, "qp.F_c_max", "finite"),
    ({"qp": {"F_c_max": [10.0, 0.0, 10.0, 7.0, 7.0, 7.0]}}, "qp.F_c_max", "greater than 0"),
    ({"qp": {"F_c_max": [10.0, 10.0, 10.0, -7.0, 7.0, 7.0]}}, "qp.F_c_max", "greater than 0"),
    ({"qp": {"tau_b_max_Nm": [15.0, -15.0, 15.0]}}, "qp.tau_b_max_Nm", "greater than or equal to 0"),
    ({"qp": {"approach_Q_tau_b": -1.0}}, "qp.approach_Q_tau_b", "greater than or equal to 0"),
    ({"qp": {"post_grasp_Q_tau_r": -1.0}}, "qp.post_grasp_Q_tau_r", "greater than or equal to 0"),
    ({"qp": {"wheel_speed_horizon_s": 0.0}}, "qp.wheel_speed_horizon_s", "greater than 0"),
    ({"qp": {"force_model": "exact"}}, "qp.force_model", "full"),
    # simulation
    ({"simulation": {"duration_s": 0.0}}, "simulation.duration_s", "greater than 0"),
    ({"simulation": {"control_period_s": 1e-6}}, "simulation.control_period_s", "greater than or equal to"),
    ({"simulation": {"control_period_s": 0.5}}, "simulation.control_period_s", "less than or equal to"),
    ({"simulation": {"physics_substeps": 0}}, "simulation.physics_substeps", "greater than or equal to 1"),
    ({"simulation": {"weld_time_constant_s": 0.0}}, "simulation.weld_time_constant_s", "greater than 0"),
    ({"simulation": {"weld_damping_ratio": -5.0}}, "simulation.weld_damping_ratio", "greater than 0"),
    ({"simulation": {"log_every": 0}}, "simulation.log_every", "greater than or equal to 1"),
    ({"simulation": {"integrator": "Verlet"}}, "simulation.integrator", "RK4"),
    # sensors and faults
    ({"sensors": {"joint_position_noise_deg": -0.1}}, "sensors.joint_position_noise_deg", "greater than or equal to 0"),
    ({"sensors": {"delay_steps": -1}}, "sensors.delay_steps", "greater than or equal to 0"),
    ({"sensors": {"client_rate_scale": 0.0}}, "sensors.client_rate_scale", "greater than 0"),
    ({"faults": {"thruster_torque_axis_failed": 3}}, "faults.thruster_torque_axis_failed", "-1"),
    # [plant.client]: the plant's own client (model error)
    ({"plant": {"client": {"mass_kg": 0.0}}}, "plant.client.mass_kg", "greater than 0"),
    ({"plant": {"client": {"principal_moi_kg_m2": [1.0, 1.0, 3.0]}}}, "plant.client.principal_moi_kg_m2",
     "=principal moments [1. 1. 3.] violate the triangle inequality I1 + I2 >= I3"),
    ({"plant": {"client": {"half_extents_m": [0.5, 0.0, 0.5]}}}, "plant.client.half_extents_m", "=positive numbers"),
    ({"plant": {"client": {"com_offset_m": [float("nan"), 0.0, 0.0]}}}, "plant.client.com_offset_m", "finite"),
    ({"plant": {"client": {"mass": 1.0}}}, "plant.client.mass", "=unknown key (a typo?)"),
    # [client.uncertainty]: the robust force QP's set
    ({"client": {"uncertainty": {"mass_rel": -0.1}}}, "client.uncertainty.mass_rel", "greater than or equal to 0"),
    ({"client": {"uncertainty": {"mass_rel": 0.1, "mass_kg": 3.0}}}, "client.uncertainty", "give mass_rel or mass_kg, not both"),
    ({"client": {"uncertainty": {"com_m": [0.1, -0.1, 0.0]}}}, "client.uncertainty", "com_m: bounds must be >= 0"),
    ({"client": {"uncertainty": {"principal_axes_deg": float("inf")}}}, "client.uncertainty.principal_axes_deg", "finite"),
    # [contact]
    ({"contact": {"on_collision": "ignore"}}, "contact.on_collision", "'stop' or 'continue'"),
    ({"contact": {"clearance_margin_m": -0.01}}, "contact.clearance_margin_m", "greater than or equal to 0"),
    ({"contact": {"posture_min_clearance_m": float("nan")}}, "contact.posture_min_clearance_m", "finite"),
    ({"contact": {"grasp_envelope_m": 0.0}}, "contact.grasp_envelope_m", "greater than 0"),
    # [simulation] engine and [orbit] (the Basilisk engine only)
    ({"simulation": {"engine": "bullet"}}, "simulation.engine", "'mujoco' or 'basilisk'"),
    ({"orbit": {"altitude_m": 500e3}}, "", "[orbit] is simulated on the Basilisk engine only"),
    ({"simulation": {"engine": "basilisk"}, "orbit": {"altitude_m": -1.0}}, "orbit.altitude_m", "greater than 0"),
    ({"simulation": {"engine": "basilisk"}, "orbit": {"altitude_m": 500e3, "eccentricity": 1.0}}, "orbit.eccentricity", "less than 1"),
    ({"simulation": {"engine": "basilisk"}, "orbit": {"altitude_m": 500e3, "semi_major_axis_m": 7e6}}, "orbit",
     "give exactly one of semi_major_axis_m and altitude_m"),
    ({"simulation": {"engine": "basilisk"}, "orbit": {"semi_major_axis_m": 7.0e6, "eccentricity": 0.2}}, "orbit",
     "inside the central body"),
    ({"simulation": {"engine": "basilisk"}, "orbit": {"altitude_m": 500e3, "inclination_deg": 181.0}}, "orbit.inclination_deg",
     "less than or equal to 180"),
    ({"contact": {"posture_min_clearance_m": 5.0}}, "initial.joint_angles_deg", "^a posture without overlapping bodies"),
]


@pytest.mark.parametrize("over, field, match", BAD_FIELDS, ids=[b[1] + ":" + b[2] for b in BAD_FIELDS])
def test_every_geometric_and_physical_field_rejects_a_bad_value(over, field, match):
    _bad(over, field, match)


def test_several_problems_are_named_in_one_line_value_errors_first():
    data = merge(SIM, {"client": {"mass_kg": -1.0, "half_extents_m": [1.0]}, "servicer": {"base": {"mass_kg": -2.0}}})
    del data["qp"]
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data, "bad.toml", SIM_DIR)
    text = str(exc.value)
    assert "\n" not in text
    assert exc.value.field != "qp"  # a value error comes first, the missing table after
    assert "also" in text and "qp: required field is missing" in text
    # up to four problems: all named, nothing appended
    two = merge(SIM, {"client": {"mass_kg": -1.0}})
    del two["qp"]
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(two, "bad.toml", SIM_DIR)
    assert str(exc.value) == "bad.toml: client.mass_kg: Input should be greater than 0; also qp: required field is missing"
    # more than four problems: the count of the rest
    many = merge(SIM, {"client": {"mass_kg": -1.0, "half_extents_m": [1.0], "grasp_position_m": [1.0]},
                       "servicer": {"base": {"mass_kg": -2.0, "half_extents_m": [1.0]}},
                       "simulation": {"log_every": 0}})
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(many, "bad.toml", SIM_DIR)
    assert "(and 2 more)" in str(exc.value)


@pytest.mark.parametrize("name", ["sim", "hil", "sim_leo", *sorted(glob.glob(str(SIM_DIR / "hard" / "*.toml")))])
def test_bundled_scenarios_are_physically_possible(name):
    assert_physically_possible(load_scenario(name))


def test_unit_conversions_at_the_edge(sim):
    s = sim.spec
    np.testing.assert_allclose(sim.q0_arm, np.array(s.initial.joint_angles_deg) * math.pi / 180, rtol=1e-15)
    np.testing.assert_allclose(sim.q_grasp, np.array(s.approach.grasp_joint_angles_deg) * math.pi / 180, rtol=1e-15)
    axis = np.array(s.initial.client_spin_axis, float)
    np.testing.assert_allclose(sim.client_twist0[3:], s.initial.client_spin_rate_deg_s * math.pi / 180 * axis / np.linalg.norm(axis), rtol=1e-12)
    # the base is placed so that the initial joint angles put the end effector on the given pose
    from orbitgrasp.model import build_servicer_model
    sm = build_servicer_model(sim.servicer)
    data = sm.model.createData()
    q = sm.configuration(sim.base_position0, pin.Quaternion(sim.base_rotation0).coeffs(), sim.q0_arm)
    pin.framesForwardKinematics(sm.model, data, q)
    ee = data.oMf[sm.ee_frame]
    np.testing.assert_allclose(ee.translation, s.initial.ee_position_m, atol=1e-12)
    np.testing.assert_allclose(ee.rotation, rotation_from_euler_xyz_deg(s.initial.ee_euler_xyz_deg), atol=1e-12)
    # the client's grasp frame is on the given initial grasp pose
    Rg = sim.client_rotation0 @ sim.client.grasp_rotation
    pg = sim.client_position0 + sim.client_rotation0 @ sim.client.grasp_translation
    np.testing.assert_allclose(pg, s.initial.client_grasp_position_m, atol=1e-12)
    np.testing.assert_allclose(Rg, rotation_from_euler_xyz_deg(s.initial.client_grasp_euler_xyz_deg), atol=1e-12)
    # a client velocity given in world axes becomes the local twist
    v = [0.01, -0.02, 0.03]
    moving = load_scenario("sim", {"initial": {"client_velocity_m_s": v}})
    np.testing.assert_allclose(moving.client_rotation0 @ moving.client_twist0[:3], v, atol=1e-15)
    # thruster limits and the approach time pass through unchanged, in SI
    np.testing.assert_array_equal(sim.thruster_force_limit, s.servicer.thrusters.force_limit_N)
    np.testing.assert_array_equal(sim.thruster_torque_limit, s.servicer.thrusters.torque_limit_Nm)
    assert sim.approach_time == s.approach.duration_s
    np.testing.assert_allclose(sim.servicer.mount_rotation, rotation_from_euler_xyz_deg(s.servicer.arm.mount.euler_xyz_deg))
    np.testing.assert_array_equal(sim.servicer.mount_translation, s.servicer.arm.mount.position_m)
    np.testing.assert_array_equal(np.diag(sim.servicer.base.body.inertia), s.servicer.base.principal_moi_kg_m2)
    np.testing.assert_array_equal(sim.servicer.base.half_extents, s.servicer.base.half_extents_m)
    np.testing.assert_array_equal(sim.client.half_extents, s.client.half_extents_m)
    assert sim.client.body.mass == s.client.mass_kg and sim.servicer.base.body.mass == s.servicer.base.mass_kg


def test_safe_posture_and_dd_gains_resolve(sim):
    safe = [10.0, 20.0, -30.0, 40.0, 0.0, -10.0, 5.0]
    sc = load_scenario("sim", {"approach": {"safe_joint_angles_deg": safe},
                               "gains": {"approach": {"K_Dn": {"damping_ratio": 0.9, "scale": [1, 2, 3, 4, 5, 6, 7]}}}})
    np.testing.assert_allclose(sc.q_safe, np.radians(safe), rtol=1e-15)
    g = sc.gains_approach
    assert g.K_Dn is None and g.dd_ratio == 0.9
    np.testing.assert_array_equal(g.dd_scale, [1, 2, 3, 4, 5, 6, 7])
    assert sim.q_safe is None
    # explicit joint damping: the DD ratio is unused and the scale is ones
    h = load_scenario("hil").gains_post
    assert h.K_Dn is not None and np.array_equal(h.dd_scale, np.ones(7))
    # Gains.scaled: every stiffness and damping times the factor; the DD scale times its root
    s2 = g.scaled(4.0)
    np.testing.assert_allclose(s2.K_Pe, 4.0 * g.K_Pe)
    np.testing.assert_allclose(s2.K_De, 4.0 * g.K_De)
    np.testing.assert_allclose(s2.K_Pn, 4.0 * g.K_Pn)
    np.testing.assert_allclose(s2.dd_scale, 2.0 * g.dd_scale)
    np.testing.assert_allclose(s2.base_damping, 4.0 * g.base_damping)
    assert s2.dd_ratio == g.dd_ratio and s2.K_Dn is None
    np.testing.assert_allclose(h.scaled(0.25).K_Dn, 0.25 * h.K_Dn)


# ----------------------------------------------------------------------------------------------
# The wheels against elevation_deg


@pytest.mark.parametrize("elevation, count", [(30.0, 4), (50.0, 4), (-20.0, 5)])
def test_pyramid_wheel_axes_follow_elevation_deg(elevation, count):
    sc = load_scenario("sim", {"servicer": {"wheels": {"elevation_deg": elevation, "count": count}}})
    e = math.radians(elevation)
    w = sc.servicer.wheels
    assert len(w) == count
    radius = sc.spec.servicer.wheels.radius_m
    height = sc.spec.servicer.wheels.height_m
    for i, wheel in enumerate(w):
        az = math.pi / 4 + 2 * math.pi * i / count
        expected = np.array([math.cos(e) * math.cos(az), math.cos(e) * math.sin(az), math.sin(e)])
        np.testing.assert_allclose(wheel.axis, expected, atol=1e-15)
        # the axis is elevation_deg above the base xy-plane
        assert math.degrees(math.asin(wheel.axis[2])) == pytest.approx(elevation, abs=1e-9)
        np.testing.assert_allclose(wheel.position, [radius * math.cos(az), radius * math.sin(az), height], atol=1e-15)
        assert wheel.name == f"wheel{i + 1}"
        assert wheel.axial_inertia == sc.spec.servicer.wheels.axial_inertia_kg_m2
        assert wheel.transverse_inertia == sc.spec.servicer.wheels.transverse_inertia_kg_m2
        assert wheel.mass == sc.spec.servicer.wheels.mass_kg
        assert wheel.torque_limit == sc.spec.servicer.wheels.torque_limit_Nm
        assert wheel.speed_limit == sc.spec.servicer.wheels.speed_limit_rad_s
    # and the plant spins its rotors about those axes (MuJoCo's joint axes in base axes)
    plant = build_plant(sc)
    R_b = plant.data.xmat[plant.base_id].reshape(3, 3)
    for wheel in w:
        j = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_JOINT, wheel.name)
        np.testing.assert_allclose(R_b.T @ plant.data.xanchor[j] - R_b.T @ plant.data.xpos[plant.base_id], wheel.position, atol=1e-9)
        np.testing.assert_allclose(R_b.T @ plant.data.xaxis[j], wheel.axis, atol=1e-9)


def test_orthogonal_and_custom_wheels():
    sc = load_scenario("hil")
    off = sc.spec.servicer.wheels.offset_m
    np.testing.assert_allclose([w.axis for w in sc.servicer.wheels], np.eye(3), atol=0)
    np.testing.assert_allclose([w.position for w in sc.servicer.wheels], off * np.eye(3), atol=0)
    custom = load_scenario("sim", {"servicer": {"wheels": {"layout": "custom", "wheel": [
        {"axis": [0.0, 3.0, 4.0], "position_m": [0.1, 0.2, 0.3]}, {"axis": [2.0, 0.0, 0.0], "position_m": [0.0, 0.0, 0.0]}]}}})
    w = custom.servicer.wheels
    assert len(w) == 2 and w[1].name == "wheel2"
    np.testing.assert_allclose(w[0].axis, [0.0, 0.6, 0.8], atol=1e-15)
    np.testing.assert_allclose(w[1].axis, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(w[0].position, [0.1, 0.2, 0.3])
    assert w[0].torque_limit == custom.spec.servicer.wheels.torque_limit_Nm


# ----------------------------------------------------------------------------------------------
# extends = "...": a variant states only what differs


def _write(p, text):
    p.write_text(text)
    return p


def test_extends_merges_over_the_base_and_names_bad_bases(tmp_path):
    v = _write(tmp_path / "v.toml", 'extends = "sim"\nname = "v"\n[client]\nmass_kg = 400.0\n')
    sc = load_scenario(v)
    assert sc.name == "v" and sc.client.body.mass == 400.0 and sc.spec.extends == "sim"
    assert sc.servicer.n == 7  # the rest from the base, its arm file found from the base's folder
    # a chain: w extends v (a path relative to w), v extends sim
    w = _write(tmp_path / "w.toml", 'extends = "v.toml"\nname = "w"\n[initial]\nclient_spin_rate_deg_s = 1.0\n')
    sw = load_scenario(w)
    assert sw.client.body.mass == 400.0 and np.linalg.norm(sw.client_twist0[3:]) == pytest.approx(math.radians(1.0))
    # a base given by relative path, with a relative arm file next to it
    sub = tmp_path / "sub"
    sub.mkdir()
    arm = (SIM_DIR.parent / "arms" / "caesar_like.urdf").read_text()
    (sub / "arm.urdf").write_text(arm)
    base_text = bundled_scenario("sim").read_text().replace('file = "arms/caesar_like.urdf"', 'file = "arm.urdf"')
    _write(sub / "base.toml", base_text)
    rel = _write(tmp_path / "rel.toml", 'extends = "sub/base.toml"\nname = "rel"\n')
    assert load_scenario(rel).servicer.n == 7

    def fails(text, expected):
        p = _write(tmp_path / "bad.toml", text)
        with pytest.raises(ScenarioError) as exc:
            load_scenario(p)
        assert exc.value.field == "extends" and exc.value.source == str(p) and exc.value.expected == expected, str(exc.value)

    fails('extends = 3\nname = "x"\n', "the name of a bundled scenario or a path to a scenario file")
    fails('extends = "nope"\nname = "x"\n', "a bundled scenario or an existing file (got 'nope')")
    _write(tmp_path / "loop.toml", 'extends = "loop.toml"\nname = "x"\n')
    with pytest.raises(ScenarioError) as exc:
        load_scenario(tmp_path / "loop.toml")
    assert exc.value.field == "extends" and exc.value.source == str(tmp_path / "loop.toml")
    assert exc.value.expected == "a chain of at most 8 base scenarios (is there a cycle?)"
    # a base without a [servicer] table: the missing table is named, no raw exception
    _write(tmp_path / "partial.toml", 'name = "partial"\n')
    with pytest.raises(ScenarioError) as exc:
        load_scenario(_write(tmp_path / "uses_partial.toml", 'extends = "partial.toml"\nname = "u"\n'))
    assert "required field is missing" in str(exc.value)
    # a chain of exactly 8 bases loads
    prev = "sim"
    for i in range(8):
        _write(tmp_path / f"c{i}.toml", f'extends = "{prev}"\nname = "c{i}"\n')
        prev = f"c{i}.toml"
    assert load_scenario(tmp_path / "c7.toml").name == "c7"
    _write(tmp_path / "c8.toml", 'extends = "c7.toml"\nname = "c8"\n')
    with pytest.raises(ScenarioError, match="at most 8"):
        load_scenario(tmp_path / "c8.toml")


def test_merge_is_recursive_and_does_not_touch_its_inputs():
    a = {"x": {"y": 1, "z": {"w": 2}}, "k": 1}
    b = {"x": {"z": {"w": 3}, "n": 4}, "k": {"new": 1}}
    out = merge(a, b)
    assert out == {"x": {"y": 1, "z": {"w": 3}, "n": 4}, "k": {"new": 1}}
    assert a == {"x": {"y": 1, "z": {"w": 2}}, "k": 1} and b == {"x": {"z": {"w": 3}, "n": 4}, "k": {"new": 1}}


def test_scaled_gains_scale_the_base_damping_too():
    sc = load_scenario("sim", {"gains": {"post_grasp": {"base_damping": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]}}})
    np.testing.assert_allclose(sc.gains_post.scaled(3.0).base_damping, [3.0, 6.0, 9.0, 12.0, 15.0, 18.0])
    np.testing.assert_allclose(sc.gains_post.base_damping, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])


def test_files_that_cannot_be_read(tmp_path):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(tmp_path / "nope.toml")
    assert exc.value.source == str(tmp_path / "nope.toml") and exc.value.field == ""
    assert exc.value.expected == "no such scenario file, and no bundled scenario of that name (try 'sim' or 'hil')"
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00name")
    with pytest.raises(ScenarioError, match="cannot read the file") as exc:
        load_scenario(p)
    assert exc.value.field == "" and str(p) in str(exc.value)
    q = _write(tmp_path / "broken.toml", "name = \n")
    with pytest.raises(ScenarioError, match="not valid TOML") as exc:
        load_scenario(q)
    assert exc.value.field == "" and str(q) in str(exc.value)
    assert bundled_scenario("nope") is None and bundled_scenario("sim").name == "sim.toml"


def test_a_scenario_file_is_named_in_its_errors_and_finds_its_arm_next_to_it(tmp_path):
    arm = SIM_DIR.parent / "arms" / "caesar_like.urdf"
    (tmp_path / "arm.urdf").write_text(arm.read_text())
    text = bundled_scenario("sim").read_text().replace('file = "arms/caesar_like.urdf"', 'file = "arm.urdf"')
    p = _write(tmp_path / "mine.toml", text)
    sc = load_scenario(p)
    assert sc.source == str(p) and sc.spec_dir == tmp_path and sc.servicer.arm.source == str(tmp_path / "arm.urdf")
    q = _write(tmp_path / "bad.toml", text.replace("mass_kg = 350.0", "mass_kg = -350.0"))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(q)
    assert exc.value.source == str(q) and exc.value.field == "client.mass_kg"


def test_an_absolute_arm_file_and_a_scenario_next_to_its_arm(tmp_path):
    arm = SIM_DIR.parent / "arms" / "caesar_like.urdf"
    data = merge(SIM, {"servicer": {"arm": {"file": str(arm)}}})
    assert parse_scenario(data, "abs.toml", tmp_path).servicer.arm.source.endswith("caesar_like.urdf")
    (tmp_path / "mine.urdf").write_text(arm.read_text())
    data = merge(SIM, {"servicer": {"arm": {"file": "mine.urdf"}}})
    assert parse_scenario(data, "mine.toml", tmp_path).servicer.arm.source == str(tmp_path / "mine.urdf")


def test_zero_and_fractional_gains_are_valid():
    """Gains are non-negative: 0 (a task axis left free) and values below 1 load as given."""
    sc = load_scenario("sim", {"gains": {"approach": {
        "K_Pe": [0.0, 0.5, 250.0, 50.0, 50.0, 50.0], "K_De": [0.0, 0.25, 200.0, 125.0, 125.0, 125.0],
        "K_Pn": [0.0, 0.5, 100.0, 100.0, 50.0, 40.0, 40.0], "K_Dn": [0.0, 0.3, 20.0, 20.0, 10.0, 8.0, 8.0]}}})
    g = sc.gains_approach
    np.testing.assert_array_equal(g.K_Pe[:2], [0.0, 0.5])
    np.testing.assert_array_equal(g.K_De[:2], [0.0, 0.25])
    np.testing.assert_array_equal(g.K_Pn[:2], [0.0, 0.5])
    np.testing.assert_array_equal(g.K_Dn[:2], [0.0, 0.3])


def test_resolve_defaults_and_the_described_parts(tmp_path, monkeypatch):
    from orbitgrasp.scenario import ScenarioSpec, resolve

    spec = ScenarioSpec.model_validate(merge(SIM, {"client": {"half_extents_m": [0.4, 0.7, 0.9]}}))
    sc = resolve(spec)
    assert sc.source == "<string>" and sc.spec_dir == Path(".")
    assert sc.servicer.name == "sim"
    np.testing.assert_array_equal(sc.client.half_extents, [0.4, 0.7, 0.9])
    with pytest.raises(ScenarioError) as exc:
        resolve(ScenarioSpec.model_validate(merge(SIM, {"client": {"half_extents_m": [0.4, 0.0, 0.9]}})))
    assert str(exc.value).startswith("<string>: client.half_extents_m: ")
    # a relative arm file is looked up next to the scenario, not in the working directory
    (tmp_path / "arm.urdf").write_text((SIM_DIR.parent / "arms" / "caesar_like.urdf").read_text())
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    (elsewhere / "arm.urdf").write_text("<robot name='broken'/>")
    monkeypatch.chdir(elsewhere)
    data = merge(SIM, {"servicer": {"arm": {"file": "arm.urdf"}}})
    assert parse_scenario(data, "s.toml", tmp_path).servicer.arm.source == str(tmp_path / "arm.urdf")


# ---- survivors of the mutation run (issue 20): parse_scenario's one-line message, the inclusive
# joint limits of the grasp and safe postures, the reach check, [plant.client], [client.uncertainty]


def _message(data) -> ScenarioError:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data)
    return exc.value


def test_the_one_line_message_names_each_problem_once():
    e = _message(merge(SIM, {"client": {"mass_kg": -1.0}}))
    assert str(e) == "<string>: client.mass_kg: Input should be greater than 0"  # the default source, no "also"
    e = _message(merge(SIM, {"client": {"mas_kg": 1.0}}))
    assert e.expected == "unknown key (a typo?)"
    data = merge(SIM, {"client": {"mass_kg": -1.0}})
    del data["approach"]  # a missing table that sorts before "client": value errors still first
    e = _message(data)
    assert e.field == "client.mass_kg" and e.expected == "Input should be greater than 0; also approach: required field is missing"
    # the first field of the file missing ([servicer]): still after the value errors, joined by "; "
    data = merge(SIM, {"client": {"mass_kg": -1.0, "half_extents_m": [1.0]}})
    del data["servicer"]
    e = _message(data)
    assert e.field == "client.mass_kg"
    assert str(e).startswith("<string>: client.mass_kg: Input should be greater than 0; also client.half_extents_m: ")
    assert str(e).endswith("; servicer: required field is missing") and str(e).count("; ") == 2
    four = merge(SIM, {"client": {"mass_kg": -1.0, "half_extents_m": [1.0]}, "servicer": {"base": {"mass_kg": -2.0}},
                       "simulation": {"log_every": 0}})
    e = _message(four)
    assert str(e).count("; ") == 3 and "more)" not in str(e)  # four problems: all named, no count
    five = merge(four, {"servicer": {"base": {"half_extents_m": [1.0]}}})
    e = _message(five)
    assert str(e).count("; ") == 3 and str(e).endswith(" (and 1 more)")  # the first, three more, the count


def test_grasp_and_safe_postures_may_sit_on_a_joint_limit():
    arm = load_scenario("sim").servicer.arm
    up, lo = math.degrees(arm.upper[0]), math.degrees(arm.lower[0])  # (joint 1: no overlap at either)
    assert math.radians(up) == arm.upper[0] and math.radians(lo) == arm.lower[0]  # exact round trip
    for name in ("grasp_joint_angles_deg", "safe_joint_angles_deg"):
        for edge in (up, lo):
            q = [edge, 50.0, 0.0, 115.0, 90.0, -75.0, 50.0]
            sc = load_scenario("sim", {"approach": {name: q}})
            assert (sc.q_grasp if name.startswith("grasp") else sc.q_safe)[0] == pytest.approx(math.radians(edge), abs=0)
        over = [up + 1e-6, 50.0, 0.0, 115.0, 90.0, -75.0, 50.0]
        _bad({"approach": {name: over}}, f"approach.{name}[0]", "=an angle within the joint limits")


def test_the_reach_check_at_its_limit():
    """A grasp point farther from the base than 4 x the arm's length + |base half extents|."""
    sc = load_scenario("sim")
    arm = sc.servicer.arm
    arm_len = sum(np.linalg.norm(j.translation) for j in arm.joints) + np.linalg.norm(arm.ee_translation)
    limit = 4.0 * arm_len + np.linalg.norm(sc.spec.servicer.base.half_extents_m)
    g0 = np.array(sc.spec.initial.client_grasp_position_m)
    d = (g0 - sc.base_position0) / np.linalg.norm(g0 - sc.base_position0)
    for f, ok in ((0.99, True), (1.01, False)):
        g = sc.base_position0 + f * limit * d
        over = {"initial": {"client_grasp_position_m": [float(x) for x in g]}}
        if ok:
            assert load_scenario("sim", over).spec.initial.client_grasp_position_m == pytest.approx(g)
        else:
            _bad(over, "initial.client_grasp_position_m", "^a grasp point the servicer can reach")


def test_plant_client_overrides_only_the_plant():
    sc = load_scenario("sim")
    assert sc.plant_client.body.mass == sc.client.body.mass and not np.any(sc.plant_client.body.com)
    np.testing.assert_array_equal(sc.plant_client.body.inertia, sc.client.body.inertia)
    com = [0.01, -0.02, 0.03]
    p = load_scenario("sim", {"plant": {"client": {"mass_kg": 420.0, "com_offset_m": com}}})
    assert p.plant_client.body.mass == 420.0 and p.client.body.mass == 350.0
    np.testing.assert_array_equal(p.plant_client.body.com, com)
    np.testing.assert_array_equal(p.plant_client.body.inertia, sc.client.body.inertia)
    np.testing.assert_array_equal(p.client.body.com, np.zeros(3))
    ones = load_scenario("sim", {"plant": {"client": {"com_offset_m": [0.1, 0.1, 0.1]}}})
    np.testing.assert_array_equal(ones.plant_client.body.com, [0.1, 0.1, 0.1])
    assert ones.plant_client.body.mass == 350.0
    m = load_scenario("sim", {"plant": {"client": {"mass_kg": 300.0}}})
    assert m.plant_client.body.mass == 300.0 and not np.any(m.plant_client.body.com)


def test_client_uncertainty_resolves_to_si_bounds():
    """Each form by hand: the SIM client (350 kg, I = 58.33 kg m^2 each, handle 1 m from the CoM)."""
    import dataclasses

    from orbitgrasp.scenario import ClientUncertaintySpec

    c = load_scenario("sim").client
    lever = float(np.linalg.norm(c.grasp_translation))
    assert lever == 1.0
    u = ClientUncertaintySpec(mass_rel=0.2, principal_moi_rel=0.1, com_rel=0.05, principal_axes_deg=2.0).resolve(c)
    assert u.mass == pytest.approx(70.0, rel=1e-15)
    np.testing.assert_allclose(u.principal_moi, 0.1 * np.diag(c.body.inertia), rtol=1e-15)
    np.testing.assert_allclose(u.com, [0.05, 0.05, 0.05], rtol=1e-15)
    np.testing.assert_allclose(u.axes, np.radians([2.0, 2.0, 2.0]), rtol=1e-15)
    v = ClientUncertaintySpec(mass_kg=30.0, principal_moi_kg_m2=[1.0, 2.0, 3.0], com_m=[0.01, 0.02, 0.03],
                              principal_axes_deg=[1.0, 0.0, 3.0]).resolve(c)
    assert v.mass == 30.0
    np.testing.assert_array_equal(v.principal_moi, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(v.com, [0.01, 0.02, 0.03])
    np.testing.assert_allclose(v.axes, np.radians([1.0, 0.0, 3.0]), rtol=1e-15)
    w = ClientUncertaintySpec(principal_moi_rel=[0.1, 0.2, 0.3], com_rel=[0.1, 0.0, 0.2]).resolve(
        dataclasses.replace(c, grasp_translation=np.array([0.0, 3.0, 4.0])))
    np.testing.assert_allclose(w.principal_moi, np.array([0.1, 0.2, 0.3]) * np.diag(c.body.inertia), rtol=1e-15)
    np.testing.assert_allclose(w.com, [0.5, 0.0, 1.0], rtol=1e-15)  # lever 5 m
    assert w.mass == 0.0 and not np.any(w.axes)
    # nothing given: a zero-width set; a handle at the CoM: the lever is floored at 1 mm
    z = ClientUncertaintySpec().resolve(c)
    assert z.mass == 0.0 and not np.any(z.principal_moi) and not np.any(z.com) and not np.any(z.axes)
    h = ClientUncertaintySpec(com_rel=0.5).resolve(dataclasses.replace(c, grasp_translation=np.zeros(3)))
    np.testing.assert_allclose(h.com, [5e-4, 5e-4, 5e-4], rtol=1e-15)
    # the scenario table reaches the same resolve
    sc = load_scenario("sim", {"client": {"uncertainty": {"mass_rel": 0.2}}})
    assert sc.spec.client.uncertainty.resolve(sc.client).mass == pytest.approx(70.0)


def test_the_reach_check_accepts_a_grasp_point_exactly_at_its_limit():
    """The reach bound is strict: a grasp point exactly 4 x arm length + |base half extents|
    from the base (along x: the distance is exact in floating point) loads; the next float
    beyond it fails."""
    sc = load_scenario("sim")
    arm = sc.servicer.arm
    arm_len = sum(np.linalg.norm(j.translation) for j in arm.joints) + np.linalg.norm(arm.ee_translation)
    limit = 4.0 * arm_len + np.linalg.norm(sc.spec.servicer.base.half_extents_m)
    b = sc.base_position0
    g = [float(b[0] + limit), float(b[1]), float(b[2])]
    assert np.linalg.norm(np.array(g) - b) == limit
    load_scenario("sim", {"initial": {"client_grasp_position_m": g}})
    beyond = [float(np.nextafter(g[0], np.inf) + 1e-12), g[1], g[2]]
    _bad({"initial": {"client_grasp_position_m": beyond}}, "initial.client_grasp_position_m", "^a grasp point the servicer can reach")


def test_a_plant_client_com_offset_of_one_metre_per_axis_is_applied():
    """com_offset_m = (1, 1, 1) m (any value, not only those != 1) moves the plant client's CoM."""
    p = load_scenario("sim", {"plant": {"client": {"com_offset_m": [1.0, 1.0, 1.0]}}})
    np.testing.assert_array_equal(p.plant_client.body.com, [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(p.client.body.com, np.zeros(3))


# ---- the pulsed-thruster wiring (_thruster_layout and its checks in resolve): the layout and the
# eq. (25) torque box, computed independently through orbitgrasp.actuation, for a layout given
# inline, by bundled name, by relative and absolute file path; every refusal with source, field
# and whole message
HE = SIM["servicer"]["base"]["half_extents_m"]
INLINE = {"layout": "pods16", "max_force_N": 22.0, "min_on_time_s": 0.01, "valve_period_s": 0.05,
          "isp_s": 220.0, "standoff_m": 0.1, "pod_height_m": 0.0}
# a layout of its own (11 N thrusters) so that a file read is told apart from the bundled 22 N one
LAYOUT_FILE = """[servicer.thrusters]
layout = "pods16"
max_force_N = 11.0
min_on_time_s = 0.02
valve_period_s = 0.1
isp_s = 220.0
standoff_m = 0.1
pod_height_m = 0.0
"""


def _expected_box(layout):
    auth = layout.authority()
    fbox = 0.5 * np.array([min(auth[f"+f{a}"], auth[f"-f{a}"]) for a in "xyz"])
    return layout_torque_box(layout, fbox)


def _assert_wiring(sc, layout):
    assert sc.thruster_layout is not None
    assert sc.thruster_layout.count == layout.count == 16
    np.testing.assert_array_equal(sc.thruster_layout.max_force, layout.max_force)
    np.testing.assert_allclose(sc.thruster_layout.B, layout.B, atol=1e-12)
    assert sc.thruster_torque_box is not None
    box = np.asarray(sc.thruster_torque_box)
    assert box.shape == (3,) and np.all(box > 0)
    np.testing.assert_allclose(box, _expected_box(layout), rtol=1e-9, atol=1e-9)




def _pulsed(layout) -> dict:
    return merge(SIM, {"servicer": {"thrusters": {"model": "pulsed", "layout": layout}}})


def test_force_share_value():
    assert PULSED_FORCE_SHARE == 0.5


def test_sim_pulsed_layout_and_torque_box():
    sc = load_scenario("sim_pulsed")
    layout = parse_layout(INLINE, HE)
    _assert_wiring(sc, layout)
    assert np.all(sc.thruster_layout.max_force == 22.0)
    np.testing.assert_allclose(sc.thruster_layout.min_on_time, 0.01)
    assert sc.thruster_layout.valve_period == 0.05


def test_ideal_scenario_has_no_layout_nor_box():
    sc = load_scenario("sim")
    assert sc.thruster_layout is None and sc.thruster_torque_box is None
    # an ideal scenario keeps its thruster_error (only pulsed refuses it)
    sc = parse_scenario(merge(SIM, {"actuators": {"thruster_error": {}}}), "ok.toml", SIM_DIR)
    assert sc.thruster_layout is None


def test_bundled_layout_by_name():
    sc = parse_scenario(_pulsed("sim"), "ok.toml", SIM_DIR)
    layout = load_layout("sim", HE)
    _assert_wiring(sc, layout)
    assert np.all(sc.thruster_layout.max_force == 22.0)
    np.testing.assert_allclose(sc.thruster_layout.min_on_time, 0.02)
    assert sc.thruster_layout.valve_period == 0.1


def test_layout_file_relative_to_the_scenario(tmp_path, monkeypatch):
    (tmp_path / "lay").mkdir()
    (tmp_path / "lay" / "mine.toml").write_text(LAYOUT_FILE)
    monkeypatch.chdir(tmp_path / "lay")  # a path taken relative to the cwd would not be found...
    (tmp_path / "lay" / "lay").mkdir()  # ...nor one joined twice
    sc = parse_scenario(_pulsed("lay/mine.toml"), "ok.toml", tmp_path)
    layout = load_layout(tmp_path / "lay" / "mine.toml", HE)
    _assert_wiring(sc, layout)
    assert np.all(sc.thruster_layout.max_force == 11.0)


def test_layout_file_absolute(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text(LAYOUT_FILE)
    sc = parse_scenario(_pulsed(str(f)), "ok.toml", SIM_DIR)
    _assert_wiring(sc, load_layout(f, HE))
    assert np.all(sc.thruster_layout.max_force == 11.0)


def test_layout_uses_the_scenario_base(tmp_path):
    """The pods sit on the scenario's base: a bigger base moves them (and the box grows)."""
    big = [HE[0] + 0.2, HE[1] + 0.2, HE[2]]
    data = merge(_pulsed(INLINE), {"servicer": {"base": {"half_extents_m": big}}})
    sc = parse_scenario(data, "ok.toml", SIM_DIR)
    layout = parse_layout(INLINE, big)
    _assert_wiring(sc, layout)
    assert np.all(sc.thruster_torque_box > _expected_box(parse_layout(INLINE, HE)) + 1e-6)
    data = merge(_pulsed("sim"), {"servicer": {"base": {"half_extents_m": big}}})
    sc = parse_scenario(data, "ok.toml", SIM_DIR)
    _assert_wiring(sc, load_layout("sim", big))


def _refused(data, source, field, expected, spec_dir=SIM_DIR):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data, source, spec_dir)
    assert exc.value.source == source
    assert exc.value.field == field
    assert exc.value.expected == expected
    return exc.value


def test_unknown_layout_name_refused(tmp_path):
    _refused(_pulsed("nosuch"), "bad.toml", "servicer.thrusters.layout",
             "a bundled layout name ('sim', 'hil') or a layout file (no 'nosuch')", tmp_path)
    _refused(_pulsed("mine.toml"), "bad.toml", "servicer.thrusters.layout",
             "a bundled layout name ('sim', 'hil') or a layout file (no 'mine.toml')", tmp_path)


def test_inline_layout_error_names_source_and_field():
    bad = dict(INLINE, max_force_N=-1.0)
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(_pulsed(bad), "bad.toml", SIM_DIR)
    assert exc.value.source == "bad.toml"
    assert exc.value.field == "servicer.thrusters.layout.max_force_N", exc.value.field
    bad = dict(INLINE, typo=1)
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(_pulsed(bad), "bad.toml", SIM_DIR)
    assert exc.value.source == "bad.toml"
    assert exc.value.field == "servicer.thrusters.layout.typo"
    assert exc.value.expected == "unknown key (a typo?)"


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_failed_torque_axis_refused_with_pulsed(axis):
    _refused(merge(_pulsed("sim"), {"faults": {"thruster_torque_axis_failed": axis}}), "bad.toml",
             "faults.thruster_torque_axis_failed",
             "no failed torque axis with model = 'pulsed' (leave the thruster out of a custom layout instead)")


def test_failed_torque_axis_allowed_when_ideal():
    sc = parse_scenario(merge(SIM, {"faults": {"thruster_torque_axis_failed": 0}}), "ok.toml", SIM_DIR)
    assert sc.thruster_layout is None


def test_thruster_error_refused_with_pulsed():
    _refused(merge(_pulsed("sim"), {"actuators": {"thruster_error": {}}}), "bad.toml",
             "actuators.thruster_error",
             "no thruster_error with model = 'pulsed': it models the continuous base wrench; an on/off "
             "thruster's force error belongs to its layout entry")


def test_pods12_box_leaves_the_force_share():
    """pods12 couples force and torque: the box keeps half the force authority free, so it is
    smaller than the no-force box (pods16 is decoupled and cannot tell)."""
    spec = dict(INLINE, layout="pods12")
    sc = parse_scenario(_pulsed(spec), "ok.toml", SIM_DIR)
    layout = parse_layout(spec, HE)
    assert sc.thruster_layout.count == 12
    box = np.asarray(sc.thruster_torque_box)
    np.testing.assert_allclose(box, _expected_box(layout), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(box, [30.71851852, 15.95, 7.975], rtol=1e-6)
    assert np.all(layout_torque_box(layout, None) > box + 1.0)
