"""Model properties: eq. (3) structure, Pinocchio-MuJoCo agreement, eqs. (5) and (6)."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.errors import DescriptionError
from orbitgrasp.mission import build_plant
from orbitgrasp.model import build_servicer_model, load_arm
from orbitgrasp.model.description import RigidBody, check_inertia
from orbitgrasp.model.dynamics import (
    ClientDynamics,
    ServicerDynamics,
    client_state_from_ee,
    combined_inertia_eq6,
    constraint_wrench,
)
from orbitgrasp.model.pinocchio_model import grasped_client_model
from orbitgrasp.scenario import load_scenario
from orbitgrasp.control.unified import UnifiedController

from conftest import random_state, six_joint_servicer


def test_inertia_block_structure_eq3(sim):
    """Wheels are symmetric rotors on the base: M_mr = 0 and M_rr does not depend on q."""
    sm = build_servicer_model(sim.servicer)
    rng = np.random.default_rng(0)
    n = sm.n
    Mrr0 = None
    for _ in range(5):
        q, v = random_state(sm, rng)
        M = ServicerDynamics(sm).evaluate(q, v).M
        assert np.abs(M[6 : 6 + n, 6 + n :]).max() < 1e-14
        assert np.abs(M[:3, 6 + n :]).max() < 1e-12  # no linear coupling (M_br^T = [0, M_wr^T])
        Mrr = M[6 + n :, 6 + n :]
        Mrr0 = Mrr if Mrr0 is None else Mrr0
        np.testing.assert_allclose(Mrr, Mrr0, atol=1e-14)
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M)[0] > 0


@pytest.mark.parametrize("name", ["sim", "hil"])
def test_mujoco_and_pinocchio_agree(name, request):
    """A state read from MuJoCo gives the same kinetic energy and end-effector pose in Pinocchio."""
    sc = request.getfixturevalue(name)
    plant = build_plant(sc)
    ctrl = UnifiedController.from_scenario(sc)
    rng = np.random.default_rng(1)
    N = 6 + ctrl.n + ctrl.r
    d = plant.data
    d.qpos[3:7] = rng.normal(size=4)
    d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
    d.qpos[plant.arm_qpos] += rng.normal(size=ctrl.n) * 0.3
    d.qvel[:N] = rng.normal(size=N)
    mujoco.mj_forward(plant.model, d)
    meas = plant.measure()
    q, v = ctrl.state(meas)
    t = ServicerDynamics(ctrl.model).evaluate(q, v)
    M = np.zeros((plant.model.nv, plant.model.nv))
    mujoco.mj_fullM(plant.model, d, M)
    ke_mj = 0.5 * d.qvel[:N] @ M[:N, :N] @ d.qvel[:N]
    ke_pin = 0.5 * v @ t.M @ v
    assert ke_pin == pytest.approx(ke_mj, rel=1e-12)
    np.testing.assert_allclose(t.ee_position, d.site_xpos[plant.ee_site], atol=1e-12)
    np.testing.assert_allclose(t.ee_rotation, d.site_xmat[plant.ee_site].reshape(3, 3), atol=1e-12)
    # end-effector twist: Pinocchio's J_e v against MuJoCo's site velocity
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(plant.model, d, mujoco.mjtObj.mjOBJ_SITE, plant.ee_site, vel, 0)
    np.testing.assert_allclose(t.Je @ v, np.concatenate([vel[3:], vel[:3]]), atol=1e-10)


def test_initial_pose_is_the_papers(sim, hil):
    for sc in (sim, hil):
        plant = build_plant(sc)
        np.testing.assert_allclose(plant.data.site_xpos[plant.ee_site], sc.spec.initial.ee_position_m, atol=1e-12)
        np.testing.assert_allclose(plant.data.site_xpos[plant.grasp_site], sc.spec.initial.client_grasp_position_m, atol=1e-12)
        assert plant.base_client_distance() > 0.1


def test_mdot_and_jacobian_derivatives_match_finite_differences(sim):
    sm = build_servicer_model(sim.servicer)
    rng = np.random.default_rng(2)
    q, v = random_state(sm, rng)
    h = 3e-5
    t = ServicerDynamics(sm).evaluate(q, v)
    tp = ServicerDynamics(sm).evaluate(pin.integrate(sm.model, q, v * h), v)
    tm = ServicerDynamics(sm).evaluate(pin.integrate(sm.model, q, -v * h), v)
    for fd, an in [((tp.M - tm.M) / (2 * h), t.Mdot), ((tp.Je - tm.Je) / (2 * h), t.dJe)]:
        assert np.abs(fd - an).max() <= 1e-6 * np.abs(an).max()


def test_combined_inertia_eq6_matches_the_combined_tree(sim_models):
    sm, sc, ee_T_client = sim_models
    cm = grasped_client_model(load_scenario("sim").client, ee_T_client)
    rng = np.random.default_rng(3)
    q, v = random_state(sm, rng)
    ts = ServicerDynamics(sm).evaluate(q, v)
    tsc = ServicerDynamics(sc).evaluate(q, v)
    qc, _ = client_state_from_ee(pin.SE3(ts.ee_rotation, ts.ee_position), np.zeros(6), ee_T_client)
    tc = ClientDynamics(cm).evaluate(qc, np.zeros(6))
    np.testing.assert_allclose(tc.grasp_position, ts.ee_position, atol=1e-12)
    Msc = combined_inertia_eq6(ts, tc)
    assert np.abs(Msc - tsc.M).max() <= 1e-9 * np.abs(tsc.M).max()


def test_constraint_wrench_eq5_matches_combined_dynamics(sim_models, sim):
    """F_c of eq. (5) equals the wrench that makes the free servicer move like the combined tree."""
    sm, sc, ee_T_client = sim_models
    cmodel = grasped_client_model(sim.client, ee_T_client)
    rng = np.random.default_rng(4)
    q, v = random_state(sm, rng)
    Gamma = rng.normal(size=sm.nv) * 10
    ts = ServicerDynamics(sm).evaluate(q, v)
    # combined-tree acceleration by Pinocchio's ABA (independent of eq. 5)
    a = pin.aba(sc.model, sc.model.createData(), q, v, Gamma)
    # the wrench on the servicer's end effector that produces that acceleration: J_e^T F_c = M_s a + C_s v - Gamma
    rhs = ts.M @ a + ts.C @ v - Gamma
    F_ref, *_ = np.linalg.lstsq(ts.Je.T, rhs, rcond=None)
    assert np.abs(ts.Je.T @ F_ref - rhs).max() < 1e-8 * np.abs(rhs).max()
    # eq. (5) with the separate client
    v_e = ts.Je @ v
    qc, vc = client_state_from_ee(pin.SE3(ts.ee_rotation, ts.ee_position), v_e, ee_T_client)
    tc = ClientDynamics(cmodel).evaluate(qc, vc)
    np.testing.assert_allclose(tc.Jc @ vc, v_e, atol=1e-12)  # eq. (4)
    F_c = constraint_wrench(ts, tc, Gamma, v, vc)
    assert np.abs(F_c - F_ref).max() <= 1e-6 * np.abs(F_ref).max()


def test_inertia_checks_reject_impossible_bodies():
    with pytest.raises(DescriptionError):
        check_inertia("b", -1.0, np.eye(3))
    with pytest.raises(DescriptionError):
        check_inertia("b", 1.0, np.diag([1.0, 1.0, 3.0]))  # triangle inequality
    with pytest.raises(DescriptionError):
        check_inertia("b", 1.0, np.diag([1.0, -1.0, 1.0]))
    RigidBody(1.0, np.zeros(3), np.diag([1.0, 1.0, 1.5])).check("ok")


def test_arm_from_mjcf_file(tmp_path):
    xml = """<mujoco><compiler angle="radian"/><worldbody>
      <body name="l1" pos="0 0 0.1"><joint name="j1" type="hinge" axis="0 0 1" range="-3 3"/>
        <inertial pos="0 0 0.1" mass="1" diaginertia="0.01 0.01 0.005"/>
        <body name="l2" pos="0 0 0.3"><joint name="j2" type="hinge" axis="0 -1 0" range="-2 2"/>
          <inertial pos="0 0 0.1" mass="1" diaginertia="0.01 0.01 0.005"/><site name="ee" pos="0 0 0.3"/>
        </body></body></worldbody></mujoco>"""
    p = tmp_path / "arm.xml"
    p.write_text(xml)
    arm = load_arm(p)
    assert arm.n == 2
    np.testing.assert_allclose(arm.joints[1].axis, [0, -1, 0])
    np.testing.assert_allclose(arm.ee_translation, [0, 0, 0.3])
    assert arm.upper[0] == pytest.approx(3.0)


def test_load_arm_errors(tmp_path):
    with pytest.raises(DescriptionError, match="not found"):
        load_arm(tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/></robot>")
    with pytest.raises(DescriptionError):
        load_arm(bad)


def test_six_joint_arm_three_wheels(hil):
    desc = six_joint_servicer(hil)
    sm = build_servicer_model(desc)
    assert (sm.n, sm.r, sm.nv) == (6, 3, 15)
