"""The controller's rigid-body models, built with Pinocchio from a description.

* :func:`build_servicer_model`: the servicer of eq. (1): free-flyer base, n arm joints, r wheels.
* :func:`attach_client`: the combined servicer-client tree of eq. (6): the client's body rigidly
  attached to the end effector at the relative pose measured at the grasp instant.
* :func:`build_client_model`: the free client of eq. (2), with its grasp frame.

A :class:`ServicerModel` is immutable once built; per-step work happens in a separate
``pin.Data`` workspace (see :mod:`.dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .description import ClientDescription, ServicerDescription


@dataclass(frozen=True)
class ServicerModel:
    """A Pinocchio model of the servicer (optionally with the grasped client attached).

    Attributes:
        model: the Pinocchio model. Configuration ``q = [p_b, quat_b (x y z w), q_n, q_r]``,
            velocity ``v = [v_b (linear, angular; base frame), qdot_n, qdot_r]``.
        n, r: number of arm joints and of reaction wheels.
        ee_frame: frame id of the end effector; base_frame: frame id of the base.
        description: the description it was built from.
        with_client: whether the client's body is attached (post-grasp model of eq. 6).
    """

    model: pin.Model
    n: int
    r: int
    ee_frame: int
    base_frame: int
    arm_joint_ids: tuple[int, ...]
    wheel_joint_ids: tuple[int, ...]
    description: ServicerDescription
    with_client: bool = False

    @property
    def nv(self) -> int:
        return 6 + self.n + self.r

    @property
    def nq(self) -> int:
        return 7 + self.n + self.r

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def configuration(self, base_position, base_quat_xyzw, q_arm, q_wheels=None) -> np.ndarray:
        """Assemble Pinocchio's q from its parts."""
        q = np.empty(self.nq)
        q[0:3] = base_position
        q[3:7] = base_quat_xyzw
        q[7 : 7 + self.n] = q_arm
        q[7 + self.n :] = 0.0 if q_wheels is None else q_wheels
        return q


def build_servicer_model(desc: ServicerDescription) -> ServicerModel:
    """Build the servicer's Pinocchio model from its description (eq. 1).

    Joints are added arm first, wheels last, so that Pinocchio's velocity vector is exactly the
    paper's ``v_s = [v_b, qdot_n, qdot_r]``. The wheels are children of the base, not of the arm,
    hence ``M_mr = 0`` in eq. (3).
    """
    desc.check()
    model = pin.Model()
    model.name = desc.name
    model.gravity = pin.Motion.Zero()  # free flight: no gravity in the body frame of the orbit
    base_id = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    model.appendBodyToJoint(base_id, desc.base.body.to_pinocchio(), pin.SE3.Identity())
    base_frame = model.addFrame(pin.Frame("base", base_id, pin.SE3.Identity(), pin.FrameType.OP_FRAME))

    mount = pin.SE3(np.asarray(desc.mount_rotation, dtype=float), np.asarray(desc.mount_translation, dtype=float))
    if desc.arm.mount_body is not None:
        model.appendBodyToJoint(base_id, desc.arm.mount_body.to_pinocchio(), mount)
    model.addFrame(pin.Frame("arm_mount", base_id, mount, pin.FrameType.OP_FRAME))

    parent = base_id
    arm_ids = []
    for k, joint in enumerate(desc.arm.joints):
        placement = pin.SE3(joint.rotation, joint.translation)
        if k == 0:
            placement = mount * placement
        jid = model.addJoint(
            parent,
            pin.JointModelRevoluteUnaligned(np.asarray(joint.axis, dtype=float)),
            placement,
            joint.name,
            np.array([joint.effort_limit]),
            np.array([joint.velocity_limit]),
            np.array([joint.lower]),
            np.array([joint.upper]),
        )
        model.appendBodyToJoint(jid, joint.body.to_pinocchio(), pin.SE3.Identity())
        arm_ids.append(jid)
        parent = jid
    ee = pin.SE3(desc.arm.ee_rotation, desc.arm.ee_translation)
    ee_frame = model.addFrame(pin.Frame("ee", parent, ee, pin.FrameType.OP_FRAME))

    wheel_ids = []
    for w in desc.wheels:
        placement = pin.SE3(w.joint_rotation(), np.asarray(w.position, dtype=float))
        big = 1e6
        jid = model.addJoint(
            base_id,
            pin.JointModelRZ(),
            placement,
            w.name,
            np.array([w.torque_limit if np.isfinite(w.torque_limit) else big]),
            np.array([w.speed_limit if np.isfinite(w.speed_limit) else big]),
            np.array([-big]),
            np.array([big]),
        )
        model.appendBodyToJoint(jid, w.rotor().to_pinocchio(), pin.SE3.Identity())
        wheel_ids.append(jid)

    return ServicerModel(
        model=model,
        n=desc.n,
        r=desc.r,
        ee_frame=ee_frame,
        base_frame=base_frame,
        arm_joint_ids=tuple(arm_ids),
        wheel_joint_ids=tuple(wheel_ids),
        description=desc,
    )


def attach_client(servicer: ServicerModel, client: ClientDescription, ee_T_client: pin.SE3) -> ServicerModel:
    """The combined servicer-client tree of eq. (6).

    The client's body is appended to the last arm joint at ``ee_T_client`` (pose of the client's
    CoM frame in the end-effector frame, as measured at the grasp instant). Pinocchio's CRBA of
    this tree is ``M_sc``; its Coriolis matrix is the ``C_sc`` this project uses (it satisfies
    ``dM_sc/dt = C_sc + C_sc^T``; eq. (6)'s product ``C_sc v_s`` is unique, the matrix is not).
    """
    model = pin.Model(servicer.model)
    model.name = servicer.model.name + "+client"
    ee = model.frames[servicer.ee_frame]
    placement = ee.placement * ee_T_client
    model.appendBodyToJoint(ee.parentJoint, client.body.to_pinocchio(), placement)
    model.addFrame(pin.Frame("client", ee.parentJoint, placement, pin.FrameType.OP_FRAME))
    return ServicerModel(
        model=model,
        n=servicer.n,
        r=servicer.r,
        ee_frame=servicer.ee_frame,
        base_frame=servicer.base_frame,
        arm_joint_ids=servicer.arm_joint_ids,
        wheel_joint_ids=servicer.wheel_joint_ids,
        description=servicer.description,
        with_client=True,
    )


@dataclass(frozen=True)
class ClientModel:
    """Pinocchio model of the free client (eq. 2): one free-flyer body, frame at its CoM.

    ``q = [p_c (world), quat_c (x y z w)]``, ``v_c = [linear, angular]`` in the client frame.
    """

    model: pin.Model
    grasp_frame: int
    description: ClientDescription


def grasped_client_model(client: ClientDescription, ee_T_client: pin.SE3) -> ClientModel:
    """The client model whose "grasp" frame is the end-effector frame as grasped (the client's CoM
    frame at ``ee_T_client`` in it), so ``J_c`` maps to the same frame as ``J_e`` and eq. (4)
    ``v_e = J_c v_c`` holds exactly."""
    client_T_ee = ee_T_client.inverse()
    return build_client_model(
        ClientDescription(client.body, np.array(client_T_ee.rotation), np.array(client_T_ee.translation), client.half_extents)
    )


def build_client_model(client: ClientDescription) -> ClientModel:
    client.check()
    model = pin.Model()
    model.name = "client"
    model.gravity = pin.Motion.Zero()
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "client")
    model.appendBodyToJoint(jid, client.body.to_pinocchio(), pin.SE3.Identity())
    model.addFrame(pin.Frame("client", jid, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    g = model.addFrame(
        pin.Frame("grasp", jid, pin.SE3(client.grasp_rotation, client.grasp_translation), pin.FrameType.OP_FRAME)
    )
    return ClientModel(model=model, grasp_frame=g, description=client)
