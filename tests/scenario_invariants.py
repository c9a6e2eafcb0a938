"""What every loaded scenario satisfies (used by the fuzz test and tests/test_pinned_scenario.py).

A scenario that loads is physically possible and ready to build: these are the checks that a
file rejected by none of the validators must pass, so a validator that is dropped shows up as a
loaded file that breaks one of them.
"""

from __future__ import annotations

import math

import numpy as np

from orbitgrasp.model.description import check_inertia
from orbitgrasp.scenario import Scenario


def _finite(*xs) -> bool:
    return all(np.all(np.isfinite(np.asarray(x, dtype=float))) for x in xs)


def _rotation(R) -> bool:
    R = np.asarray(R, dtype=float)
    return R.shape == (3, 3) and np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0


def assert_physically_possible(sc: Scenario) -> None:
    s = sc.servicer
    check_inertia("base", s.base.body.mass, s.base.body.inertia)
    check_inertia("client", sc.client.body.mass, sc.client.body.inertia)
    # the plant's own client ([plant.client]): as physical as the controller's
    pc = sc.plant_client
    check_inertia("plant client", pc.body.mass, pc.body.inertia)
    assert _finite(pc.half_extents, pc.body.com, pc.grasp_translation) and np.all(pc.half_extents > 0), "plant client"
    assert _rotation(pc.grasp_rotation)
    if sc.spec.client.uncertainty is not None:  # [client.uncertainty]: finite, non-negative bounds
        u = sc.spec.client.uncertainty.resolve(sc.client)
        assert math.isfinite(u.mass) and u.mass >= 0
        assert _finite(u.principal_moi, u.com, u.axes) and min(u.principal_moi.min(), u.com.min(), u.axes.min()) >= 0
    assert sc.spec.contact.clearance_margin_m >= 0 and math.isfinite(sc.spec.contact.posture_min_clearance_m)
    assert sc.spec.contact.grasp_envelope_m > 0
    o = sc.spec.orbit  # [orbit]: a bound orbit above the central body, on the engine that flies it
    if o is not None:
        assert sc.spec.simulation.engine == "basilisk" and 0 <= o.eccentricity < 1 and 0 <= o.inclination_deg <= 180
        assert o.periapsis_radius > o.body.radius and math.isfinite(o.periapsis_radius)
    assert _finite(s.base.half_extents) and np.all(s.base.half_extents > 0), "base half extents"
    assert _finite(sc.client.half_extents) and np.all(sc.client.half_extents > 0), "client half extents"
    assert s.arm.n >= 1
    s.arm.check()
    for w in s.wheels:
        w.rotor().check(w.name)
        assert _finite(w.axis, w.position) and math.isclose(np.linalg.norm(w.axis), 1.0, rel_tol=1e-9), w.name
        assert w.torque_limit > 0 and w.speed_limit > 0, w.name
    assert _rotation(s.mount_rotation) and _finite(s.mount_translation)
    assert _rotation(sc.client.grasp_rotation) and _finite(sc.client.grasp_translation)
    assert _rotation(sc.base_rotation0) and _rotation(sc.client_rotation0)
    assert _finite(sc.base_position0, sc.client_position0, sc.client_twist0)
    # initial and grasp postures have one angle per joint, within the joint limits
    for q in (sc.q0_arm, sc.q_grasp) + ((sc.q_safe,) if sc.q_safe is not None else ()):
        assert q.shape == (s.arm.n,) and np.all(s.arm.lower <= q) and np.all(q <= s.arm.upper)
    # the client spins at the given rate
    spec = sc.spec
    assert math.isclose(np.linalg.norm(sc.client_twist0[3:]), math.radians(spec.initial.client_spin_rate_deg_s),
                        rel_tol=1e-9, abs_tol=1e-15)
    # limits: none negative; the force limits of the interface strictly positive (they divide)
    assert np.all(sc.thruster_force_limit >= 0) and np.all(sc.thruster_torque_limit >= 0)
    assert np.all(np.asarray(spec.qp.F_c_max) > 0) and np.all(np.asarray(spec.qp.tau_b_max_Nm) >= 0)
    assert sc.approach_time > 0
    c = spec.capture
    assert min(c.position_tolerance_m, c.orientation_tolerance_deg, c.velocity_tolerance_m_s,
               c.angular_velocity_tolerance_deg_s, c.window_s) > 0
    sim = spec.simulation
    assert sim.duration_s > 0 and sim.control_period_s > 0 and sim.physics_substeps >= 1
    assert sim.weld_time_constant_s > 0 and sim.weld_damping_ratio > 0
    for g in (sc.gains_approach, sc.gains_post):
        assert g.K_Pe.shape == (6,) and g.K_De.shape == (6,) and g.K_Pn.shape == (s.arm.n,)
        assert np.all(g.K_Pe >= 0) and np.all(g.K_De >= 0) and np.all(g.K_Pn >= 0) and np.all(g.base_damping >= 0)
        if g.K_Dn is None:
            assert g.dd_ratio > 0 and g.dd_scale.shape == (s.arm.n,) and np.all(g.dd_scale > 0)
        else:
            assert g.K_Dn.shape == (s.arm.n,) and np.all(g.K_Dn >= 0)
