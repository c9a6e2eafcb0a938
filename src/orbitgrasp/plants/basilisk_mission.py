"""The mission in Basilisk: orbitgrasp's controller as a Basilisk flight-software module.

:func:`run_basilisk_mission` builds a :class:`~orbitgrasp.plants.basilisk.BasiliskPlant` and a
Python ``SysModel`` (:class:`ControllerModule`) that runs at the control rate in a
flight-software process of lower priority than the dynamics process: at every tick ``t_k``
Basilisk first integrates the scene from ``t_{k-1}`` to ``t_k`` (its integrator) with the command written
at ``t_{k-1}``, then the module reads the state of ``t_k`` (state message, joint constraint
forces), checks the capture, steps the controller and writes the new command to the actuator
messages (zero-order hold until ``t_{k+1}``). This is the step of the MuJoCo mission loop
(:func:`orbitgrasp.mission.run_mission`, its Python path) in Basilisk's scheduler, with the same
sensors, capture window (:class:`orbitgrasp.mission.CaptureWindow`, the same object type and
code), logged columns (:func:`orbitgrasp.mission._record`) and metrics
(:func:`orbitgrasp.analysis.metrics.compute_metrics`), so the result is a
:class:`~orbitgrasp.mission.MissionResult` like the MuJoCo mission's.

The controller's plain steps (those of :meth:`orbitgrasp.fastloop.CompiledLoop.plain_steps`:
after the first step of a phase; the capture window's checks and hand-over included) run in
C++: the compiled mission loop on the plant's MuJoCo mirror (measurement from the mirror's data,
the controller with its QPs, the clipping), stopped before its plant step
(:meth:`~orbitgrasp.fastloop.CompiledLoop.held_step`); the clipped command goes to Basilisk's
actuators, and the period's impulses and monitor (clearance, joint limits) are the loop's too
(:meth:`~orbitgrasp.fastloop.CompiledLoop.period_end` at the next tick). Their bookkeeping (log
peaks, counters, impulses, clearance) waits in the loop until the next log row or Python step,
as the MuJoCo mission's blocks of plain steps do. The tick after such a step is one call into
the loop (:meth:`~orbitgrasp.fastloop.CompiledLoop.basilisk_tick`: the state from Basilisk's
payload into the mirror, the period's end, the plain step, its command into the actuator
payloads: the same operations as the Python round of :meth:`BasiliskPlant.sync`,
``period_end``, ``held_step`` and ``write_generalized``, float for float); the log row, the
replay frame, the gravity-gradient update and the identification sample of that tick follow in
Python. The other steps, and every step where
the compiled loop does not apply, take the Python step (:func:`orbitgrasp.mission.control_step`);
both fly the same mission (``tests/test_basilisk.py``). With ``[client.identification]`` the
estimator is fed as in the MuJoCo mission: the wrist wrench from Basilisk's constraint forces,
summed over the compiled steps by the loop (:meth:`~orbitgrasp.fastloop.CompiledLoop.wrench_sum`).

``orbitgrasp run ... --engine basilisk`` (or ``[simulation] engine = "basilisk"``) flies this
through :func:`orbitgrasp.mission.run_mission`; campaigns with ``engine = "basilisk"`` build one
simulation per case in the worker. Not on Basilisk: injected thruster failures (``[faults]``, a
clear :class:`~orbitgrasp.errors.ScenarioError`).
"""

from __future__ import annotations

import gc
import logging
import time

import numpy as np

from ..analysis.metrics import compute_metrics
from ..control.unified import UnifiedController
from ..errors import PlantDivergedError, ScenarioError
from ..mission import CaptureWindow, MissionResult, Recorder, _record, _record_poses, control_step, controller_counts, plant_metrics
from ..scenario import Scenario
from ..sensing.identification import IDENTIFICATION_METRICS, IdentificationFeed
from ..sensing.noise import SensorModel
from ..fastloop import BEFORE_PLANT, DIVERGED, EVENT
from .basilisk import NS, BasiliskPlant

log = logging.getLogger(__name__)


def build_basilisk_plant(scenario: Scenario, client=None, orbit=None) -> BasiliskPlant:
    """The Basilisk plant of a scenario (not yet reset: flight software may still be added).

    ``client`` replaces the client description on the plant side only, as in
    :func:`orbitgrasp.mission.build_plant`. ``orbit``: an
    :class:`~orbitgrasp.orbit.config.OrbitSpec` (point-mass gravity and gravity-gradient torques;
    see :mod:`orbitgrasp.plants.basilisk`), or None (no gravity, as the MuJoCo plant)."""
    sim = scenario.spec.simulation
    if sim.physics_substeps != 1:
        raise ScenarioError(scenario.source, "simulation.physics_substeps",
                            "1 on the Basilisk engine (Basilisk's integrator takes one step per control period)")
    return BasiliskPlant(
        scenario.servicer, client or scenario.plant_client, control_period=sim.control_period_s,
        thruster_force_limit=scenario.thruster_force_limit, thruster_torque_limit=scenario.thruster_torque_limit,
        weld_time_constant=sim.weld_time_constant_s, weld_damping_ratio=sim.weld_damping_ratio,
        grasp_envelope=scenario.spec.contact.grasp_envelope_m, orbit=orbit, integrator=sim.basilisk_integrator,
    )


def reset_to_initial_state(plant, scenario: Scenario) -> None:
    """``plant.reset`` with the scenario's initial state."""
    plant.reset(scenario.base_rotation0, scenario.base_position0, scenario.q0_arm,
                scenario.client_rotation0, scenario.client_position0, scenario.client_twist0)


def compiled_core():
    """The compiled core module (orbitgrasp._core) or None."""
    from ..control import compiled

    return compiled._core


def _sysmodel_base():
    from Basilisk.architecture import sysModel  # (only with bsk installed; BasiliskPlant checked it)

    return sysModel.SysModel


class _MissionStep:
    """One control step of the mission at a Basilisk tick (the body of run_mission's loop)."""

    def __init__(self, scenario, ctrl, plant, steps, record_poses, pose_every):
        self.scenario, self.ctrl, self.plant, self.steps = scenario, ctrl, plant, steps
        sim = scenario.spec.simulation
        self.every = sim.log_every
        self.rec = Recorder(steps // self.every + 2, self.every)
        self.pose_every = pose_every
        self.poses = Recorder(steps // pose_every + 2, pose_every) if record_poses else None
        self.snapshots = {}
        self.window = CaptureWindow(scenario)  # (mission.py: the MuJoCo mission's, one implementation)
        self.F_max = ctrl.config.F_c_max
        if scenario.spec.sensors.flight is not None or scenario.spec.actuators != type(scenario.spec.actuators)():
            raise ScenarioError(scenario.source, "sensors.flight / actuators",
                                "the Basilisk plant does not fly the flight-like sensing or non-ideal actuators yet (MuJoCo does)")
        self.sensors = SensorModel(scenario.spec.sensors)
        self.k = 0
        self.outcome = "running"
        self.done = False
        self.error: BaseException | None = None
        self.fast = _compiled_step(ctrl, plant, self.sensors, self.F_max)
        if self.fast is not None:
            self.window.arm(self.fast)  # the window's checks of plain steps in C++, as on MuJoCo
        self.held = False  # the period that ends at the next tick is the compiled loop's (held_step)
        # the tick after a held step in one call into the loop (fastloop.CompiledLoop.basilisk_tick):
        # None until the payloads are checked (_configure_tick), then True or False (the Python path)
        self._tick = None if self.fast is not None and getattr(compiled_core(), "LOOP_HAS_BASILISK_TICK", False) else False
        self._tick_forces = False  # (the constraint forces' payload set: grasped ticks too)
        self.stop_on_collision = scenario.spec.contact.on_collision == "stop"
        # [client.identification]: the estimator fed as in the MuJoCo mission (the wrist wrench
        # from the constraint forces, the compiled steps' through CompiledLoop.wrench_sum)
        self.ident = IdentificationFeed.for_mission(ctrl, plant, sim.control_period_s, scenario.spec.sensors.seed)
        self.collision = None
        self._limits_reported: set[str] = set()

    @property
    def capture(self):
        return self.window.capture

    def __call__(self, t_ns: int) -> None:
        if self.done:
            return
        try:
            self._step(t_ns)
        except PlantDivergedError as exc:
            self.outcome, self.done = "plant diverged", True
            log.error("%s: the mission ends here", exc)
        except BaseException as exc:  # raised again outside Basilisk's scheduler
            self.error, self.done = exc, True

    def _settle(self) -> None:
        """The compiled loop's bookkeeping of the held steps into the log, controller and plant."""
        if self.held:
            self.fast.settle(self.rec)
            self.held = False

    def _step(self, t_ns: int) -> None:
        plant, fast = self.plant, self.fast
        if self.held and self._tick and self._tick_applies(t_ns):
            # the tick in one C++ call: sync, the held period's end, the next plain step, its command
            status = fast.basilisk_tick(t_ns / NS, plant.grasped, self.rec)
            if status == BEFORE_PLANT:
                plant._t_ns = int(t_ns)
                self._after_tick(t_ns)
                return
            if status >= 0:
                plant._t_ns = int(t_ns)
                if status == DIVERGED:
                    raise PlantDivergedError(f"the Basilisk plant state is not finite at t = {t_ns / NS:.6f} s")
                if status == EVENT:  # an overlap: the mirror's monitor records it
                    self._settle()
                    plant.mirror._monitor(plant.control_period, limits=False)
                else:  # PYTHON: the step declined (settled): the Python step takes it
                    self.held = False
                self._after_sync(compiled=status == EVENT)
                return
            self._tick = False  # (-1: the payloads are not what was checked: nothing done)
            log.info("Basilisk: the flight software's tick goes through Python (the payloads changed)")
        held = self.held
        plant.sync(t_ns, monitor=not held)  # (the period of a held step ends in the compiled loop)
        if held and fast.period_end() == EVENT:  # an overlap: the mirror's monitor records it
            self._settle()
            plant.mirror._monitor(plant.control_period, limits=False)
        if self._tick is None or (self._tick and plant.grasped and not self._tick_forces):
            self._configure_tick()
        self._after_sync(compiled=True)

    def _tick_applies(self, t_ns: int) -> bool:
        """Whether the tick after a held step may be the one C++ call: a step to take and, once
        grasped, the constraint forces known."""
        return self.k < self.steps and (self._tick_forces or not self.plant.grasped)

    def _after_tick(self, t_ns: int) -> None:
        """After the one-call tick (its step held): what the Python round does besides, in
        Python: the log row and replay frame (the held step settled for them, as
        ``held_step(settle=True)``), the gravity-gradient update (from the same state: the step
        does not move the mirror) and the identification sample."""
        k, plant, fast = self.k, self.plant, self.fast
        if k % self.every == 0 or (self.poses is not None and k % self.pose_every == 0):
            cmd = fast.basilisk_settle(self.rec)
            if not self._events():  # (an unplanned contact shows as EVENT, before the step: not here)
                _record(self.rec, plant, self.ctrl, plant.measure(), plant.applied)
                self.done = True
                return
            self._log(k, plant.measure(), cmd)
        if plant._gg_msgs and (t_ns // plant._dt_ns) % plant._gg_every == 0:
            plant._write_gravity_gradient(t_ns)
        if self._ident_due(k):  # (its wrench is in the loop's sum: measured=False)
            self.ident.at_step(k, plant.measure(), fast.wrench_sum(), measured=False)
        self.k += 1

    def _configure_tick(self) -> None:
        """Hand the payloads that checked out against SWIG (plants/basilisk.py ``_InPlace``) to the
        loop for :meth:`CompiledLoop.basilisk_tick`; the Python path where one did not, and on an
        eccentric reference orbit (the loop knows the circular one's closed form only)."""
        plant = self.plant
        ip = plant._in_place
        if ip.state is None or ip.commands is None or (plant.orbit is not None and plant._circular is None):
            self._tick = False
            return
        if not plant._state_checked:
            return  # (the first tick compares the state with SWIG's)
        r0, v0, n = plant._circular if plant.orbit is not None else (np.zeros(3), np.zeros(3), 0.0)
        forces = ip.reactions[0] + ip.reactions[1] if ip.reactions else 0
        self.fast.set_basilisk(ip.state, forces, [v.ctypes.data + 8 * i for v in ip.commands for i in range(v.size)],
                               r0, v0, n)
        self._tick, self._tick_forces = True, bool(forces)

    def _after_sync(self, compiled: bool) -> None:
        """The tick after the plant's state is read (the events, then the compiled or the Python
        step); ``compiled``: the compiled step may take it."""
        plant, ctrl, rec, fast = self.plant, self.ctrl, self.rec, self.fast
        k = self.k
        if k > 0 and not self._events():
            self._settle()
            _record(rec, plant, ctrl, plant.measure(), plant.applied)  # the row of the state the contact was found in
            self.done = True
            return
        logged = k % self.every == 0 or (self.poses is not None and k % self.pose_every == 0)
        if compiled and fast is not None and k < self.steps and fast.plain_steps(1, self.window.t_check):
            # a plain step (fastloop.CompiledLoop.plain_steps) in C++ on the mirror's data: the
            # measurement, the capture window, the controller with its QPs, the clipping;
            # stopped before the plant step (Basilisk's), its command to Basilisk's actuators.
            # Its bookkeeping (peaks, counters, impulses, monitor) waits in the loop until a
            # logged step (held_step(settle=True)) or a Python step
            status, cmd = fast.held_step(logged, rec)
            if status == BEFORE_PLANT:
                plant.write_generalized(fast.applied)
                self.held = True
                if logged:
                    self._log(k, plant.measure(), cmd)
                if self._ident_due(k):  # (its wrench is in the loop's sum: measured=False)
                    self.ident.at_step(k, plant.measure(), fast.wrench_sum(), measured=False)
                self.k += 1
                return
            self.held = False  # declined (fastloop.PYTHON, settled): the Python step takes it
        self._settle()
        meas = plant.measure()
        if self.window.check(plant, meas.t, self._grasp_snapshot):
            meas = plant.measure()
            if self.ident is not None:
                self.ident.grasped(meas)
        elif self.window.missed:
            self.outcome = "no capture"
        if k == 0 and self.poses is not None:
            self.snapshots["start"] = plant.body_poses()
        if self.outcome == "no capture" or k == self.steps:
            self.done = True
            return
        cmd = control_step(ctrl, plant, self.sensors, meas, rec, self.F_max)
        if self.ident is not None and meas.grasped:
            self.ident.at_step(k, meas, None if fast is None else fast.wrench_sum())
        self._log(k, meas, cmd)
        self.k += 1

    def _ident_due(self, k: int) -> bool:
        """An identification sample is due at step ``k`` (``[client.identification]``, grasped)."""
        return self.ident is not None and self.plant.grasped and k % self.ident.every == 0

    def _grasp_snapshot(self) -> None:
        if self.poses is not None:
            self.snapshots["grasp"] = self.plant.body_poses()

    def _log(self, k: int, meas, cmd) -> None:
        """The log row and the replay frame of step ``k``, if it has them."""
        if k % self.every == 0:
            _record(self.rec, self.plant, self.ctrl, meas, cmd)
        if self.poses is not None and k % self.pose_every == 0:
            _record_poses(self.poses, self.plant, meas.t)

    def _events(self) -> bool:
        """After a plant step (the MuJoCo mission loop's events): new joint-limit hits logged; an
        unplanned contact logged, and False if it ends the mission (``on_collision = "stop"``)."""
        plant = self.plant
        if plant.limit_hit_count() > len(self._limits_reported):
            for name, h in plant.limit_hits.items():
                if name not in self._limits_reported:
                    self._limits_reported.add(name)
                    log.warning("joint %s reached its %s limit at t = %.3f s", name, h["side"], h["first_t_s"])
        ev = plant.contact_event
        if ev is not None and self.collision is None:
            self.collision = ev
            log.warning("%s%s", ev.describe(), ": the mission ends here" if self.stop_on_collision else " (on_collision = continue)")
            if self.stop_on_collision:
                self.outcome = "collision"
                return False
        return True


def _compiled_step(ctrl, plant, sensors, F_max):
    """The compiled mission loop (:class:`orbitgrasp.fastloop.CompiledLoop`) on the plant's
    MuJoCo mirror, for single controller steps; None (the Python step) where it does not apply."""
    from ..errors import LoopUnavailableError
    from ..fastloop import CompiledLoop, unavailable_reason

    from ..control import compiled

    why = unavailable_reason(ctrl, plant.mirror, sensors)
    if why is None and not getattr(compiled._core, "LOOP_HAS_PERIODS", False):  # (period_start, period_end)
        why = "orbitgrasp._core's loop is older than the Basilisk driver (rebuild: python setup.py build_ext --inplace)"
    if why is None:
        try:
            return CompiledLoop(ctrl, plant.mirror, F_max, sensors)
        except LoopUnavailableError as exc:
            why = str(exc)
    log.info("Basilisk: the controller's Python step: %s", why)
    return None


def controller_module(step) -> object:
    """A Basilisk ``SysModel`` whose ``UpdateState(t_ns)`` calls ``step(t_ns)``."""

    class ControllerModule(_sysmodel_base()):
        """orbitgrasp's controller as Basilisk flight software (see the module docstring)."""

        def __init__(self):
            super().__init__()
            self.ModelTag = "orbitgrasp_controller"

        def Reset(self, CurrentSimNanos):  # noqa: N802 (Basilisk's names)
            pass

        def UpdateState(self, CurrentSimNanos):  # noqa: N802
            step(int(CurrentSimNanos))

    return ControllerModule()


def run_basilisk_mission(
    scenario: Scenario,
    duration: float | None = None,
    controller: UnifiedController | None = None,
    client=None,
    record_poses: bool = False,
    pose_period: float = 0.05,
    progress=None,
    orbit=None,
    vizard=None,
    vizard_period: float = 0.05,
) -> MissionResult:
    """Fly the mission of ``scenario`` in Basilisk (see the module docstring) for ``duration``
    seconds (default: the scenario's ``simulation.duration_s``).

    ``client``: the plant's client description (parameter uncertainty), as in
    :func:`orbitgrasp.mission.build_plant`. ``record_poses``, ``pose_period``, ``progress``: as in
    :func:`orbitgrasp.mission.run_mission`. ``orbit``: see :func:`build_basilisk_plant` (default:
    the scenario's ``[orbit]``, None without one); with an
    orbit, ``metrics["orbit_max_gravity_gradient_torque_Nm"]`` is the largest gravity-gradient
    torque on any body over the run. ``metrics["engine"]`` is ``"basilisk"``. ``vizard``: a
    file path: record the run for Vizard there every ``vizard_period`` seconds
    (:meth:`~orbitgrasp.plants.basilisk.BasiliskPlant.enable_vizard`).
    """
    faults = scenario.spec.faults
    if faults.thruster_torque_axis_failed >= 0:
        raise ScenarioError(scenario.source, "faults.thruster_torque_axis_failed",
                            "-1 on the Basilisk engine (thruster failures are not yet simulated there)")
    sim = scenario.spec.simulation
    dt = sim.control_period_s
    t_end = duration if duration is not None else sim.duration_s
    steps = int(round(t_end / dt))
    ctrl = controller or UnifiedController.from_scenario(scenario)
    orbit = scenario.spec.orbit if orbit is None else orbit
    plant = build_basilisk_plant(scenario, client, orbit)
    mission = _MissionStep(scenario, ctrl, plant, steps, record_poses, max(1, int(round(pose_period / dt))))
    module = controller_module(mission)
    plant.add_flight_software(module)
    if vizard is not None:
        plant.enable_vizard(vizard, vizard_period)
    reset_to_initial_state(plant, scenario)
    wall0 = time.perf_counter()
    t_stop = steps * dt
    t_chunk = 0.0
    # the objects that exist now (modules, models, the scene's wrappers) out of the garbage
    # collector's full passes for the run: the ticks' short-lived objects trigger them often
    # and each pass would walk every object of bsk, scipy, pinocchio (a few % of the run)
    frozen = gc.get_freeze_count() == 0  # (not inside a caller's freeze)
    if frozen:
        gc.freeze()
    try:
        while not mission.done:
            t_chunk = min(t_chunk + 1.0, t_stop)
            plant.run_until(t_chunk)
            if mission.error is not None:
                raise mission.error
            if progress is not None:
                progress(plant.time, t_end)
            if t_chunk >= t_stop and not mission.done:  # (the last tick is at t_stop: done is set there)
                break
    finally:
        if frozen:
            gc.unfreeze()
    wall = time.perf_counter() - wall0
    mission._settle()  # (a mission that ran to its end: the last held step's bookkeeping)
    outcome, capture = mission.outcome, mission.capture
    if outcome == "running":
        outcome = "captured" if capture is not None else "ended before capture"
    poses = mission.poses
    if record_poses:
        mission.snapshots["end"] = plant.body_poses()
        _record_poses(poses, plant, plant.time)
    table = mission.rec.table()
    metrics = compute_metrics(table, F_c_max=mission.F_max, **mission.window.metrics(), wall_time=wall)
    metrics["outcome"] = outcome
    metrics.update(plant_metrics(plant, mission.collision, scenario.spec.contact.clearance_margin_m))
    metrics["engine"] = "basilisk"
    metrics["controller_core"] = ctrl.core  # as run_mission: "compiled" or "reference"
    if orbit is not None:
        metrics["orbit_max_gravity_gradient_torque_Nm"] = plant.gg_peak
    metrics["mission_loop"] = "basilisk flight software"
    metrics.update(controller_counts(ctrl, mission.fast))
    metrics.update(mission.ident.metrics() if mission.ident is not None else dict.fromkeys(IDENTIFICATION_METRICS))
    return MissionResult(
        scenario, table, metrics, capture is not None, outcome, wall, mission.snapshots,
        poses={k: v for k, v in poses.table().items() if not k.startswith("peak_")} if poses is not None else {},
        scene_xml=plant.xml,
    )


__all__ = ["run_basilisk_mission", "build_basilisk_plant", "controller_module", "NS"]
