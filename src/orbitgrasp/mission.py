"""The mission loop: plant and controller at the control rate, capture detection, logging.

``run_mission(scenario)`` flies approach, grasp and post-grasp stabilization in MuJoCo through
the controller's public API and returns a :class:`MissionResult` (time series and metrics).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import fastloop
from .analysis.metrics import compute_metrics
from .control.unified import POST_GRASP, UnifiedController
from .errors import LoopUnavailableError, PlantDivergedError, ScenarioError
from .plants.mujoco import CaptureTolerance, MujocoPlant
from .scenario import Scenario
from .sensing.feed import FlightSensorModel
from .sensing.identification import IDENTIFICATION_METRICS, IdentificationFeed
from .sensing.noise import SensorModel
from .spatial import quat_xyzw_from_rotation

log = logging.getLogger(__name__)

# the longest block of the compiled loop when it writes the log rows itself (run_mission): 1 s of
# SIM (progress is reported, and the plant's bookkeeping taken over, at least that often)
BLOCK_STEPS = 1000


def build_plant(scenario: Scenario, client=None, thruster_actuators: str = "resultant") -> MujocoPlant:
    """The MuJoCo plant of a scenario, reset to its initial state.

    The plant's client is the scenario's ``[plant.client]`` (:attr:`Scenario.plant_client`: the
    ``[client]`` table with the keys given there replaced); ``client`` replaces it (parameter
    uncertainty: the controller keeps the nominal client either way). ``thruster_actuators``:
    the MuJoCo form of on/off thrusters (:func:`orbitgrasp.model.mjcf.build_mjcf`).
    """
    sim = scenario.spec.simulation
    plant = MujocoPlant(
        scenario.servicer,
        client or scenario.plant_client,
        control_period=sim.control_period_s,
        substeps=sim.physics_substeps,
        integrator=sim.integrator,
        thruster_force_limit=scenario.thruster_force_limit,
        thruster_torque_limit=scenario.thruster_torque_limit,
        weld_time_constant=sim.weld_time_constant_s,
        weld_damping_ratio=sim.weld_damping_ratio,
        grasp_envelope=scenario.spec.contact.grasp_envelope_m,
        thrusters=scenario.thruster_layout,
        thruster_actuators=thruster_actuators,
    )
    plant.set_actuators(scenario.spec.actuators)
    plant.reset(
        scenario.base_rotation0, scenario.base_position0, scenario.q0_arm,
        scenario.client_rotation0, scenario.client_position0, scenario.client_twist0,
    )
    return plant


def capture_tolerance(scenario: Scenario) -> CaptureTolerance:
    c = scenario.spec.capture
    return CaptureTolerance(
        c.position_tolerance_m, np.radians(c.orientation_tolerance_deg), c.velocity_tolerance_m_s,
        np.radians(c.angular_velocity_tolerance_deg_s),
    )


class CaptureWindow:
    """The approach's capture window, one implementation for both engines (:func:`run_mission`
    and the Basilisk driver, :mod:`orbitgrasp.plants.basilisk_mission`): from the approach time
    on, the capture check before each control step (:meth:`MujocoPlant.capture_check`, the
    scenario's ``[capture]`` tolerances); the latch closes at the first step within them; past
    ``approach_time + window_s`` without a capture the mission ends ("no capture"). The compiled
    loop runs the same check in C++ (:meth:`arm`) and hands the step back to Python when a
    capture is due or the deadline is past.
    """

    def __init__(self, scenario: Scenario):
        self.tol = capture_tolerance(scenario)
        self.t_check = scenario.approach_time - 1e-12  # capture checks from the approach time on
        self.deadline = scenario.approach_time + scenario.spec.capture.window_s
        self.capture = None  # (t, CaptureCheck) at the capture
        self.missed = False  # the deadline passed without a capture

    def arm(self, fast) -> None:
        """Let the compiled loop (:class:`~orbitgrasp.fastloop.CompiledLoop`) check the window too."""
        fast.capture_window(self.t_check, self.deadline, self.tol)

    def check(self, plant, t: float, before_close=None) -> bool:
        """The window at a control step at time ``t`` (before the controller's step): True if the
        latch closed now (``before_close()`` called just before it closes: snapshots); past the
        deadline :attr:`missed` is set and a warning logged."""
        if plant.grasped or t < self.t_check:
            return False
        chk = plant.capture_check()
        if chk.within(self.tol):
            if before_close is not None:
                before_close()
            plant.close_grasp()
            self.capture = (t, chk)
            return True
        if t > self.deadline:
            self.missed = True
            log.warning("no capture: the end effector did not reach the grasp frame within tolerance by t = %.1f s", t)
        return False

    def metrics(self) -> dict:
        """The capture's arguments of :func:`~orbitgrasp.analysis.metrics.compute_metrics`."""
        c = self.capture
        return dict(captured=c is not None, capture_time=None if c is None else c[0],
                    capture_position_error=None if c is None else c[1].position_error,
                    capture_relative_speed=None if c is None else c[1].relative_speed)


class Recorder:
    """Time series in columns that grow in chunks (no up-front allocation for long missions);
    rows every ``every`` control steps.

    Columns named ``peak_*`` hold the maximum over all control steps since the previous row, so
    peaks are exact at the control rate while the log stays at ``1/every`` of it.
    """

    PEAKS = fastloop.PEAKS  # (the compiled loop returns its peaks in this order)

    def __init__(self, rows: int, every: int):
        self.rows, self.every = min(int(rows), 4096), every  # capacity, doubled when full
        self.cols: dict[str, np.ndarray] = {}
        self.k = 0
        self._peak = dict.fromkeys(self.PEAKS, 0.0)
        self.hooks = []  # callables hook(rec, measurement) that add columns to each row (the estimates)

    def peak(self, name: str, value: float) -> None:
        """Raise the running peak of column ``name`` (one of ``PEAKS``) to ``value`` if larger."""
        if value > self._peak[name]:
            self._peak[name] = value

    def put(self, name: str, value) -> None:
        """Set column ``name`` of the current row (a number, or an array of one shape for all rows)."""
        try:
            col = self.cols[name]
        except KeyError:  # (a new column: NaN in the rows before)
            shape = np.shape(np.asarray(value, dtype=float))
            col = self.cols[name] = np.full((self.rows,) + shape, np.nan)
        col[self.k] = value  # (numpy converts, and broadcasts or raises on another shape, as asarray did)

    def commit(self) -> None:
        """End the current row (with the peaks since the previous one); double the capacity of
        every column when it is full."""
        for name in self.PEAKS:
            self.put(name, self._peak[name])
            self._peak[name] = 0.0
        self.k += 1
        if self.k == self.rows:
            self.rows *= 2
            for name, col in self.cols.items():
                grown = self.cols[name] = np.full((self.rows,) + col.shape[1:], np.nan)
                grown[: self.k] = col

    def table(self) -> dict[str, np.ndarray]:
        return {k: v[: self.k] for k, v in self.cols.items()}


@dataclass
class MissionResult:
    scenario: Scenario
    log: dict[str, np.ndarray]
    metrics: dict
    captured: bool
    outcome: str
    wall_time: float
    snapshots: dict = field(default_factory=dict)  # instant name -> body poses
    poses: dict[str, np.ndarray] = field(default_factory=dict)  # replay frames (see record_poses)
    scene_xml: str = ""


def run_mission(
    scenario: Scenario,
    controller: UnifiedController | None = None,
    plant: MujocoPlant | None = None,
    duration: float | None = None,
    progress=None,
    record_poses: bool = False,
    pose_period: float = 0.05,
    loop: str = "auto",
    engine: str | None = None,
    vizard=None,
) -> MissionResult:
    """Fly the mission of ``scenario`` (see module docstring).

    ``progress``: a callable ``progress(t, t_end)`` called about every simulated second.
    ``record_poses``: also record every body's world pose every ``pose_period`` seconds into
    ``MissionResult.poses`` (columns ``t``, ``<body>.p`` (F, 3), ``<body>.q`` (F, 4), x y z w) and
    the poses at the start, grasp and end instants into ``snapshots`` (for replays and stills).
    ``loop``: ``"auto"`` (the compiled loop of :mod:`orbitgrasp.fastloop` for its plain steps
    when it applies, else this Python loop), ``"compiled"`` (raise
    :class:`~orbitgrasp.errors.LoopUnavailableError` if it does not apply) or ``"python"``.
    Both fly the same mission (``tests/test_fastloop.py``).
    ``engine``: ``"mujoco"`` or ``"basilisk"`` (default: the scenario's ``[simulation] engine``);
    on Basilisk the mission is flown by :func:`orbitgrasp.plants.basilisk_mission.run_basilisk_mission`
    (the controller as flight software; ``plant`` and ``loop="compiled"`` do not apply there);
    ``vizard``: on Basilisk, a path for a Vizard recording of the run.
    """
    engine = engine or scenario.spec.simulation.engine
    if engine == "basilisk":
        return _run_on_basilisk(scenario, controller, plant, duration, progress, record_poses, pose_period, loop, vizard)
    if engine != "mujoco":
        raise ValueError(f"engine must be 'mujoco' or 'basilisk', not {engine!r}")
    if vizard is not None:
        raise ScenarioError(scenario.source, "simulation.engine", '"basilisk" for a Vizard file (--engine basilisk)')
    if scenario.spec.orbit is not None:
        raise ScenarioError(scenario.source, "orbit", '[orbit] on the Basilisk engine only (engine = "basilisk")')
    sim = scenario.spec.simulation
    ctrl = controller or UnifiedController.from_scenario(scenario)
    plant = plant or build_plant(scenario)
    window = CaptureWindow(scenario)
    dt = sim.control_period_s
    t_end = duration if duration is not None else sim.duration_s
    steps = int(round(t_end / dt))
    every = sim.log_every
    rec = Recorder(steps // every + 2, every)
    F_max = ctrl.config.F_c_max
    outcome = "running"
    snapshots = {}
    sensors = build_sensors(scenario, ctrl)
    flight = sensors if isinstance(sensors, FlightSensorModel) else None
    if flight is not None:
        flight.start(plant.measure())
        rec.hooks.append(flight.record)
    faults = scenario.spec.faults
    thruster_failed = False

    def fail_thruster():
        ax = faults.thruster_torque_axis_failed
        lim = plant.torque_limit.copy()
        lim[ax] = 0.0
        plant.torque_limit = lim
        if faults.controller_knows_failure:
            tq = ctrl.torque_qp.tau_b_max.copy()
            tq[ax] = 0.0
            ctrl.set_thruster_torque_limits(tq)
        log.info("thruster torque axis %d failed at t = %.3f s", ax, plant.time)

    if faults.thruster_torque_axis_failed >= 0 and faults.thruster_failure == "start":
        fail_thruster()
        thruster_failed = True
    stop_on_collision = scenario.spec.contact.on_collision == "stop"
    collision = None
    limit_reported: set[str] = set()
    pose_every = max(1, int(round(pose_period / dt)))
    poses = Recorder(steps // pose_every + 2, pose_every) if record_poses else None
    fast = _compiled_loop(loop, ctrl, plant, sensors, F_max)
    if fast is not None:
        fast.row_writer = _record_row  # (with [sensors.flight] the window's hand-over reads the client estimate: sensing/feed.py)
        window.arm(fast)
    ident = IdentificationFeed.for_mission(ctrl, plant, dt, scenario.spec.sensors.seed)  # [client.identification]
    pulsed = _pulsed_thrusters(scenario, plant)

    def stack():  # the momentum dump's estimate (actuation/dump.py): what the controller measured, its stack model
        return ctrl.stack_momentum(_seen_measurement(sensors, plant))

    def valve_period(k, cmd):  # on/off thrusters: the period that starts at step k (actuation/pulsed.py)
        plant.set_thrust(pulsed.new_period(k, plant.time, cmd.base_force, cmd.base_torque, stack), pulsed.saturated)
        rec.peak("peak_thruster_torque_Nm", float(np.abs(plant.thrust_wrench[3:]).max()))

    def valves(k):  # the valve pattern of step k within its period (a valve may have closed)
        if pulsed is not None and not pulsed.is_period_start(k):
            u = pulsed.changed_at(k)
            if u is not None and not np.array_equal(u, plant.thrust):
                plant.set_thrust(u, pulsed.saturated)
                rec.peak("peak_thruster_torque_Nm", float(np.abs(plant.thrust_wrench[3:]).max()))

    def log_rows(k, meas, cmd):  # the log row and the replay frame of step k, if it has them
        if k % every == 0:
            _record(rec, plant, ctrl, meas, cmd)
        if poses is not None and k % pose_every == 0:
            _record_poses(poses, plant, meas.t)

    def plant_diverged(exc):  # keep what was logged; the outcome says why it ended
        nonlocal outcome
        outcome = "plant diverged"
        log.error("%s: the mission ends here", exc)

    def events() -> bool:  # after plant steps: False if an unplanned contact ends the mission
        nonlocal outcome, collision
        if plant.limit_hit_count() > len(limit_reported):
            for name, h in plant.limit_hits.items():
                if name not in limit_reported:
                    limit_reported.add(name)
                    log.warning("joint %s reached its %s limit at t = %.3f s", name, h["side"], h["first_t_s"])
        ev = plant.contact_event
        if ev is not None and collision is None:
            collision = ev
            log.warning("%s%s", ev.describe(), ": the mission ends here" if stop_on_collision else " (on_collision = continue)")
            if stop_on_collision:
                outcome = "collision"
                return False
        return True

    def step_plant() -> bool:  # False if the plant diverged or collided
        try:
            plant.step()
        except PlantDivergedError as exc:
            plant_diverged(exc)
            return False
        return events()

    def next_logged(k, rows=True):  # the first step after k with a log row (rows), a replay frame, a valve change or an identification sample
        j = (k // every + 1) * every if rows else steps
        if pulsed is not None:
            j = min(j, pulsed.next_change(k))
        if ident is not None and (plant.grasped or ident.pre_grasp):  # (before the grasp: FreeMotionCoM's twists)
            j = min(j, ident.next_stop(k))
        return min(j, (k // pose_every + 1) * pose_every) if poses is not None else j

    def rows_in_blocks() -> bool:  # the compiled loop writes the log rows inside its blocks (fastloop.CompiledLoop.run)
        if not fast.rows_ok or (ident is not None and plant.grasped):  # (identification: its samples at the block ends)
            return False
        if flight is None:
            return not rec.hooks
        # the flight estimates' columns (FlightSensorModel.record) are Python's while it tracks the client
        return rec.hooks == [flight.record] and (plant.grasped or not flight.tracking)

    def before_close():  # the latch closes at this step (CaptureWindow.check): the grasp's snapshots
        if record_poses:
            snapshots["grasp"] = plant.body_poses()
        if flight is not None:
            flight.mark_capture(meas)

    wall0 = time.perf_counter()
    next_progress = 0.0
    k, declined = 0, -1
    while True:
        valves(k)
        if flight is not None and plant.time >= flight.next_event - 1e-9:
            flight.sync(plant.measure())
        if fast is not None and k < steps and k != declined:
            # a block of plain steps in the compiled loop (fastloop.py) up to and including the
            # next logged step, stopped before that step's plant step (one call per log row; the
            # first step of a valve period and a step at which a valve closes stop it too)
            # (the log rows within a block, where the loop writes them: rows_in_blocks; a block then
            # runs up to BLOCK_STEPS steps)
            inside = rows_in_blocks()
            if (k % every == 0 or (poses is not None and k % pose_every == 0)
                    or (pulsed is not None and pulsed.is_period_start(k))):
                want, stop = 1, True
            else:
                j = next_logged(k, rows=not inside)
                want, stop = (j - k + 1, True) if j < steps else (steps - k, False)
                if inside and want > BLOCK_STEPS:
                    want, stop = BLOCK_STEPS, False
            if flight is not None:  # the block ends before the estimators' next instant (that step sees them)
                e = k + flight.steps_to_next_event(plant.time)
                if e < k + want:
                    want, stop = e - k, False
            count = fast.plain_steps(want, window.t_check)
            if count:
                stop = stop and count == want
                rows = list(range(-k % every or every, count - stop, every)) if inside else ()
                done, status, cmd = fast.run(count, stop, rec, rows)
                k += done
                if status == fastloop.PYTHON:  # declined: the Python path takes step k
                    declined = k
                    continue
                if status == fastloop.DIVERGED:
                    plant_diverged(PlantDivergedError(f"the plant state is not finite at t = {plant.time:.6f} s"))
                    break
                if not events():  # (the loop's contacts, clearance, limits: fastloop.CompiledLoop.run)
                    _record(rec, plant, ctrl, plant.measure(), cmd if cmd is not None else plant.applied)
                    break
                if status == fastloop.BEFORE_PLANT:  # log, then its plant step (in the compiled loop)
                    if pulsed is not None and pulsed.is_period_start(k - 1):
                        valve_period(k - 1, cmd)
                    else:  # (a valve that closes at this step)
                        valves(k - 1)
                    if pulsed is not None:  # (that step's thrust: control_step's peak)
                        rec.peak("peak_thruster_torque_Nm", float(np.abs(plant.thrust_wrench[3:]).max()))
                    meas_logged = plant.measure()
                    log_rows(k - 1, meas_logged, cmd)
                    if ident is not None and (plant.grasped or ident.pre_grasp):  # (the block ends on the identification grid too)
                        ident.at_step(k - 1, meas_logged, fast.wrench_sum(), measured=False)
                    if fast.plant_step() == fastloop.DIVERGED:
                        plant_diverged(PlantDivergedError(f"the plant state is not finite at t = {plant.time:.6f} s"))
                        break
                    if not events():
                        _record(rec, plant, ctrl, plant.measure(), cmd)
                        break
                if progress is not None and plant.time >= next_progress:
                    progress(plant.time, t_end)
                    next_progress = plant.time + 1.0
                continue
        meas = plant.measure()
        t = meas.t
        if window.check(plant, t, before_close):
            if pulsed is not None:
                _pulsed_after_grasp(pulsed, scenario.spec.servicer.thrusters, k, ctrl)
            meas = plant.measure()
            if ident is not None:
                ident.grasped(meas)
            if faults.thruster_torque_axis_failed >= 0 and not thruster_failed:
                fail_thruster()
                thruster_failed = True
        elif window.missed:
            outcome = "no capture"
        if k == 0 and record_poses:
            snapshots["start"] = plant.body_poses()
        if outcome == "no capture" or k == steps:
            break
        cmd = control_step(ctrl, plant, sensors, meas, rec, F_max)
        if pulsed is not None and pulsed.is_period_start(k):
            valve_period(k, cmd)
        if ident is not None and (meas.grasped or ident.pre_grasp):
            ident.at_step(k, meas, None if fast is None else fast.wrench_sum())
        log_rows(k, meas, cmd)
        if not step_plant():
            if outcome == "collision":  # the row of the state the contact was found in
                _record(rec, plant, ctrl, plant.measure(), cmd)
            break
        if progress is not None and t >= next_progress:
            progress(t, t_end)
            next_progress = t + 1.0
        k += 1
    capture = window.capture
    if outcome == "running":
        outcome = "captured" if capture is not None else "ended before capture"
    if record_poses:
        snapshots["end"] = plant.body_poses()
        _record_poses(poses, plant, plant.time)
    wall = time.perf_counter() - wall0
    table = rec.table()
    metrics = compute_metrics(
        table,
        F_c_max=F_max,
        **window.metrics(),
        wall_time=wall,
    )
    metrics["outcome"] = outcome
    if flight is not None:
        metrics.update(flight.metrics(table, None if capture is None else capture[0]))
    metrics.update(plant_metrics(plant, collision, scenario.spec.contact.clearance_margin_m))
    if pulsed is not None:
        metrics["thrusters"] = "pulsed"
        metrics.update(pulsed.metrics(plant.time, _at_rest(metrics)))
    else:
        metrics["thrusters"] = "ideal"
    metrics["controller_core"] = ctrl.core  # "compiled" (orbitgrasp._core) or "reference" (numpy)
    metrics["mission_loop"] = "python" if fast is None else "compiled"
    metrics.update(controller_counts(ctrl, fast))
    metrics.update(ident.metrics() if ident is not None else dict.fromkeys(IDENTIFICATION_METRICS))
    return MissionResult(
        scenario, table, metrics, capture is not None, outcome, wall, snapshots,
        poses={k: v for k, v in poses.table().items() if not k.startswith("peak_")} if poses is not None else {},
        scene_xml=plant.xml,
    )


def _pulsed_after_grasp(pulsed, spec, k: int, ctrl) -> None:
    """The on/off thrusters' post-grasp settings (``[servicer.thrusters]``) from step ``k``, the grasp."""
    if spec.post_grasp_deadband_fraction is not None:
        pulsed.set_deadband(spec.post_grasp_deadband_fraction)
    if spec.post_grasp_hold_off_s is not None:
        pulsed.set_hold_off(k, spec.post_grasp_hold_off_s, spec.post_grasp_hold_off_fraction)
    if spec.post_grasp_momentum_dump:  # (within eq. 25's thruster-torque box)
        pulsed.set_dump(ctrl.torque_qp.tau_b_max)


def _seen_measurement(sensors, plant):
    """What the controller measured at the last control step: the oldest row of the sensor
    model's delay buffer (sensing/noise.py), or the plant's measurement without noise and delay.
    Flight sensing (estimators) has no such row: the plant's measurement (documented fallback,
    docs/assumptions.md Sec. 15)."""
    if type(sensors) is SensorModel and sensors.active and int(sensors.state[0]) > 0:
        return sensors.decode(sensors.delay[0])
    return plant.measure()


def _pulsed_thrusters(scenario: Scenario, plant):
    """The mission's :class:`~orbitgrasp.actuation.pulsed.PulsedThrusters` when the plant flies
    the base with on/off thrusters (``[servicer.thrusters] model = "pulsed"``), else None."""
    layout = getattr(plant, "thrusters", None)
    if layout is None:
        return None
    from .actuation.pulsed import PulsedThrusters

    t = scenario.spec.servicer.thrusters
    return PulsedThrusters(layout, scenario.spec.simulation.control_period_s, t.deadband_fraction, scenario.source)


def _at_rest(metrics: dict) -> float | None:
    """The instant (s) from which the grasped stack is at rest to the end, or None."""
    t_g, t_s = metrics.get("capture_time_s"), metrics.get("post_grasp_stack_settling_time_s")
    return None if t_g is None or t_s is None else t_g + t_s


def _run_on_basilisk(scenario, controller, plant, duration, progress, record_poses, pose_period, loop, vizard) -> MissionResult:
    """``run_mission`` on the Basilisk engine (see there)."""
    if plant is not None:
        raise ValueError("run_mission(plant=...) is a MuJoCo plant: the Basilisk engine builds its own")
    if loop == "compiled":
        raise LoopUnavailableError("the compiled mission loop does not apply: the Basilisk engine runs the controller "
                                   "as flight software in Basilisk's scheduler")
    if loop not in ("auto", "python"):
        raise ValueError(f"loop must be 'auto', 'compiled' or 'python', not {loop!r}")
    from .plants.basilisk_mission import run_basilisk_mission

    return run_basilisk_mission(scenario, duration=duration, controller=controller, record_poses=record_poses,
                                pose_period=pose_period, progress=progress, vizard=vizard)


def build_sensors(scenario: Scenario, ctrl: UnifiedController) -> SensorModel:
    """What stands between the plant and the controller: the white-noise model of ``[sensors]``
    (:mod:`~orbitgrasp.sensing.noise`), or with ``[sensors.flight]`` the flight-like sensors and
    their estimators (:mod:`~orbitgrasp.sensing.feed`)."""
    spec = scenario.spec.sensors
    if spec.flight is None:
        return SensorModel(spec)
    return FlightSensorModel(spec, ctrl.n, ctrl.r, ctrl.client_desc.body.inertia, scenario.plant_client.body.inertia,
                             scenario.spec.simulation.control_period_s, scenario.source,
                             client_com=ctrl.client_desc.body.com, true_client_com=scenario.plant_client.body.com)


def controller_counts(ctrl: UnifiedController, fast) -> dict:
    """The run's step and QP counters for metrics.json: steps in the compiled loop (``fast``,
    None: none) and in Python, controller faults, both QPs' solves and failures."""
    compiled = 0 if fast is None else fast.steps
    return {
        "compiled_loop_steps": compiled,
        "python_loop_steps": ctrl.steps - compiled,
        "controller_faults": ctrl.faults,
        "force_qp_failures": ctrl.force_qp.failures,
        "torque_qp_failures": ctrl.torque_qp.failures,
        "force_qp_solves": ctrl.force_qp.solves,
        "torque_qp_solves": ctrl.torque_qp.solves,
    }


def plant_metrics(plant: MujocoPlant, collision, margin: float) -> dict:
    """What the plant saw at every control step: clearance, contacts, joint-limit hits."""
    pair = plant.min_clearance_pair
    x = plant.min_clearance
    return {
        "min_clearance_m": float(x) if math.isfinite(x) else None,
        "min_clearance_pair": f"{pair[0]} / {pair[1]}" if pair[0] else None,
        "min_clearance_time_s": plant.min_clearance_time if math.isfinite(plant.min_clearance_time) else None,
        "clearance_margin_m": float(margin),
        "clearance_ok": bool(math.isfinite(x) and x >= margin),
        "collision": None if collision is None else collision.as_dict(),
        "contact_steps": int(plant.contact_events),
        "joint_limit_hits": [{"joint": k, **v} for k, v in plant.limit_hits.items()],
    }


def control_step(ctrl: UnifiedController, plant, sensors: SensorModel, meas, rec: Recorder, F_max):
    """One control step of the Python mission loop on any plant: the controller on what the
    sensors give, the command applied, the control-rate peaks of the log raised; the command."""
    cmd = ctrl.step(sensors.apply(meas))
    plant.apply(cmd)
    info = ctrl.info
    rec.peak("peak_ee_position_error_m", info.position_error)
    rec.peak("peak_ee_orientation_error_rad", info.orientation_error)
    rec.peak("peak_joint_error_rad", np.abs(info.joint_error).max())
    rec.peak("peak_thruster_torque_Nm", np.abs(plant.applied.base_torque).max())
    if meas.grasped:  # before the grasp F_c = 0: the ratios are 0, no peak
        ratio = np.abs(meas.wrist_wrench) / F_max
        rec.peak("peak_force_ratio", ratio[:3].max())
        rec.peak("peak_torque_ratio", ratio[3:].max())
    return cmd


def _compiled_loop(which: str, ctrl, plant, sensors, F_max):
    """The :class:`~orbitgrasp.fastloop.CompiledLoop` for ``run_mission(loop=which)``, or None."""
    if which not in ("auto", "compiled", "python"):
        raise ValueError(f"loop must be 'auto', 'compiled' or 'python', not {which!r}")
    if which == "python":
        return None
    why = fastloop.unavailable_reason(ctrl, plant, sensors)
    if why is None:
        try:
            return fastloop.CompiledLoop(ctrl, plant, F_max, sensors)
        except LoopUnavailableError as exc:
            why = str(exc)
    if which == "compiled":
        raise LoopUnavailableError(f"the compiled mission loop does not apply: {why}")
    log.info("Python mission loop: %s", why)
    return None


def _record_poses(rec: Recorder, plant: MujocoPlant, t: float) -> None:
    rec.put("t", t)
    for name, (R, p) in plant.body_poses().items():
        rec.put(f"{name}.p", p)
        rec.put(f"{name}.q", quat_xyzw_from_rotation(R))
    rec.commit()


def _record(rec: Recorder, plant: MujocoPlant, ctrl: UnifiedController, meas, cmd) -> None:
    """The log row of the plant's state now (``meas``: its measurement) and the controller's
    last step (``ctrl.info``, its command ``cmd``)."""
    _record_row(rec, plant, meas, ctrl.info, cmd, plant.applied, plant.saturated, ctrl.phase == POST_GRASP,
                plant.momentum(), plant.base_client_distance(), plant.last_clearance)


def _record_row(rec: Recorder, plant: MujocoPlant, meas, info, cmd, applied, saturated: bool, post: bool, mom: dict,
                distance: float, clearance: float) -> None:
    """A log row from its pieces: the measurement, the controller's :class:`StepInfo` and
    command, what acts on the plant (``applied``, ``saturated``), the phase, the momenta
    (:meth:`MujocoPlant.momentum`), the base-client distance and the last clearance; the plant's
    impulse sums (then zeroed) and thrusts. :func:`_record` takes them from the plant and the
    controller; the compiled loop from the rows it wrote inside a block
    (fastloop.CompiledLoop._write_rows)."""
    ref = info.ref
    rec.put("t", meas.t)
    rec.put("post_grasp", 1.0 if post else 0.0)
    rec.put("base_position", meas.base_position)
    rec.put("base_quaternion", meas.base_quaternion)
    rec.put("base_twist", meas.base_twist)
    rec.put("q", meas.joint_positions)
    rec.put("dq", meas.joint_velocities)
    rec.put("q_des", ref.q_n)
    rec.put("dq_des", ref.dq_n)
    rec.put("wheel_speed", meas.wheel_velocities)
    rec.put("ee_position", info.ee_position)
    rec.put("ee_quaternion", quat_xyzw_from_rotation(info.ee_rotation))
    rec.put("ee_position_des", ref.p_e)
    rec.put("ee_quaternion_des", quat_xyzw_from_rotation(ref.R_e))
    rec.put("ee_twist_des", ref.v_e)
    rec.put("ee_position_error_m", info.position_error)
    rec.put("ee_orientation_error_rad", info.orientation_error)
    rec.put("client_position", meas.client_position)
    rec.put("client_quaternion", meas.client_quaternion)
    rec.put("client_twist", meas.client_twist)
    rec.put("F_c", meas.wrist_wrench)
    rec.put("F_c_estimate", info.F_c_estimate)
    rec.put("F_e_nominal", info.F_e_nominal)
    rec.put("F_e", info.F_e)
    rec.put("cmd_base_force", cmd.base_force)
    rec.put("cmd_base_torque", cmd.base_torque)
    rec.put("base_force", applied.base_force)
    rec.put("base_torque", applied.base_torque)
    rec.put("joint_torque", applied.joint_torques)
    rec.put("wheel_torque", applied.wheel_torques)
    rec.put("force_qp_ok", float(info.force_qp_ok))
    rec.put("force_qp_active", float(info.force_qp_active))
    rec.put("torque_qp_ok", float(info.torque_qp_ok))
    rec.put("torque_qp_active", float(info.torque_qp_active))
    rec.put("fault", float(bool(info.fault)))
    rec.put("saturated", float(saturated))
    rec.put("momentum_linear", mom["linear"])
    rec.put("momentum_angular", mom["angular"])
    rec.put("momentum_wheels", mom["wheels"])
    rec.put("momentum_client_linear", mom["client_linear"])
    rec.put("momentum_client_angular", mom["client_angular"])
    rec.put("base_client_distance_m", distance)
    rec.put("clearance_m", clearance)  # (after the last step; plants/mujoco.py)
    for name, value in plant.impulse.items():  # since the previous row (plants/mujoco.py), then zeroed
        rec.put(name, value)
        value.fill(0.0)
    rec.put("manipulability", info.manipulability)
    if getattr(plant, "thrusters", None) is not None:  # on/off thrusters: each one's thrust now
        rec.put("thrust", plant.thrust)
    for hook in rec.hooks:
        hook(rec, meas)
    rec.commit()
