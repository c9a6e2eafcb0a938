"""The hardware as data: base, arm, reaction wheels, tool and client.

One :class:`ServicerDescription` (plus a :class:`ClientDescription`) is the single source from
which both the controller's Pinocchio model (:mod:`.pinocchio_model`) and the plant's MuJoCo
scene (:mod:`.mjcf`) are built, so the two cannot disagree.

All quantities are SI. Poses are ``(R, p)``: rotation matrix and translation of a child frame in
its parent frame. Inertias are about the body's centre of mass, in the body frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import DescriptionError
from ..spatial import rotation_aligning_z


#: the smallest mass (kg) and principal moment (kg m^2) of a moving body: MuJoCo's mjMINVAL,
#: below which the plant's engine refuses the scene
MIN_BODY_VALUE = 1e-15


def check_inertia(name: str, mass: float, inertia: np.ndarray) -> None:
    """Raise :class:`DescriptionError` unless the body is physically possible.

    A rigid body needs ``mass > 0`` and a symmetric positive-definite inertia about its CoM whose
    principal moments satisfy the triangle inequality ``I1 + I2 >= I3`` (for every ordering); mass
    and principal moments must also reach :data:`MIN_BODY_VALUE`, the floor of the plant's engine.
    """
    if not np.isfinite(mass) or mass <= 0.0:
        raise DescriptionError(f"{name}: mass must be a finite number > 0 kg, got {mass}")
    if mass < MIN_BODY_VALUE:
        raise DescriptionError(f"{name}: mass must be at least {MIN_BODY_VALUE:g} kg (the plant's floor), got {mass:g}")
    inertia = np.asarray(inertia, dtype=float)
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise DescriptionError(f"{name}: inertia must be a finite 3x3 matrix")
    if not np.allclose(inertia, inertia.T, atol=1e-12 * max(1.0, np.abs(inertia).max())):
        raise DescriptionError(f"{name}: inertia must be symmetric")
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] <= 0.0:
        raise DescriptionError(f"{name}: inertia must be positive definite, principal moments {eig}")
    if eig[0] < MIN_BODY_VALUE:
        raise DescriptionError(f"{name}: principal moments must be at least {MIN_BODY_VALUE:g} kg m^2 "
                               f"(the plant's floor), got {eig}")
    tol = 1e-9 * eig.sum()
    if eig[0] + eig[1] < eig[2] - tol:
        raise DescriptionError(
            f"{name}: principal moments {eig} violate the triangle inequality I1 + I2 >= I3"
        )


@dataclass(frozen=True)
class RigidBody:
    """Mass (kg), centre of mass (m, body frame) and inertia about the CoM (kg m^2, body frame)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "com", np.asarray(self.com, dtype=float).reshape(3))
        object.__setattr__(self, "inertia", np.asarray(self.inertia, dtype=float).reshape(3, 3))

    def check(self, name: str) -> None:
        check_inertia(name, self.mass, self.inertia)

    def to_pinocchio(self) -> pin.Inertia:
        return pin.Inertia(float(self.mass), self.com.copy(), self.inertia.copy())

    @staticmethod
    def from_pinocchio(inertia: pin.Inertia) -> "RigidBody":
        return RigidBody(float(inertia.mass), np.array(inertia.lever), np.array(inertia.inertia))


def merge_bodies(a: "RigidBody", b: "RigidBody", R_ab: np.ndarray, p_ab: np.ndarray) -> "RigidBody":
    """Body ``a`` plus body ``b`` rigidly attached to it, ``b``'s frame at ``(R_ab, p_ab)`` in
    ``a``'s frame (parallel-axis theorem)."""
    m = a.mass + b.mass
    cb = R_ab @ b.com + p_ab
    c = (a.mass * a.com + b.mass * cb) / m

    def shifted(I, mass, com):
        d = com - c
        return I + mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))

    return RigidBody(m, c, shifted(a.inertia, a.mass, a.com) + shifted(R_ab @ b.inertia @ R_ab.T, b.mass, cb))


@dataclass(frozen=True)
class ArmJoint:
    """One revolute joint of a serial arm.

    Attributes:
        name: joint name.
        rotation, translation: pose of the joint frame in the previous joint frame at q = 0 (for
            the first joint: in the arm's mounting frame).
        axis: unit rotation axis in the joint frame.
        lower, upper: position limits (rad); velocity_limit (rad/s); effort_limit (Nm).
        body: the rigid body moved by this joint (all fixed links after it merged), joint frame.
    """

    name: str
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    velocity_limit: float
    effort_limit: float
    body: RigidBody


@dataclass(frozen=True)
class ArmDescription:
    """A serial arm with n revolute joints, its mounting link and its end-effector frame.

    Attributes:
        joints: the n joints from the mount outwards.
        mount_body: the arm's root link, fixed to the base (may be ``None``).
        ee_rotation, ee_translation: end-effector (grasp) frame in the last joint frame.
        source: the file it was read from.
    """

    joints: tuple[ArmJoint, ...]
    mount_body: RigidBody | None
    ee_rotation: np.ndarray
    ee_translation: np.ndarray
    source: str = ""

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    @property
    def effort_limit(self) -> np.ndarray:
        return np.array([j.effort_limit for j in self.joints])

    def check(self) -> None:
        if self.n < 1:
            raise DescriptionError(f"{self.source}: the arm has no revolute joint")
        for j in self.joints:
            j.body.check(f"{self.source}: link of {j.name}")
            if not np.isclose(np.linalg.norm(j.axis), 1.0):
                raise DescriptionError(f"{self.source}: axis of {j.name} is not a unit vector")
            if not j.lower < j.upper:
                raise DescriptionError(f"{self.source}: {j.name} has lower limit >= upper limit")


def _axis_of(joint_model) -> np.ndarray:
    short = joint_model.shortname()
    table = {"JointModelRX": (1.0, 0, 0), "JointModelRY": (0, 1.0, 0), "JointModelRZ": (0, 0, 1.0)}
    if short in table:
        return np.array(table[short], dtype=float)
    if short == "JointModelRevoluteUnaligned":
        return np.array(joint_model.extract().axis, dtype=float)
    raise DescriptionError(f"unsupported joint type {short}: only revolute joints are supported")


def arm_from_pinocchio(model: pin.Model, ee_frame: str = "ee", source: str = "") -> ArmDescription:
    """Read a fixed-base serial arm out of a Pinocchio model (as parsed from URDF or MJCF).

    Fixed links are merged into the joint that carries them, as Pinocchio's parsers do. The model
    must be a serial chain of 1-DoF revolute joints and have a frame named ``ee_frame``.
    """
    joints = []
    for i in range(1, model.njoints):
        if model.parents[i] != i - 1:
            raise DescriptionError(f"{source}: the arm must be a serial chain ({model.names[i]})")
        jm = model.joints[i]
        if jm.nv != 1:
            raise DescriptionError(f"{source}: joint {model.names[i]} is not a 1-DoF revolute joint")
        placement = model.jointPlacements[i]
        joints.append(
            ArmJoint(
                name=model.names[i],
                rotation=np.array(placement.rotation),
                translation=np.array(placement.translation),
                axis=_axis_of(jm),
                lower=float(model.lowerPositionLimit[jm.idx_q]),
                upper=float(model.upperPositionLimit[jm.idx_q]),
                velocity_limit=float(model.velocityLimit[jm.idx_v]),
                effort_limit=float(model.effortLimit[jm.idx_v]),
                body=RigidBody.from_pinocchio(model.inertias[i]),
            )
        )
    if not model.existFrame(ee_frame):
        raise DescriptionError(f"{source}: no frame named '{ee_frame}' (the end-effector)")
    frame = model.frames[model.getFrameId(ee_frame)]
    if frame.parentJoint != model.njoints - 1:
        raise DescriptionError(f"{source}: frame '{ee_frame}' is not on the last joint")
    mount = model.inertias[0]
    arm = ArmDescription(
        joints=tuple(joints),
        mount_body=RigidBody.from_pinocchio(mount) if mount.mass > 0 else None,
        ee_rotation=np.array(frame.placement.rotation),
        ee_translation=np.array(frame.placement.translation),
        source=source,
    )
    arm.check()
    return arm


def load_arm(path: str | Path, ee_frame: str = "ee") -> ArmDescription:
    """Load an arm from a URDF (``.urdf``) or MJCF (``.xml``) file with Pinocchio's parsers."""
    path = Path(path)
    if not path.is_file():
        raise DescriptionError(f"arm file not found: {path}")
    try:
        if path.suffix.lower() == ".urdf":
            model = pin.buildModelFromUrdf(str(path))
        elif path.suffix.lower() in (".xml", ".mjcf"):
            model = pin.buildModelFromMJCF(str(path))
        else:
            raise DescriptionError(f"{path}: arm files must be .urdf or .xml (MJCF)")
    except DescriptionError:
        raise
    except Exception as exc:  # the parsers raise plain RuntimeError / ValueError
        raise DescriptionError(f"{path}: cannot parse arm description: {exc}") from exc
    return arm_from_pinocchio(model, ee_frame=ee_frame, source=str(path))


@dataclass(frozen=True)
class WheelDescription:
    """A reaction wheel: a rotor symmetric about its spin axis, on a revolute joint of the base.

    Attributes:
        name: wheel name.
        position: rotor centre in the base frame (m).
        axis: unit spin axis in the base frame.
        mass: rotor mass (kg); axial_inertia, transverse_inertia: rotor inertia (kg m^2) about its
            centre, along and across the spin axis. By symmetry the rotor angle does not enter
            the inertia matrix, so eq. (3) has M_mr = 0 and a constant M_rr.
        torque_limit: motor torque limit (Nm); speed_limit: rotor speed limit (rad/s).
    """

    name: str
    position: np.ndarray
    axis: np.ndarray
    mass: float
    axial_inertia: float
    transverse_inertia: float
    torque_limit: float = np.inf
    speed_limit: float = np.inf

    def rotor(self) -> RigidBody:
        """The rotor body in its joint frame (z along the spin axis)."""
        I = np.diag([self.transverse_inertia, self.transverse_inertia, self.axial_inertia])
        return RigidBody(self.mass, np.zeros(3), I)

    def joint_rotation(self) -> np.ndarray:
        return rotation_aligning_z(self.axis)


def pyramid_wheels(
    count: int,
    elevation_rad: float,
    radius: float,
    height: float,
    mass: float,
    axial_inertia: float,
    transverse_inertia: float,
    torque_limit: float = np.inf,
    speed_limit: float = np.inf,
) -> tuple[WheelDescription, ...]:
    """``count`` wheels with axes on a cone about base +z (the usual pyramid for 4 wheels).

    Wheel i has azimuth ``pi/4 + 2 pi i / count`` and its axis is tilted ``elevation_rad`` above the
    base xy-plane; rotors sit at ``radius`` from the z axis, ``height`` along it.
    """
    wheels = []
    for i in range(count):
        az = np.pi / 4 + 2 * np.pi * i / count
        axis = np.array(
            [np.cos(elevation_rad) * np.cos(az), np.cos(elevation_rad) * np.sin(az), np.sin(elevation_rad)]
        )
        pos = np.array([radius * np.cos(az), radius * np.sin(az), height])
        wheels.append(
            WheelDescription(
                f"wheel{i + 1}", pos, axis, mass, axial_inertia, transverse_inertia, torque_limit, speed_limit
            )
        )
    return tuple(wheels)


def orthogonal_wheels(
    offset: float,
    mass: float,
    axial_inertia: float,
    transverse_inertia: float,
    torque_limit: float = np.inf,
    speed_limit: float = np.inf,
) -> tuple[WheelDescription, ...]:
    """Three wheels along the base x, y and z axes, each ``offset`` from the base origin on its axis."""
    eye = np.eye(3)
    return tuple(
        WheelDescription(
            f"wheel{i + 1}", offset * eye[i], eye[i], mass, axial_inertia, transverse_inertia, torque_limit, speed_limit
        )
        for i in range(3)
    )


@dataclass(frozen=True)
class BaseDescription:
    """The servicer's base spacecraft: body (frame at its geometric centre) and box half-extents."""

    body: RigidBody
    half_extents: np.ndarray = field(default_factory=lambda: np.array([0.5, 0.5, 0.5]))


@dataclass(frozen=True)
class ServicerDescription:
    """Base + arm (mounted at ``mount_rotation, mount_translation`` in the base frame) + wheels.

    Velocity order (paper, eq. 1): ``v_s = [v_b (6), qdot_n (n), qdot_r (r)]``.
    """

    base: BaseDescription
    arm: ArmDescription
    mount_rotation: np.ndarray
    mount_translation: np.ndarray
    wheels: tuple[WheelDescription, ...]
    name: str = "servicer"

    @property
    def n(self) -> int:
        return self.arm.n

    @property
    def r(self) -> int:
        return len(self.wheels)

    def with_wheels_locked(self) -> "ServicerDescription":
        """The same servicer with its wheels welded to the base (their rotors merged into the
        base body): r = 0, the thrusters-only strategy."""
        body = self.base.body
        for w in self.wheels:
            body = merge_bodies(body, w.rotor(), w.joint_rotation(), np.asarray(w.position, dtype=float))
        from dataclasses import replace

        return replace(self, base=replace(self.base, body=body), wheels=())

    def check(self) -> None:
        self.base.body.check("base")
        self.arm.check()
        for w in self.wheels:
            w.rotor().check(f"wheel {w.name}")


@dataclass(frozen=True)
class ClientDescription:
    """The client satellite: body frame at its CoM; the grasp frame (handle) in that body frame.

    Attributes:
        body: mass and inertia (``com`` should be zero: the body frame is at the CoM).
        grasp_rotation, grasp_translation: grasp frame in the client body frame.
        half_extents: box half-extents for pictures and distance checks (m).
    """

    body: RigidBody
    grasp_rotation: np.ndarray
    grasp_translation: np.ndarray
    half_extents: np.ndarray = field(default_factory=lambda: np.array([0.5, 0.5, 0.5]))

    def check(self) -> None:
        self.body.check("client")
