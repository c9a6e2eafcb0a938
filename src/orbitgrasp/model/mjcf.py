"""The plant's MuJoCo scene, generated from the same description as the Pinocchio model.

Body frames coincide with Pinocchio's joint frames (MuJoCo puts a body's joint at the body
origin), inertias are written as ``fullinertia`` about the CoM in the body frame like
``pin.Inertia``, so kinetic energy and end-effector pose agree to machine precision (tested).

Zero gravity; the grasp is a weld equality switched on at capture; the joint order of the tree
is the same as Pinocchio's: base free joint, arm joints, wheel joints, then the client's free
joint. Arm joints carry the description's position limits (``range``), which MuJoCo enforces as
joint-limit constraints (``solreflimit`` 2 ms: a joint driven into its limit at its rated torque
overshoots by 0.04 rad and rests 0.002 rad past it; MuJoCo's default 20 ms gave 0.5 and 0.18).

Collision geometry (MuJoCo's own contact model, soft constraints with its default solref) comes
from the descriptions: the base box and the pedestal, one capsule per arm link (joint origin to
the next joint origin), the tool (the last link's capsule and the two fingers), the client box
and its handle. Which pairs collide is set by ``contype``/``conaffinity`` bits
(:data:`COLLISION_BITS`): servicer against client, and the arm and tool against the base; not
link against link (the capsules of a serial chain meet at every joint), not the wheels (inside the
base box). The tool against the handle (the pair the grasp closes) collides like any other pair
except inside the grasp envelope and after the latch closes: the plant then clears the handle's
``TOOL`` affinity bit (:meth:`orbitgrasp.plants.mujoco.MujocoPlant.update_grasp_exemption`).
MuJoCo also drops every parent-child pair (the base and link 1).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from ..spatial import quat_xyzw_from_rotation, quat_xyzw_to_wxyz
from .description import ClientDescription, RigidBody, ServicerDescription, merge_bodies


# The grasp weld's impedance (MuJoCo solimp d_min = d_max): MuJoCo regularizes a soft
# constraint by R = (1 - d)/d diag_approx(A), a *diagonal* estimate of the weld's inverse inertia
# A = J M^-1 J^T. The weld's A is ill-conditioned (SIM at the grasp: eigenvalues 6e-3 to 8.5, the
# heavy stack's directions the smallest), so with d = 0.99 R exceeded A in two directions: a step
# of the rigid-grasp wrench reached the interface at 21 % and 27 % in the first step and the rest
# through the weld's error spring (the solref's slow pole), late and then overshooting: the
# grasp transient of issue 16 (docs/theory.md, "The grasp transient"). 0.9999 is MuJoCo's
# largest impedance: every direction then passes at least 96 % at once.
WELD_IMPEDANCE = 0.9999


def _f(x) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(x))


def _quat(R) -> str:
    return _f(quat_xyzw_to_wxyz(quat_xyzw_from_rotation(np.asarray(R))))


def _inertial(parent: ET.Element, body: RigidBody) -> None:
    I = body.inertia
    ET.SubElement(
        parent,
        "inertial",
        pos=_f(body.com),
        mass=f"{body.mass:.17g}",
        fullinertia=_f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]),
    )


# contype/conaffinity bits: a pair collides if (contype1 & conaffinity2) or (contype2 & conaffinity1)
CLIENT, BASE, ARM, HANDLE, TOOL = 1, 2, 4, 8, 16
COLLISION_BITS = {
    "client": (CLIENT, BASE | ARM | TOOL),
    "base": (BASE, CLIENT | ARM | TOOL | HANDLE),
    "arm": (ARM, CLIENT | BASE | HANDLE),
    "handle": (HANDLE, BASE | ARM | TOOL),
    "tool": (TOOL, CLIENT | BASE),
    "none": (0, 0),
}


def _z_along(d) -> np.ndarray:
    """A rotation whose z axis is the unit vector ``d`` (its x axis: any perpendicular)."""
    z = np.asarray(d, float) / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _bits(kind: str) -> dict:
    ct, ca = COLLISION_BITS[kind]
    return dict(contype=str(ct), conaffinity=str(ca))


#: the actuators of the thrusters' wrench (``thruster_actuators = "resultant"``): force along,
#: torque about the base frame's x, y, z
RESULTANT_ACTUATORS = ("thrust_fx", "thrust_fy", "thrust_fz", "thrust_tx", "thrust_ty", "thrust_tz")


def build_mjcf(
    servicer: ServicerDescription,
    client: ClientDescription,
    timestep: float = 1e-3,
    integrator: str = "RK4",
    weld_time_constant: float = 0.003,
    weld_damping_ratio: float = 5.0,
    thrusters=None,
    thruster_actuators: str = "resultant",
) -> str:
    """MJCF text of the scene: servicer (base, arm, tool, wheels) + free client + grasp weld.

    ``thrusters`` (a :class:`~orbitgrasp.actuation.ThrusterLayout`, optional): one site per
    thruster on the base (``thr_<name>``, at its position, its z axis along its force direction)
    and their actuators, one of two exactly equivalent forms (``thruster_actuators``):

    * ``"sites"``: one MuJoCo ``motor`` per thruster on its site (gear ``(0, 0, 1)`` in the site
      frame: a force of ``ctrl`` newtons on the base, at the site, along the site's z;
      ``ctrlrange = [0, f_max]``); ``MjData.ctrl`` holds the thrusts, in the layout's order.
    * ``"resultant"`` (the default): six ``motor`` actuators on the site ``base`` (the base frame's
      origin and axes), unit gears along its three axes (force) and about them (torque);
      ``MjData.ctrl`` holds the thrusters' wrench ``B u`` (N, N m; base axes, about the base
      origin). The thrusters all push on the one rigid base, so the generalized force is the
      same: a thruster's force ``f d_i`` at ``r_i`` gives ``J_p(r_i)^T R d_i f`` and
      ``J_p(r_i) = J_p(0) - [R r_i]_x J_r``, whose sum over the thrusters is the force ``sum d_i f_i``
      at the origin and the torque ``sum r_i x d_i f_i`` -- ``B u``, re-evaluated at every RK4 stage
      with the base's attitude as the per-site motors are. Six site Jacobians per stage instead
      of one per thruster (issue 17: 16 thrusters cost 40 % of a plant step);
      ``tests/test_thrusters_mission.py`` checks that both give the same generalized force and
      the same trajectory."""
    root = ET.Element("mujoco", model=servicer.name or "orbitgrasp")
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    ET.SubElement(root, "option", timestep=f"{timestep:.17g}", integrator=integrator, gravity="0 0 0")
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth="1280", offheight="960")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "material", name="base", rgba="0.85 0.72 0.25 1")
    ET.SubElement(asset, "material", name="arm", rgba="0.75 0.75 0.78 1")
    ET.SubElement(asset, "material", name="tool", rgba="0.25 0.45 0.85 1")
    ET.SubElement(asset, "material", name="client", rgba="0.55 0.6 0.7 1")
    ET.SubElement(asset, "material", name="handle", rgba="0.9 0.3 0.2 1")
    ET.SubElement(asset, "material", name="wheel", rgba="0.3 0.3 0.3 1")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0 0 10", dir="0 0 -1", directional="true")

    base = ET.SubElement(world, "body", name="base", pos="0 0 0")
    ET.SubElement(base, "freejoint", name="base")
    base_body = servicer.base.body
    if servicer.arm.mount_body is not None:
        base_body = merge_bodies(base_body, servicer.arm.mount_body, servicer.mount_rotation, servicer.mount_translation)
    _inertial(base, base_body)
    common = dict(group="1")
    ET.SubElement(base, "geom", name="base", type="box", size=_f(servicer.base.half_extents), material="base", mass="0",
                  **common, **_bits("base"))
    ET.SubElement(base, "site", name="base", pos="0 0 0", size="0.02")
    if thrusters is not None:
        ET.SubElement(asset, "material", name="thruster", rgba="1 0.45 0.1 1")
        for name, r, d in zip(thrusters.names, thrusters.positions, thrusters.directions):
            ET.SubElement(base, "site", name=f"thr_{name}", pos=_f(r), quat=_quat(_z_along(d)), size="0.03",
                          type="sphere", material="thruster", group="4")

    parent = base
    link_scale = max(0.03, 0.04 * sum(np.linalg.norm(j.translation) for j in servicer.arm.joints))
    for k, joint in enumerate(servicer.arm.joints):
        R, p = joint.rotation, joint.translation
        if k == 0:
            p = servicer.mount_rotation @ p + servicer.mount_translation
            R = servicer.mount_rotation @ R
            # visual pedestal from the mount to joint 1
            if np.linalg.norm(p - servicer.mount_translation) > 1e-6:
                ET.SubElement(base, "geom", name="pedestal", type="capsule",
                              fromto=_f(np.concatenate([servicer.mount_translation, p])),
                              size=f"{link_scale:.4g}", material="arm", mass="0", **common, **_bits("base"))
        body = ET.SubElement(parent, "body", name=f"link{k + 1}", pos=_f(p), quat=_quat(R))
        limits = {}
        if np.isfinite(joint.lower) and np.isfinite(joint.upper) and joint.upper - joint.lower < 2 * np.pi - 1e-9:
            # a stiff limit (MuJoCo's default solref 0.02 s let a joint driven at its rated torque
            # overshoot by 0.5 rad and rest 0.18 rad past it); two time steps is MuJoCo's floor
            limits = dict(limited="true", range=f"{joint.lower:.17g} {joint.upper:.17g}",
                          solreflimit=f"{max(0.002, 2.0 * timestep):.6g} 1")
        ET.SubElement(body, "joint", name=joint.name, type="hinge", axis=_f(joint.axis), damping="0", armature="0", **limits)
        _inertial(body, joint.body)
        nxt = servicer.arm.joints[k + 1].translation if k + 1 < servicer.n else servicer.arm.ee_translation
        if np.linalg.norm(nxt) > 1e-6:
            last = k == servicer.n - 1
            ET.SubElement(body, "geom", name="tool" if last else f"link{k + 1}", type="capsule",
                          fromto=_f(np.concatenate([np.zeros(3), nxt])),
                          size=f"{link_scale * (0.8 if last else 0.9):.4g}",
                          material="tool" if last else "arm", mass="0", **common, **_bits("tool" if last else "arm"))
        parent = body
    ee = ET.SubElement(parent, "site", name="ee", pos=_f(servicer.arm.ee_translation), quat=_quat(servicer.arm.ee_rotation), size="0.02")
    del ee
    # gripper fingers at the end effector (part of the tool)
    R_ee, p_ee = servicer.arm.ee_rotation, servicer.arm.ee_translation
    for i, sgn in enumerate((-1, 1)):
        a = p_ee + R_ee @ np.array([sgn * link_scale * 1.5, 0, -link_scale])
        b = p_ee + R_ee @ np.array([sgn * link_scale * 1.0, 0, 0.0])
        ET.SubElement(parent, "geom", name=f"finger{i + 1}", type="capsule", fromto=_f(np.concatenate([a, b])),
                      size=f"{link_scale * 0.35:.4g}", material="tool", mass="0", **common, **_bits("tool"))

    for w in servicer.wheels:
        body = ET.SubElement(base, "body", name=w.name, pos=_f(w.position), quat=_quat(w.joint_rotation()))
        ET.SubElement(body, "joint", name=w.name, type="hinge", axis="0 0 1", damping="0", armature="0")
        _inertial(body, w.rotor())
        ET.SubElement(body, "geom", type="cylinder", size="0.12 0.03", material="wheel", mass="0", **common, **_bits("none"))

    cbody = ET.SubElement(world, "body", name="client", pos="0 0 0")
    ET.SubElement(cbody, "freejoint", name="client")
    _inertial(cbody, client.body)
    ET.SubElement(cbody, "geom", name="client", type="box", size=_f(client.half_extents), material="client", mass="0",
                  **common, **_bits("client"))
    g = client.grasp_translation
    Rg = client.grasp_rotation
    # handle: a bar from the grasp point towards the CoM, ending on the client's box surface
    u = -g / max(np.linalg.norm(g), 1e-9)
    t_face = 1.0 / max(np.max(np.abs(u) / np.asarray(client.half_extents)), 1e-9)
    start = g + u * max(0.0, np.linalg.norm(g) - t_face)
    if np.linalg.norm(g - start) > 1e-3:  # (no handle for a grasp point on or inside the box)
        ET.SubElement(cbody, "geom", name="handle", type="capsule", fromto=_f(np.concatenate([g, start])),
                      size="0.03", material="handle", mass="0", **common, **_bits("handle"))
    ET.SubElement(cbody, "site", name="grasp", pos=_f(g), quat=_quat(Rg), size="0.02")

    if thrusters is not None:
        act = ET.SubElement(root, "actuator")
        if thruster_actuators == "sites":
            for name, f_max in zip(thrusters.names, thrusters.max_force):
                ET.SubElement(act, "motor", name=f"thr_{name}", site=f"thr_{name}", gear="0 0 1 0 0 0",
                              ctrlrange=f"0 {float(f_max):.17g}", ctrllimited="true")
        elif thruster_actuators == "resultant":
            for k, name in enumerate(RESULTANT_ACTUATORS):
                ET.SubElement(act, "motor", name=name, site="base", gear=" ".join("1" if j == k else "0" for j in range(6)))
        else:
            raise ValueError(f"thruster_actuators must be 'sites' or 'resultant', not {thruster_actuators!r}")
    eq = ET.SubElement(root, "equality")
    ET.SubElement(eq, "weld", name="grasp", body1=f"link{servicer.n}", body2="client", active="false",
                  solref=f"{weld_time_constant:.6g} {weld_damping_ratio:.6g}", solimp=f"{WELD_IMPEDANCE} {WELD_IMPEDANCE} 0.001 0.5 2")
    return ET.tostring(root, encoding="unicode")
