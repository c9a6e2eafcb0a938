"""The plant: the servicer and the client in MuJoCo (zero gravity), driven through the public
controller API (:class:`~orbitgrasp.control.unified.Measurement` in,
:class:`~orbitgrasp.control.unified.Command` out).

* The base is a free body actuated by a thruster wrench (force and torque in base axes, clipped
  per axis to the thruster limits), applied through ``qfrc_applied`` on its free joint.
* Arm joints and wheels take motor torques (clipped to their limits) on their hinge dofs; the
  wheels' reaction on the base comes from MuJoCo's dynamics.
* The grasp is a plastic contact: :meth:`MujocoPlant.close_grasp` switches on a weld between the
  last arm link and the client at their current relative pose.
* Ground truth: :meth:`MujocoPlant.interface_wrench` is the weld's constraint wrench, as the
  client exerts it on the end effector (end-effector axes, about its origin).
* Contact and clearance (:mod:`orbitgrasp.model.mjcf` has the collision geometry): MuJoCo's
  contact model acts in every step; after every step :meth:`MujocoPlant.step` measures the
  clearance of every colliding pair (``mj_geomDistance``: the signed distance, negative when the
  geoms overlap; :attr:`MujocoPlant.clearance_pairs`), keeps its minimum, notes the first
  unplanned contact (:class:`ContactEvent`) and every joint at its position limit
  (:attr:`MujocoPlant.limit_hits`). MuJoCo's contact detection is switched off while every pair
  is farther apart than :data:`CONTACT_SWITCH_DISTANCE` (no contact can act then: the motion is
  the same), which saves most of its cost.
* The grasp pair (the tool's geoms, i.e. the last link's capsule and the fingers, against the
  handle) is exempt from contact and clearance only *near the capture*: while the end effector is
  within ``grasp_envelope`` (m) of the handle's grasp frame, ``|p_ee - p_grasp| < grasp_envelope``
  (the capture check's position error), and after the latch closes
  (:meth:`MujocoPlant.update_grasp_exemption`, after every step). Outside the envelope a tool-handle
  contact is an unplanned contact like any other. The tool's crude capsule overlaps the handle
  bar by 8.7 cm (SIM) and 6.8 cm (HIL) at the grasp pose, so the exemption must start before the
  handle enters the tool's geometry (docs/assumptions.md, "contact").
* Impulses: :attr:`MujocoPlant.impulse` accumulates, step by step, what the actuators applied
  (the thruster force and torque in world axes, the moment of the thruster force about the
  system CoM, the joint and wheel motor impulses), so that a log can close the momentum balance
  between its rows: ``P(t2) - P(t1) = int f dt`` and ``L_c(t2) - L_c(t1) = int (tau + (p_b - c) x f) dt``
  (everything else is internal: arm and wheel torques, the grasp weld, contacts).

Conventions (see ``docs/conventions.md``): MuJoCo's free joint has ``qpos = [p, quat (w x y z)]``
and ``qvel = [linear velocity of the body origin in world axes, angular velocity in body axes]``;
Pinocchio's ``v = [linear, angular]`` are both in body axes, so ``v_lin = R^T qvel[0:3]`` and
``qfrc_applied[0:3] = R f_local``, ``qfrc_applied[3:6] = tau_local``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..ports import Command, Measurement
from ..errors import DescriptionError, PlantDivergedError
from ..model.description import ClientDescription, ServicerDescription
from ..model.mjcf import TOOL, build_mjcf
from ..spatial import cross3, quat_wxyz_to_xyzw, quat_xyzw_from_rotation, quat_xyzw_to_wxyz, rotation_angle, rotation_from_quat_xyzw

#: relative cut of a command component that counts as saturation (:meth:`MujocoPlant.apply`; the
#: compiled loop's ``kSaturationRtol`` in csrc/loop.hpp is the same)
SATURATION_RTOL = 1e-9

_STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL
_DSBL_CONTACT = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


@dataclass
class CaptureTolerance:
    position: float = 0.01  # m   (the defaults of the scenario's [capture] table)
    orientation: float = np.radians(2.0)  # rad
    velocity: float = 0.01  # m/s
    angular_velocity: float = np.radians(1.0)  # rad/s


@dataclass
class CaptureCheck:
    """Relative state of end effector and grasp frame (ground truth)."""

    position_error: float
    orientation_error: float
    relative_speed: float
    relative_angular_speed: float

    def within(self, tol: CaptureTolerance) -> bool:
        return (
            self.position_error <= tol.position
            and self.orientation_error <= tol.orientation
            and self.relative_speed <= tol.velocity
            and self.relative_angular_speed <= tol.angular_velocity
        )


@dataclass
class ContactEvent:
    """An unplanned contact: the two geoms (and their bodies), when, how deep, and the normal
    impulse of the contact forces over the step that found it (N s)."""

    t: float
    geom1: str
    geom2: str
    body1: str
    body2: str
    penetration: float  # m (> 0)
    impulse: float  # N s

    def as_dict(self) -> dict:
        return {"t_s": self.t, "geoms": [self.geom1, self.geom2], "bodies": [self.body1, self.body2],
                "penetration_m": self.penetration, "contact_impulse_Ns": self.impulse}

    def describe(self) -> str:
        return (f"collision of {self.body1} ({self.geom1}) and {self.body2} ({self.geom2}) at t = {self.t:.3f} s, "
                f"penetration {self.penetration * 1e3:.2f} mm, contact impulse {self.impulse:.3g} N s")


IMPULSE_COLUMNS = ("impulse_base_force", "impulse_base_torque", "impulse_angular_com", "impulse_joint", "impulse_wheel")


def collision_pairs(model) -> list[tuple[int, int]]:
    """The geom pairs MuJoCo's contact model checks in this scene: contype/conaffinity match,
    different bodies, not parent and child (MuJoCo's ``filterparent``)."""
    ids = [i for i in range(model.ngeom) if model.geom_contype[i] or model.geom_conaffinity[i]]
    out = []
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            if not (model.geom_contype[a] & model.geom_conaffinity[b] or model.geom_contype[b] & model.geom_conaffinity[a]):
                continue
            ba, bb = model.geom_bodyid[a], model.geom_bodyid[b]
            if ba == bb or model.body_parentid[ba] == bb or model.body_parentid[bb] == ba:
                continue
            out.append((int(a), int(b)))
    return out


CLEARANCE_RANGE = 10.0  # m: mj_geomDistance's distmax (a clearance beyond it reads as this)
# m: MuJoCo's contact detection runs while some pair is closer than this, and is switched off
# (mjDSBL_CONTACT) while every pair is farther: no contact can act then (they act below 0 m), so
# the motion is the same to the bit. A pair closes at most 0.05 m in the 10 ms between two
# checks of the compiled loop only at 5 m/s; the missions' relative speeds are below 0.2 m/s.
CONTACT_SWITCH_DISTANCE = 0.05


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """``idx`` as a slice if it is a run of consecutive indices (indexing is then a view, not a
    gather), else ``idx`` itself."""
    if len(idx) > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


class MujocoPlant:
    """MuJoCo simulation of servicer and client (see the module docstring)."""

    def __init__(
        self,
        servicer: ServicerDescription,
        client: ClientDescription,
        control_period: float = 1e-3,
        substeps: int = 1,
        integrator: str = "RK4",
        thruster_force_limit=(np.inf,) * 3,
        thruster_torque_limit=(np.inf,) * 3,
        weld_time_constant: float = 0.003,
        weld_damping_ratio: float = 5.0,
        grasp_envelope: float = 0.15,
        thrusters=None,
        thruster_actuators: str = "resultant",
    ):
        self.servicer_desc, self.client_desc = servicer, client
        self.thrusters = thrusters  # an actuation.ThrusterLayout: on/off thrusters fly the base (set_thrust)
        self.n, self.r = servicer.n, servicer.r
        self.control_period = control_period
        self.substeps = int(substeps)
        self._rk4 = integrator == "RK4"
        self.thruster_actuators = thruster_actuators  # the MuJoCo form of the thrusters (model.mjcf.build_mjcf)
        self.xml = build_mjcf(servicer, client, control_period / substeps, integrator, weld_time_constant, weld_damping_ratio,
                              thrusters, thruster_actuators)
        try:
            self.model = mujoco.MjModel.from_xml_string(self.xml)
        except ValueError as exc:  # MuJoCo's compiler refused the scene the descriptions make
            why = " ".join(str(exc).split())
            raise DescriptionError(f"MuJoCo cannot build the scene: {why}") from None
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.base_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
        self.client_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "client")
        self.last_link_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{self.n}")
        self.ee_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee")
        self.grasp_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "grasp")
        self.weld_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "grasp")
        arm = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name) for j in servicer.arm.joints]
        wheels = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, w.name) for w in servicer.wheels]
        self.arm_qpos = np.array([m.jnt_qposadr[j] for j in arm], dtype=int)
        self.arm_dof = np.array([m.jnt_dofadr[j] for j in arm], dtype=int)
        self.wheel_qpos = np.array([m.jnt_qposadr[j] for j in wheels], dtype=int)
        self.wheel_dof = np.array([m.jnt_dofadr[j] for j in wheels], dtype=int)
        cj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "client")
        self.client_qpos = int(m.jnt_qposadr[cj])
        self.client_dof = int(m.jnt_dofadr[cj])
        assert m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "base")] == 0
        self.force_limit = np.asarray(thruster_force_limit, dtype=float)
        self.torque_limit = np.asarray(thruster_torque_limit, dtype=float)
        if thrusters is not None:  # the commanded base wrench is not applied: the thrusters' is
            self.force_limit, self.torque_limit = np.zeros(3), np.zeros(3)
            self.thrust = np.zeros(thrusters.count)  # N, the open valves' thrusts (into MjData.ctrl: set_thrust)
            self.thrust_wrench = np.zeros(6)  # their [f; tau], B axes, about B's origin
            self.thrust_saturated = False
        self.joint_torque_limit = servicer.arm.effort_limit
        self.wheel_torque_limit = np.array([w.torque_limit for w in servicer.wheels])
        self.wheel_speed_limit = np.array([w.speed_limit for w in servicer.wheels])
        self._motor_limit = np.concatenate([self.joint_torque_limit, self.wheel_torque_limit])  # (pulsed_saturated)
        self.applied = Command(np.zeros(3), np.zeros(3), np.zeros(self.n), np.zeros(self.r))
        self.command_path = None  # actuators that are not ideal (set_actuators)
        self.grasped = False
        self.saturated = False
        # For the per-step methods: index sets (slices where they are contiguous), ...
        self._arm_q, self._arm_v = _as_slice(self.arm_qpos), _as_slice(self.arm_dof)
        self._wheel_q, self._wheel_v = _as_slice(self.wheel_qpos), _as_slice(self.wheel_dof)
        self.tau_dof = np.concatenate([np.arange(3, 6), self.arm_dof, self.wheel_dof])  # of [tau_b; tau_n; tau_r]
        self._tau_dof = _as_slice(self.tau_dof)
        self._motor_dof = _as_slice(self.tau_dof[3:])  # arm and wheel motors
        xyzw = np.array([1, 2, 3, 0])  # x y z w in MuJoCo's quaternion (w x y z)
        self._base_quat_xyzw, self._client_quat_xyzw = 3 + xyzw, self.client_qpos + 3 + xyzw  # in qpos
        # ... views into MjData's arrays (allocated once with the MjData: a view always shows the
        # current state; on them ``R.dot(v)`` is ``R @ v`` at half the cost) ...
        d = self.data
        self._qpos, self._qvel = d.qpos, d.qvel
        self._qfrc_applied, self._qfrc_constraint = d.qfrc_applied, d.qfrc_constraint
        self._R_base = d.xmat[self.base_id].reshape(3, 3)
        self._R_client, self._p_client = d.xmat[self.client_id].reshape(3, 3), d.xpos[self.client_id]
        self._R_ee, self._p_ee = d.site_xmat[self.ee_site].reshape(3, 3), d.site_xpos[self.ee_site]
        self._R_grasp, self._p_grasp = d.site_xmat[self.grasp_site].reshape(3, 3), d.site_xpos[self.grasp_site]
        # ... and the rest
        self._v_ee, self._v_grasp = np.zeros(6), np.zeros(6)  # mj_objectVelocity outputs
        self._wheel_h = [(w.axial_inertia, np.asarray(w.axis)) for w in servicer.wheels]  # kg m^2, unit axis
        self._geoms = tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("base", "client"))
        # contact, clearance, joint limits, impulses (see the module docstring)
        self.clearance_pairs = collision_pairs(m)
        self._pair_names = [(self.geom_name(a), self.geom_name(b)) for a, b in self.clearance_pairs]
        self.joint_lower = np.array([j.lower for j in servicer.arm.joints])
        self.joint_upper = np.array([j.upper for j in servicer.arm.joints])
        self.joint_names = [j.name for j in servicer.arm.joints]
        # joint-limit hits, per joint (shared with the compiled loop's monitor, which adds to them
        # through fastloop.CompiledLoop): control steps at the limit, first time (s), side (-1/+1)
        self.limit_steps = np.zeros(self.n)
        self.limit_first_t = np.full(self.n, math.nan)
        self.limit_side = np.zeros(self.n)
        self.monitor_clearance = True  # the per-step clearance and contact check (step())
        self._pair_a = np.array([a for a, _ in self.clearance_pairs], dtype=int)
        self._pair_b = np.array([b for _, b in self.clearance_pairs], dtype=int)
        self._pair_rb = m.geom_rbound[self._pair_a] + m.geom_rbound[self._pair_b]
        self._geom_xpos = self.data.geom_xpos
        # the grasp pair's exemption (see the module docstring): its pairs, the handle's affinity
        self.grasp_envelope = float(grasp_envelope)
        self.handle_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "handle")
        tool = {g for g in range(m.ngeom) if m.geom_bodyid[g] == self.last_link_id and m.geom_contype[g] & TOOL}
        self.grasp_pairs = np.array([(a == self.handle_geom and b in tool) or (b == self.handle_geom and a in tool)
                                     for a, b in self.clearance_pairs], dtype=bool)
        self._grasp_pair_set = {frozenset(self.clearance_pairs[i]) for i in np.flatnonzero(self.grasp_pairs)}
        self._handle_affinity = int(m.geom_conaffinity[self.handle_geom]) if self.handle_geom >= 0 else 0
        self.grasp_exempt = np.zeros(1)  # 1.0 while exempt (shared with the compiled loop)
        self.last_clearance = -math.inf  # the clearance after the last step (-inf: not measured)
        self.reset_monitor()

    # ----------------------------------------------------------------------------------------
    def reset(self, base_rotation, base_position, q_arm, client_rotation, client_position, client_twist_local):
        """Servicer at rest at the given pose and posture; client with the given local twist."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        self.set_configuration(base_rotation, base_position, q_arm, client_rotation, client_position)
        cd = self.client_dof
        d.qvel[cd : cd + 3] = np.asarray(client_rotation) @ np.asarray(client_twist_local[:3])
        d.qvel[cd + 3 : cd + 6] = client_twist_local[3:]
        self.model.eq_active0[self.weld_id] = 0
        d.eq_active[self.weld_id] = 0
        self.grasped = False
        if self.command_path is not None:
            self.command_path.reset()
        mujoco.mj_forward(self.model, d)
        self.reset_monitor()
        self.update_grasp_exemption()
        self.last_clearance = self.clearance()[0]
        self.switch_contacts()

    def set_actuators(self, spec) -> None:
        """Actuators that are not ideal (:class:`~orbitgrasp.actuation.nonideal.ActuatorSpec`):
        friction into the MuJoCo model, the lag, ripple and thruster error into the command path
        of :meth:`apply`."""
        from ..actuation.nonideal import CommandPath, set_friction

        set_friction(self.model, spec, self.arm_dof, self.wheel_dof, self.joint_torque_limit)
        self.command_path = CommandPath(spec, self.n, self.r, self.control_period) if spec.in_apply else None

    def set_configuration(self, base_rotation, base_position, q_arm, client_rotation, client_position) -> None:
        """Write a configuration into ``qpos`` (base pose, arm angles, client pose; world frame,
        rotation matrices), nothing else: velocities and derived quantities are left as they are."""
        d = self.data
        d.qpos[0:3] = base_position
        d.qpos[3:7] = quat_xyzw_to_wxyz(quat_xyzw_from_rotation(base_rotation))
        d.qpos[self.arm_qpos] = q_arm
        c = self.client_qpos
        d.qpos[c : c + 3] = client_position
        d.qpos[c + 3 : c + 7] = quat_xyzw_to_wxyz(quat_xyzw_from_rotation(client_rotation))

    def reset_monitor(self) -> None:
        """Forget the clearance minimum, the contacts, the limit hits and the impulses."""
        self.min_clearance = math.inf
        self.min_clearance_pair = ("", "")
        self.min_clearance_time = math.nan
        self.contact_event: ContactEvent | None = None  # the first unplanned contact
        self.contact_events = 0  # control steps with an unplanned contact
        self.limit_steps[:] = 0.0
        self.limit_first_t[:] = math.nan
        self.limit_side[:] = 0.0
        self.impulse = {k: np.zeros(3) for k in IMPULSE_COLUMNS[:3]}
        self.impulse["impulse_joint"] = np.zeros(self.n)
        self.impulse["impulse_wheel"] = np.zeros(self.r)

    @property
    def limit_hits(self) -> dict[str, dict]:
        """Joints that reached a position limit: ``{joint: {"first_t_s", "steps", "side"}}`` in
        the order of their first hit (``steps``: control steps ended at or past the limit)."""
        hit = np.flatnonzero(self.limit_steps)
        hit = sorted(hit.tolist(), key=lambda j: (self.limit_first_t[j], j))
        return {self.joint_names[j]: {"first_t_s": float(self.limit_first_t[j]), "steps": int(self.limit_steps[j]),
                                      "side": "lower" if self.limit_side[j] < 0 else "upper"} for j in hit}

    def limit_hit_count(self) -> int:
        """How many joints reached a position limit (cheap: for the mission loop's checks)."""
        return int(np.count_nonzero(self.limit_steps))

    def update_grasp_exemption(self) -> None:
        """The grasp pair exempt (MuJoCo's contact between tool and handle off, the pair out of the
        clearance) while the end effector is within ``grasp_envelope`` of the grasp frame or the
        latch is closed; an ordinary pair otherwise. The same rule as csrc/loop.hpp's monitor."""
        if self.handle_geom < 0:
            return
        dp = self._p_ee - self._p_grasp
        on = self.grasped or math.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]) < self.grasp_envelope
        if on != (self.grasp_exempt[0] != 0.0):
            self.grasp_exempt[0] = 1.0 if on else 0.0
            self.model.geom_conaffinity[self.handle_geom] = self._handle_affinity & ~TOOL if on else self._handle_affinity

    def take_impulse(self) -> dict[str, np.ndarray]:
        """The actuator impulses since the previous call (world axes; N s, N m s), then zeroed."""
        out = self.impulse
        self.impulse = {k: np.zeros_like(v) for k, v in out.items()}
        return out

    def geom_name(self, g: int) -> str:
        m = self.model
        return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"

    def body_of_geom(self, g: int) -> str:
        m = self.model
        return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or "world"

    def clearance(self) -> tuple[float, int]:
        """The smallest signed distance over :attr:`clearance_pairs` (m; negative: overlap) and
        the index of its pair. The grasp pair (tool and handle) counts only while it is not
        exempt (:meth:`update_grasp_exemption`).

        Pairs are measured in the order of a lower bound of their distance (centre distance
        minus both bounding-sphere radii) until that bound exceeds the best distance found."""
        m, d = self.model, self.data
        xp = self._geom_xpos
        dx = xp[self._pair_a] - xp[self._pair_b]
        bound = np.sqrt(np.einsum("ij,ij->i", dx, dx)) - self._pair_rb
        if self.grasp_exempt[0]:
            bound[self.grasp_pairs] = math.inf
        best, arg = math.inf, -1
        pairs = self.clearance_pairs
        for i in np.argsort(bound).tolist():
            if bound[i] >= best:
                break
            a, b = pairs[i]
            x = mujoco.mj_geomDistance(m, d, a, b, CLEARANCE_RANGE, None)
            if x < best:
                best, arg = x, i
        return best, arg

    def switch_contacts(self) -> None:
        """MuJoCo's contact detection on while some pair is within :data:`CONTACT_SWITCH_DISTANCE`
        (or the clearance is unknown), off otherwise (see there)."""
        opt = self.model.opt
        off = self.monitor_clearance and self.last_clearance > CONTACT_SWITCH_DISTANCE
        flags = opt.disableflags | _DSBL_CONTACT if off else opt.disableflags & ~_DSBL_CONTACT
        if flags != opt.disableflags:
            opt.disableflags = flags

    def clearance_report(self) -> list[tuple[float, str, str]]:
        """Every pair's signed distance (m) with the two bodies' names, smallest first (the grasp
        pair only while it is not exempt)."""
        m, d = self.model, self.data
        exempt = self.grasp_exempt[0] != 0.0
        out = [(float(mujoco.mj_geomDistance(m, d, a, b, CLEARANCE_RANGE, None)), self.body_of_geom(a), self.body_of_geom(b))
               for (a, b), grasp in zip(self.clearance_pairs, self.grasp_pairs) if not (exempt and grasp)]
        return sorted(out)

    def contacts(self) -> list[tuple[int, int, float, float]]:
        """MuJoCo's active contacts now: ``(geom1, geom2, distance (m, < 0 in penetration), normal force (N))``
        (not the grasp pair's while it is exempt)."""
        m, d = self.model, self.data
        out = []
        f = np.zeros(6)
        exempt = self.grasp_exempt[0] != 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            if c.exclude != 0 or (exempt and frozenset((int(c.geom1), int(c.geom2))) in self._grasp_pair_set):
                continue
            mujoco.mj_contactForce(m, d, i, f)
            out.append((int(c.geom1), int(c.geom2), float(c.dist), float(f[0])))
        return out

    def _monitor(self, dt: float, limits: bool = True) -> None:
        """After a step of ``dt`` seconds: joint limits, the grasp pair's exemption, the clearance
        minimum, unplanned contacts (csrc/loop.hpp's monitor does the same, in this order)."""
        t = float(self.data.time)
        q = self._qpos[self._arm_q]
        lo, hi = q <= self.joint_lower, q >= self.joint_upper
        if limits and (lo.any() or hi.any()):
            for j in np.flatnonzero(lo | hi):
                if self.limit_steps[j] == 0:
                    self.limit_first_t[j], self.limit_side[j] = t, -1.0 if lo[j] else 1.0
                self.limit_steps[j] += 1
        self.update_grasp_exemption()
        if not self.monitor_clearance:
            return
        x, i = self.clearance()
        self.last_clearance = x
        self.switch_contacts()
        if x < self.min_clearance:
            self.min_clearance, self.min_clearance_pair, self.min_clearance_time = x, self._pair_names[i], t
        if x < 0.0 or self.data.ncon:
            if not self.data.ncon:  # overlapping while the detection was off (switch_contacts): detect now
                mujoco.mj_forward(self.model, self.data)
            cs = self.contacts()
            if cs:
                self.contact_events += 1
                if self.contact_event is None:
                    g1, g2, dist, _ = min(cs, key=lambda c: c[2])
                    self.contact_event = ContactEvent(t, self.geom_name(g1), self.geom_name(g2), self.body_of_geom(g1),
                                                      self.body_of_geom(g2), -dist, sum(c[3] for c in cs) * dt)

    def _accumulate_impulse(self, dt: float, end: bool) -> None:
        """Add half of this step's actuator impulses, evaluated at the step's start (``end``
        False) or end (True): the trapezoidal rule for what turns with the base (the command is
        held in base axes, the force is fixed in world axes over the step, ``qfrc_applied``)."""
        a, R, imp = self.applied, self._R_base, self.impulse
        h = 0.5 * dt
        # the ideal wrench: the force fixed in world axes over the step (qfrc_applied); a
        # thruster's turns with the base (the trapezoidal rule, like the torque)
        f_w = self._qfrc_applied[0:3] if self.thrusters is None else R.dot(a.base_force)
        tau_w = R.dot(a.base_torque)
        r = self.data.xpos[self.base_id] - self.data.subtree_com[0]
        imp["impulse_base_torque"] += tau_w * h
        imp["impulse_angular_com"] += (tau_w + cross3(r, f_w)) * h
        if self.thrusters is not None:
            imp["impulse_base_force"] += f_w * h
        if not end:
            if self.thrusters is None:
                imp["impulse_base_force"] += f_w * dt
            imp["impulse_joint"] += a.joint_torques * dt
            imp["impulse_wheel"] += a.wheel_torques * dt

    @property
    def time(self) -> float:
        return float(self.data.time)

    # ----------------------------------------------------------------------------------------
    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        return d.xmat[self.base_id].reshape(3, 3).copy(), d.xpos[self.base_id].copy()

    def measure(self) -> Measurement:
        """The measurement a real servicer would have (ground truth, no noise; SI units, see
        :class:`~orbitgrasp.control.unified.Measurement`). Every array is new."""
        return self.measurement(float(self.data.time), self._qpos, self._qvel, self._R_base, self._R_client,
                                self.interface_wrench() if self.grasped else np.zeros(6), self.grasped)

    def measurement(self, t: float, qpos, qvel, R_base, R_client, wrench, grasped: bool) -> Measurement:
        """:meth:`measure` of a state given by its MjData arrays (``qpos``, ``qvel``, the base's and
        the client's ``xmat`` as 3x3) at time ``t``, with the grasp ``wrench`` (the compiled loop's
        log rows: fastloop.CompiledLoop._row). Every array is new."""
        c, cd = self.client_qpos, self.client_dof
        qb, qc = qpos[3:7], qpos[c + 3 : c + 7]  # w x y z, normalized below (integration drift)
        return Measurement(
            t=t,
            base_position=qpos[0:3].copy(),
            base_quaternion=qpos[self._base_quat_xyzw] / math.sqrt(qb.dot(qb)),
            base_twist=np.concatenate([R_base.T.dot(qvel[0:3]), qvel[3:6]]),
            joint_positions=qpos[self._arm_q].copy(),
            joint_velocities=qvel[self._arm_v].copy(),
            wheel_velocities=qvel[self._wheel_v].copy(),
            wheel_positions=qpos[self._wheel_q].copy(),
            client_position=qpos[c : c + 3].copy(),
            client_quaternion=qpos[self._client_quat_xyzw] / math.sqrt(qc.dot(qc)),
            client_twist=np.concatenate([R_client.T.dot(qvel[cd : cd + 3]), qvel[cd + 3 : cd + 6]]),
            wrist_wrench=wrench,
            grasped=grasped,
        )

    def apply(self, cmd: Command) -> None:
        """Hold the command for the next control period (zero-order hold), clipped to the limits
        (N, Nm); ``applied`` is what acts, ``saturated`` tells whether it differs from ``cmd``."""
        n = self.n
        G = cmd.generalized()  # [f_b; tau_b; tau_n; tau_r]
        limit = np.concatenate([self.force_limit, self.torque_limit, self.joint_torque_limit, self.wheel_torque_limit])
        a = np.minimum(np.maximum(G, -limit), limit)  # np.clip, at a third of its cost
        # a wheel motor at its speed limit cannot accelerate the rotor further (back EMF)
        w = self._qvel[self._wheel_v]
        at_limit = np.abs(w) >= self.wheel_speed_limit
        if np.count_nonzero(at_limit):
            tr = a[6 + n :]
            tr[at_limit & (np.sign(tr) == np.sign(w))] = 0.0
        # saturated: a component cut by more than SATURATION_RTOL of itself (at least 1 N, N m):
        # a command the QPs hold at its bound (equal to it to rounding) is not a saturation
        self.saturated = bool(np.any(np.abs(a - G) > SATURATION_RTOL * np.maximum(1.0, np.abs(G))))
        if self.command_path is not None:  # torque lag, wheel ripple, thruster error (set_actuators)
            a = self.command_path(a, self._qpos[self._wheel_q])
        if self.thrusters is not None:  # (the base part: what the open valves push)
            a[0:6] = self.thrust_wrench
            self.saturated = self.pulsed_saturated(a[6:])
        self.applied = Command(a[0:3], a[3:6], a[6 : 6 + n], a[6 + n :])
        qfrc = self._qfrc_applied
        qfrc[:] = 0.0
        if self.thrusters is None:
            qfrc[0:3] = self._R_base.dot(a[0:3])
            qfrc[self._tau_dof] = a[3:]
        else:  # (the thrust acts through the actuators, MjData.ctrl)
            qfrc[self._motor_dof] = a[6:]

    def set_thrust(self, forces, saturated: bool = False) -> None:
        """On/off thrusters: the thrust of each thruster (N; ``f_max`` while its valve is open,
        else 0) from now on, into the actuators (``MjData.ctrl``: the thrusts, or with the default
        ``thruster_actuators = "resultant"`` their wrench, model.mjcf.build_mjcf); ``applied``'s base
        force and torque become their wrench (B axes, about B's origin). ``saturated``: the allocation of
        this valve period was saturated (``saturated`` is then True at every step of it)."""
        u = np.asarray(forces, dtype=float)
        self.thrust = u.copy()
        self.thrust_wrench = self.thrusters.B @ u
        self.data.ctrl[:] = u if self.thruster_actuators == "sites" else self.thrust_wrench
        self.thrust_saturated = bool(saturated)
        a = self.applied
        self.applied = Command(self.thrust_wrench[0:3].copy(), self.thrust_wrench[3:6].copy(), a.joint_torques,
                               a.wheel_torques)

    def pulsed_saturated(self, motor_torques) -> bool:
        """On/off thrusters: ``saturated`` is the valve period's allocation saturating, or an arm
        or wheel motor at its torque limit (the compiled loop knows no more than that)."""
        return self.thrust_saturated or bool(np.any(np.abs(motor_torques) >= self._motor_limit))

    def add_thrust_impulse(self, R0: np.ndarray, r0: np.ndarray, dt: float, end=None) -> None:
        """Add the thrusters' impulse over ``dt`` seconds during which their thrust was constant
        (the compiled loop's steps), by the trapezoidal rule on the base attitude ``R`` and the
        lever ``r = p_b - c`` at the start (``R0, r0``) and now (or at ``end``, ``(R1, r1)``: a log
        row inside a compiled block): the same rule as :meth:`_accumulate_impulse` on the interval."""
        if self.thrusters is None or dt <= 0:
            return
        f_b, tau_b = self.thrust_wrench[0:3], self.thrust_wrench[3:6]
        R1, r1 = end if end is not None else (self._R_base, self.data.xpos[self.base_id] - self.data.subtree_com[0])
        f0, f1 = R0.dot(f_b), R1.dot(f_b)
        t0, t1 = R0.dot(tau_b), R1.dot(tau_b)
        h = 0.5 * dt
        imp = self.impulse
        imp["impulse_base_force"] += (f0 + f1) * h
        imp["impulse_base_torque"] += (t0 + t1) * h
        imp["impulse_angular_com"] += (t0 + cross3(r0, f0) + t1 + cross3(r1, f1)) * h

    def lever(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the base attitude and of ``p_b - c`` (base origin minus system CoM), for
        :meth:`add_thrust_impulse`."""
        return self._R_base.copy(), self.data.xpos[self.base_id] - self.data.subtree_com[0]

    def step(self) -> None:
        """Advance one control period.

        With RK4, the same as ``mj_step`` (bit for bit) without its redundant first stages: the positions
        and velocities are already evaluated at this state (by the previous call's
        ``mj_forward``), so only the acceleration stage is recomputed with the new command
        before the RK4 stages. ``mj_step``'s silent reset of a diverged state is replaced by
        :class:`~orbitgrasp.errors.PlantDivergedError`.
        """
        m, d = self.model, self.data
        self._accumulate_impulse(self.control_period, False)
        for _ in range(self.substeps):
            if self._rk4:
                mujoco.mj_forwardSkip(m, d, _STAGE_VEL, 1)
                mujoco.mj_RungeKutta(m, d, 4)
            else:  # Euler, implicitfast: MuJoCo's own step
                mujoco.mj_step(m, d)
            # Recompute the derived quantities (positions, constraint forces) at the new state,
            # so that measure() and interface_wrench() read the state the controller acts on.
            mujoco.mj_forward(m, d)
        if not (math.isfinite(float(self._qpos.sum())) and math.isfinite(float(self._qvel.sum()))):
            raise PlantDivergedError(f"the plant state is not finite at t = {d.time:.6f} s")
        self._accumulate_impulse(self.control_period, True)
        self._monitor(self.control_period)

    # ----------------------------------------------------------------------------------------
    def capture_check(self) -> CaptureCheck:
        """Pose and velocity of the end effector relative to the client's grasp frame (m, rad,
        m/s, rad/s; world axes)."""
        m, d = self.model, self.data
        ve, vg = self._v_ee, self._v_grasp
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self.ee_site, ve, 0)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self.grasp_site, vg, 0)
        # mj_objectVelocity returns [angular; linear]
        dp, dv, dw = self._p_ee - self._p_grasp, ve[3:] - vg[3:], ve[:3] - vg[:3]
        return CaptureCheck(
            position_error=math.sqrt(dp.dot(dp)),
            orientation_error=rotation_angle(self._R_grasp @ self._R_ee.T),
            relative_speed=math.sqrt(dv.dot(dv)),
            relative_angular_speed=math.sqrt(dw.dot(dw)),
        )

    def close_grasp(self) -> None:
        """Weld the client to the last arm link at their current relative pose (plastic contact)."""
        m, d = self.model, self.data
        R1 = d.xmat[self.last_link_id].reshape(3, 3)
        p1 = d.xpos[self.last_link_id]
        R2 = d.xmat[self.client_id].reshape(3, 3)
        p2 = d.xpos[self.client_id]
        rel_p = R1.T @ (p2 - p1)
        rel_R = R1.T @ R2
        data = m.eq_data[self.weld_id]
        data[0:3] = 0.0  # anchor at body2's origin
        data[3:6] = rel_p
        data[6:10] = quat_xyzw_to_wxyz(quat_xyzw_from_rotation(rel_R))
        data[10] = 1.0  # torque scale
        d.eq_active[self.weld_id] = 1
        self.grasped = True
        self.update_grasp_exemption()
        mujoco.mj_forward(m, d)

    def weld_violation(self) -> tuple[float, float]:
        """How far the welded pair is from the relative pose set at grasp (m, rad)."""
        d = self.data
        R1 = d.xmat[self.last_link_id].reshape(3, 3)
        R2 = d.xmat[self.client_id].reshape(3, 3)
        data = self.model.eq_data[self.weld_id]
        p_err = d.xpos[self.client_id] - (d.xpos[self.last_link_id] + R1 @ data[3:6])
        R_rel = rotation_from_quat_xyzw(quat_wxyz_to_xyzw(data[6:10]))
        return float(np.linalg.norm(p_err)), rotation_angle((R1 @ R_rel).T @ R2)

    def interface_wrench(self) -> np.ndarray:
        """Ground-truth grasp wrench ``[f; tau]`` the client exerts on the end effector,
        end-effector axes, about the end-effector origin (N, Nm). Zero before grasp."""
        if not self.grasped:
            return np.zeros(6)
        cd = self.client_dof
        return self.wrench_from(self._qfrc_constraint[cd : cd + 6], self._R_client, self._p_client, self._R_ee, self._p_ee)

    @staticmethod
    def wrench_from(qfrc_client, R_client, p_client, R_ee, p_ee) -> np.ndarray:
        """:meth:`interface_wrench` from the client's ``qfrc_constraint`` (6) and the client's and
        end effector's poses (the compiled loop's log rows: fastloop.CompiledLoop._row)."""
        f_client = qfrc_client[0:3]  # world force on the client at its origin
        tau_client = R_client.dot(qfrc_client[3:6])  # world torque on the client
        # the same wrench about the end-effector point, then the reaction on the end effector
        tau_at_ee = tau_client + cross3(p_client - p_ee, f_client)
        Re_T = R_ee.T
        return -np.concatenate([Re_T.dot(f_client), Re_T.dot(tau_at_ee)])

    # ----------------------------------------------------------------------------------------
    def momentum(self) -> dict[str, np.ndarray]:
        """Momenta in world axes: total linear (N s) and angular about the system CoM (N m s),
        the part stored in the wheels (their spin relative to the base), and the client's."""
        d = self.data
        mujoco.mj_subtreeVel(self.model, d)
        c = self.client_id
        return self.momentum_from(d.subtree_linvel[0], d.subtree_angmom[0], d.subtree_linvel[c], d.subtree_angmom[c],
                                  self._R_base, self._qvel[self._wheel_v])

    def momentum_from(self, linvel0, angmom0, linvel_client, angmom_client, R_base, wheel_speeds) -> dict[str, np.ndarray]:
        """:meth:`momentum` from ``mj_subtreeVel``'s velocity and angular momentum of body 0 and the
        client, the base's rotation and the wheel speeds (the compiled loop's log rows)."""
        m = self.model
        total_lin = linvel0 * m.body_subtreemass[0]
        total_ang = angmom0.copy()
        h_w = np.zeros(3)
        for (inertia, axis), speed in zip(self._wheel_h, wheel_speeds):
            h_w += inertia * speed * R_base.dot(axis)
        cm = m.body_mass[self.client_id]
        return {
            "linear": total_lin,
            "angular": total_ang,
            "wheels": h_w,
            "client_linear": cm * linvel_client,
            "client_angular": angmom_client.copy(),
        }

    def body_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World poses ``(R, p)`` of every body, for replays."""
        m, d = self.model, self.data
        out = {}
        for b in range(1, m.nbody):
            out[mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)] = (d.xmat[b].reshape(3, 3).copy(), d.xpos[b].copy())
        return out

    def base_client_distance(self) -> float:
        """Minimum distance between the base box and the client box (m; negative: overlap)."""
        return float(mujoco.mj_geomDistance(self.model, self.data, *self._geoms, 50.0, None))
