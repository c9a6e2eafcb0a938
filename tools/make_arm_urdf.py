#!/usr/bin/env python3
"""Generate the arm robot descriptions (URDF) shipped with orbitgrasp.

Two 7-DoF arms with the KUKA LWR 4+ kinematic layout (axes z, y, z, y, z, y, z;
zero configuration = arm stretched along +z of its mounting frame) are written:

* ``src/orbitgrasp/data/arms/lwr4.urdf`` -- the KUKA LWR 4+ of the
  hardware-in-the-loop (HIL) setup, built from the public LWR 4+ data, with a
  capture tool of realistic size.
* ``src/orbitgrasp/data/arms/caesar_like.urdf`` -- a DLR CAESAR-like space arm
  for the simulation (SIM) setup.  CAESAR data are not public, so the LWR data
  are scaled (lengths, masses, torques) and the joint limits widened.

Link structure of both files::

    arm_mount -joint1-> link1 -joint2-> ... -joint7-> link7
        -tool_joint (fixed)-> tool -ee_joint (fixed)-> ee

``arm_mount`` is the root link and carries the mount mass.  ``tool`` is the
capture tool (gripper), a rigid body of its own, whose frame coincides with
the ``link7`` frame.  ``ee`` is a massless frame at the tool tip: the
end-effector / grasp frame, whose z axis is the approach axis (+z of link7).

The public LWR inertia tensors are not plausible, so every link inertia is
derived from a solid cylinder of the link mass, axis along the link z axis,
centred on the link's centre of mass (see :func:`cylinder_inertia`).  Every
inertia is checked to be positive definite and to satisfy the triangle
inequality; generation fails loudly otherwise.

All assumptions are named constants below and are repeated in the header
comment of each generated URDF.  The URDFs are generated files: edit this
script, never the URDFs, and regenerate::

    python tools/make_arm_urdf.py            # write, then verify
    python tools/make_arm_urdf.py --check    # fail if files on disk are stale
    python tools/make_arm_urdf.py --no-verify

Verification loads each file with Pinocchio (required for verification) and
MuJoCo (optional; MuJoCo is not required to read these files, failures are
only reported), prints the model summary and the ``ee`` placement at a
reference configuration, and checks that the total mass equals the sum of
the link, mount and tool masses.
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
OUTPUT_DIR = REPO_ROOT / "src" / "orbitgrasp" / "data" / "arms"
SCRIPT_NAME = "tools/make_arm_urdf.py"

Vec3 = tuple[float, float, float]

# ---------------------------------------------------------------------------
# Public KUKA LWR 4+ data.  Index i describes joint i+1 and the link after it.
# ---------------------------------------------------------------------------
#: Offset from the previous joint (mount frame for joint 1) along z [m].
LWR_JOINT_OFFSETS: tuple[float, ...] = (0.102, 0.2085, 0.1915, 0.2085, 0.1915, 0.1985, 0.078)
#: Joint axes in the frame of the link before the joint.
LWR_JOINT_AXES: tuple[Vec3, ...] = (
    (0.0, 0.0, 1.0),
    (0.0, -1.0, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, 1.0, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, -1.0, 0.0),
    (0.0, 0.0, 1.0),
)
#: Symmetric position limits [deg].
LWR_JOINT_LIMITS_DEG: tuple[float, ...] = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0)
#: Speed limits [deg/s].
LWR_VELOCITY_LIMITS_DEG_S: tuple[float, ...] = (112.5, 112.5, 112.5, 112.5, 180.0, 112.5, 112.5)
#: Rated torques [N m].
LWR_EFFORT_LIMITS: tuple[float, ...] = (200.0, 200.0, 100.0, 100.0, 100.0, 30.0, 30.0)
#: Mass of link i (the link after joint i) [kg].
LWR_LINK_MASSES: tuple[float, ...] = (2.303, 2.303, 2.303, 2.303, 1.601, 1.493, 0.109)
#: Centre of mass of link i in the link i frame [m].
LWR_LINK_COMS: tuple[Vec3, ...] = (
    (0.0, 0.023, 0.118),
    (0.0, -0.033, 0.074),
    (0.0, -0.023, 0.118),
    (0.0, 0.033, 0.074),
    (0.0, 0.021, 0.086),
    (0.0, -0.005, -0.003),
    (0.0, 0.0, -0.016),
)
#: Mass of the mounting link (link 0) [kg].
LWR_MOUNT_MASS = 1.21

# ---------------------------------------------------------------------------
# Assumptions (not public data).
# ---------------------------------------------------------------------------
#: Radius of the solid cylinders used to derive the LWR link inertias [m].
LWR_CYLINDER_RADIUS = 0.06
#: Cylinder length of link 7 (there is no next joint) for the LWR [m];
#: scaled by the length scale for CAESAR.
LWR_LINK7_CYLINDER_LENGTH = 0.05
#: The mount CoM is not public: it is put on the z axis at this fraction of
#: the mount -> joint 1 offset (i.e. the centre of the mount cylinder, whose
#: length is that offset).
MOUNT_COM_FRACTION = 0.5

#: LWR (HIL) capture tool.  Principal axes are assumed aligned with link7.
LWR_TOOL_MASS = 3.0
LWR_TOOL_COM_Z = 0.06
LWR_TOOL_INERTIA: Vec3 = (0.05, 0.05, 0.04)
LWR_TOOL_TIP_Z = 0.12

#: CAESAR-like arm: LWR data scaled.
CAESAR_LENGTH_SCALE = 1.5  # joint offsets and link CoMs
CAESAR_MASS_SCALE = 2.5  # link and mount masses
CAESAR_EFFORT_SCALE = 3.0  # rated torques
CAESAR_CYLINDER_RADIUS = 0.09
CAESAR_JOINT_LIMIT_DEG = 175.0  # every joint; its initial posture has q4 = 132 deg
#: CAESAR-like (SIM) capture tool.  Principal axes are assumed aligned with link7.
CAESAR_TOOL_MASS = 8.0
CAESAR_TOOL_COM_Z = 0.10
CAESAR_TOOL_INERTIA: Vec3 = (0.25, 0.25, 0.20)
CAESAR_TOOL_TIP_Z = 0.20

#: Reference configurations [deg] printed by the verification.
VERIFY_Q_DEG: dict[str, tuple[float, ...]] = {
    "lwr4": (-6.64, 13.26, 3.75, 90.56, 2.35, -54.18, -3.39),
    "caesar_like": (90.0, 60.0, 0.0, 132.0, 90.0, -90.0, 50.0),
}

#: Relative tolerance of the inertia checks.
_INERTIA_RTOL = 1e-12


# ---------------------------------------------------------------------------
# Data model
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class BodySpec:
    """Rigid body: mass [kg], CoM [m] and diagonal inertia about the CoM [kg m^2]
    (principal axes aligned with the body frame)."""

    name: str
    mass: float
    com: Vec3
    inertia: Vec3


@dataclass(frozen=True)
class JointSpec:
    """Revolute joint between ``parent`` and ``child``, offset along parent z."""

    name: str
    parent: str
    child: str
    offset_z: float
    axis: Vec3
    limit_rad: float
    effort: float
    velocity: float


@dataclass(frozen=True)
class ArmSpec:
    """Everything needed to write one arm URDF."""

    name: str
    title: str
    assumptions: tuple[str, ...]
    mount: BodySpec
    links: tuple[BodySpec, ...]
    joints: tuple[JointSpec, ...]
    tool: BodySpec
    tip_z: float

    @property
    def total_mass(self) -> float:
        """Mount + links + tool mass [kg]."""
        return self.mount.mass + sum(link.mass for link in self.links) + self.tool.mass


# ---------------------------------------------------------------------------
# Inertia helpers
# ---------------------------------------------------------------------------
def cylinder_inertia(mass: float, radius: float, length: float) -> Vec3:
    """Principal inertia about the CoM of a solid cylinder with its axis along z.

    Returns ``(Ixx, Iyy, Izz)`` with ``Ixx = Iyy = m (3 R^2 + L^2) / 12`` and
    ``Izz = m R^2 / 2``.
    """
    if mass <= 0.0 or radius <= 0.0 or length <= 0.0:
        raise ValueError(f"cylinder needs positive mass/radius/length, got {mass}, {radius}, {length}")
    i_xy = mass * (3.0 * radius**2 + length**2) / 12.0
    i_z = mass * radius**2 / 2.0
    return (i_xy, i_xy, i_z)


def check_body(body: BodySpec) -> None:
    """Raise ``ValueError`` unless ``body`` has physically consistent inertia.

    Checks: positive finite mass, symmetric positive definite inertia about
    the CoM, and the triangle inequality on its principal moments
    (``I1 + I2 >= I3`` for every permutation).
    """
    if not (math.isfinite(body.mass) and body.mass > 0.0):
        raise ValueError(f"{body.name}: mass must be positive and finite, got {body.mass}")
    inertia = np.diag(np.asarray(body.inertia, dtype=float))
    if not np.all(np.isfinite(inertia)):
        raise ValueError(f"{body.name}: non-finite inertia {body.inertia}")
    principal = np.linalg.eigvalsh(inertia)
    if principal.min() <= 0.0:
        raise ValueError(f"{body.name}: inertia not positive definite, principal moments {principal}")
    tol = _INERTIA_RTOL * principal.max()
    i1, i2, i3 = np.sort(principal)
    if i1 + i2 < i3 - tol:
        raise ValueError(
            f"{body.name}: inertia violates the triangle inequality, principal moments {principal}"
        )


# ---------------------------------------------------------------------------
# Arm specifications
# ---------------------------------------------------------------------------
def build_arm_spec(
    *,
    name: str,
    title: str,
    length_scale: float,
    mass_scale: float,
    effort_scale: float,
    radius: float,
    joint_limits_deg: Sequence[float],
    tool_mass: float,
    tool_com_z: float,
    tool_inertia: Vec3,
    tip_z: float,
    assumptions: Sequence[str],
) -> ArmSpec:
    """Build an arm from the LWR 4+ table, scaled, with cylinder inertias.

    Link ``i`` is a cylinder of length = offset to joint ``i+1`` (link 7:
    :data:`LWR_LINK7_CYLINDER_LENGTH` scaled), radius ``radius``, centred on
    the (scaled) table CoM.  The mount is a cylinder of length = the mount ->
    joint 1 offset, CoM on the z axis at :data:`MOUNT_COM_FRACTION` of it.
    """
    offsets = [length_scale * d for d in LWR_JOINT_OFFSETS]
    lengths = offsets[1:] + [length_scale * LWR_LINK7_CYLINDER_LENGTH]

    mount_mass = mass_scale * LWR_MOUNT_MASS
    mount = BodySpec(
        name="arm_mount",
        mass=mount_mass,
        com=(0.0, 0.0, MOUNT_COM_FRACTION * offsets[0]),
        inertia=cylinder_inertia(mount_mass, radius, offsets[0]),
    )

    links = []
    for i, (mass, com, length) in enumerate(zip(LWR_LINK_MASSES, LWR_LINK_COMS, lengths), start=1):
        m = mass_scale * mass
        links.append(
            BodySpec(
                name=f"link{i}",
                mass=m,
                com=tuple(length_scale * c for c in com),  # type: ignore[arg-type]
                inertia=cylinder_inertia(m, radius, length),
            )
        )

    joints = []
    parents = ["arm_mount"] + [link.name for link in links[:-1]]
    for i in range(7):
        joints.append(
            JointSpec(
                name=f"joint{i + 1}",
                parent=parents[i],
                child=links[i].name,
                offset_z=offsets[i],
                axis=LWR_JOINT_AXES[i],
                limit_rad=math.radians(joint_limits_deg[i]),
                effort=effort_scale * LWR_EFFORT_LIMITS[i],
                velocity=math.radians(LWR_VELOCITY_LIMITS_DEG_S[i]),
            )
        )

    tool = BodySpec(name="tool", mass=tool_mass, com=(0.0, 0.0, tool_com_z), inertia=tool_inertia)
    if tip_z <= 0.0:
        raise ValueError(f"{name}: tool tip must lie along +z of link7, got {tip_z}")

    spec = ArmSpec(
        name=name,
        title=title,
        assumptions=tuple(assumptions),
        mount=mount,
        links=tuple(links),
        joints=tuple(joints),
        tool=tool,
        tip_z=tip_z,
    )
    for body in (spec.mount, *spec.links, spec.tool):
        check_body(body)
    return spec


def _common_assumptions(radius: float, link7_length: float) -> list[str]:
    return [
        "Link inertias are NOT the public LWR tensors (implausible): each link is a solid",
        f"  cylinder of the link mass, axis along link z, radius {_fmt(radius)} m, centred on the",
        "  link CoM, length = offset to the next joint",
        f"  (link7: {_fmt(link7_length)} m).",
        "Mount (arm_mount, root): solid cylinder of the mount mass, same radius, length =",
        f"  mount to joint1 offset, CoM on z at {_fmt(MOUNT_COM_FRACTION)} of that offset.",
        "Tool principal axes aligned with link7; tool frame = link7 frame.",
        "ee: massless grasp frame at the tool tip, z = approach axis (+z of link7).",
        "Zero configuration: arm stretched along +z of arm_mount.",
        "Units: m, kg, kg m^2, rad, rad/s, N m.",
    ]


def build_lwr4_spec() -> ArmSpec:
    """KUKA LWR 4+ of the HIL setup: the public table as is, plus the HIL tool."""
    assumptions = [
        "Kinematics, masses, CoMs, limits, speeds and torques: public KUKA LWR 4+ data.",
        *_common_assumptions(LWR_CYLINDER_RADIUS, LWR_LINK7_CYLINDER_LENGTH),
        f"Tool (HIL capture tool): mass {_fmt(LWR_TOOL_MASS)} kg, CoM {_fmt(LWR_TOOL_COM_Z)} m along",
        f"  link7 z, principal inertia about CoM {_fmt_vec(LWR_TOOL_INERTIA)} kg m^2,",
        f"  tip (ee) {_fmt(LWR_TOOL_TIP_Z)} m along link7 z.",
    ]
    return build_arm_spec(
        name="lwr4",
        title="KUKA LWR 4+ (HIL setup) with capture tool",
        length_scale=1.0,
        mass_scale=1.0,
        effort_scale=1.0,
        radius=LWR_CYLINDER_RADIUS,
        joint_limits_deg=LWR_JOINT_LIMITS_DEG,
        tool_mass=LWR_TOOL_MASS,
        tool_com_z=LWR_TOOL_COM_Z,
        tool_inertia=LWR_TOOL_INERTIA,
        tip_z=LWR_TOOL_TIP_Z,
        assumptions=assumptions,
    )


def build_caesar_like_spec() -> ArmSpec:
    """DLR CAESAR-like space arm of the SIM setup: scaled LWR data, wider limits."""
    assumptions = [
        "DLR CAESAR data are not public: this is the LWR 4+ layout (axes z,y,z,y,z,y,z) with",
        f"  all lengths (joint offsets, link CoMs) scaled by {_fmt(CAESAR_LENGTH_SCALE)},",
        f"  link and mount masses scaled by {_fmt(CAESAR_MASS_SCALE)},",
        f"  rated torques scaled by {_fmt(CAESAR_EFFORT_SCALE)}, speed limits as the LWR 4+,",
        f"  joint limits +/-{_fmt(CAESAR_JOINT_LIMIT_DEG)} deg for every joint.",
        *_common_assumptions(CAESAR_CYLINDER_RADIUS, CAESAR_LENGTH_SCALE * LWR_LINK7_CYLINDER_LENGTH),
        f"Tool (SIM capture tool): mass {_fmt(CAESAR_TOOL_MASS)} kg, CoM {_fmt(CAESAR_TOOL_COM_Z)} m along",
        f"  link7 z, principal inertia about CoM {_fmt_vec(CAESAR_TOOL_INERTIA)} kg m^2,",
        f"  tip (ee) {_fmt(CAESAR_TOOL_TIP_Z)} m along link7 z.",
    ]
    return build_arm_spec(
        name="caesar_like",
        title="DLR CAESAR-like space arm (SIM setup) with capture tool",
        length_scale=CAESAR_LENGTH_SCALE,
        mass_scale=CAESAR_MASS_SCALE,
        effort_scale=CAESAR_EFFORT_SCALE,
        radius=CAESAR_CYLINDER_RADIUS,
        joint_limits_deg=(CAESAR_JOINT_LIMIT_DEG,) * 7,
        tool_mass=CAESAR_TOOL_MASS,
        tool_com_z=CAESAR_TOOL_COM_Z,
        tool_inertia=CAESAR_TOOL_INERTIA,
        tip_z=CAESAR_TOOL_TIP_Z,
        assumptions=assumptions,
    )


# ---------------------------------------------------------------------------
# URDF rendering
# ---------------------------------------------------------------------------
def _fmt(x: float) -> str:
    """Compact, deterministic number formatting (9 significant digits, no -0)."""
    s = f"{x:.9g}"
    return "0" if s in ("0", "-0") else s


def _fmt_vec(v: Sequence[float]) -> str:
    return "(" + ", ".join(_fmt(c) for c in v) + ")"


def _xyz(v: Sequence[float]) -> str:
    return " ".join(_fmt(c) for c in v)


def _inertial_xml(body: BodySpec, indent: str = "    ") -> list[str]:
    ixx, iyy, izz = body.inertia
    return [
        f"{indent}<inertial>",
        f'{indent}  <origin xyz="{_xyz(body.com)}" rpy="0 0 0"/>',
        f'{indent}  <mass value="{_fmt(body.mass)}"/>',
        f'{indent}  <inertia ixx="{_fmt(ixx)}" ixy="0" ixz="0" iyy="{_fmt(iyy)}" iyz="0" izz="{_fmt(izz)}"/>',
        f"{indent}</inertial>",
    ]


def _header_comment(spec: ArmSpec) -> list[str]:
    lines = [
        f"{spec.title}.",
        f"GENERATED by {SCRIPT_NAME}: do not edit by hand, edit the script and rerun it.",
        f"Total mass (mount + 7 links + tool): {_fmt(spec.total_mass)} kg.",
        "Assumptions:",
        *(f"  {a}" for a in spec.assumptions),
    ]
    for line in lines:
        if "--" in line:  # forbidden inside an XML comment
            raise ValueError(f"header line contains '--': {line!r}")
    return ["<!--", *(f"  {line}".rstrip() for line in lines), "-->"]


def render_urdf(spec: ArmSpec) -> str:
    """Return the URDF text of ``spec``."""
    out = ['<?xml version="1.0"?>', *_header_comment(spec), f'<robot name="{spec.name}">', ""]

    out += [f'  <link name="{spec.mount.name}">', *_inertial_xml(spec.mount), "  </link>", ""]
    for joint, link in zip(spec.joints, spec.links):
        lim = _fmt(joint.limit_rad)
        out += [
            f'  <joint name="{joint.name}" type="revolute">',
            f'    <parent link="{joint.parent}"/>',
            f'    <child link="{joint.child}"/>',
            f'    <origin xyz="0 0 {_fmt(joint.offset_z)}" rpy="0 0 0"/>',
            f'    <axis xyz="{_xyz(joint.axis)}"/>',
            f'    <limit lower="-{lim}" upper="{lim}" effort="{_fmt(joint.effort)}"'
            f' velocity="{_fmt(joint.velocity)}"/>',
            "  </joint>",
            "",
            f'  <link name="{link.name}">',
            *_inertial_xml(link),
            "  </link>",
            "",
        ]

    out += [
        '  <joint name="tool_joint" type="fixed">',
        f'    <parent link="{spec.links[-1].name}"/>',
        f'    <child link="{spec.tool.name}"/>',
        '    <origin xyz="0 0 0" rpy="0 0 0"/>',
        "  </joint>",
        "",
        f'  <link name="{spec.tool.name}">',
        *_inertial_xml(spec.tool),
        "  </link>",
        "",
        '  <joint name="ee_joint" type="fixed">',
        f'    <parent link="{spec.tool.name}"/>',
        '    <child link="ee"/>',
        f'    <origin xyz="0 0 {_fmt(spec.tip_z)}" rpy="0 0 0"/>',
        "  </joint>",
        "",
        '  <link name="ee"/>',
        "</robot>",
        "",
    ]
    text = "\n".join(out)
    ET.fromstring(text)  # fail loudly on malformed XML
    return text


ARM_BUILDERS = {"lwr4": build_lwr4_spec, "caesar_like": build_caesar_like_spec}


# ---------------------------------------------------------------------------
# Verification
# ---------------------------------------------------------------------------
def verify_pinocchio(path: Path, spec: ArmSpec, q_deg: Sequence[float]) -> None:
    """Load ``path`` with Pinocchio, print a summary and check structure and mass."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    names = list(model.names)[1:]
    print(f"  pinocchio: nq={model.nq} nv={model.nv} joints={names}")
    expected = [j.name for j in spec.joints]
    if model.nq != 7 or names != expected:
        raise RuntimeError(f"{path.name}: unexpected joints {names} (nq={model.nq})")

    # Fixed-joint bodies (tool) are merged into their movable parent; the root
    # link's inertia (arm_mount) goes to the universe joint 0.
    mass_all = float(sum(inertia.mass for inertia in model.inertias))
    mass_moving = float(pin.computeTotalMass(model))
    print(
        f"  pinocchio: total mass incl. mount {mass_all:.6f} kg "
        f"(moving bodies, pin.computeTotalMass: {mass_moving:.6f} kg); expected {spec.total_mass:.6f} kg"
    )
    if not math.isclose(mass_all, spec.total_mass, rel_tol=1e-9):
        raise RuntimeError(f"{path.name}: Pinocchio mass {mass_all} != expected {spec.total_mass}")
    if not math.isclose(mass_moving, spec.total_mass - spec.mount.mass, rel_tol=1e-9):
        raise RuntimeError(f"{path.name}: Pinocchio moving mass {mass_moving} unexpected")

    if not model.existFrame("ee"):
        raise RuntimeError(f"{path.name}: no 'ee' frame")
    ee = model.getFrameId("ee")
    np.set_printoptions(precision=6, suppress=True)
    for label, q in (("q = 0", np.zeros(model.nq)), (f"q = deg2rad({list(q_deg)})", np.deg2rad(q_deg))):
        pin.framesForwardKinematics(model, data, q)
        m = data.oMf[ee]
        print(f"  ee at {label}:")
        print(f"    translation [m]: {m.translation}")
        print("    rotation:\n" + "\n".join(f"      {row}" for row in m.rotation))

    # Sanity: at q = 0 the arm is stretched along +z and the ee frame is unrotated.
    pin.framesForwardKinematics(model, data, np.zeros(model.nq))
    reach = sum(j.offset_z for j in spec.joints) + spec.tip_z
    if not (np.allclose(data.oMf[ee].translation, [0.0, 0.0, reach]) and np.allclose(data.oMf[ee].rotation, np.eye(3))):
        raise RuntimeError(f"{path.name}: ee at q=0 is not at (0, 0, {reach})")


def verify_mujoco(path: Path, spec: ArmSpec) -> None:
    """Try loading ``path`` with MuJoCo; report, never fail (MuJoCo is optional)."""
    try:
        import mujoco
    except ImportError:
        print("  mujoco: not installed, skipped")
        return
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:  # noqa: BLE001 -- report whatever MuJoCo complains about
        print(f"  mujoco: could NOT load ({type(exc).__name__}: {exc})")
        return
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(model.nbody)]
    mass = float(model.body_mass.sum())
    print(
        f"  mujoco: loaded, nq={model.nq} bodies={bodies} total mass {mass:.6f} kg "
        f"(expected {spec.total_mass:.6f} kg)"
    )


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    """Write (or ``--check``) the URDFs, then verify them unless ``--no-verify``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", type=Path, default=OUTPUT_DIR, help="default: %(default)s")
    parser.add_argument("--check", action="store_true", help="do not write; fail if files on disk are stale")
    parser.add_argument("--no-verify", action="store_true", help="skip the Pinocchio/MuJoCo verification")
    args = parser.parse_args(argv)

    stale = []
    for name, build in ARM_BUILDERS.items():
        spec = build()
        text = render_urdf(spec)
        path = args.output_dir / f"{name}.urdf"
        if args.check:
            if not path.is_file() or path.read_text(encoding="utf-8") != text:
                stale.append(path)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path} (total mass {spec.total_mass:.6f} kg)")
        if not args.no_verify and path.is_file():
            print(f"verifying {path}")
            verify_pinocchio(path, spec, VERIFY_Q_DEG[name])
            verify_mujoco(path, spec)

    if stale:
        print("stale URDF(s), rerun python " + SCRIPT_NAME + ": " + ", ".join(map(str, stale)), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
