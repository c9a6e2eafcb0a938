"""The compiled core (csrc/core.hpp) against the numpy reference path (issue 6).

Both controllers get the same measurements, step by step, along a closed-loop trajectory of the
ideal Pinocchio plant (examples/pinocchio_plant.py) flown by the reference controller: the
approach, then a grasp and the post-grasp phase with limits low enough that both QPs bind.
Gamma (and what the step reports) must agree to 1e-10 relative.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp import UnifiedController
from orbitgrasp.control import compiled
from orbitgrasp.control.unified import config_from_scenario
from orbitgrasp.model.dynamics import ServicerDynamics

from conftest import random_state, six_joint_servicer

_spec = importlib.util.spec_from_file_location(
    "pinocchio_plant", Path(__file__).resolve().parents[1] / "examples" / "pinocchio_plant.py"
)
example = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(example)

TOL = 1e-10
# HIL is worse conditioned (cond M ~ 6e4; its post-grasp client, 1600 kg m^2 about the grasp
# point, against a light wrist): there a 1-ulp change of the joint angles moves the reference
# path's own Gamma by up to 4e-11 relative, and the two paths differ by up to 2.6e-10.
TOL_HIL = 1e-9


def test_core_is_built():
    """The install must build the core (setup.py); without it the fast path is not tested."""
    assert compiled.available(), "orbitgrasp._core did not build: see the pip install log"


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _lockstep(servicer, client, config, q0, v0, client0, n_approach, n_post, grasp_offset=None):
    """Fly the reference controller on the ideal plant; step the compiled one on the same
    measurements. Returns per-step (phase, rel. Gamma difference, info pairs)."""
    ref = UnifiedController(servicer, client, config.__class__(**{**config.__dict__, "core": "reference"}))
    fast = UnifiedController(servicer, client, config.__class__(**{**config.__dict__, "core": "compiled"}))
    assert ref.core == "reference" and fast.core == "compiled"
    sm = ref.model
    plant = example.PinocchioPlant(sm.model, q0, v0)
    dt = config.control_period
    rows = []
    grasped, c_state = False, client0
    for k in range(n_approach + n_post):
        m = plant.measurement(k * dt, sm.n, c_state)
        if k == n_approach:  # close the grasp: the client's grasp frame at the end effector
            ee = ServicerDynamics(sm).ee_placement(plant.q)
            c_T_g = pin.SE3(client.grasp_rotation, client.grasp_translation)
            off = grasp_offset if grasp_offset is not None else pin.SE3.Identity()
            w_T_c = ee * off * c_T_g.inverse()
            c_state = (np.array(w_T_c.translation), pin.Quaternion(w_T_c.rotation).coeffs().copy(), np.zeros(6))
            grasped = True
        if grasped:
            m = plant.measurement(k * dt, sm.n, c_state)
            m.grasped = True
        G_ref = ref.step(m).generalized()
        G_fast = fast.step(m).generalized()
        assert ref.faults == 0 and fast.faults == 0, (ref.info.fault, fast.info.fault)
        rows.append((ref.phase, _rel(G_fast, G_ref), ref.info, fast.info))
        plant.step(G_ref, dt)
    return rows


def _check(rows, tol=TOL):
    worst = {}
    for phase, d, ri, fi in rows:
        worst[phase] = max(worst.get(phase, 0.0), d)
        assert fi.force_qp_ok == ri.force_qp_ok and fi.torque_qp_ok == ri.torque_qp_ok
        assert fi.force_qp_active == ri.force_qp_active and fi.torque_qp_active == ri.torque_qp_active
        for name in ("F_e", "F_e_nominal", "F_c_estimate", "joint_error", "ee_position"):
            a, b = getattr(fi, name), getattr(ri, name)
            # the eq. (5) estimate (a diagnostic) solves with A M^-1 A^T: 100x looser
            bound = 100 * tol if name == "F_c_estimate" else tol
            assert _rel(a, b) <= bound or np.linalg.norm(a - b) < 1e-12, name
        assert abs(fi.position_error - ri.position_error) <= tol * max(ri.position_error, 1e-9)
        # arccos near 1: an angle of 1e-8 rad is resolved to ~1e-8 only, in both paths
        assert abs(fi.orientation_error - ri.orientation_error) <= 1e-7
        assert abs(fi.manipulability - ri.manipulability) <= tol * ri.manipulability
    assert worst["approach"] <= tol and worst["post-grasp"] <= tol, worst
    return worst


def _initial(scenario, ctrl_model, rng, speed):
    q0 = ctrl_model.configuration(scenario.base_position0, pin.Quaternion(scenario.base_rotation0).coeffs(),
                                  scenario.q0_arm if scenario.q0_arm.size == ctrl_model.n else np.zeros(ctrl_model.n))
    v0 = rng.normal(size=ctrl_model.nv) * speed
    client0 = (scenario.client_position0, pin.Quaternion(scenario.client_rotation0).coeffs(), scenario.client_twist0)
    return q0, v0, client0


@pytest.mark.parametrize("name", ["sim", "hil"])
def test_same_gamma_both_phases_both_qps_binding(name, request):
    """SIM (DD damping, 4 pyramid wheels) and HIL (diagonal K_Dn, base-twist damping)."""
    sc = request.getfixturevalue(name)
    rng = np.random.default_rng(3)
    limits = {"sim": [0.3, 0.3, 0.3, 0.1, 0.1, 0.1], "hil": [0.1, 0.1, 0.1, 0.02, 0.02, 0.02]}[name]
    cfg = config_from_scenario(sc, F_c_max=np.array(limits), tau_b_max=np.full(3, 0.2))
    ctrl = UnifiedController(sc.servicer, sc.client, cfg)
    q0, v0, c0 = _initial(sc, ctrl.model, rng, 0.02)
    rows = _lockstep(sc.servicer, sc.client, cfg, q0, v0, c0, 150, 150,
                     grasp_offset=pin.SE3(pin.exp3(np.array([0.01, -0.02, 0.01])), np.array([0.004, -0.003, 0.002])))
    post = [r for r in rows if r[0] == "post-grasp"]
    assert any(r[3].force_qp_active for r in post), "the force QP never bound: the test does not test it"
    assert any(r[3].torque_qp_active for r in post), "the torque QP never bound"
    _check(rows, TOL if name == "sim" else TOL_HIL)


@pytest.mark.parametrize("force_model,variant", [("robust", "unified"), ("full", "parallel-posture")])
def test_same_gamma_six_joints_three_wheels_variants(hil, force_model, variant):
    """Another system (n = 6, r = 3), the robust force model, the parallel-posture variant, the
    wheel motor and wheel-speed rows of the torque QP."""
    serv = six_joint_servicer(hil)
    n = len(serv.arm.joints)
    base = config_from_scenario(hil)
    phase = lambda g: dataclasses.replace(g, K_Pn=np.resize(g.K_Pn, n), K_Dn=None if g.K_Dn is None else np.resize(g.K_Dn, n),
                                          dd_scale=None)
    cfg = dataclasses.replace(
        base, approach=phase(base.approach), post_grasp=phase(base.post_grasp), q_grasp=np.full(n, 0.3), q_safe=None,
        F_c_max=np.array([2.0, 2.0, 2.0, 0.5, 0.5, 0.5]), tau_b_max=np.full(3, 0.1), force_model=force_model,
        variant=variant, wheel_torque_max=np.full(3, 5.0), wheel_speed_max=np.full(3, 50.0),
    )
    ctrl = UnifiedController(serv, hil.client, cfg)
    rng = np.random.default_rng(7)
    q, v = random_state(ctrl.model, rng, speed=0.02)
    q[7 : 7 + n] = np.full(n, 0.5)
    client0 = (hil.client_position0, pin.Quaternion(hil.client_rotation0).coeffs(), hil.client_twist0)
    rows = _lockstep(serv, hil.client, cfg, q, v, client0, 100, 150)
    assert any(r[3].torque_qp_active for r in rows)
    _check(rows)


def test_same_gamma_with_task_integral(sim):
    """T1's integral term (law.TaskIntegral, csrc/integral.hpp) in both phases: the same Gamma,
    and the term is really there (Gamma differs from the run without it by far more than TOL)."""
    base = config_from_scenario(sim, F_c_max=np.full(6, 50.0))
    K_a, K_p = np.array([400.0, 300.0, 200.0, 60.0, 50.0, 40.0]), np.array([20.0, 20.0, 20.0, 5.0, 5.0, 5.0])
    cfg = dataclasses.replace(base, approach=dataclasses.replace(base.approach, K_Ie=K_a),
                              post_grasp=dataclasses.replace(base.post_grasp, K_Ie=K_p))
    rng = np.random.default_rng(5)
    ctrl = UnifiedController(sim.servicer, sim.client, cfg)
    q0, v0, c0 = _initial(sim, ctrl.model, rng, 0.02)
    off = pin.SE3(pin.exp3(np.array([0.01, -0.02, 0.01])), np.array([0.004, -0.003, 0.002]))
    rows = _lockstep(sim.servicer, sim.client, cfg, q0, v0, c0, 120, 120, grasp_offset=off)
    _check(rows)
    # the same first steps without the term: the integral has grown to a visible share of Gamma
    plain = _lockstep(sim.servicer, sim.client, base, q0, v0, c0, 120, 1, grasp_offset=off)
    assert _rel(rows[119][2].F_e_nominal, plain[119][2].F_e_nominal) > 1e-6


def test_core_terms_equal_pinocchio_python(sim_models):
    """The joint-by-joint copy of the model (control/compiled.model_spec) has the same M and
    end-effector pose as the Python model, on random states."""
    sm = sim_models[0]
    core = compiled.new_core(sm.model, sm.ee_frame, sm.n, sm.r)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, v = random_state(sm, rng)
        t = ServicerDynamics(sm).evaluate(q, v)
        z = np.zeros(6)
        core.set_gains(False, np.ones(6), np.ones(6), np.ones(sm.n), np.eye(sm.n), 0.7, np.zeros(0), z, False)
        core.nominal(q, v, False, np.eye(3), np.zeros(3), z, z, np.zeros(sm.n), np.zeros(sm.n), np.zeros(sm.n))
        assert _rel(core.M, t.M) < 1e-13
        assert _rel(core.ee_position, t.ee_position) < 1e-13
        assert _rel(core.JN[:6], t.Je) < 1e-13


def test_unknown_core_is_an_error(sim):
    with pytest.raises(ValueError, match="core must be"):
        UnifiedController.from_scenario(sim, core="fortran")


def test_same_gamma_wheels_locked(sim):
    """r = 0 (the thrusters-only variant: T3 and the torque QP are empty)."""
    sc = dataclasses.replace(sim, servicer=sim.servicer.with_wheels_locked())
    cfg = config_from_scenario(sc, F_c_max=np.array([0.3, 0.3, 0.3, 0.1, 0.1, 0.1]))
    ctrl = UnifiedController(sc.servicer, sc.client, cfg)
    assert ctrl.r == 0
    q0, v0, c0 = _initial(sc, ctrl.model, np.random.default_rng(3), 0.02)
    rows = _lockstep(sc.servicer, sc.client, cfg, q0, v0, c0, 60, 60,
                     grasp_offset=pin.SE3(pin.exp3(np.array([0.01, -0.02, 0.01])), np.array([0.004, -0.003, 0.002])))
    assert any(r[3].force_qp_active for r in rows)
    _check(rows)
