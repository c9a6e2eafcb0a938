"""The unified controller: one step function for the approach and post-grasp phases (Algorithm).

Public API (knows nothing of MuJoCo)::

    ctrl = UnifiedController.from_scenario(scenario)        # or UnifiedController(servicer, client, config)
    cmd = ctrl.step(measurement)                              # once per control period

A :class:`Measurement` holds what a real servicer measures; a :class:`Command` is what its
actuators take. Frames are stated in ``docs/conventions.md``.

Each step runs the Algorithm of the paper:

1. rigid-body terms of the phase's model (``M_s, C_s`` before grasp, ``M_sc, C_sc`` after, eq. 1/6),
2. ``J_N`` (eq. 9), ``Lambda, mu`` (eq. 11), Coriolis decoupling (eq. 12), ``Lambda', mu'`` (eq. 14),
3. nominal ``F'`` and ``Gamma`` (eqs. 15, 16),
4. post-grasp: ``F_e*`` from the force-limit QP (eqs. 19 to 22),
5. ``F_r*`` from the torque-redistribution QP (eqs. 23 to 25),
6. ``Gamma = J_e^T F_e* + Jbar_n^T F'_n + Jbar_r^T F_r* + Gamma_mu``.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import ControllerInputError, DescriptionError, GainError, ScenarioError
from ..model.description import ClientDescription, RigidBody, ServicerDescription
from ..model.dynamics import (ClientDynamics, ServicerDynamics, client_state_from_ee, constraint_wrench, constraint_wrench_map,
                              constraint_wrench_maps)
from ..model.pinocchio_model import attach_client, build_client_model, build_servicer_model, grasped_client_model
from ..model.uncertainty import ClientSet, ClientUncertainty, principal_axes
from ..ports import Command, Measurement
from ..sensing.identification import (ClientIdentifier, Excitation, FreeMotionCoM, IdentificationConfig, InertialEstimate,
                                      MeanRegressor, params_from_body)
from ..reference import (ApproachTrajectory, ClientMotionPredictor, CompiledApproach, FrameMotion, JointTrajectory,
                         quintic_blend)
from ..spatial import cross3, exp_so3, log_so3, rotation_angle, rotation_from_quat_xyzw
from . import compiled
from .coordinates import projected_coordinates
from .decoupling import projected_dynamics
from .law import TaskIntegral, TaskReference, double_diagonalization_damping, nominal_wrench, task_errors
from .qp import ForceLimitQP, TorqueRedistributionQP
from .variants import free_floating_torques, manipulability

log = logging.getLogger(__name__)

APPROACH, POST_GRASP = "approach", "post-grasp"
_FORCE_MODELS = {"full": 0, "first-order": 1, "robust": 2, "robust-set": 3}  # codes of the compiled core
_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False  # shared default of StepInfo.F_c_estimate before the grasp


@dataclass(frozen=True)
class PhaseGains:
    """Gains of one phase (vectors are the diagonals of Table II's matrices).

    ``K_Dn = None`` selects double-diagonalization damping with ``dd_ratio``, scaled per joint by
    ``dd_scale`` as ``D = S^1/2 D_DD S^1/2`` (the paper's "DD scaled by diag(...)").
    ``base_damping``: the optional damping of the base twist in the nullspace of the
    end-effector task (paper, HIL post-grasp), ``N s/m`` and ``N m s/rad``.
    ``K_Ie``: the optional integral gain of T1 (:class:`~orbitgrasp.control.law.TaskIntegral`;
    ``N/(m s)`` and ``N m/s``; ``None`` or zeros: none, as in the paper).
    """

    K_Pe: np.ndarray
    K_De: np.ndarray
    K_Pn: np.ndarray
    K_Dn: np.ndarray | None = None
    dd_ratio: float = 0.7
    dd_scale: np.ndarray | None = None
    base_damping: np.ndarray | None = None
    K_Ie: np.ndarray | None = None


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller needs besides the models."""

    approach: PhaseGains
    post_grasp: PhaseGains
    approach_time: float
    q_grasp: np.ndarray
    F_c_max: np.ndarray
    tau_b_max: np.ndarray
    force_qp: bool = True
    q_safe: np.ndarray | None = None  # post-grasp joint goal (Table I, T2); None: the grasp posture
    force_model: str = "full"
    torque_qp: bool = True
    Q_tau_b: tuple[float, float] = (1.0, 0.0)  # (approach, post-grasp)
    Q_tau_r: tuple[float, float] = (0.0, 1.0)
    qp_backend: str = "daqp"
    prediction_horizon: float = 1000.0
    wheel_torque_max: np.ndarray | None = None
    control_period: float = 1e-3
    variant: str = "unified"  # or "free-floating", "parallel-posture" (see control/variants.py)
    strict: bool = False  # raise ControllerInputError on a bad measurement instead of the safe command
    wheel_speed_max: np.ndarray | None = None  # rad/s; adds a wheel-speed constraint to the torque QP
    wheel_speed_horizon: float = 0.2  # s: the constraint looks this far ahead
    max_generalized_force: float = 1e5  # N or Nm: a larger command is treated as a fault
    safe_joint_damping: float = 1.0  # Nms/rad, the safe command's joint damping
    handover_time: float = 2.0  # s after the approach: prediction -> measured grasp frame (0: off)
    core: str = "auto"  # "compiled" (C++ core), "reference" (numpy), "auto" (compiled if built)
    # the clients force_model = "robust-set" holds the limit for ([client.uncertainty]); None: the nominal only
    client_uncertainty: ClientUncertainty | None = None
    # in orbit: relative_motion(t0, p0, v0) -> .state(t), the client CoM's predicted free motion
    # (ClientMotionPredictor; e.g. orbit.relative_motion.CWRelativeMotion); None: uniform motion
    relative_motion: object | None = None
    # client identification after the grasp and the switch to its estimate ([client.identification]); None: off
    identification: IdentificationConfig | None = None


@dataclass
class StepInfo:
    """What one step computed, for logs and analysis (all SI, world axes unless noted):
    ``ctrl.info`` after ``ctrl.step(m)`` (a new object every step).

    Attributes:
        phase: ``"approach"`` or ``"post-grasp"`` (the first step with ``m.grasped`` switches).
        ee_position: end-effector origin E in the world, m (the controller's model, 3).
        ee_rotation: end-effector attitude, 3x3, E to world.
        ref: the task reference of this step (:class:`~orbitgrasp.control.law.TaskReference`:
            desired pose ``R_e, p_e``, twist ``v_e``, acceleration ``a_e`` in world axes; desired
            joints ``q_n, dq_n, ddq_n``); None before the first step.
        position_error: ``|p_des - p|`` of the end effector, m.
        orientation_error: rotation angle of ``R_des R^T``, rad.
        joint_error: ``q_des - q`` of the arm joints, rad (n).
        F_e_nominal: T1's nominal wrench ``F'_e`` of eq. (15), ``[f; tau]``, N and N m, world
            axes about E.
        F_e: the wrench after the force QP, ``F_e*`` of eqs. (19)-(22) (``= F_e_nominal`` when the
            QP is off, not needed or failed), world axes about E.
        F_c_estimate: the interaction wrench estimated from eq. (5), ``[f; tau]``, **E axes**
            about E; zeros before the grasp.
        force_qp_ok: the force QP was solved (True when it is off or not needed).
        force_qp_active: the force QP changed ``F'_e`` (a limit was binding).
        torque_qp_ok: the torque-redistribution QP (eqs. 23-25) was solved (False: the fallback
            command was used, see the QP's ``failures`` counter).
        torque_qp_active: a constraint of the torque QP was binding.
        manipulability: ``sqrt(det(J_m J_m^T))`` of the arm Jacobian (dimensionless).
        fault: ``""``, or why the measurement was rejected and the safe command returned
            (thrusters and wheels off, joints damped); ``ctrl.faults`` counts them. With
            ``ControllerConfig(strict=True)`` the step raises ``ControllerInputError`` instead.
    """

    phase: str = APPROACH
    ee_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ee_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    ref: TaskReference | None = None
    position_error: float = 0.0
    orientation_error: float = 0.0  # rad
    joint_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    F_e_nominal: np.ndarray = field(default_factory=lambda: np.zeros(6))
    F_e: np.ndarray = field(default_factory=lambda: np.zeros(6))
    F_c_estimate: np.ndarray = field(default_factory=lambda: np.zeros(6))  # end-effector axes
    force_qp_ok: bool = True
    force_qp_active: bool = False
    torque_qp_ok: bool = True
    torque_qp_active: bool = False
    manipulability: float = 0.0
    fault: str = ""


def _diag(x) -> np.ndarray:
    return np.diag(np.asarray(x, dtype=float))


class UnifiedController:
    """The unified hierarchical controller of the paper (see the module docstring)."""

    def __init__(self, servicer: ServicerDescription, client: ClientDescription, config: ControllerConfig):
        self.servicer_desc = servicer
        self.client_desc = client
        self.config = config
        self.model = build_servicer_model(servicer)
        self.n, self.r = self.model.n, self.model.r
        self._dyn_s = ServicerDynamics(self.model)
        self._client_free = build_client_model(client)
        self.force_qp = ForceLimitQP(config.F_c_max, config.force_model, config.qp_backend)
        # robust-set: the cover of the uncertainty set (clients whose body frame is at the nominal CoM)
        self._set_bodies = None
        if config.force_model == "robust-set":
            self._set_bodies = (config.client_uncertainty or ClientUncertainty()).cover(client.body)
        self._set_nominal = self._set_bodies
        self._com_data = None  # (model, pinocchio data) of stack_momentum's last call
        self.torque_qp = TorqueRedistributionQP(
            self.n, self.r, config.tau_b_max, config.wheel_torque_max, config.qp_backend
        )
        self._integral = TaskIntegral(config.approach.K_Ie, config.post_grasp.K_Ie, config.control_period)
        self._core = self._make_core(config.core)
        if self._core is not None:
            self._configure_core()
        self.reset()

    def _make_core(self, which: str):
        """The compiled core (see :mod:`orbitgrasp.control.compiled`), or None for numpy."""
        if which not in ("auto", "compiled", "reference"):
            raise ValueError(f"core must be 'auto', 'compiled' or 'reference', not {which!r}")
        if which == "reference" or self.config.variant == "free-floating":
            return None
        if which == "auto" and not compiled.available():
            log.warning("orbitgrasp._core is not built: the controller runs its numpy reference path (slower)")
            return None
        return compiled.new_core(self.model.model, self.model.ee_frame, self.n, self.r)

    @property
    def core(self) -> str:
        """Which path computes the steps: "compiled" or "reference"."""
        return "reference" if self._core is None else "compiled"

    def force_rows(self) -> int:
        """Rows of the force QP of eqs. (21), (22): 6 per client map (the cover's clients with
        ``"robust-set"``), 1 for eq. (22), and 6 more for ``"robust"``'s first-order box."""
        K = len(self._set_bodies) if self._set_bodies is not None else 1
        return 6 * K + 1 + (6 if self.config.force_model == "robust" else 0)

    def set_client_set(self, bodies) -> None:
        """robust-set: the clients eq. (21) is imposed for (client body frame, CoM offsets from
        the nominal CoM; :func:`orbitgrasp.model.dynamics.constraint_wrench_maps`), in both paths.
        ``bodies``: a :class:`ClientSet` (kept as it is) or :class:`RigidBody` objects."""
        self._set_bodies = ClientSet.of(bodies)
        if self._core is not None:
            cs = self._set_bodies
            self._core.set_client_set(cs.masses, cs.coms, cs.inertias.reshape(3 * len(cs), 3), ForceLimitQP.SET_MARGIN)

    # ----------------------------------------------------------------------------------------
    @classmethod
    def from_scenario(cls, scenario, **overrides) -> "UnifiedController":
        """Build from a :class:`orbitgrasp.scenario.Scenario`; ``overrides`` replace config fields."""
        return cls(scenario.servicer, scenario.client, config_from_scenario(scenario, **overrides))

    def reset(self) -> None:
        """Forget the phase and the references (a new mission)."""
        self.phase = APPROACH
        self.t_grasp: float | None = None
        self._integral.reset()
        if self._core is not None and self._integral_on():
            self._core.reset_integral()
        self._ee_traj: ApproachTrajectory | None = None
        self._q_traj: JointTrajectory | None = None
        self._ref_core: CompiledApproach | None = None  # both, evaluated by the compiled core
        self._post_ref: TaskReference | None = None
        self._excitation: Excitation | None = None  # identification: the post-grasp reference's excitation
        self._dyn_sc: ServicerDynamics | None = None
        self._client_dyn: ClientDynamics | None = None
        self._ee_T_client: pin.SE3 | None = None
        self._user_reference = None
        self.info = StepInfo(joint_error=np.zeros(self.n))
        self.steps = 0
        self.faults = 0
        self._last_good: Measurement | None = None
        # identification (identify()): the estimator, the blend's state, what was used
        self._ident: MeanRegressor | None = None
        self._blend: dict | None = None
        self._id_used: dict | None = None  # the client the post-grasp model uses (m, c, I, set widths), client frame
        self.ft_tare: np.ndarray | None = None  # the F/T sensor's tare before the grasp (the bias's prior mean)
        self.client_estimate: InertialEstimate | None = None  # the estimate the controller switched to
        self.client_id_time: float | None = None  # s after the grasp when the switch began (None: never)
        self.last_client_estimate: InertialEstimate | None = None
        self._com_pre = self._pre_grasp_com_estimator()  # the CoM from the client's free motion (or None)
        self._com_pre_bound: tuple[np.ndarray, np.ndarray] | None = None  # its interval at the grasp (center, half)
        if self._set_nominal is not None and self._set_bodies is not self._set_nominal:
            self.set_client_set(self._set_nominal)  # (a new mission starts from the nominal set)
            self._set_nominal = self._set_bodies

    # ----------------------------------------------------------------------------------------
    def state(self, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio's ``(q, v)`` of the servicer from a measurement (checked)."""
        return self._checked_state(m)

    _FIELDS = ("base_position", "base_quaternion", "base_twist", "joint_positions", "joint_velocities",
               "wheel_velocities", "client_position", "client_quaternion", "client_twist", "wrist_wrench")

    def _checked_state(self, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """Check a measurement (sizes, NaN and inf, unit quaternions) and return ``(q, v)``."""
        n, r = self.n, self.r
        sizes = (3, 4, 6, n, n, r, 3, 4, 6, 6)
        try:
            parts = [np.asarray(getattr(m, f), dtype=float) for f in self._FIELDS]
            wheel_q = np.zeros(r) if m.wheel_positions is None else np.asarray(m.wheel_positions, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ControllerInputError(f"measurement: not numeric ({exc})") from None
        for name, x, size in zip(self._FIELDS, parts, sizes):
            if x.shape != (size,):
                raise ControllerInputError(f"measurement.{name}: expected {size} values, got shape {x.shape}")
        if wheel_q.shape != (r,):
            raise ControllerInputError(f"measurement.wheel_positions: expected {r} values")
        if not np.isfinite(np.concatenate(parts)).all() or not math.isfinite(m.t):
            for name, x in zip(self._FIELDS, parts):
                if not np.all(np.isfinite(x)):
                    raise ControllerInputError(f"measurement.{name}: contains NaN or inf")
            raise ControllerInputError("measurement.t: not finite")
        for name, x in ((self._FIELDS[1], parts[1]), (self._FIELDS[7], parts[7])):
            nq = math.sqrt(x.dot(x))
            if abs(nq - 1.0) > 1e-6:
                raise ControllerInputError(f"measurement.{name}: not a unit quaternion (norm {nq:.9f})")
        q = np.concatenate([parts[0], parts[1], parts[3], wheel_q])
        v = np.concatenate([parts[2], parts[4], parts[5]])
        return q, v

    # ----------------------------------------------------------------------------------------
    def _start_approach(self, m: Measurement, q: np.ndarray) -> None:
        ee0 = self._dyn_s.ee_placement(q)
        c = self.client_desc
        pred = ClientMotionPredictor(
            c.body.inertia, c.grasp_rotation, c.grasp_translation, m.t, m.client_position,
            m.client_quaternion, m.client_twist, self.config.prediction_horizon, self.config.relative_motion,
        )
        self._ee_traj = ApproachTrajectory(pred, ee0.rotation, ee0.translation, self.config.approach_time)
        self._q_traj = JointTrajectory(m.joint_positions, self.config.q_grasp, self.config.approach_time, m.t)
        # (one implementation: on the compiled core the C++ evaluation of these classes, csrc/reference.hpp)
        self._ref_core = None if self._core is None else CompiledApproach.build(compiled._core, self._ee_traj, self._q_traj)

    def _start_post_grasp(self, m: Measurement, q: np.ndarray) -> None:
        """Switch to the post-grasp model (eq. 6), gains and regulation set-point."""
        world_T_ee = self._dyn_s.ee_placement(q)
        world_T_client = pin.SE3(rotation_from_quat_xyzw(m.client_quaternion), np.asarray(m.client_position, float))
        self._ee_T_client = world_T_ee.inverse() * world_T_client
        self._dyn_sc = ServicerDynamics(attach_client(self.model, self.client_desc, self._ee_T_client))
        self._client_dyn = ClientDynamics(grasped_client_model(self.client_desc, self._ee_T_client))
        if self._core is not None:
            compiled.set_post_grasp(self._core, self._dyn_sc.servicer.model, self._dyn_sc.servicer.ee_frame,
                                    self._client_dyn.client.model, self._client_dyn.client.grasp_frame, self._ee_T_client)
        q_goal = self._q_traj.goal if self._q_traj is not None else np.asarray(self.config.q_grasp, float)
        if self._user_reference is not None:
            q_goal = np.asarray(self._user_reference(m.t).q_n, float)
        if self.config.q_safe is not None:  # a post-grasp "safe configuration" (Table I, T2)
            q_goal = np.asarray(self.config.q_safe, float)
        self._post_ref = TaskReference(
            R_e=np.array(world_T_ee.rotation), p_e=np.array(world_T_ee.translation), v_e=np.zeros(6), a_e=np.zeros(6),
            q_n=q_goal.copy(), dq_n=np.zeros(self.n), ddq_n=np.zeros(self.n),
        )
        check_sampling_stability(self._dyn_sc.evaluate(q, np.zeros(6 + self.n + self.r)), self.config.post_grasp.K_De,
                                 self.config.control_period, "post-grasp", hard=False)
        self.phase = POST_GRASP
        self.t_grasp = m.t
        log.info("grasp closed at t = %.3f s: post-grasp phase", m.t)
        idc = self.config.identification
        if idc is not None:  # the estimator: the declared set (or a weak prior) around the nominal client as grasped
            readings = int(round(idc.tare_time / self.config.control_period))
            sf, st = max(idc.force_noise_N, 1e-3), max(idc.torque_noise_Nm, 1e-3)
            bias_std = (sf / math.sqrt(readings), st / math.sqrt(readings)) if readings > 0 else (5.0, 2.0)
            est = ClientIdentifier(idc.force_noise_N, idc.torque_noise_Nm, prior=self.client_desc.body,
                                   prior_T=self._ee_T_client, rule=idc.rule, prior_set=self.config.client_uncertainty,
                                   bias_std=bias_std, bias_mean=self.ft_tare if readings > 0 else None)
            self._ident = MeanRegressor(est, m.t, idc.settle_time)
            self._t_estimate = m.t + idc.settle_time + idc.estimate_period
            self._id_data = self.model.model.createData()
            b0 = self.client_desc.body
            self._id_used = dict(m=b0.mass, c=np.asarray(b0.com, float), I=np.asarray(b0.inertia, float),
                                 w=(self.config.client_uncertainty or ClientUncertainty()).width)
            if idc.excitation > 0 and idc.excitation_time > 0:  # turn the client (its inertia; Excitation)
                com = (world_T_ee * self._ee_T_client).act(np.asarray(b0.com, float))
                p_e = np.asarray(world_T_ee.translation, float)
                center = p_e + Excitation.CENTER * (com - p_e)
                self._excitation = Excitation(self._post_ref, center, m.t + idc.settle_time, idc.excitation_time,
                                              idc.excitation)
            self._use_pre_grasp_com()

    # ----------------------------------------------------------------------------------------
    # Before the grasp: the client's CoM from its free motion (issue 16; FreeMotionCoM)
    def _pre_grasp_com_estimator(self) -> FreeMotionCoM | None:
        idc, u = self.config.identification, self.config.client_uncertainty
        if idc is None or not idc.pre_grasp_com or u is None or not np.any(u.com > 0):
            return None
        d_max = float(np.linalg.norm(np.asarray(self.client_desc.body.com, float)) + np.linalg.norm(u.com))
        return FreeMotionCoM(idc.client_velocity_noise, idc.client_rate_noise, idc.client_attitude_noise, d_max)

    def observe_client(self, t: float, R: np.ndarray, v_body: np.ndarray, w_body: np.ndarray) -> None:
        """Before the grasp: one measured client twist (attitude ``R``, the body origin's velocity
        and the rates, body axes) for the CoM estimate of :class:`FreeMotionCoM` (the mission's
        :class:`IdentificationFeed` calls it every ``identification.period``)."""
        if self._com_pre is not None and self.phase == APPROACH:
            self._com_pre.add(t, R, v_body, w_body)

    def _use_pre_grasp_com(self) -> None:
        """At the grasp: the declared CoM bounds intersected with the free-motion estimate +-
        ``set_sigma`` standard deviations (:meth:`FreeMotionCoM.interval`) become the robust
        set's CoM bounds, and the post-grasp model's CoM the interval's center (mass and inertia
        stay the nominal ones until the F/T estimate is used)."""
        est, u0 = self._com_pre, self.config.client_uncertainty
        if est is None or est.samples < 4:
            return
        b0 = self.client_desc.body
        k = self.config.identification.set_sigma
        center, half, ok = est.interval(k, np.asarray(b0.com, float), u0.com)
        d, P = est.estimate()
        if not ok:
            log.warning("client CoM from its free motion (%s m, std %s m) is outside the declared bounds: not used",
                        np.round(d, 4), np.round(np.sqrt(np.diag(P)), 4))
            return
        body = RigidBody(b0.mass, center, np.asarray(b0.inertia, float))
        u = ClientUncertainty(u0.mass, u0.principal_moi, half, u0.axes)
        if self._set_bodies is not None:
            try:
                bodies = u.cover(body)
            except DescriptionError as exc:
                log.warning("client CoM from its free motion: set not usable (%s): not used", exc)
                return
            self.set_client_set(bodies)
        c = self.client_desc
        self._set_post_grasp_model(ClientDescription(body, c.grasp_rotation, c.grasp_translation, c.half_extents))
        self._com_pre_bound = (center.copy(), half.copy())
        self._id_used = dict(m=b0.mass, c=center.copy(), I=np.asarray(b0.inertia, float), w=u.width, cs=center.copy())
        log.info("client CoM from its free motion before the grasp (%d twists): %s m, set bounds +-%s m (declared +-%s)",
                 est.samples, np.round(center, 4), np.round(half, 4), np.round(u0.com, 4))

    # ----------------------------------------------------------------------------------------
    # Identification after the grasp and the switch of the post-grasp model (issue 16)
    def identify(self, m: Measurement, readings: int = 1) -> None:
        """Hand one sample to the client estimator (call every ``identification.period`` after
        the grasp with what the sensors give; ``m.wrist_wrench`` the mean of the F/T sensor's
        ``readings`` readings since the last call, :class:`MeanRegressor`); when the estimate's
        mass and CoM are confident, start moving the post-grasp model (M_sc, C_sc of eq. 6, the
        client of eqs. 4, 5, 19) and the robust force QP's set to it: a quintic blend over
        ``blend_time`` in the client's parameters and in the set's center and widths
        (:meth:`_use_client`), one update per sample, so no update moves the commanded torques by
        more than a small part of an instant switch (tests). The estimate keeps improving; a
        later one that differs from the one in use by more than two standard deviations (or
        shrinks a bound to less than half) starts a new blend from where the model is."""
        if self.phase != POST_GRASP or self._ident is None:
            return
        try:
            q, v = self._checked_state(m)
        except ControllerInputError:
            return
        model, data = self.model.model, self._id_data
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        twist = pin.getFrameVelocity(model, data, self.model.ee_frame, pin.LOCAL).vector  # sensor axes
        self._ident.add(m.t, twist, m.wrist_wrench, readings)
        idc = self.config.identification
        if self._blend is not None:
            self._blend_step(m.t)
            return
        if m.t + 1e-9 >= self._t_estimate:
            self._t_estimate = m.t + idc.estimate_period
            est = self._ident.identifier.estimate()
            self.last_client_estimate = est
            if not est.mass_com_ok:
                return
            target = self._blend_targets(est, m.t)
            if self.client_estimate is None:
                self.client_id_time = m.t - self.t_grasp
                log.info("client identified %.2f s after the grasp (%d samples): mass %.2f kg (std %.2g %%), CoM std "
                         "%.1f mm, inertia std %.1f %%; the post-grasp model moves to the estimate over %.2f s",
                         self.client_id_time, est.samples, est.mass, 100 * est.mass_rel_std, 1e3 * est.com_std_m,
                         100 * est.inertia_rel_std, idc.blend_time)
            elif not self._differs(target, est):
                return
            self.client_estimate = est
            self._blend = target
            self._blend_step(m.t)

    def _differs(self, target: dict, est: InertialEstimate) -> bool:
        """A new estimate worth a new blend (each costs a second of model and set updates): mass
        or CoM moved by more than two standard deviations from the client in use, or a bound of
        the set shrinks to less than half."""
        u = self._id_used
        dm = abs(target["m"][1] - u["m"]) / max(est.mass_rel_std * est.mass, 1e-12)
        dc = np.linalg.norm(target["c"][1] - u["c"]) / max(est.com_std_m, 1e-12)
        w0, w1 = u["w"], target["w"][1]
        shrink = np.any((w0 > 0) & (w1 < 0.5 * w0))
        return bool(dm > 2.0 or dc > 2.0 or shrink)

    def _blend_targets(self, est: InertialEstimate, t0: float) -> dict:
        """From the client in use (at first the nominal one) to the estimate, in the nominal
        client's frame (the controller's ``ee_T_client`` of the grasp), and the set's widths
        (10, ClientUncertainty.width): the estimate's ``set_sigma`` standard deviations per
        dimension (mass; each moment about the nominal principal axes; each CoM axis), never wider
        than a nonzero declared bound; the axes' bounds stay the declared ones."""
        T = self._ee_T_client
        R, p = np.array(T.rotation), np.array(T.translation)
        b0 = self.client_desc.body
        c1 = R.T @ (est.com - p)
        I1 = R.T @ est.inertia @ R
        k = self.config.identification.set_sigma
        u0 = self.config.client_uncertainty or ClientUncertainty()
        U = principal_axes(b0.inertia)[1]
        w_est = np.concatenate([[k * est.mass_rel_std * est.mass], k * est.moment_std(R @ U), k * est.com_std(R), np.zeros(3)])
        w0 = u0.width
        w1 = np.where(w0 > 0, np.minimum(w0, w_est), w_est)
        w1[7:10] = w0[7:10]
        cs1 = c1.copy()  # the set's CoM center (the model's, unless the free-motion bound below cuts it)
        if self._com_pre_bound is not None:  # two independent bounds on the CoM: their intersection
            cp, hp = self._com_pre_bound
            lo, hi = np.maximum(c1 - w1[4:7], cp - hp), np.minimum(c1 + w1[4:7], cp + hp)
            if np.all(lo <= hi):
                cs1, w1[4:7] = 0.5 * (lo + hi), 0.5 * (hi - lo)
            else:  # (they contradict each other: the hull of both, within the declared bounds)
                c_nom = np.asarray(b0.com, float)
                lo = np.maximum(np.minimum(c1 - w1[4:7], cp - hp), c_nom - w0[4:7])
                hi = np.minimum(np.maximum(c1 + w1[4:7], cp + hp), c_nom + w0[4:7])
                cs1, w1[4:7] = 0.5 * (lo + hi), 0.5 * (hi - lo)
                log.warning("client CoM: the F/T estimate and the free-motion bound disagree; the set takes both")
        u = self._id_used
        # (the set's covers at both ends: _blend_sets, built by the blend's first update; most
        # targets are only compared with the client in use, _differs, and dropped)
        return dict(t0=t0, m=(u["m"], est.mass), c=(u["c"], c1), I=(u["I"], I1), w=(u["w"], w1), s=0.0,
                    cs=(u.get("cs", u["c"]), cs1), set0=self._set_bodies)

    def _blend_sets(self, b: dict):
        """The robust set's covers at both ends of the blend ``b`` (the set in use when the target
        was made, and the estimate's), or None when they do not correspond client by client (the
        estimate's cover is not usable or has another size)."""
        B0 = b["set0"]
        if B0 is None:
            return None
        w1, I1 = b["w"][1], b["I"][1]
        try:
            B1 = ClientUncertainty(w1[0], w1[1:4], w1[4:7], w1[7:10]).cover(RigidBody(b["m"][1], b["cs"][1], 0.5 * (I1 + I1.T)))
        except DescriptionError:
            return None
        return (B0, B1) if len(B1) == len(B0) else None

    def _blend_step(self, t: float) -> None:
        b = self._blend
        s, _, _ = quintic_blend((t - b["t0"]) / self.config.identification.blend_time)
        if s <= b["s"]:
            return
        self._use_client(b, s)
        b["s"] = s
        if s >= 1.0:
            self._blend = None
            self._id_used = dict(m=b["m"][1], c=b["c"][1], I=b["I"][1], w=b["w"][1], cs=b["cs"][1])
            log.info("post-grasp model: the identified client from t = %.3f s", t)

    def _use_client(self, b: dict, s: float) -> None:
        """The post-grasp model and the force QP's set at blend parameter ``s`` (0: the client in
        use, 1: the estimate): mass, CoM and inertia about the CoM interpolated linearly (a convex
        combination of rigid bodies is one: the pseudo-inertia is linear in them), the set's
        clients interpolated between the covers at both ends when they correspond (the same
        number of clients), else the cover of the interpolated center and widths."""
        mass = (1 - s) * b["m"][0] + s * b["m"][1]
        com = (1 - s) * b["c"][0] + s * b["c"][1]
        inertia = (1 - s) * b["I"][0] + s * b["I"][1]
        body = RigidBody(float(mass), com, 0.5 * (inertia + inertia.T))
        c = self.client_desc
        desc = ClientDescription(body, c.grasp_rotation, c.grasp_translation, c.half_extents)
        if self._set_bodies is not None and "sets" not in b:
            b["sets"] = self._blend_sets(b)
        if self._set_bodies is not None and b["sets"] is not None:
            # the covers at both ends, client by client (a convex combination of rigid bodies is
            # one), as arrays (ClientSet.blend; the cover of the interpolated widths, rebuilt,
            # costs ~1 ms for 432 clients)
            B0, B1 = b["sets"]
            self.set_client_set(B0.blend(B1, s))
        elif self._set_bodies is not None:  # (the covers differ in size: the cover of the interpolated widths)
            w = (1 - s) * b["w"][0] + s * b["w"][1]
            cs = (1 - s) * b["cs"][0] + s * b["cs"][1]  # (the set's CoM center: the model's, or cut by the free-motion bound)
            try:
                bodies = ClientUncertainty(w[0], w[1:4], w[4:7], w[7:10]).cover(RigidBody(body.mass, cs, body.inertia))
            except DescriptionError as exc:
                log.warning("identified client set not usable (%s): the set stays", exc)
                bodies = None
            if bodies is not None:
                self.set_client_set(bodies)
        self._set_post_grasp_model(desc)

    def _set_post_grasp_model(self, desc: ClientDescription) -> None:
        """The post-grasp models of eq. (6) and of the client (eqs. 4, 5) for the client ``desc``
        held at the grasp's ``ee_T_client``, in both paths."""
        self._dyn_sc = ServicerDynamics(attach_client(self.model, desc, self._ee_T_client))
        self._client_dyn = ClientDynamics(grasped_client_model(desc, self._ee_T_client))
        if self._core is not None:
            compiled.set_post_grasp(self._core, self._dyn_sc.servicer.model, self._dyn_sc.servicer.ee_frame,
                                    self._client_dyn.client.model, self._client_dyn.client.grasp_frame, self._ee_T_client)

    def set_reference(self, reference) -> None:
        """Replace the approach references by ``reference(t) -> TaskReference`` (world frame).

        For users who plan their own end-effector and joint trajectories; the post-grasp
        set-point is unchanged. Call after :meth:`reset`.
        """
        self._user_reference = reference

    def reference(self, t: float, m: Measurement | None = None) -> TaskReference:
        """Desired task state at time t (approach trajectory, or post-grasp set-point).

        After the approach time the end effector follows the *measured* grasp frame (the
        predicted one drifts when the client's parameters are off): over ``handover_time`` the
        reference blends from the prediction to the measurement with the quintic ``s``
        (positions, rotation vector and velocities blended, with the blend's own rates), then it
        is the measured grasp frame, its measured twist and the
        acceleration of torque-free motion with the nominal inertia.
        """
        if self.phase == POST_GRASP:
            return self._post_ref if self._excitation is None else self._excitation(t)
        if self._user_reference is not None:
            return self._user_reference(t)
        if self._ref_core is not None:
            f, qd, dqd, ddqd = self._ref_core(t)
        else:
            f = self._ee_traj(t)
            qd, dqd, ddqd = self._q_traj(t)
        T = self.config.handover_time
        if m is not None and T > 0 and t > self._ee_traj.t0 + self._ee_traj.t_a:
            g = self._measured_grasp(m)
            s, ds, dds = quintic_blend((t - self._ee_traj.t0 - self._ee_traj.t_a) / T)
            ds, dds = ds / T, dds / T**2
            dp = g.p - f.p
            dv = g.v - f.v
            p = f.p + s * dp
            v = f.v + s * dv
            v[:3] += ds * dp
            a = f.a + s * (g.a - f.a)
            a[:3] += 2 * ds * dv[:3] + dds * dp
            phi = f.R @ log_so3(f.R.T @ g.R)  # rotation vector prediction -> measurement, world
            v[3:] += ds * phi
            a[3:] += 2 * ds * dv[3:] + dds * phi
            R = exp_so3(s * phi) @ f.R
            f = FrameMotion(R, p, v, a)
        return TaskReference(f.R, f.p, f.v, f.a, qd, dqd, ddqd)

    def _measured_grasp(self, m: Measurement) -> FrameMotion:
        """Grasp frame from the client estimate: pose, twist, torque-free acceleration."""
        c = self.client_desc
        Rc = rotation_from_quat_xyzw(m.client_quaternion)
        w_b = np.asarray(m.client_twist[3:], float)
        I = c.body.inertia
        dw_b = -np.linalg.solve(I, cross3(w_b, I @ w_b))
        w, dw = Rc @ w_b, Rc @ dw_b
        r = Rc @ c.grasp_translation
        v_c = Rc @ np.asarray(m.client_twist[:3], float)
        v = v_c + cross3(w, r)
        a = cross3(dw, r) + cross3(w, cross3(w, r))
        return FrameMotion(Rc @ c.grasp_rotation, np.asarray(m.client_position, float) + r,
                           np.concatenate([v, w]), np.concatenate([a, dw]))

    def stack_momentum(self, m: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The phase model's linear momentum from a measurement (not part of the control law: the
        on/off thrusters' momentum dump reads it, actuation/dump.py): ``(p, R_WB, c)`` with ``p``
        the total linear momentum (N s, world axes; post-grasp: servicer and client as grasped,
        eq. 6's model), ``R_WB`` the base attitude and ``c`` the model's centre of mass from the
        base origin (m, base axes)."""
        q, v = self._checked_state(m)
        model = (self._dyn_sc if self.phase == POST_GRASP else self._dyn_s).servicer.model
        if self._com_data is None or self._com_data[0] is not model:
            self._com_data = (model, model.createData())
        data = self._com_data[1]
        pin.centerOfMass(model, data, q, v)
        R = rotation_from_quat_xyzw(m.base_quaternion)
        c = R.T @ (np.asarray(data.com[0]) - np.asarray(m.base_position, float))
        return data.mass[0] * np.asarray(data.vcom[0]), R, c

    def client_state_from_servicer(self, q: np.ndarray, v: np.ndarray, t_s) -> tuple[np.ndarray, np.ndarray]:
        """Post-grasp: client ``(q_c, v_c)`` from the servicer state, ``v_c = J_c^-1 J_e v_s`` (eq. 4)."""
        return client_state_from_ee(pin.SE3(t_s.ee_rotation, t_s.ee_position), t_s.Je @ v, self._ee_T_client)

    # ----------------------------------------------------------------------------------------
    def step(self, m: Measurement) -> Command:
        """One control step: the Algorithm of the paper. Returns the actuator command.

        Guard: a measurement with the wrong sizes, NaN or inf, or a non-unit quaternion, and a
        command that is not finite or exceeds ``max_generalized_force``, give the *safe command*
        (:meth:`safe_actuation`: thrusters and wheels off, joints damped) instead; the fault is
        named in ``info.fault`` and counted in ``faults``. With ``strict=True`` a bad
        measurement raises :class:`~orbitgrasp.errors.ControllerInputError` instead.
        """
        try:
            q, v = self._checked_state(m)
        except ControllerInputError as exc:
            if self.config.strict:
                raise
            return self._fault(m, f"bad measurement: {exc}")
        try:
            cmd = self._step(m, q, v)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
            return self._fault(m, f"controller error: {type(exc).__name__}: {exc}")
        G = cmd.generalized()
        if not np.abs(G).max() <= self.config.max_generalized_force:  # (False for NaN too)
            return self._fault(m, "unbounded actuation")
        self._last_good = m
        return cmd

    def _fault(self, m: Measurement, why: str) -> Command:
        self.faults += 1
        if self.faults <= 5 or self.faults % 1000 == 0:
            log.warning("controller fault #%d at t = %s: %s; safe command", self.faults, getattr(m, "t", "?"), why)
        info = StepInfo(phase=self.phase, joint_error=np.zeros(self.n), fault=why, ref=self.info.ref)
        info.ee_position, info.ee_rotation = self.info.ee_position, self.info.ee_rotation
        self.info = info
        dq = np.asarray(getattr(m, "joint_velocities", np.zeros(self.n)), dtype=float)
        v = np.zeros(6 + self.n + self.r)
        if dq.shape == (self.n,):
            v[6 : 6 + self.n] = np.where(np.isfinite(dq), dq, 0.0)
        return Command.from_generalized(self.safe_actuation(v), self.n)

    def set_thruster_torque_limits(self, tau_b_max) -> None:
        """Change tau_b,max of eq. (25) at run time (e.g. a failed thruster axis: limit 0)."""
        self.torque_qp.tau_b_max = np.asarray(tau_b_max, dtype=float)

    def _step(self, m: Measurement, q: np.ndarray, v: np.ndarray) -> Command:
        cfg = self.config
        if self.steps == 0:
            check_sampling_stability(self._dyn_s.evaluate(q, v), cfg.approach.K_De, cfg.control_period, "approach")
        if self._ee_traj is None and self.phase == APPROACH and self._user_reference is None:
            self._start_approach(m, q)
        if m.grasped and self.phase == APPROACH:
            self._start_post_grasp(m, q)
        post = self.phase == POST_GRASP
        gains = cfg.post_grasp if post else cfg.approach
        k = 1 if post else 0
        n, r = self.n, self.r
        ref = self.reference(m.t, m)
        if self._core is not None:
            return self._step_compiled(q, v, m, post, ref)

        # Require: rigid-body terms of the phase's model (eq. 1 or eq. 6).
        t_s = self._dyn_s.evaluate(q, v)
        t_phase = self._dyn_sc.evaluate(q, v) if post else t_s
        # Steps 1-3: coordinates, decoupling, task-coordinate dynamics (eqs. 9-14).
        pc = projected_coordinates(t_phase, n, r)
        pd = projected_dynamics(t_phase, pc, v)
        # Step 4: nominal law (eq. 15).
        v_e = t_phase.Je @ v
        err = task_errors(ref, t_phase.ee_rotation, t_phase.ee_position, v_e, m.joint_positions, m.joint_velocities)
        K_Pn = _diag(gains.K_Pn)
        if gains.K_Dn is None:
            K_Dn = double_diagonalization_damping(pc.Lambda_n, K_Pn, gains.dd_ratio)
            if gains.dd_scale is not None:
                s = np.sqrt(np.asarray(gains.dd_scale, float))
                K_Dn = s[:, None] * K_Dn * s[None, :]
        else:
            K_Dn = _diag(gains.K_Dn)
        K_Pe = _diag(gains.K_Pe)
        Fp = nominal_wrench(pd.Lambda_task, pd.mu_task, ref, err, K_Pe, _diag(gains.K_De), K_Pn, K_Dn, r)
        self._integral.add(post, err.dx_e, Fp[:6])  # T1's integral term, if any (law.TaskIntegral)
        F_e_nom = Fp[:6].copy()
        Gamma_mu = pc.JN.T @ pd.F_mu
        if cfg.variant == "parallel-posture" and post:  # joint PD in parallel with T1, not projected
            Gamma_T2 = np.zeros(6 + n + r)
            Gamma_T2[6 : 6 + n] = K_Pn @ err.q_err + K_Dn @ err.dq_err
        else:
            Gamma_T2 = pc.Jbar_n.T @ Fp[6 : 6 + n]
        if gains.base_damping is not None and np.any(np.asarray(gains.base_damping) > 0):
            # Damping of the base twist in the dynamically consistent nullspace of T1 (HIL).
            Jpinv = pc.JN_inv[:, :6]
            g = np.zeros(6 + n + r)
            g[:6] = -np.asarray(gains.base_damping, float) * v[:6]
            Gamma_T2 = Gamma_T2 + g - t_phase.Je.T @ (Jpinv.T @ g)

        info = StepInfo(phase=self.phase, joint_error=err.q_err.copy(), ref=ref)
        # Step 5-7: interaction-force limitation (eqs. 19-22), post-grasp only.
        F_e = F_e_nom
        if post:
            Gamma_other = Gamma_mu + Gamma_T2 + pc.Jbar_r.T @ Fp[6 + n :]
            qc, vc = self.client_state_from_servicer(q, v, t_s)
            t_c = self._client_dyn.evaluate(qc, vc)
            if self._set_bodies is not None:  # eq. (19) for every client of the set's cover
                S, f = constraint_wrench_maps(t_s, Gamma_other, v, self._ee_T_client, self._set_bodies)
            else:
                S, f = constraint_wrench_map(t_s, t_c, Gamma_other, v, vc)
            if cfg.force_qp:
                res = self.force_qp.solve(F_e_nom, S, f, t_phase.ee_rotation, v_e, err.E @ (K_Pe @ err.dx_e))
                F_e = res.x
                info.force_qp_ok, info.force_qp_active = res.ok, res.active
        # Step 8: torque redistribution (eqs. 23-25).
        Gamma_bar = t_phase.Je.T @ F_e + Gamma_T2 + Gamma_mu
        F_r = Fp[6 + n :]
        if cfg.torque_qp and r > 0:
            speed = None
            if cfg.wheel_speed_max is not None:
                # wheel acceleration without F_r: [M^-1 (Gamma_bar - C v)]_r; F_r adds M_rr^-1 F_r
                a0 = np.linalg.solve(t_phase.M, Gamma_bar - t_phase.C @ v)[6 + n :]
                speed = (m.wheel_velocities, a0, pc.Lambda_r, np.asarray(cfg.wheel_speed_max, float), cfg.wheel_speed_horizon)
            res = self.torque_qp.solve(Gamma_bar, pc.Jbar_r, cfg.Q_tau_b[k], cfg.Q_tau_r[k], F_r, speed=speed)
            F_r = res.x
            info.torque_qp_ok, info.torque_qp_active = res.ok, res.active
        # Step 9: Gamma of eq. (16) with F_e*, F_r*.
        Gamma = Gamma_bar + pc.Jbar_r.T @ F_r
        if cfg.variant == "free-floating" and not post:
            Gamma = free_floating_torques(t_s, n, ref, err, v)

        if post:  # the controller's own estimate of the interface wrench, eq. (5)
            Fc = constraint_wrench(t_s, t_c, Gamma, v, vc)
            R = t_s.ee_rotation
            info.F_c_estimate = np.concatenate([R.T @ Fc[:3], R.T @ Fc[3:]])
        info.manipulability = manipulability(t_s.Je, n)
        info.ee_position = t_s.ee_position.copy()
        info.ee_rotation = t_s.ee_rotation.copy()
        info.position_error = float(np.linalg.norm(err.dx_e[:3]))
        info.orientation_error = rotation_angle(ref.R_e @ t_s.ee_rotation.T)
        info.F_e_nominal, info.F_e = F_e_nom, np.asarray(F_e).copy()
        self.info = info  # (step() checks Gamma before it leaves the controller)
        self.steps += 1
        return Command.from_generalized(Gamma, n)

    def _configure_core(self) -> None:
        """Hand the core what does not change per step: both phases' gains, the torque QP's data."""
        core, cfg, n = self._core, self.config, self.n
        if self._set_bodies is not None:
            self.set_client_set(self._set_bodies)
        for post, g in ((False, cfg.approach), (True, cfg.post_grasp)):
            K_Pn = np.asarray(g.K_Pn, float)
            if K_Pn.shape != (n,):
                raise GainError(f"K_Pn: expected {n} values")
            core.set_gains(
                post, np.asarray(g.K_Pe, float), np.asarray(g.K_De, float), K_Pn,
                np.zeros((0, 0)) if g.K_Dn is None else _diag(g.K_Dn), float(g.dd_ratio),
                np.zeros(0) if g.dd_scale is None else np.asarray(g.dd_scale, float),
                np.zeros(6) if g.base_damping is None else np.asarray(g.base_damping, float),
                cfg.variant == "parallel-posture",
            )
        if self._integral_on():  # T1's integral term (csrc/integral.hpp; an older core without it raises here)
            core.set_integral(*self._integral.K_I, float(cfg.control_period))
        tq, wmax, r = self.torque_qp, cfg.wheel_speed_max, self.r
        if r == 0:  # no wheels (locked): T3 and the torque QP are empty
            return
        core.set_torque_qp(np.asarray(cfg.Q_tau_b, float), np.asarray(cfg.Q_tau_r, float),
                           np.where(np.isfinite(tq.wheel_torque_max), tq.wheel_torque_max, 0.0),
                           [int(j) for j in tq.wheel_rows], wmax is not None,
                           np.zeros(r) if wmax is None else np.asarray(wmax, float),
                           float(cfg.wheel_speed_horizon), tq.TIKHONOV)

    def _integral_on(self) -> bool:
        return self._integral.on(False) or self._integral.on(True)

    def _step_compiled(self, q, v, m: Measurement, post: bool, ref: TaskReference) -> Command:
        """Steps 1-9 on the compiled core (same equations as the reference path of :meth:`_step`;
        the QPs and their fallbacks are the same objects)."""
        cfg, core, n, r = self.config, self._core, self.n, self.r
        core.nominal(q, v, post, ref.R_e, ref.p_e, ref.v_e, ref.a_e, ref.q_n, ref.dq_n, ref.ddq_n)
        F_e, f_ok, f_active = core.F_e_nom, True, False
        if post and cfg.force_qp:  # steps 5-7, eqs. (19) to (22)
            res = self.force_qp.solve_on_core(core, _FORCE_MODELS[self.force_qp.model])
            F_e, f_ok, f_active = res.x, res.ok, res.active
        F_r, t_ok, t_active = core.Fp[6 + n :].copy(), True, False
        tq = self.torque_qp
        core.torque_problem(F_e, tq.tau_b_max)
        if cfg.torque_qp and r > 0:  # step 8, eqs. (23) to (25)
            G = core.Gamma_bar
            res = tq.solve_problem(core.tH, core.tg, core.tC, core.tl, core.tu, core.Bt, G[3:6], G[6 + n :], F_r, core.tV)
            F_r, t_ok, t_active = res.x, res.ok, res.active
        core.finish(F_r)  # step 9, eq. (16)
        return self.finish_compiled_step(post, ref, F_e, f_ok, f_active, t_ok, t_active)

    def finish_compiled_step(self, post: bool, ref: TaskReference, F_e, force_ok: bool, force_active: bool,
                             torque_ok: bool, torque_active: bool) -> Command:
        """``info`` and the command of a step the compiled core has just computed (here, or in
        the compiled mission loop: :mod:`orbitgrasp.fastloop`); counts the step."""
        core = self._core
        self.info = self.compiled_info(post, ref, F_e, force_ok, force_active, torque_ok, torque_active,
                                       core.ee_position, core.ee_rotation, core.q_err, core.F_e_nom, core.F_c_est,
                                       core.dx_e, core.manipulability(), core.orientation_error(ref.R_e))
        self.steps += 1
        return Command.from_generalized(core.Gamma, self.n)

    def compiled_info(self, post: bool, ref: TaskReference, F_e, force_ok, force_active, torque_ok, torque_active,
                      ee_position, ee_rotation, q_err, F_e_nom, F_c_est, dx_e, manipulability: float,
                      orientation_error: float) -> StepInfo:
        """The :class:`StepInfo` of a compiled step from the core's outputs of that step (now:
        :meth:`finish_compiled_step`; or as the compiled loop wrote them into a log row:
        fastloop.CompiledLoop._row). Every array is new."""
        info = StepInfo(self.phase, np.array(ee_position, dtype=float), np.array(ee_rotation, dtype=float), ref,
                        joint_error=np.array(q_err, dtype=float), F_e_nominal=np.array(F_e_nom, dtype=float),
                        F_c_estimate=_ZERO6)
        info.force_qp_ok, info.force_qp_active = bool(force_ok), bool(force_active)
        info.torque_qp_ok, info.torque_qp_active = bool(torque_ok), bool(torque_active)
        if post:
            info.F_c_estimate = np.array(F_c_est, dtype=float)
        info.manipulability = manipulability
        dx = dx_e
        info.position_error = math.sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2])
        info.orientation_error = orientation_error
        info.F_e = np.array(F_e, dtype=float)
        return info

    def safe_actuation(self, v: np.ndarray) -> np.ndarray:
        """The documented safe command: thrusters and wheels off, joints damped
        (``safe_joint_damping``, 1 Nms/rad by default)."""
        Gamma = np.zeros(6 + self.n + self.r)
        Gamma[6 : 6 + self.n] = -self.config.safe_joint_damping * v[6 : 6 + self.n]
        return Gamma


def largest_damping(K_De, rho: float, limit: float = 2.0) -> str:
    """The end-effector damping ``K_De`` scaled to the sampling limit ``rho = limit`` (``rho`` is
    linear in ``K_De``: ``rho(s K_De) = s rho(K_De)``), formatted as a list."""
    s = limit / rho if rho > 0 else math.inf
    return "[" + ", ".join(f"{x:.4g}" for x in np.asarray(K_De, float) * s) + "]"


def check_sampling_stability(terms, K_De, dt: float, phase: str, hard: bool = True) -> float:
    """Check the end-effector damping against the sampling period; return ``rho``.

    Under a zero-order hold, pure damping ``Lambda_ee dv/dt = -K_De v`` is stable only if every
    eigenvalue of ``Lambda_ee^-1 K_De`` is below ``2 / dt``. With ``rho = dt lambda_max``:
    ``rho >= 2`` raises :class:`~orbitgrasp.errors.GainError` (the loop would diverge within
    milliseconds; give the end effector a tool of realistic inertia or lower K_De); ``rho > 1``
    logs a warning (sign-alternating ringing).
    """
    MinvJT = np.linalg.solve(terms.M, terms.Je.T)
    Lambda_inv = terms.Je @ MinvJT
    lam = float(np.max(np.real(np.linalg.eigvals(Lambda_inv @ np.diag(np.asarray(K_De, float))))))
    rho = lam * dt
    if rho >= 2.0 and not hard:
        log.error("%s: dt * max eig(Lambda_ee^-1 K_De) = %.2f >= 2: the end-effector loop may diverge", phase, rho)
    elif rho >= 2.0:
        raise GainError(
            f"{phase}: K_De is too stiff for the control period: dt * max eig(Lambda_ee^-1 K_De) = {rho:.2f} >= 2; "
            "the end effector is too light (add a tool body) or K_De too large: the largest K_De that passes at "
            f"dt = {dt:g} s is below {largest_damping(K_De, rho)} (K_De x 2/rho; x 1/rho for no ringing)"
        )
    if rho > 1.0:
        log.warning("%s: dt * max eig(Lambda_ee^-1 K_De) = %.2f > 1: the end-effector loop will ring", phase, rho)
    return rho


def _relative_motion(orbit):
    """The approach's client-motion model in orbit (``[orbit] predict_relative_motion``): the
    Clohessy-Wiltshire motion in the free-falling world frame, or None (uniform)."""
    if orbit is None or not orbit.predict_relative_motion:
        return None
    from ..orbit.relative_motion import CWRelativeMotion

    return functools.partial(CWRelativeMotion, orbit)


def _client_uncertainty(scenario) -> ClientUncertainty | None:
    """The SI uncertainty set of ``[client.uncertainty]`` (checked: every vertex is a rigid
    body), or None; ``force_model = "robust-set"`` needs one."""
    spec = scenario.spec
    u = spec.client.uncertainty
    if u is None:
        if spec.qp.force_model == "robust-set":
            raise ScenarioError(scenario.source, "qp.force_model",
                                "'robust-set' needs the client's uncertainty set: a [client.uncertainty] table")
        return None
    try:
        cu = u.resolve(scenario.client)
        cu.cover(scenario.client.body)
    except DescriptionError as exc:
        raise ScenarioError(scenario.source, "client.uncertainty", str(exc)) from None
    return cu


def _identification(scenario) -> IdentificationConfig | None:
    """``[client.identification]`` as an :class:`IdentificationConfig` (the F/T noise from
    ``[sensors]``), or None."""
    spec = scenario.spec
    idn = spec.client.identification
    if idn is None or not idn.enabled:
        return None
    from ..sensing.identification import ConfidenceRule

    return IdentificationConfig(
        period=1.0 / idn.rate_hz, settle_time=idn.settle_time_s, tare_time=idn.tare_time_s,
        excitation=math.radians(idn.excitation_deg), excitation_time=idn.excitation_time_s,
        estimate_period=idn.estimate_period_s,
        blend_time=idn.blend_time_s, set_sigma=idn.set_sigma,
        rule=ConfidenceRule(idn.mass_rel_std, idn.com_std_m, idn.inertia_rel_std),
        force_noise_N=spec.sensors.force_noise_N, torque_noise_Nm=spec.sensors.torque_noise_Nm,
        # (flight-like sensing: the client's twist comes from a filter, not white noise: no free-motion CoM)
        pre_grasp_com=idn.pre_grasp_com and spec.sensors.flight is None,
        client_velocity_noise=spec.sensors.client_velocity_noise_m_s,
        client_rate_noise=math.radians(spec.sensors.client_rate_noise_deg_s),
        client_attitude_noise=math.radians(spec.sensors.client_attitude_noise_deg),
        client_rate_scale=spec.sensors.client_rate_scale,
    )


def config_from_scenario(scenario, **overrides) -> ControllerConfig:
    """The :class:`ControllerConfig` of a scenario (Table II), with field overrides."""
    s = scenario.spec

    def phase(g) -> PhaseGains:
        return PhaseGains(
            K_Pe=g.K_Pe, K_De=g.K_De, K_Pn=g.K_Pn, K_Dn=g.K_Dn, dd_ratio=g.dd_ratio,
            dd_scale=g.dd_scale, base_damping=g.base_damping, K_Ie=g.K_Ie,
        )

    wt = np.array([w.torque_limit for w in scenario.servicer.wheels])
    cfg = dict(
        approach=phase(scenario.gains_approach),
        post_grasp=phase(scenario.gains_post),
        approach_time=scenario.approach_time,
        q_grasp=scenario.q_grasp,
        q_safe=scenario.q_safe,
        F_c_max=np.array(s.qp.F_c_max),
        # eq. (25): with on/off thrusters, no more than their attainable box (scenario.py)
        tau_b_max=np.array(s.qp.tau_b_max_Nm) if scenario.thruster_torque_box is None
        else np.minimum(s.qp.tau_b_max_Nm, scenario.thruster_torque_box),
        force_qp=s.qp.force,
        force_model=s.qp.force_model,
        client_uncertainty=_client_uncertainty(scenario),
        identification=_identification(scenario),
        torque_qp=s.qp.torque,
        Q_tau_b=(s.qp.approach_Q_tau_b, s.qp.post_grasp_Q_tau_b),
        Q_tau_r=(s.qp.approach_Q_tau_r, s.qp.post_grasp_Q_tau_r),
        prediction_horizon=s.simulation.duration_s + 10.0,
        wheel_torque_max=wt,
        control_period=s.simulation.control_period_s,
        wheel_speed_max=np.array([w.speed_limit for w in scenario.servicer.wheels]) if s.qp.wheel_speed_constraint else None,
        wheel_speed_horizon=s.qp.wheel_speed_horizon_s,
        relative_motion=_relative_motion(s.orbit),
    )
    cfg.update(overrides)
    return ControllerConfig(**cfg)
