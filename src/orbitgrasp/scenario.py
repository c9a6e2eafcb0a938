"""Scenario files: TOML data validated into typed objects (paper Table II plus every assumption).

A scenario holds the hardware (base, arm file and mount, wheels, thrusters, client), the initial
state (Table II), the approach and capture settings, the gains of both phases, the QP settings
and the simulation settings. Angles are in degrees in the file (names end in ``_deg``) and are
converted to radians once, here; everything after :func:`load_scenario` is SI.

Errors name the file, the field and what was expected (:class:`~orbitgrasp.errors.ScenarioError`);
unknown keys are rejected, so a typo cannot silently fall back to a default.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pinocchio as pin
from pydantic import Field, ValidationError, field_validator, model_validator

from .errors import DescriptionError, ScenarioError
from .model.description import (
    ArmDescription,
    BaseDescription,
    ClientDescription,
    RigidBody,
    ServicerDescription,
    WheelDescription,
    check_inertia,
    load_arm,
    orthogonal_wheels,
    pyramid_wheels,
)
from .model.pinocchio_model import build_servicer_model
from .orbit.config import OrbitSpec
from .schema import NonNegative, Positive, Vec3
from .actuation.nonideal import ActuatorSpec
from .sensing.feed import FlightSensingSpec
from .schema import Strict as _Strict
from .spatial import rotation_from_euler_xyz_deg

Vec6 = Annotated[list[float], Field(min_length=6, max_length=6)]
Vec3NonNegative = Annotated[list[NonNegative], Field(min_length=3, max_length=3)]  # limits (0: none)
Vec6Positive = Annotated[list[Positive], Field(min_length=6, max_length=6)]


class BaseSpec(_Strict):
    mass_kg: Positive
    principal_moi_kg_m2: Vec3
    half_extents_m: Vec3 = Field(description="box half-extents, for pictures and distances")


class MountSpec(_Strict):
    position_m: Vec3
    euler_xyz_deg: Vec3 = [0.0, 0.0, 0.0]


class ArmSpec(_Strict):
    file: str = Field(description="URDF or MJCF file, relative to the scenario or to the package data")
    ee_frame: str = "ee"
    mount: MountSpec


class WheelSpec(_Strict):
    axis: Vec3
    position_m: Vec3

    @field_validator("axis")
    @classmethod
    def _nonzero(cls, v):
        if np.linalg.norm(v) == 0:
            raise ValueError("the wheel axis must not be the zero vector")
        return v


class WheelsSpec(_Strict):
    layout: Literal["pyramid", "orthogonal", "custom"]
    count: Annotated[int, Field(ge=0, le=64)] = 4
    elevation_deg: float = 30.0
    radius_m: NonNegative = 0.3
    height_m: float = 0.0
    offset_m: NonNegative = 0.3
    mass_kg: Positive
    axial_inertia_kg_m2: Positive
    transverse_inertia_kg_m2: Positive
    torque_limit_Nm: Positive = 1.0e9
    speed_limit_rad_s: Positive = 1.0e9
    wheel: Annotated[list[WheelSpec], Field(max_length=64)] = []

    @model_validator(mode="after")
    def _custom_needs_wheels(self):
        if self.layout == "custom" and not self.wheel:
            raise ValueError("layout 'custom' needs [[servicer.wheels.wheel]] entries")
        return self


class ThrusterSpec(_Strict):
    """``[servicer.thrusters]``: the continuous wrench box, and how the base wrench is flown.

    ``model = "ideal"`` (the default, the paper's): the plant applies the commanded base force
    and torque, clipped per axis to ``force_limit_N`` and ``torque_limit_Nm``. ``model =
    "pulsed"``: on/off thrusters fly it (:mod:`orbitgrasp.actuation`); ``layout`` names a bundled
    layout (``"sim"``, ``"hil"``: ``orbitgrasp/data/thrusters/``) or is the layout table itself
    (:class:`~orbitgrasp.actuation.LayoutSpec`: ``layout = "pods16"`` with its parameters, or
    ``"custom"`` with ``[[servicer.thrusters.layout.thruster]]`` entries). ``deadband_fraction``:
    the modulator's arming level as a fraction of each thruster's ``f_max`` (disarm at half of it).
    """

    force_limit_N: Vec3NonNegative
    torque_limit_Nm: Vec3NonNegative
    model: Literal["ideal", "pulsed"] = Field(
        "ideal", description="ideal: the commanded wrench, clipped to the limits above; pulsed: on/off thrusters fly it")
    layout: str | dict | None = Field(
        None, description="pulsed: a bundled layout ('sim', 'hil'), a layout file, or the layout table "
                          "(layout = 'pods16' / 'pods12' with max_force_N, min_on_time_s, valve_period_s, isp_s; "
                          "or 'custom' with [[servicer.thrusters.layout.thruster]] entries)")
    deadband_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] | None = Field(
        None, description="pulsed: the modulator's arming level as a fraction of f_max (default 0.01; disarm at half)")
    post_grasp_deadband_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] | None = Field(
        None, description="pulsed: the arming level from the grasp on (default: deadband_fraction)")
    post_grasp_hold_off_s: Annotated[float, Field(gt=0.0)] | None = Field(
        None, description="pulsed: after the grasp, once no valve has opened for this long (s), the arming level "
                          "becomes post_grasp_hold_off_fraction for the rest of the mission (default: never)")
    post_grasp_hold_off_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] | None = Field(
        None, description="pulsed: the arming level of the hold-off, a fraction of f_max (with post_grasp_hold_off_s)")
    post_grasp_momentum_dump: bool = Field(
        False, description="pulsed, with the hold-off: when it begins, remove the stack's estimated linear momentum "
                           "with planned pulses first (orbitgrasp.actuation.dump)")

    @model_validator(mode="after")
    def _layout_for_pulsed(self):
        if self.model == "pulsed" and self.layout is None:
            raise ValueError("model 'pulsed' needs a layout (a bundled name such as 'sim', or a table)")
        if self.model == "ideal" and (self.layout is not None or self.deadband_fraction is not None
                                      or self.post_grasp_deadband_fraction is not None
                                      or self.post_grasp_hold_off_s is not None
                                      or self.post_grasp_hold_off_fraction is not None
                                      or self.post_grasp_momentum_dump):
            raise ValueError("layout, the deadband fractions, the hold-off and the dump are for model = 'pulsed' (model is 'ideal')")
        if (self.post_grasp_hold_off_s is None) != (self.post_grasp_hold_off_fraction is None):
            raise ValueError("post_grasp_hold_off_s and post_grasp_hold_off_fraction go together")
        if self.post_grasp_momentum_dump and self.post_grasp_hold_off_s is None:
            raise ValueError("post_grasp_momentum_dump begins with the hold-off: it needs post_grasp_hold_off_s")
        return self


class ServicerSpec(_Strict):
    base: BaseSpec
    arm: ArmSpec
    wheels: WheelsSpec
    thrusters: ThrusterSpec


class ClientUncertaintySpec(_Strict):
    """The clients the robust force QP holds the limit for (`qp.force_model = "robust-set"`):
    symmetric bounds around the nominal client, each as a fraction (`*_rel`) or in SI units, one
    form per quantity (docs/theory.md, "Robust force limit")."""

    mass_rel: NonNegative | None = Field(None, description="|dm| <= mass_rel * mass_kg")
    mass_kg: NonNegative | None = None
    principal_moi_rel: NonNegative | Vec3 | None = Field(None, description="|dI_i| <= rel * I_i")
    principal_moi_kg_m2: Vec3 | None = None
    com_rel: NonNegative | Vec3 | None = Field(None, description="|dc_j| <= rel * |grasp_position_m| (the handle lever)")
    com_m: Vec3 | None = Field(None, description="|dc_j| <= com_m[j], client body axes")
    principal_axes_deg: NonNegative | Vec3 = Field(0.0, description="principal axes turned by up to this about each")

    @model_validator(mode="after")
    def _one_form_each(self):
        for a, b in (("mass_rel", "mass_kg"), ("principal_moi_rel", "principal_moi_kg_m2"), ("com_rel", "com_m")):
            if getattr(self, a) is not None and getattr(self, b) is not None:
                raise ValueError(f"give {a} or {b}, not both")
        for name in ("principal_moi_kg_m2", "com_m", "principal_axes_deg", "principal_moi_rel", "com_rel"):
            x = getattr(self, name)
            if isinstance(x, list) and any(v < 0 for v in x):
                raise ValueError(f"{name}: bounds must be >= 0")
        return self

    def resolve(self, client: ClientDescription):
        """The SI set (:class:`orbitgrasp.model.uncertainty.ClientUncertainty`) around ``client``."""
        from .model.uncertainty import ClientUncertainty

        def vec(x):
            return np.zeros(3) if x is None else np.broadcast_to(np.asarray(x, float), (3,)).copy()

        moi = np.diag(client.body.inertia)
        lever = max(float(np.linalg.norm(client.grasp_translation)), 1e-3)
        return ClientUncertainty(
            mass=self.mass_kg if self.mass_kg is not None else (self.mass_rel or 0.0) * client.body.mass,
            principal_moi=vec(self.principal_moi_kg_m2) if self.principal_moi_kg_m2 is not None else vec(self.principal_moi_rel) * moi,
            com=vec(self.com_m) if self.com_m is not None else vec(self.com_rel) * lever,
            axes=np.radians(vec(self.principal_axes_deg)),
        )


class ClientIdentificationSpec(_Strict):
    """Estimate the grasped client from the wrist F/T wrench after the grasp and, once confident,
    move the post-grasp model and the robust force QP's set to it (`orbitgrasp.sensing.identification`;
    docs/theory.md, "Client identification after the grasp")."""

    enabled: bool = True
    rate_hz: Annotated[float, Field(gt=0, le=1000)] = Field(100.0, description="samples handed to the estimator per second")
    settle_time_s: NonNegative = Field(0.3, description="samples of the first seconds after the grasp are not used (the interface's transient)")
    tare_time_s: NonNegative = Field(1.0, description="unloaded F/T readings before the grasp that measure the sensor's bias (0: none)")
    excitation_deg: NonNegative = Field(0.06, description="after the settle time, turn the client about its CoM by this much (0: no excitation)")
    excitation_time_s: NonNegative = Field(4.0, description="... for this long (multi-sine, 0.35 to 0.65 Hz)")
    estimate_period_s: Positive = Field(0.1, description="time between two confidence checks")
    blend_time_s: Positive = Field(1.0, description="nominal -> estimate model blend")
    set_sigma: Positive = Field(4.0, description="the shrunk set: the estimate +- this many standard deviations")
    mass_rel_std: Positive = Field(0.01, description="the model switches when std(m)/m is below this ...")
    com_std_m: Positive = Field(0.005, description="... and the CoM's std below this")
    inertia_rel_std: Positive = Field(0.025, description="the inertia is confident when its relative std is below this")
    pre_grasp_com: bool = Field(True, description="before the grasp, bound the client's CoM from its measured free motion (white-noise client sensors)")


class ClientSpec(_Strict):
    mass_kg: Positive
    principal_moi_kg_m2: Vec3
    half_extents_m: Vec3
    grasp_position_m: Vec3 = Field(description="grasp frame origin in the client CoM frame")
    grasp_euler_xyz_deg: Vec3 = [0.0, 0.0, 0.0]
    uncertainty: ClientUncertaintySpec | None = None
    identification: ClientIdentificationSpec | None = None


class PlantClientSpec(_Strict):
    """``[plant.client]``: the keys of ``[client]`` that differ in the plant (model error); the
    controller keeps ``[client]``."""

    mass_kg: Positive | None = None
    principal_moi_kg_m2: Vec3 | None = None
    half_extents_m: Vec3 | None = None
    grasp_position_m: Vec3 | None = None
    grasp_euler_xyz_deg: Vec3 | None = None
    com_offset_m: Vec3 | None = Field(None, description="the plant client's CoM, client frame (default: its origin)")


class PlantSpec(_Strict):
    client: PlantClientSpec = PlantClientSpec()


class ContactSpec(_Strict):
    """Contact and clearance (plants/mujoco.py): what an unplanned contact does, and the clearance the
    report asks for."""

    on_collision: Literal["stop", "continue"] = "stop"
    clearance_margin_m: NonNegative = 0.05
    # the load-time posture check refuses bodies closer than this (m; 0: overlapping only)
    posture_min_clearance_m: float = 0.0
    grasp_envelope_m: Positive = Field(
        0.15, description="the tool-handle pair is exempt from contact and clearance only while the end "
                          "effector is closer than this to the grasp frame (m), and after the latch closes")


class InitialSpec(_Strict):
    joint_angles_deg: list[float]
    ee_position_m: Vec3
    ee_euler_xyz_deg: Vec3
    client_grasp_position_m: Vec3
    client_grasp_euler_xyz_deg: Vec3
    client_spin_rate_deg_s: float = Field(
        ge=0.0, le=360.0,
        description="client spin rate (deg/s); at most one revolution per second: tumbling debris and "
                    "satellites turn at up to a few tens of deg/s, and above 360 deg/s no arm or "
                    "prediction of this controller can follow the handle")
    client_spin_axis: Vec3 = Field(description="client body axes")
    client_velocity_m_s: Vec3 = [0.0, 0.0, 0.0]

    @field_validator("client_spin_axis")
    @classmethod
    def _nonzero(cls, v):
        if np.linalg.norm(v) == 0:
            raise ValueError("the spin axis must not be the zero vector")
        return v


class ApproachSpec(_Strict):
    duration_s: Positive
    grasp_joint_angles_deg: list[float]
    # post-grasp T2 goal, the "safe configuration" of Table I (default: keep the grasp posture)
    safe_joint_angles_deg: list[float] | None = None


class CaptureSpec(_Strict):
    position_tolerance_m: Positive = 0.01
    orientation_tolerance_deg: Positive = 2.0
    velocity_tolerance_m_s: Positive = 0.01
    angular_velocity_tolerance_deg_s: Positive = 1.0
    window_s: Positive = Field(10.0, description="time after the approach ends to wait for capture")


class DDDamping(_Strict):
    damping_ratio: Positive = 0.7
    scale: list[float] | None = None


class PhaseGains(_Strict):
    K_Pe: Vec6
    K_De: Vec6
    K_Pn: list[float]
    K_Dn: list[float] | DDDamping
    base_damping: Vec6 = [0.0] * 6
    # T1's integral gain (control/law.py TaskIntegral; not in the paper): N/(m s), N m/s; zeros: none
    K_Ie: Vec6 = [0.0] * 6


class GainsSpec(_Strict):
    approach: PhaseGains
    post_grasp: PhaseGains


class QPSpec(_Strict):
    force: bool = True
    force_model: Literal["full", "first-order", "robust", "robust-set"] = "full"
    F_c_max: Vec6Positive
    torque: bool = True
    tau_b_max_Nm: Vec3NonNegative
    approach_Q_tau_b: NonNegative = 1.0
    approach_Q_tau_r: NonNegative = 0.0
    post_grasp_Q_tau_b: NonNegative = 0.0
    post_grasp_Q_tau_r: NonNegative = 1.0
    wheel_speed_constraint: bool = False  # add the wheel-speed rows to the torque QP
    wheel_speed_horizon_s: Positive = 0.2


class SimulationSpec(_Strict):
    duration_s: Annotated[float, Field(gt=0, le=1e6)]
    control_period_s: Annotated[float, Field(ge=1e-5, le=0.1)] = 0.001
    physics_substeps: Annotated[int, Field(ge=1, le=100)] = 1
    integrator: Literal["RK4", "implicitfast", "Euler"] = "RK4"
    # the grasp interface: a stiff, overdamped weld (plastic contact); see docs/assumptions.md
    weld_time_constant_s: Positive = 0.003
    weld_damping_ratio: Positive = 5.0
    log_every: Annotated[int, Field(ge=1, le=1_000_000)] = 10
    # the simulation engine: MuJoCo (orbitgrasp.plants.mujoco) or Basilisk's embedded MuJoCo
    # (orbitgrasp.plants.basilisk, the optional extra "basilisk"; needed for [orbit])
    engine: Literal["mujoco", "basilisk"] = "mujoco"
    # Basilisk's integrator (one step per control period; the MuJoCo `integrator` above does not
    # apply there): RK2 has 2 forward evaluations per step, RK4 4 (README: Basilisk and orbit)
    basilisk_integrator: Literal["RK4", "RK2"] = "RK4"


class SensorSpec(_Strict):
    """Measurement errors: white Gaussian noise (1 sigma) and a delay of whole control steps."""

    delay_steps: Annotated[int, Field(ge=0, le=100)] = 0
    base_position_noise_m: NonNegative = 0.0
    base_attitude_noise_deg: NonNegative = 0.0
    base_velocity_noise_m_s: NonNegative = 0.0
    base_rate_noise_deg_s: NonNegative = 0.0
    joint_position_noise_deg: NonNegative = 0.0
    joint_velocity_noise_deg_s: NonNegative = 0.0
    wheel_velocity_noise_rad_s: NonNegative = 0.0
    client_position_noise_m: NonNegative = 0.0
    client_attitude_noise_deg: NonNegative = 0.0
    client_velocity_noise_m_s: NonNegative = 0.0
    client_rate_noise_deg_s: NonNegative = 0.0
    force_noise_N: NonNegative = 0.0
    torque_noise_Nm: NonNegative = 0.0
    client_rate_scale: Positive = 1.0  # a biased client rate estimate (1 = unbiased)
    seed: int = 0
    # flight-like sensors and estimators (sensing/feed.py); the white-noise fields above still
    # apply to what they do not replace (base position and velocity; joints, wheels and F/T add)
    flight: FlightSensingSpec | None = None

    @model_validator(mode="after")
    def _flight_replaces(self):
        if self.flight is not None:
            replaced = [k for k in ("base_attitude_noise_deg", "base_rate_noise_deg_s", "client_position_noise_m",
                                    "client_attitude_noise_deg", "client_velocity_noise_m_s", "client_rate_noise_deg_s")
                        if getattr(self, k) != 0.0]
            if self.delay_steps:
                replaced.append("delay_steps")
            if replaced:
                raise ValueError(f"with [sensors.flight] the estimators give the base attitude and rate and the client "
                                 f"state (each sensor has its own latency): remove {', '.join(replaced)}")
        return self


class FaultSpec(_Strict):
    """Injected faults."""

    thruster_torque_axis_failed: Literal[-1, 0, 1, 2] = -1  # base axis whose thruster torque is lost
    thruster_failure: Literal["post-grasp", "start"] = "post-grasp"
    controller_knows_failure: bool = True  # the torque QP gets tau_b,max = 0 on that axis


class ScenarioSpec(_Strict):
    name: str
    extends: str | None = None
    description: str = ""
    servicer: ServicerSpec
    client: ClientSpec
    initial: InitialSpec
    approach: ApproachSpec
    capture: CaptureSpec = CaptureSpec()
    gains: GainsSpec
    qp: QPSpec
    simulation: SimulationSpec
    sensors: SensorSpec = SensorSpec()
    actuators: ActuatorSpec = ActuatorSpec()  # actuators that are not ideal (actuation/nonideal.py)
    faults: FaultSpec = FaultSpec()
    plant: PlantSpec = PlantSpec()
    contact: ContactSpec = ContactSpec()
    # the servicer's orbit (orbitgrasp.orbit.config.OrbitSpec): point-mass gravity and
    # gravity-gradient torques on every body, on the Basilisk engine only
    orbit: OrbitSpec | None = None

    @model_validator(mode="after")
    def _orbit_needs_basilisk(self):
        if self.orbit is not None and self.simulation.engine != "basilisk":
            raise ValueError('[orbit] is simulated on the Basilisk engine only: set [simulation] engine = "basilisk" '
                             '(or run with --engine basilisk)')
        return self


# --------------------------------------------------------------------------------------------
# Resolved, SI-unit scenario


@dataclass(frozen=True)
class Gains:
    """Gains of one phase in SI units (diagonal matrices kept as vectors)."""

    K_Pe: np.ndarray
    K_De: np.ndarray
    K_Pn: np.ndarray
    K_Dn: np.ndarray | None  # explicit diagonal, or None for double diagonalization
    dd_ratio: float
    dd_scale: np.ndarray  # per-joint scale of the DD damping (ones if not scaled)
    base_damping: np.ndarray
    K_Ie: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(6))  # T1's integral gain

    def scaled(self, factor: float) -> "Gains":
        """Every stiffness and damping times ``factor`` (the paper's gain sensitivity, Fig. 7).

        Double-diagonalization damping grows with ``sqrt(K)``; its scale is multiplied by
        ``sqrt(factor)`` so that the damping, too, is ``factor`` times the nominal one.
        """
        return Gains(
            self.K_Pe * factor,
            self.K_De * factor,
            self.K_Pn * factor,
            None if self.K_Dn is None else self.K_Dn * factor,
            self.dd_ratio,
            self.dd_scale * math.sqrt(factor),
            self.base_damping * factor,
            self.K_Ie * factor,
        )


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, SI units. Build the controller and plant from it."""

    name: str
    source: str
    spec: ScenarioSpec
    servicer: ServicerDescription
    client: ClientDescription  # the controller's client ([client])
    plant_client: ClientDescription  # the plant's client ([client] with [plant.client] over it)
    thruster_force_limit: np.ndarray
    thruster_torque_limit: np.ndarray
    q0_arm: np.ndarray
    base_rotation0: np.ndarray
    base_position0: np.ndarray
    client_rotation0: np.ndarray
    client_position0: np.ndarray
    client_twist0: np.ndarray  # local [v; w] of the client CoM frame
    approach_time: float
    q_grasp: np.ndarray
    q_safe: np.ndarray | None
    gains_approach: Gains
    gains_post: Gains
    spec_dir: Path
    thruster_layout: "ThrusterLayout | None" = None  # model = "pulsed": the on/off thrusters
    thruster_torque_box: np.ndarray | None = None  # their attainable torque box (eq. 25), N m

    @property
    def ee_pose0(self) -> pin.SE3:
        s = self.spec.initial
        return pin.SE3(rotation_from_euler_xyz_deg(s.ee_euler_xyz_deg), np.array(s.ee_position_m))


def _fail(source: str, field: str, expected: str):
    raise ScenarioError(source, field, expected)


def _format_loc(loc) -> str:
    return ".".join(str(x) for x in loc)


def _resolve_file(name: str, spec_dir: Path) -> Path:
    p = Path(name)
    if p.is_absolute() and p.is_file():
        return p
    cand = spec_dir / p
    if cand.is_file():
        return cand
    pkg = resources.files("orbitgrasp") / "data" / p
    if pkg.is_file():
        return Path(str(pkg))
    return cand


def bundled_scenario(name: str) -> Path | None:
    """Path of a scenario shipped with the package (``sim``, ``hil``, ...), or None."""
    p = resources.files("orbitgrasp") / "data" / "scenarios" / f"{name}.toml"
    return Path(str(p)) if p.is_file() else None


def _gains(g: PhaseGains, n: int, source: str, where: str) -> Gains:
    for key in ("K_Pe", "K_De"):
        vals = np.array(getattr(g, key), dtype=float)
        if np.any(vals < 0):
            _fail(source, f"{where}.{key}", "non-negative diagonal entries (a positive semi-definite gain)")
    if len(g.K_Pn) != n:
        _fail(source, f"{where}.K_Pn", f"{n} entries, one per arm joint (got {len(g.K_Pn)})")
    if np.any(np.array(g.K_Pn) < 0):
        _fail(source, f"{where}.K_Pn", "non-negative entries")
    if np.any(np.array(g.base_damping) < 0):
        _fail(source, f"{where}.base_damping", "non-negative entries")
    if np.any(np.array(g.K_Ie) < 0):
        _fail(source, f"{where}.K_Ie", "non-negative entries")
    if isinstance(g.K_Dn, DDDamping):
        scale = np.ones(n) if g.K_Dn.scale is None else np.array(g.K_Dn.scale, dtype=float)
        if scale.shape != (n,) or np.any(scale <= 0):
            _fail(source, f"{where}.K_Dn.scale", f"{n} positive entries")
        K_Dn, ratio = None, g.K_Dn.damping_ratio
    else:
        K_Dn = np.array(g.K_Dn, dtype=float)
        if K_Dn.shape != (n,) or np.any(K_Dn < 0):
            _fail(source, f"{where}.K_Dn", f"{n} non-negative entries or a table {{damping_ratio, scale}}")
        ratio, scale = 0.7, np.ones(n)
    return Gains(
        np.array(g.K_Pe, dtype=float),
        np.array(g.K_De, dtype=float),
        np.array(g.K_Pn, dtype=float),
        K_Dn,
        float(ratio),
        scale,
        np.array(g.base_damping, dtype=float),
        np.array(g.K_Ie, dtype=float),
    )


def _client(c: ClientSpec) -> ClientDescription:
    return ClientDescription(
        body=RigidBody(c.mass_kg, np.zeros(3), np.diag(c.principal_moi_kg_m2)),
        grasp_rotation=rotation_from_euler_xyz_deg(c.grasp_euler_xyz_deg),
        grasp_translation=np.array(c.grasp_position_m),
        half_extents=np.array(c.half_extents_m),
    )


def _wheels(w: WheelsSpec) -> tuple[WheelDescription, ...]:
    common = dict(
        mass=w.mass_kg,
        axial_inertia=w.axial_inertia_kg_m2,
        transverse_inertia=w.transverse_inertia_kg_m2,
        torque_limit=w.torque_limit_Nm,
        speed_limit=w.speed_limit_rad_s,
    )
    if w.layout == "pyramid":
        return pyramid_wheels(w.count, math.radians(w.elevation_deg), w.radius_m, w.height_m, **common)
    if w.layout == "orthogonal":
        return orthogonal_wheels(w.offset_m, **common)
    return tuple(
        WheelDescription(f"wheel{i + 1}", np.array(s.position_m), np.array(s.axis) / np.linalg.norm(s.axis), **common)
        for i, s in enumerate(w.wheel)
    )


def resolve(spec: ScenarioSpec, source: str = "<string>", spec_dir: Path | None = None) -> Scenario:
    """Turn a validated :class:`ScenarioSpec` into a :class:`Scenario` (SI units, descriptions)."""
    spec_dir = Path(spec_dir or ".")
    s = spec
    # Bodies
    try:
        check_inertia("servicer.base", s.servicer.base.mass_kg, np.diag(s.servicer.base.principal_moi_kg_m2))
    except DescriptionError as e:
        _fail(source, "servicer.base.principal_moi_kg_m2", str(e).split(": ", 1)[-1])
    try:
        check_inertia("client", s.client.mass_kg, np.diag(s.client.principal_moi_kg_m2))
    except DescriptionError as e:
        _fail(source, "client.principal_moi_kg_m2", str(e).split(": ", 1)[-1])
    try:
        WheelDescription("w", np.zeros(3), np.array([0, 0, 1.0]), s.servicer.wheels.mass_kg,
                         s.servicer.wheels.axial_inertia_kg_m2, s.servicer.wheels.transverse_inertia_kg_m2).rotor().check("wheel")
    except DescriptionError as e:
        _fail(source, "servicer.wheels", str(e).split(": ", 1)[-1])
    if np.any(np.array(s.servicer.base.half_extents_m) <= 0):
        _fail(source, "servicer.base.half_extents_m", "positive numbers")
    if np.any(np.array(s.client.half_extents_m) <= 0):
        _fail(source, "client.half_extents_m", "positive numbers")
    arm_path = _resolve_file(s.servicer.arm.file, spec_dir)
    try:
        arm: ArmDescription = load_arm(arm_path, s.servicer.arm.ee_frame)
    except DescriptionError as e:
        _fail(source, "servicer.arm.file", str(e))
    n = arm.n
    base = BaseDescription(
        RigidBody(s.servicer.base.mass_kg, np.zeros(3), np.diag(s.servicer.base.principal_moi_kg_m2)),
        np.array(s.servicer.base.half_extents_m),
    )
    wheels = _wheels(s.servicer.wheels)
    servicer = ServicerDescription(
        base=base,
        arm=arm,
        mount_rotation=rotation_from_euler_xyz_deg(s.servicer.arm.mount.euler_xyz_deg),
        mount_translation=np.array(s.servicer.arm.mount.position_m),
        wheels=wheels,
        name=s.name,
    )
    client = _client(s.client)
    pc = {k: v for k, v in s.plant.client.model_dump().items() if v is not None}
    com = np.array(pc.pop("com_offset_m", [0.0, 0.0, 0.0]))
    plant_client = _client(s.client.model_copy(update=pc))
    if np.any(com != 0.0):
        plant_client = dataclasses.replace(plant_client, body=RigidBody(plant_client.body.mass, com, plant_client.body.inertia))
    if pc or np.any(com != 0.0):
        try:
            check_inertia("plant.client", plant_client.body.mass, plant_client.body.inertia)
        except DescriptionError as e:
            _fail(source, "plant.client.principal_moi_kg_m2", str(e).split(": ", 1)[-1])
        if np.any(plant_client.half_extents <= 0):
            _fail(source, "plant.client.half_extents_m", "positive numbers")

    # Initial state
    init = s.initial
    if len(init.joint_angles_deg) != n:
        _fail(source, "initial.joint_angles_deg", f"{n} angles, one per arm joint (got {len(init.joint_angles_deg)})")
    q0 = np.radians(init.joint_angles_deg)
    for i, (lo, hi) in enumerate(zip(arm.lower, arm.upper)):
        if not lo <= q0[i] <= hi:
            _fail(source, f"initial.joint_angles_deg[{i}]",
                  f"an angle within the joint limits [{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg of {arm.joints[i].name}")
    if len(s.approach.grasp_joint_angles_deg) != n:
        _fail(source, "approach.grasp_joint_angles_deg", f"{n} angles (got {len(s.approach.grasp_joint_angles_deg)})")
    q_grasp = np.radians(s.approach.grasp_joint_angles_deg)
    q_safe = None
    if s.approach.safe_joint_angles_deg is not None:
        if len(s.approach.safe_joint_angles_deg) != n:
            _fail(source, "approach.safe_joint_angles_deg", f"{n} angles (got {len(s.approach.safe_joint_angles_deg)})")
        q_safe = np.radians(s.approach.safe_joint_angles_deg)
        for i, (lo, hi) in enumerate(zip(arm.lower, arm.upper)):
            if not lo <= q_safe[i] <= hi:
                _fail(source, f"approach.safe_joint_angles_deg[{i}]", "an angle within the joint limits")
    for i, (lo, hi) in enumerate(zip(arm.lower, arm.upper)):
        if not lo <= q_grasp[i] <= hi:
            _fail(source, f"approach.grasp_joint_angles_deg[{i}]", "an angle within the joint limits")

    # The base pose is not in the paper: place the base so that the initial joint angles put the
    # end effector exactly on the paper's initial end-effector pose, given the assumed mount.
    sm = build_servicer_model(servicer)
    data = sm.model.createData()
    qn = sm.configuration(np.zeros(3), np.array([0, 0, 0, 1.0]), q0)
    pin.framesForwardKinematics(sm.model, data, qn)
    base_T_ee = data.oMf[sm.ee_frame]
    world_T_ee = pin.SE3(rotation_from_euler_xyz_deg(init.ee_euler_xyz_deg), np.array(init.ee_position_m))
    world_T_base = world_T_ee * base_T_ee.inverse()

    R_g0 = rotation_from_euler_xyz_deg(init.client_grasp_euler_xyz_deg)
    world_T_grasp = pin.SE3(R_g0, np.array(init.client_grasp_position_m))
    client_T_grasp = pin.SE3(client.grasp_rotation, client.grasp_translation)
    world_T_client = world_T_grasp * client_T_grasp.inverse()
    axis = np.array(init.client_spin_axis, dtype=float)
    axis /= np.linalg.norm(axis)
    w_local = math.radians(init.client_spin_rate_deg_s) * axis
    v_local = world_T_client.rotation.T @ np.array(init.client_velocity_m_s)

    reach = np.linalg.norm(world_T_grasp.translation - world_T_base.translation)
    arm_len = sum(np.linalg.norm(j.translation) for j in arm.joints) + np.linalg.norm(arm.ee_translation)
    if reach > 4.0 * arm_len + np.linalg.norm(s.servicer.base.half_extents_m):
        _fail(source, "initial.client_grasp_position_m",
              f"a grasp point the servicer can reach (it is {reach:.2f} m from the base, the arm is {arm_len:.2f} m long)")

    layout, torque_box = _thruster_layout(s.servicer, source, spec_dir)
    if layout is not None and s.faults.thruster_torque_axis_failed >= 0:
        _fail(source, "faults.thruster_torque_axis_failed",
              "no failed torque axis with model = 'pulsed' (leave the thruster out of a custom layout instead)")
    if layout is not None and s.actuators.thruster_error is not None:
        _fail(source, "actuators.thruster_error",
              "no thruster_error with model = 'pulsed': it models the continuous base wrench; an on/off "
              "thruster's force error belongs to its layout entry")
    g = s.gains
    scenario = Scenario(
        name=s.name,
        source=source,
        spec=s,
        servicer=servicer,
        client=client,
        plant_client=plant_client,
        thruster_force_limit=np.array(s.servicer.thrusters.force_limit_N),
        thruster_torque_limit=np.array(s.servicer.thrusters.torque_limit_Nm),
        q0_arm=q0,
        base_rotation0=np.array(world_T_base.rotation),
        base_position0=np.array(world_T_base.translation),
        client_rotation0=np.array(world_T_client.rotation),
        client_position0=np.array(world_T_client.translation),
        client_twist0=np.concatenate([v_local, w_local]),
        approach_time=s.approach.duration_s,
        q_grasp=q_grasp,
        q_safe=q_safe,
        gains_approach=_gains(g.approach, n, source, "gains.approach"),
        gains_post=_gains(g.post_grasp, n, source, "gains.post_grasp"),
        spec_dir=spec_dir,
        thruster_layout=layout,
        thruster_torque_box=torque_box,
    )
    from .postures import check_postures  # (imports the plant: MuJoCo)

    check_postures(scenario)
    return scenario


#: the share of the layout's force authority (per axis, the smaller sign) that the eq. (25)
#: torque box of a pulsed layout leaves for the base force (docs/assumptions.md, Sec. 15)
PULSED_FORCE_SHARE = 0.5


def _thruster_layout(servicer: ServicerSpec, source: str, spec_dir: Path):
    """``model = "pulsed"``: the validated layout (:mod:`orbitgrasp.actuation`) and the
    thruster-torque box the torque QP may use (eq. 25), else ``(None, None)``.

    The box is the largest box (of the shape of the layout's per-axis torque authority) of
    torques the layout can produce *together with* any base force up to
    :data:`PULSED_FORCE_SHARE` of its force authority on each axis
    (:func:`~orbitgrasp.actuation.layout_torque_box`); the controller's ``tau_b,max`` is the
    smaller of it and ``[qp] tau_b_max_Nm``, so eq. (25) never asks the thrusters for a torque
    they cannot give while they also push the base (a force beyond that share is saturated by
    the allocation, torque first).
    """
    t = servicer.thrusters
    if t.model == "ideal":
        return None, None
    from .actuation import layout_torque_box, load_layout, parse_layout  # (SciPy's LPs, once)
    from .actuation.thrusters import bundled_layout_path

    where = "servicer.thrusters.layout"
    he = servicer.base.half_extents_m
    if isinstance(t.layout, dict):
        layout = parse_layout(t.layout, he, source, where)
    else:
        p = Path(t.layout)
        if not p.is_absolute():
            p = spec_dir / p
        if not p.is_file() and bundled_layout_path(t.layout) is None:
            _fail(source, where, f"a bundled layout name ('sim', 'hil') or a layout file (no {t.layout!r})")
        layout = load_layout(p if p.is_file() else t.layout, he)
    auth = layout.authority()
    force_box = PULSED_FORCE_SHARE * np.array([min(auth[f"+f{a}"], auth[f"-f{a}"]) for a in "xyz"])
    return layout, layout_torque_box(layout, force_box)


def parse_scenario(data: dict, source: str = "<string>", spec_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as a dict (e.g. parsed TOML)."""
    try:
        spec = ScenarioSpec.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            msg = err.get("msg", "invalid value")
            if err.get("type") == "extra_forbidden":
                msg = "unknown key (a typo?)"
            elif err.get("type") == "missing":
                msg = "required field is missing"
            problems.append((_format_loc(err.get("loc", ())), msg))
        # value errors first: they are what the user wrote wrong; missing fields follow
        problems.sort(key=lambda p: p[1] == "required field is missing")
        field, msg = problems[0]
        if len(problems) > 1:
            rest = "; ".join(f"{f}: {m}" for f, m in problems[1:4])
            more = f" (and {len(problems) - 4} more)" if len(problems) > 4 else ""
            msg = f"{msg}; also {rest}{more}"
        raise ScenarioError(source, field, msg) from None
    return resolve(spec, source, spec_dir)


def load_scenario(path_or_name: str | Path, overrides: dict | None = None) -> Scenario:
    """Load a scenario file, or a bundled scenario by name (``"sim"``, ``"hil"``).

    ``overrides`` is merged into the parsed TOML (nested dicts), e.g.
    ``{"qp": {"force": False}}``.
    """
    p = Path(path_or_name)
    if not p.is_file():
        b = bundled_scenario(str(path_or_name))
        if b is None:
            raise ScenarioError(str(path_or_name), "", "no such scenario file, and no bundled scenario of that name (try 'sim' or 'hil')")
        p = b
    data = _read_toml(p)
    data = _extend(data, p, depth=0)
    if overrides:
        data = merge(data, overrides)
    return parse_scenario(data, str(p), p.parent)


def _read_toml(p: Path) -> dict:
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(p), "", f"not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(p), "", f"cannot read the file: {exc}") from None


def _extend(data: dict, p: Path, depth: int) -> dict:
    """``extends = "sim"`` (a bundled name or a path relative to the file): the file's tables are
    merged over the base scenario's, so a variant states only what differs."""
    base_name = data.get("extends")
    if base_name is None:
        return data
    if not isinstance(base_name, str):
        raise ScenarioError(str(p), "extends", "the name of a bundled scenario or a path to a scenario file")
    if depth >= 8:  # this file is the depth-th base, so its base would be the 9th
        raise ScenarioError(str(p), "extends", "a chain of at most 8 base scenarios (is there a cycle?)")
    cand = p.parent / base_name
    base_path = cand if cand.is_file() else bundled_scenario(base_name)
    if base_path is None or not Path(base_path).is_file():
        raise ScenarioError(str(p), "extends", f"a bundled scenario or an existing file (got {base_name!r})")
    base = _extend(_read_toml(Path(base_path)), Path(base_path), depth + 1)
    base.pop("extends", None)
    # relative files of the base (the arm) stay relative to the base's folder
    arm = base.get("servicer", {}).get("arm", {})
    if isinstance(arm.get("file"), str) and not Path(arm["file"]).is_absolute():
        f = _resolve_file(arm["file"], Path(base_path).parent)
        if f.is_file():
            arm["file"] = str(f)
    out = merge(base, {k: v for k, v in data.items()})
    out["extends"] = base_name
    return out


def merge(base: dict, over: dict) -> dict:
    """Recursive dict merge (``over`` wins)."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out
