"""The plant in Basilisk: servicer and client as one Basilisk ``MJScene`` (Basilisk's embedded
MuJoCo), integrated by Basilisk (RK4 or RK2, one step per control period), driven through Basilisk
messages.

It implements :class:`orbitgrasp.plants.interface.Plant` with the physics of
:class:`orbitgrasp.plants.mujoco.MujocoPlant` and the same scene description:

* **Scene.** The MJCF text is the MuJoCo plant's (:func:`orbitgrasp.model.mjcf.build_mjcf`, the
  same arguments), with one change, the grasp weld (see below). Basilisk integrates the state
  itself (``svIntegratorRK4``, or ``svIntegratorRK2`` with ``integrator="RK2"``: the scenario's
  ``[simulation] basilisk_integrator``; the control period as its step) and calls MuJoCo's forward
  dynamics, so the MJCF ``<option integrator>``/``timestep`` are not used. Zero gravity, no
  contacts, as in the MuJoCo plant.
* **Actuation.** The thruster wrench ``[f_b; tau_b]`` (base axes, about B's origin) is a
  Basilisk force-torque actuator on the site ``base`` (at B's origin, axes of B), fed by a
  ``ForceAtSiteMsg`` and a ``TorqueAtSiteMsg``; every arm joint and wheel has a joint actuator
  (``addJointSingleActuator``, gear 1, N m) fed by a ``SingleActuatorMsg``. The command is
  clipped exactly as the MuJoCo plant clips it (:meth:`MujocoPlant.apply`, called on the mirror
  below) and held for one control period.
* **Grasp.** Basilisk can switch an equality on at run time (``MJEquality.setActive``) but cannot
  set a weld's relative pose then (it is fixed when the model compiles). The MuJoCo plant welds
  the client at the relative pose it has at the capture instant. Here the weld between the last
  link and the client is compiled with the relative pose of the **predicted** capture, E = G
  (the definition of capture, ``docs/conventions.md``): ``link_T_C = link_T_E (C_T_G)^-1``
  from the ``ee`` site and the client's grasp frame (:func:`capture_relative_pose`), with the
  MuJoCo plant's anchor (the client's origin), solref and solimp. At capture the two frames
  coincide within the capture tolerance (SIM: 1e-7 m), so activating the weld pulls them
  together by at most that tolerance (1 cm, 2 deg by default) through the weld's stiff,
  overdamped constraint (``weld_time_constant``, ``weld_damping_ratio``); with a residual of
  zero it is the MuJoCo plant's constraint exactly. (A weld between the *sites* ``ee`` and
  ``grasp`` holds the same frames together, but MuJoCo then measures the constraint at the grasp
  point rather than at the client's CoM, which changes the soft constraint's transient: on SIM
  the first post-grasp wrench samples differed threefold from the MuJoCo plant's.)
* **Wrist wrench.** ``MJJointReactionForces`` gives MuJoCo's joint-space constraint force
  ``qfrc_constraint`` at the end of each Basilisk step; its client free-joint block is mapped to
  the wrench on the end effector by the MuJoCo plant's :meth:`MujocoPlant.interface_wrench`
  (world force at the client CoM and client-axes torque -> moved to E's origin, reaction, E
  axes). At the capture instant itself the constraint force of the just-activated weld is not yet
  computed by Basilisk (its next step does): that one sample is MuJoCo's evaluation of the
  relative-pose weld at the same state (the mirror's :meth:`MujocoPlant.close_grasp`).
* **Ground truth.** Basilisk's Python wrapper exposes no ``mjData`` (no object velocities,
  momenta, geometry distances). A *mirror* -- a :class:`~orbitgrasp.plants.mujoco.MujocoPlant` of the same
  description, never stepped -- is set to Basilisk's ``qpos``/``qvel`` after each step
  (``mj_forward``) and answers :meth:`measure`, :meth:`capture_check`, :meth:`momentum`,
  :meth:`body_poses`, :meth:`base_client_distance` with the MuJoCo plant's own code (one
  implementation of each read-out). The state message's ``qpos``/``qvel`` use MuJoCo's layout
  (free joints ``[p; quat w x y z]``, ``[v world; w body]``).
* **Orbit** (optional, ``orbit=OrbitSpec``). Basilisk's ``NBodyGravity`` applies the central
  body's point-mass gravity at the CoM of every body of the scene, whose frame is then the
  central body's inertial frame (ECI). The scenario's world frame W becomes a **free-falling,
  non-rotating frame**: its origin moves on the reference orbit ``r_ref(t)`` (the servicer's
  orbit at the epoch, Keplerian, :meth:`~orbitgrasp.orbit.config.OrbitSpec.state_vectors`), its
  axes are ECI's. Bodies start at ``r_ref(0) + p_W`` with ``v_ref(0) + v_W``; the mirror, the
  measurements and the logs are in W (``p_W = p - r_ref(t)``, ``v_W = v - v_ref(t)``), so the
  controller sees only what the orbit changes relative to that frame: the tidal (differential)
  gravity and the gravity-gradient torques. ``NBodyGravity`` applies no gravity-gradient torque;
  it is added on every body (:func:`~orbitgrasp.orbit.gravity_gradient.gravity_gradient_torque`
  with the body's inertia, at its CoM, a torque actuator on the body's origin site), computed
  from the state every ``GRAVITY_GRADIENT_PERIOD`` (10 ms) and held in between (it changes on the
  time scale of the orbit and of the attitude, much longer).

Two ways to drive it: :meth:`step` (the :class:`~orbitgrasp.plants.interface.Plant` protocol,
one ``ExecuteSimulation`` per control period), or flight software inside Basilisk's scheduler
(:meth:`add_flight_software` before :meth:`reset`, then :meth:`run_until`; the flight-software
process runs after the dynamics process at every tick, so it sees the state of the same instant:
see :mod:`orbitgrasp.plants.basilisk_mission`).

Requires the optional extra ``basilisk`` (PyPI ``bsk`` 2.12); without it, constructing a
:class:`BasiliskPlant` raises :class:`~orbitgrasp.errors.BasiliskUnavailableError`.
"""

from __future__ import annotations

import ctypes
import logging
import math
import xml.etree.ElementTree as ET
from itertools import chain

import mujoco
import numpy as np

from ..errors import BasiliskUnavailableError, PlantDivergedError
from ..model.description import ClientDescription, ServicerDescription
from .mujoco import CaptureCheck, MujocoPlant
from ..spatial import quat_xyzw_from_rotation, quat_xyzw_to_wxyz

log = logging.getLogger(__name__)

NS = 1_000_000_000  # Basilisk's clock counts nanoseconds
DYNAMICS_PROCESS_PRIORITY = 200  # higher runs first at a tick: the dynamics, then ...
FSW_PROCESS_PRIORITY = 100  # ... the flight software sees the state of the same instant
# s: the gravity-gradient torques are held this long (they change with the orbit, 95 min, and
# the attitude: a client spinning at 3 deg/s turns 0.03 deg in 10 ms, a relative change of 1e-3)
GRAVITY_GRADIENT_PERIOD = 0.01
VIZARD_PROCESS_PRIORITY = 50  # the Vizard recorder, after the flight software


def _basilisk():
    """Basilisk's modules, or :class:`BasiliskUnavailableError` with the install command."""
    try:
        from Basilisk.architecture import messaging
        from Basilisk.simulation import MJJointReactionForces, svIntegrators
        from Basilisk.simulation import mujoco as bsk_mujoco
        from Basilisk.utilities import SimulationBaseClass
    except ImportError as exc:  # (bsk is an optional extra)
        raise BasiliskUnavailableError(
            f"Basilisk is not installed ({exc}); install the optional extra: pip install -e \".[basilisk]\""
        ) from exc
    return messaging, MJJointReactionForces, svIntegrators, bsk_mujoco, SimulationBaseClass


def require_basilisk() -> None:
    """Raise :class:`BasiliskUnavailableError` (with the install command) unless Basilisk imports."""
    _basilisk()


def capture_relative_pose(servicer: ServicerDescription, client: ClientDescription) -> tuple[np.ndarray, np.ndarray]:
    """Pose ``(R, p)`` of the client frame C in the last link's frame at the predicted capture,
    E = G: ``link_T_C = link_T_E (C_T_G)^-1``, so ``R = R_E R_G^T`` and ``p = p_E - R g``
    (``link_T_E``: the ``ee`` site on the last link; ``C_T_G``: the grasp frame on the client)."""
    R = servicer.arm.ee_rotation @ client.grasp_rotation.T
    return R, servicer.arm.ee_translation - R @ client.grasp_translation


def weld_at_predicted_capture(xml: str, servicer: ServicerDescription, client: ClientDescription, weld: str = "grasp") -> str:
    """``xml`` with the weld equality ``weld`` given the relative pose of the predicted capture
    (:func:`capture_relative_pose`; MJCF ``relpose``, anchor at the client's origin as the MuJoCo
    plant's :meth:`~orbitgrasp.plants.mujoco.MujocoPlant.close_grasp` sets it at run time; see the
    module docstring: Basilisk cannot set a weld's relative pose at run time)."""
    root = ET.fromstring(xml)
    el = root.find(f"./equality/weld[@name='{weld}']")
    if el is None:
        raise ValueError(f"the scene has no weld equality named {weld!r}")
    R, p = capture_relative_pose(servicer, client)
    q = quat_xyzw_to_wxyz(quat_xyzw_from_rotation(R))
    el.set("anchor", "0 0 0")
    el.set("relpose", " ".join(f"{float(x):.17g}" for x in np.concatenate([p, q])))
    return ET.tostring(root, encoding="unicode")


def without_tool_handle_contact(xml: str) -> str:
    """``xml`` with the handle's ``TOOL`` affinity bit cleared: the grasp pair's exemption of the
    MuJoCo plant (:meth:`~orbitgrasp.plants.mujoco.MujocoPlant.update_grasp_exemption`) for good.
    The MuJoCo plant switches the tool-handle contact off inside the grasp envelope and after the
    latch closes; Basilisk compiles the scene once, so its scene never has that contact (the
    mirror's monitor still reports a tool-handle overlap outside the envelope as an unplanned
    contact, which ends the mission with ``on_collision = "stop"``, the default)."""
    from ..model.mjcf import TOOL

    root = ET.fromstring(xml)
    for g in root.iter("geom"):
        if g.get("name") == "handle" and g.get("conaffinity") is not None:
            g.set("conaffinity", str(int(g.get("conaffinity")) & ~TOOL))
    return ET.tostring(root, encoding="unicode")


def _doubles(address: int, k: int) -> np.ndarray:
    """The ``k`` doubles at ``address`` (a Basilisk message payload) as a numpy array: a view,
    written and read in place."""
    return np.ctypeslib.as_array((ctypes.c_double * k).from_address(address))


_PTR, _LONG = ctypes.c_void_p, ctypes.c_int64


def _vector_at(address: int) -> tuple[int, int]:
    """``(data address, size)`` of the C++ ``std::vector<double>`` at ``address`` (GCC's layout:
    begin, end, end of storage)."""
    begin, end = _PTR.from_address(address).value or 0, _PTR.from_address(address + 8).value or 0
    return begin, (end - begin) // 8 if end >= begin and begin % 8 == 0 and end % 8 == 0 else -1


def _column_at(address: int) -> tuple[int, int]:
    """``(data address, size)`` of the dynamic Eigen column (``VectorXd``) at ``address``."""
    return _PTR.from_address(address).value or 0, _LONG.from_address(address + 8).value


class _InPlace:
    """Basilisk's per-tick message traffic through the payloads' memory
    (``Message.getPayloadAddress``) instead of SWIG's per-call wrappers: the command payloads
    written in place (a subscriber reads its author's payload), the state (two Eigen columns)
    and the constraint forces (one ``std::vector`` of the reactions payload) copied with
    ``memmove``. Each part is checked against the SWIG path before it is used (sizes first, then
    the values: :meth:`BasiliskPlant._check_in_place`); a part that does not check out keeps the
    SWIG path (logged)."""

    def __init__(self):
        self.commands = None  # [force (3), torque (3), one (1) per joint and wheel]: views
        self.gravity_gradient = None  # one view (3) per body
        self.state = None  # the state payload's address
        self.reactions = None  # (the reactions payload's address, the constraint forces' offset)


def _gravity_gradient_batch():
    """The compiled core's ``gravity_gradient_batch`` (csrc/orbit.hpp), or None (numpy then)."""
    from ..control import compiled

    return getattr(compiled._core, "gravity_gradient_batch", None)


def _rotation_from_quat_wxyz(q) -> np.ndarray:
    """The rotation matrix of MuJoCo's unit quaternion ``[w, x, y, z]``."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, float))
    return R.reshape(3, 3)


def mrp_from_rotation(R: np.ndarray) -> np.ndarray:
    """Modified Rodrigues parameters ``sigma = e tan(theta / 4)`` of the body-to-world rotation
    ``R`` (Basilisk's attitude ``sigma_BN``), the short one (``|sigma| <= 1``)."""
    x, y, z, w = quat_xyzw_from_rotation(R)  # w >= 0
    return np.array([x, y, z]) / (1.0 + w)


class BasiliskPlant:
    """Basilisk simulation of servicer and client (see the module docstring).

    The arguments are those of :class:`~orbitgrasp.plants.mujoco.MujocoPlant` (``substeps`` and the
    MuJoCo integrator do not apply: Basilisk's integrator takes one step per control period),
    and ``integrator``: Basilisk's, ``"RK4"`` or ``"RK2"`` (second-order Runge-Kutta: 2 forward evaluations per
    step instead of 4; on SIM the two fly the mission within the engine-parity tolerances of the
    MuJoCo plant: README, Basilisk and orbit).
    """

    def __init__(
        self,
        servicer: ServicerDescription,
        client: ClientDescription,
        control_period: float = 1e-3,
        thruster_force_limit=(np.inf,) * 3,
        thruster_torque_limit=(np.inf,) * 3,
        weld_time_constant: float = 0.003,
        weld_damping_ratio: float = 5.0,
        grasp_envelope: float = 0.15,
        orbit=None,
        gravity_gradient: bool = True,
        integrator: str = "RK4",
    ):
        messaging, reactions, integrators, bsk_mujoco, base_class = _basilisk()
        self._messaging = messaging
        self.servicer_desc, self.client_desc = servicer, client
        self.n, self.r = servicer.n, servicer.r
        self.control_period = float(control_period)
        self._dt_ns = int(round(control_period * NS))
        if abs(self._dt_ns - control_period * NS) > 1e-6 * control_period * NS:
            raise ValueError(f"the control period {control_period} s is not a whole number of nanoseconds")
        # the mirror: the MuJoCo plant of the same description, for the read-outs (never stepped)
        self.mirror = MujocoPlant(
            servicer, client, control_period=control_period, integrator="RK4",
            thruster_force_limit=thruster_force_limit, thruster_torque_limit=thruster_torque_limit,
            weld_time_constant=weld_time_constant, weld_damping_ratio=weld_damping_ratio, grasp_envelope=grasp_envelope,
        )
        self.xml = without_tool_handle_contact(weld_at_predicted_capture(self.mirror.xml, servicer, client))

        self.sim = base_class.SimBaseClass()
        dyn = self.sim.CreateNewProcess("dynamics", DYNAMICS_PROCESS_PRIORITY)
        dyn.addTask(self.sim.CreateNewTask("dynamics", self._dt_ns))
        self.scene = bsk_mujoco.MJScene(self.xml)
        if integrator not in ("RK4", "RK2"):
            raise ValueError(f"Basilisk's integrator must be 'RK4' or 'RK2', not {integrator!r}")
        self.integrator = integrator
        self._integrator = getattr(integrators, f"svIntegrator{integrator}")(self.scene)  # (kept: the scene does not own it)
        self.scene.setIntegrator(self._integrator)
        self.scene.extraEoMCall = True  # output messages (state, forces) of the step's final state
        self.sim.AddModelToTask("dynamics", self.scene, 200)
        self.reactions = reactions.MJJointReactionForces()
        self.reactions.scene = self.scene
        self.sim.AddModelToTask("dynamics", self.reactions, 100)  # after the scene's step

        # actuators and their input messages (stand-alone messages written by apply())
        self._joint_msgs, self._joint_payloads = [], []
        for name in [j.name for j in servicer.arm.joints] + [w.name for w in servicer.wheels]:
            act = self.scene.addJointSingleActuator(f"motor_{name}", name)
            msg = messaging.SingleActuatorMsg()
            act.actuatorInMsg.subscribeTo(msg)
            self._joint_msgs.append(msg)
            self._joint_payloads.append(messaging.SingleActuatorMsgPayload())
        thr = self.scene.addForceTorqueActuator("thrusters", "base")
        self._force_msg, self._torque_msg = messaging.ForceAtSiteMsg(), messaging.TorqueAtSiteMsg()
        thr.forceInMsg.subscribeTo(self._force_msg)
        thr.torqueInMsg.subscribeTo(self._torque_msg)
        self._force_payload, self._torque_payload = messaging.ForceAtSiteMsgPayload(), messaging.TorqueAtSiteMsgPayload()
        # per-step message traffic without Basilisk's per-call helpers (msg.write adds an author
        # and msg.read a subscriber at every call; payload attributes go through a Python
        # __setattr__ check): one writer per message, one reader per output, SWIG's own setters
        from Basilisk.architecture.messaging import _SingleActuatorMsgPayload

        self._joint_writers = [m.addAuthor() for m in self._joint_msgs]
        self._set_input = _SingleActuatorMsgPayload.SingleActuatorMsgPayload_input_set
        self._force_writer, self._torque_writer = self._force_msg.addAuthor(), self._torque_msg.addAuthor()
        self._state_reader = messaging.MJSceneStateMsgReader()
        self._state_reader.subscribeTo(self.scene.stateOutMsg)
        self._reactions_reader = messaging.MJJointReactionsMsgReader()
        self._reactions_reader.subscribeTo(self.reactions.reactionForcesOutMsg)
        self._weld = self.scene.getEquality("grasp")
        self._in_place = _InPlace()  # (checked at reset and at the first grasped sync)
        # orbit: point-mass gravity on every body, the gravity-gradient torque per body
        self.orbit = orbit
        self._ref_cache = (None, None)  # (t, (r_ref, v_ref))
        self._circular = None
        if orbit is not None and orbit.eccentricity == 0.0:
            self._circular = (*orbit.state_vectors(0.0), orbit.mean_motion)
        self._mu = None if orbit is None else float(orbit.mu)
        self._gg_msgs, self._gg_payloads, self._gg_bodies = [], [], []
        self.gg_torques = np.zeros((0, 3))  # last gravity-gradient torques (N m, world axes), per body
        self.gg_peak = 0.0  # N m: the largest of them on any body so far
        if orbit is not None:
            from Basilisk.utilities import simIncludeGravBody

            self._grav_factory = simIncludeGravBody.gravBodyFactory()
            central = self._grav_factory.createEarth()  # (OrbitSpec.central_body is "earth")
            central.isCentralBody = True
            central.mu = orbit.mu  # orbitgrasp's value, the one of the reference orbit
            self._gravity = self._grav_factory.addBodiesTo(self.scene)
            if gravity_gradient:
                m = self.mirror.model
                for name in self.scene.getBodyNames():
                    act = self.scene.addTorqueActuator(f"gravity_gradient_{name}", f"{name}_origin")
                    msg = messaging.TorqueAtSiteMsg()
                    act.torqueInMsg.subscribeTo(msg)
                    self._gg_msgs.append(msg)
                    self._gg_payloads.append(messaging.TorqueAtSiteMsgPayload())
                    self._gg_bodies.append(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name))
                self.gg_torques = np.zeros((len(self._gg_bodies), 3))
                self._gg_writers = [m.addAuthor() for m in self._gg_msgs]
                self._gg_body_index = b = np.array(self._gg_bodies, dtype=int)
                # per body: the principal inertia (diagonal, kg m^2) and the rotation from its
                # principal axes to its frame's (MuJoCo's body_iquat), both constant
                self._gg_inertia = np.einsum("ki,ij->kij", m.body_inertia[b], np.eye(3))
                self._gg_iframe = np.array([_rotation_from_quat_wxyz(q) for q in m.body_iquat[b]])
                self._gg_principal = np.ascontiguousarray(m.body_inertia[b], dtype=float)
                self._gg_site = np.zeros((len(b), 3))
                self._gg_addresses = None  # (the in-place payloads' addresses, once checked)
        # the gravity-gradient torques are recomputed every GRAVITY_GRADIENT_PERIOD (held between)
        self._gg_every = max(1, int(round(GRAVITY_GRADIENT_PERIOD / self.control_period)))
        self._fsw_task = None
        self._initialized = False
        self._state_checked = False
        self._t_ns = 0
        self.grasped = False
        self._nq, self._nv = self.mirror.model.nq, self.mirror.model.nv

    # ----------------------------------------------------------------------------------------
    # flight software and the clock
    def add_flight_software(self, module, priority: int = 100) -> None:
        """Run ``module`` (a Basilisk ``SysModel``) at the control rate in a flight-software
        process that runs after the dynamics at every tick (it sees the state of that instant and
        its commands act from that instant on). Call before :meth:`reset`."""
        if self._initialized:
            raise RuntimeError("add_flight_software must be called before reset()")
        if self._fsw_task is None:
            fsw = self.sim.CreateNewProcess("fsw", FSW_PROCESS_PRIORITY)
            fsw.addTask(self.sim.CreateNewTask("fsw", self._dt_ns))
            self._fsw_task = "fsw"
        self.sim.AddModelToTask(self._fsw_task, module, priority)

    def enable_vizard(self, path, period: float = 0.05) -> None:
        """Record the run for Basilisk's Vizard viewer into the binary file ``path``: every body of
        the scene (base, arm links, wheels, client; world-parented bodies as spacecraft, the
        others as child spacecraft) with its box, capsule and cylinder geoms as shapes, every
        ``period`` seconds (Basilisk's ``vizSupport.enableUnityVisualization`` in a task of that
        rate after the dynamics). In orbit the positions are the central body's inertial frame
        and the Earth is in the file. Call before :meth:`reset`."""
        if self._initialized:
            raise RuntimeError("enable_vizard must be called before reset()")
        from Basilisk.utilities import vizSupport

        period_ns = int(round(period * NS))
        if period_ns <= 0 or period_ns % self._dt_ns:
            raise ValueError(f"the Vizard period {period} s must be a positive multiple of the control period")
        proc = self.sim.CreateNewProcess("vizard", VIZARD_PROCESS_PRIORITY)
        proc.addTask(self.sim.CreateNewTask("vizard", period_ns))
        if self.orbit is not None:
            self.scene._vizGravBodies = self._grav_factory.gravBodies  # (the Earth in the viewer)
        self._vizard = vizSupport.enableUnityVisualization(self.sim, "vizard", self.scene, saveFile=str(path))

    def run_until(self, t: float) -> None:
        """Let Basilisk's scheduler run every task up to time ``t`` (s) inclusive."""
        self._require_reset()
        self.sim.ConfigureStopTime(int(round(t * NS)))
        self.sim.ExecuteSimulation()

    # ----------------------------------------------------------------------------------------
    def reset(self, base_rotation, base_position, q_arm, client_rotation, client_position, client_twist_local):
        """Initial state (see :meth:`Plant.reset`). Basilisk takes initial states only after
        ``InitializeSimulation``, so this initializes the simulation; a Basilisk simulation
        starts once (time 0): a second reset raises ``RuntimeError`` (build a new plant)."""
        if self._initialized:
            raise RuntimeError("a BasiliskPlant is reset once (Basilisk's clock starts at 0): build a new plant")
        self.sim.InitializeSimulation()
        self._initialized = True
        scene = self.scene
        r0, v0 = self.reference_orbit(0.0)
        base = scene.getBody("base")
        base.setPosition(r0 + np.asarray(base_position, float))
        base.setAttitude(mrp_from_rotation(base_rotation))
        if self.orbit is not None:
            base.setVelocity(v0)
        for k, (joint, q) in enumerate(zip(self.servicer_desc.arm.joints, np.asarray(q_arm, float))):
            scene.getBody(f"link{k + 1}").getScalarJoint(joint.name).setPosition(float(q))
        client = scene.getBody("client")
        client.setPosition(r0 + np.asarray(client_position, float))
        client.setAttitude(mrp_from_rotation(client_rotation))
        client.setVelocity(v0 + np.asarray(client_rotation) @ np.asarray(client_twist_local[:3], float))  # world axes
        client.setAttitudeRate(np.asarray(client_twist_local[3:], float))  # body axes
        self._weld.setActive(False)
        self.grasped = False
        # the mirror takes the same initial state (the same conversions as MuJoCo's qpos/qvel)
        self.mirror.reset(base_rotation, base_position, q_arm, client_rotation, client_position, client_twist_local)
        self.apply_zero()
        self._write_gravity_gradient(0)
        self._check_in_place()

    def _check_in_place(self) -> None:
        """Enable the in-place message traffic (:class:`_InPlace`) where it reads and writes what
        SWIG does: commands and gravity-gradient torques (after :meth:`reset`'s SWIG writes: the
        messages' headers say written), the state (its sizes, then at the first tick its values)."""
        ip = self._in_place
        views = [_doubles(self._force_msg.getPayloadAddress(), 3), _doubles(self._torque_msg.getPayloadAddress(), 3)]
        views += [_doubles(m.getPayloadAddress(), 1) for m in self._joint_msgs]
        probe = np.arange(1.0, 7.0 + self.n + self.r)
        self.write_generalized(probe)  # (through SWIG: ip.commands is None)
        seen = np.concatenate([v for v in views])
        back = np.concatenate([self._force_msg.read().force_S, self._torque_msg.read().torque_S,
                               [m.read().input for m in self._joint_msgs]])
        if np.array_equal(seen, probe) and np.array_equal(back, probe):
            ip.commands = views
        else:
            log.info("Basilisk: the command messages keep SWIG's writes (their payloads are not where expected)")
        self.apply_zero()
        if self._gg_msgs:
            gv = [_doubles(m.getPayloadAddress(), 3) for m in self._gg_msgs]
            if all(np.array_equal(v, m.read().torque_S) for v, m in zip(gv, self._gg_msgs)):
                ip.gravity_gradient = gv
        a = self.scene.stateOutMsg.getPayloadAddress()
        if self.scene.stateOutMsg.getPayloadSize() >= 32:  # Eigen columns qpos, qvel first (checked at the first sync)
            ip.state = a

    def _read_state(self, d) -> None:
        """Basilisk's state message into the mirror's ``qpos``, ``qvel`` (in place if checked)."""
        a = self._in_place.state
        if a is not None:
            (pq, rq), (pv, rv) = _column_at(a), _column_at(a + 16)
            if (rq, rv) == (self._nq, self._nv) and pq and pv and not self._state_checked:
                ctypes.memmove(d.qpos.ctypes.data, pq, 8 * self._nq)
                ctypes.memmove(d.qvel.ctypes.data, pv, 8 * self._nv)
                self._read_state_swig(d, check=True)
                return
            if (rq, rv) == (self._nq, self._nv) and pq and pv:
                ctypes.memmove(self._qpos_address, pq, 8 * self._nq)
                ctypes.memmove(self._qvel_address, pv, 8 * self._nv)
                return
            if self._t_ns > 0 or rq:  # (before the first step the message is empty)
                log.info("Basilisk: the state message is read through SWIG (its payload does not start with two columns of the model's sizes)")
                self._in_place.state = None
        self._read_state_swig(d)

    def _read_state_swig(self, d, check: bool = False) -> None:
        st = self._state_reader()
        qpos, qvel = st.qpos, st.qvel  # (column vectors: lists of 1-lists)
        if len(qpos) != self._nq or len(qvel) != self._nv:
            raise RuntimeError(f"Basilisk's scene has nq = {len(qpos)}, nv = {len(qvel)}; the MuJoCo mirror "
                               f"{self._nq}, {self._nv}: not the same model")
        q = np.fromiter(chain.from_iterable(qpos), float, self._nq)
        v = np.fromiter(chain.from_iterable(qvel), float, self._nv)
        if check:  # the in-place copy just made
            if np.array_equal(d.qpos, q) and np.array_equal(d.qvel, v):
                self._state_checked = True
                self._qpos_address, self._qvel_address = d.qpos.ctypes.data, d.qvel.ctypes.data
            else:
                log.info("Basilisk: the state message is read through SWIG (its in-place copy differs)")
                self._in_place.state = None
        d.qpos[:] = q
        d.qvel[:] = v

    def _read_constraint_forces(self, d) -> None:
        """The client free joint's block of Basilisk's joint-space constraint forces into the
        mirror's ``qfrc_constraint`` (what :meth:`MujocoPlant.interface_wrench` reads; the rest of
        it is the mirror's own); in place once a vector of the reactions payload checked out."""
        cd, ip = self.mirror.client_dof, self._in_place
        if ip.reactions:  # (None: not yet found, False: SWIG's path)
            begin, size = _vector_at(ip.reactions[0] + ip.reactions[1])
            if size == self._nv and begin:
                ctypes.memmove(self._qfrc_constraint_address + 8 * cd, begin + 8 * cd, 48)
                return
            ip.reactions = False
        forces = np.fromiter(self._reactions_reader().constraintForces, float, self._nv)
        if ip.reactions is None and np.abs(forces).max() > 0:  # which vector of the payload is it?
            a = self.reactions.reactionForcesOutMsg.getPayloadAddress()
            k = self.reactions.reactionForcesOutMsg.getPayloadSize() // 24
            found = [o for o in range(0, 24 * k, 24)
                     if _vector_at(a + o)[1] == self._nv and _vector_at(a + o)[0]
                     and np.array_equal(_doubles(_vector_at(a + o)[0], self._nv), forces)]
            if len(found) == 1:
                ip.reactions = (a, found[0])
                self._qfrc_constraint_address = d.qfrc_constraint.ctypes.data
            else:
                log.info("Basilisk: the constraint forces are read through SWIG (no single vector of the payload matches)")
                ip.reactions = False
        d.qfrc_constraint[cd : cd + 6] = forces[cd : cd + 6]

    def reference_orbit(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Origin of W in the simulation frame: ``(r_ref(t), v_ref(t))`` (m, m/s) on the reference
        orbit, or zeros without an orbit."""
        if self.orbit is None:
            return np.zeros(3), np.zeros(3)
        if self._ref_cache[0] != t:
            if self._circular is not None:  # circular: r(t) = r0 cos nt + v0/n sin nt (exact, cheap)
                r0, v0, n = self._circular
                c, s = math.cos(n * t), math.sin(n * t)
                self._ref_cache = (t, (r0 * c + v0 * (s / n), v0 * c - r0 * (n * s)))
            else:
                self._ref_cache = (t, self.orbit.state_vectors(t))
        return self._ref_cache[1]

    def _require_reset(self):
        if not self._initialized:
            raise RuntimeError("reset() the BasiliskPlant first")

    @property
    def time(self) -> float:
        return self._t_ns / NS

    def sync(self, t_ns: int, monitor: bool = True) -> None:
        """Read Basilisk's state (and the constraint forces) of time ``t_ns`` (ns) into the mirror.
        :meth:`step` calls it; flight software calls it at the start of its ``UpdateState``.
        With ``monitor`` (and a step since the last call) the mirror ends the period: the
        impulses' second half and its monitor (else the compiled loop does:
        :meth:`orbitgrasp.fastloop.CompiledLoop.period_end`)."""
        d = self.mirror.data
        self._read_state(d)
        d.time = t_ns / NS
        if self.orbit is not None:  # into the free-falling frame W
            r, v = self.reference_orbit(d.time)
            c, cd = self.mirror.client_qpos, self.mirror.client_dof
            d.qpos[0:3] -= r
            d.qpos[c : c + 3] -= r
            d.qvel[0:3] -= v
            d.qvel[cd : cd + 3] -= v
        stepped = int(t_ns) > self._t_ns
        self._t_ns = int(t_ns)
        if not (math.isfinite(float(d.qpos.sum())) and math.isfinite(float(d.qvel.sum()))):
            raise PlantDivergedError(f"the Basilisk plant state is not finite at t = {d.time:.6f} s")
        mujoco.mj_forward(self.mirror.model, d)
        if self.grasped:
            self._read_constraint_forces(d)
        if stepped and monitor:  # the end of a control period: the impulses' second half, the monitor
            mirror = self.mirror
            mirror._accumulate_impulse(self.control_period, True)
            mirror._monitor(self.control_period)
        if self._gg_msgs and (self._t_ns // self._dt_ns) % self._gg_every == 0:
            self._write_gravity_gradient(t_ns)

    def _write_gravity_gradient(self, t_ns: int) -> None:
        """Gravity-gradient torque of every body at the mirror's state (held until the next tick)."""
        if not self._gg_msgs:
            return
        from ..orbit.gravity_gradient import gravity_gradient_torque

        d = self.mirror.data
        r_ref, _ = self.reference_orbit(t_ns / NS)
        b = self._gg_body_index
        batch = _gravity_gradient_batch()
        if batch is not None:  # the same formula in one compiled call (csrc/orbit.hpp)
            views = self._in_place.gravity_gradient
            if views is not None and self._gg_addresses is None:
                self._gg_addresses = [v.ctypes.data for v in views]
            peak = batch(self._mu, r_ref, d.xipos, d.ximat, b, self._gg_principal, self._gg_iframe, self.gg_torques,
                         self._gg_site, self._gg_addresses if views is not None else [])
            self.gg_peak = max(self.gg_peak, peak)
            if views is not None:
                return
            tau_body = self._gg_site
            for writer, payload, tb in zip(self._gg_writers, self._gg_payloads, tau_body.tolist()):
                payload.torque_S = tb
                writer(payload, 0, t_ns)
            return
        Ri = d.ximat[b].reshape(-1, 3, 3)  # principal axes -> world
        r = d.xipos[b]
        r += r_ref
        tau_p = gravity_gradient_torque(self._mu, r, self._gg_inertia, Ri)  # principal axes, (k, 3)
        self.gg_torques[:] = (Ri @ tau_p[..., None])[..., 0]  # world axes
        self.gg_peak = max(self.gg_peak, float(np.sqrt((tau_p * tau_p).sum(axis=1)).max()))
        tau_body = (self._gg_iframe @ tau_p[..., None])[..., 0]  # the origin sites' (the body frames') axes
        if self._in_place.gravity_gradient is not None:
            for view, tb in zip(self._in_place.gravity_gradient, tau_body):
                view[:] = tb
            return
        for writer, payload, tb in zip(self._gg_writers, self._gg_payloads, tau_body.tolist()):
            payload.torque_S = tb
            writer(payload, 0, t_ns)

    def step(self) -> None:
        """Advance one control period (one step of Basilisk's integrator), then read the new state."""
        self._require_reset()
        t_next = self._t_ns + self._dt_ns
        self.sim.ConfigureStopTime(t_next)
        self.sim.ExecuteSimulation()
        self.sync(t_next)

    # ----------------------------------------------------------------------------------------
    def measure(self):
        return self.mirror.measure()

    def apply(self, cmd) -> None:
        """Clip ``cmd`` as the MuJoCo plant does (its :meth:`~MujocoPlant.apply`, on the mirror) and
        write the result to the actuators' messages (held until the next call)."""
        self.mirror.apply(cmd)
        self._write(self.mirror.applied)
        self.mirror._accumulate_impulse(self.control_period, False)  # its first half (start of the period)

    def write_generalized(self, u: np.ndarray) -> None:
        """Write a clipped generalized command ``[f_b; tau_b; joints; wheels]`` (base axes; the
        compiled loop's, which clipped it on the mirror's data and keeps its impulses) to the
        actuators, held until the next write."""
        views = self._in_place.commands
        if views is not None:
            views[0][:] = u[0:3]
            views[1][:] = u[3:6]
            for view, x in zip(views[2:], u[6:].tolist()):
                view[0] = x
            return
        t, mid = self._t_ns, 0
        u = u.tolist()
        self._force_payload.force_S = u[0:3]
        self._torque_payload.torque_S = u[3:6]
        self._force_writer(self._force_payload, mid, t)
        self._torque_writer(self._torque_payload, mid, t)
        set_input = self._set_input
        for writer, payload, x in zip(self._joint_writers, self._joint_payloads, u[6:]):
            set_input(payload, x)
            writer(payload, mid, t)

    def apply_zero(self) -> None:
        """Thrusters, joints and wheels off."""
        a = self.mirror.applied
        self.mirror.applied = type(a)(np.zeros(3), np.zeros(3), np.zeros(self.n), np.zeros(self.r))
        self._write(self.mirror.applied)

    def _write(self, a) -> None:
        self.write_generalized(np.concatenate([a.base_force, a.base_torque, a.joint_torques, a.wheel_torques]))

    @property
    def applied(self):
        return self.mirror.applied

    @property
    def saturated(self) -> bool:
        return self.mirror.saturated

    @property
    def force_limit(self) -> np.ndarray:
        return self.mirror.force_limit

    @force_limit.setter
    def force_limit(self, value) -> None:
        self.mirror.force_limit = np.asarray(value, dtype=float)

    @property
    def torque_limit(self) -> np.ndarray:
        return self.mirror.torque_limit

    @torque_limit.setter
    def torque_limit(self, value) -> None:
        self.mirror.torque_limit = np.asarray(value, dtype=float)

    # ----------------------------------------------------------------------------------------
    def capture_check(self) -> CaptureCheck:
        return self.mirror.capture_check()

    @property
    def last_clearance(self) -> float:
        """The smallest signed distance between colliding bodies after the last step (m), on the
        mirror's state (:meth:`MujocoPlant.clearance`, measured every control period by the
        mirror's monitor in :meth:`sync`); a log row's ``clearance_m``."""
        return self.mirror.last_clearance

    @property
    def impulse(self) -> dict[str, np.ndarray]:
        """The log's impulse columns since the previous row (the MuJoCo plant's
        :attr:`MujocoPlant.impulse`, the same trapezoidal rule, accumulated on the mirror: the
        first half at :meth:`apply` from the state the period starts in, the second at the
        :meth:`sync` that ends it). One difference: Basilisk holds the thruster force in base
        axes over the period (a site force), the rule takes its world value at the start, as the
        MuJoCo plant holds it: an error of ``|f| |w_base| dt^2 / 2`` per period."""
        return self.mirror.impulse

    # the per-step monitor of the MuJoCo plant (clearance, contacts, joint limits), on the mirror
    @property
    def min_clearance(self) -> float:
        return self.mirror.min_clearance

    @property
    def min_clearance_pair(self) -> tuple[str, str]:
        return self.mirror.min_clearance_pair

    @property
    def min_clearance_time(self) -> float:
        return self.mirror.min_clearance_time

    @property
    def contact_event(self):
        return self.mirror.contact_event

    @property
    def contact_events(self) -> int:
        return self.mirror.contact_events

    @property
    def limit_hits(self) -> dict:
        return self.mirror.limit_hits

    def limit_hit_count(self) -> int:
        return self.mirror.limit_hit_count()

    def close_grasp(self) -> None:
        """Activate Basilisk's weld (the client held at the predicted capture pose). The wrench of this instant is MuJoCo's
        evaluation of the relative-pose weld at the same state (module docstring); the mirror's
        weld is switched off again at once (Basilisk's constraint forces replace it from the
        next step on)."""
        self._require_reset()
        self._weld.setActive(True)
        self.mirror.close_grasp()
        self.mirror.data.eq_active[self.mirror.weld_id] = 0
        self.grasped = True

    def interface_wrench(self) -> np.ndarray:
        return self.mirror.interface_wrench()

    def momentum(self) -> dict[str, np.ndarray]:
        return self.mirror.momentum()

    def body_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return self.mirror.body_poses()

    def base_client_distance(self) -> float:
        return self.mirror.base_client_distance()
