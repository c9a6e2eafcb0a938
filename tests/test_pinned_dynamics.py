"""The Pinocchio models and rigid-body terms pinned (issue 20): what build_servicer_model and
attach_client put into the model (names, frames, ids, limits), the configuration vector, the
end-effector placement, and the client's mass matrix against the rigid body written by hand."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.model.description import RigidBody
from orbitgrasp.model.dynamics import ClientDynamics, ServicerDynamics
from orbitgrasp.model.pinocchio_model import attach_client, build_client_model, build_servicer_model, grasped_client_model
from orbitgrasp.scenario import load_scenario


@pytest.fixture(scope="module")
def sim_sm():
    sc = load_scenario("sim")
    return sc, build_servicer_model(sc.servicer)


def test_servicer_model_structure(sim_sm):
    sc, sm = sim_sm
    m = sm.model
    d = sc.servicer
    assert sm.n == 7 and sm.r == 4 and sm.nv == 6 + 7 + 4 and sm.nq == 7 + 7 + 4 and sm.with_client is False
    assert sm.description is d
    assert m.names[1] == "base" and m.frames[sm.base_frame].name == "base" and m.frames[sm.base_frame].parentJoint == 1
    assert m.frames[sm.ee_frame].name == "ee" and m.frames[sm.ee_frame].parentJoint == sm.arm_joint_ids[-1]
    assert m.existFrame("arm_mount") and m.frames[m.getFrameId("arm_mount")].parentJoint == 1
    assert isinstance(sm.arm_joint_ids, tuple) and sm.arm_joint_ids == tuple(range(2, 9))
    assert isinstance(sm.wheel_joint_ids, tuple) and sm.wheel_joint_ids == tuple(range(9, 13))
    assert [m.names[j] for j in sm.arm_joint_ids] == [j.name for j in d.arm.joints]
    assert [m.names[j] for j in sm.wheel_joint_ids] == [w.name for w in d.wheels]
    # the mount frame: the description's mount rotation and translation
    M = m.frames[m.getFrameId("arm_mount")].placement
    np.testing.assert_allclose(M.rotation, d.mount_rotation, atol=1e-15)
    np.testing.assert_allclose(M.translation, d.mount_translation, atol=1e-15)
    # wheel joints: their limits, 1e6 where the description has none; no position limit (+-1e6)
    for j, w in zip(sm.wheel_joint_ids, d.wheels):
        iv = m.joints[j].idx_v
        iq = m.joints[j].idx_q
        assert m.effortLimit[iv] == (w.torque_limit if np.isfinite(w.torque_limit) else 1e6)
        assert m.velocityLimit[iv] == (w.speed_limit if np.isfinite(w.speed_limit) else 1e6)
        assert m.lowerPositionLimit[iq] == -1e6 and m.upperPositionLimit[iq] == 1e6
        np.testing.assert_allclose(m.jointPlacements[j].translation, w.position, atol=1e-15)
    # a wheel without limits gets 1e6 in both
    free = dataclasses.replace(d, wheels=tuple(dataclasses.replace(w, torque_limit=np.inf, speed_limit=np.inf) for w in d.wheels))
    fm = build_servicer_model(free).model
    for j in sm.wheel_joint_ids:
        assert fm.effortLimit[fm.joints[j].idx_v] == 1e6 and fm.velocityLimit[fm.joints[j].idx_v] == 1e6


def test_configuration_neutral_and_ee_placement(sim_sm):
    sc, sm = sim_sm
    q = sm.configuration(np.array([1.0, 2.0, 3.0]), np.array([0, 0, 0, 1.0]), sc.q_grasp)
    np.testing.assert_array_equal(q[:3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(q[3:7], [0, 0, 0, 1.0])
    np.testing.assert_array_equal(q[7:14], sc.q_grasp)
    np.testing.assert_array_equal(q[14:], np.zeros(4))  # wheel angles default to 0
    qw = sm.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), sc.q_grasp, q_wheels=np.array([0.1, 0.2, 0.3, 0.4]))
    np.testing.assert_array_equal(qw[14:], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(sm.neutral(), pin.neutral(sm.model))
    assert sm.neutral()[6] == 1.0  # identity quaternion (x, y, z, w)
    ds = ServicerDynamics(sm)
    T = ds.ee_placement(q)
    data = sm.model.createData()
    pin.framesForwardKinematics(sm.model, data, q)
    np.testing.assert_allclose(T.homogeneous, data.oMf[sm.ee_frame].homogeneous, atol=1e-15)
    v = np.linspace(-0.1, 0.1, sm.nv)
    t = ds.evaluate(q, v)
    np.testing.assert_array_equal(t.q, q)
    np.testing.assert_array_equal(t.v, v)
    np.testing.assert_allclose(t.ee_position, T.translation, atol=1e-15)


def test_attach_client_keeps_the_servicer_ids(sim_sm):
    sc, sm = sim_sm
    T = pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0]))
    scm = attach_client(sm, sc.client, T)
    assert scm.with_client is True and scm.model.name == sm.model.name + "+client"
    assert scm.base_frame == sm.base_frame and scm.arm_joint_ids == sm.arm_joint_ids
    assert scm.wheel_joint_ids == sm.wheel_joint_ids and scm.description is sm.description
    assert scm.n == sm.n and scm.r == sm.r and scm.ee_frame == sm.ee_frame
    f = scm.model.frames[scm.model.getFrameId("client")]
    assert f.parentJoint == sm.arm_joint_ids[-1]
    # the client's mass is on the last arm joint: the total mass grew by it
    assert pin.computeTotalMass(scm.model) == pytest.approx(pin.computeTotalMass(sm.model) + sc.client.body.mass, rel=1e-12)


def test_client_mass_matrix_is_the_rigid_body_by_hand():
    """Free-flyer at the CoM, local axes: M_c = diag(m I_3, I_c) for any inertia tensor I_c,
    products of inertia included (their lower triangle as well as their upper)."""
    sc = load_scenario("sim")
    I = np.array([[60.0, 2.0, -3.0], [2.0, 55.0, 1.5], [-3.0, 1.5, 58.0]])
    c = dataclasses.replace(sc.client, body=RigidBody(350.0, np.zeros(3), I))
    for cm in (build_client_model(c), grasped_client_model(c, pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0])))):
        t = ClientDynamics(cm).evaluate(pin.neutral(cm.model), np.zeros(6))
        M = np.zeros((6, 6))
        M[:3, :3] = 350.0 * np.eye(3)
        M[3:, 3:] = I
        np.testing.assert_allclose(t.M, M, atol=1e-12)
        R, p = t.grasp_rotation, t.grasp_position
        assert isinstance(R, np.ndarray) and R.shape == (3, 3) and isinstance(p, np.ndarray) and p.shape == (3,)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
