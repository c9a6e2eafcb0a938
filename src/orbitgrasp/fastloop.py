"""The compiled mission loop: blocks of plain control steps of :func:`orbitgrasp.mission.run_mission`
in one call into ``orbitgrasp._core.Loop`` (csrc/loop.hpp).

A *plain* step is one in which the Python loop only measures, runs the controller, applies the
command, updates the peaks and steps the plant: after the first step of a phase and before the
capture window (approach), or after the grasp step (post-grasp). The compiled loop does exactly
that, with the same equations (the controller's compiled core), the same QP solver (daqp, here
from C, warm-started from the very buffers of the Python QP objects), the same clipping and the
same MuJoCo calls. The approach's capture window runs here too (:meth:`CompiledLoop.capture_window`):
the loop checks the capture before each step and hands the step back when the check passes or
the deadline is past, and computes the hand-over reference (the predicted grasp frame blended into
the measured one) from the measurement the controller sees. The log rows: where nothing else of
Python's happens at a row (no estimator columns, no identification sample), the loop writes the
raw pieces of each row inside its block (``Loop.set_rows``: the state, the controller's outputs,
the peaks and impulses since the previous row) and runs on; :meth:`CompiledLoop._write_rows`
makes the row from them with the functions the Python loop's row uses (one implementation of
every column, ``mission._record_row``). Otherwise the loop stops before the plant step of a
logged step, the Python loop writes the row from the plant and the controller, then steps the
plant. Everything else stays in Python: the first step, the grasp itself and every step the loop
declines (a bad measurement, an unbounded command: nothing of it is applied, the
Python path takes it and applies its fallback). An infeasible torque QP gets its documented
fallback here (the best effort of ``TorqueRedistributionQP._best_effort``, from the same
warm-start buffer).

``run_mission(..., loop="auto")`` uses it when it applies (:func:`unavailable_reason` says why
not): the compiled core with its loop is built, daqp QPs, the plain
:class:`~orbitgrasp.plants.mujoco.MujocoPlant`, :class:`~orbitgrasp.sensing.noise.SensorModel` and
:class:`~orbitgrasp.control.unified.UnifiedController` classes, no user reference.
Sensor noise and delay: the loop applies the sensor model of :mod:`orbitgrasp.sensing.noise` in C++ to
the same rows of standard normals (the model's block, drawn in Python from its seeded
Generator) and updates the model's delay buffer in place, so the two loops consume one random
stream, step for step, whichever of them takes a step. ``tests/test_fastloop.py`` checks that
both loops fly the same mission, with and without noise. With ``[sensors.flight]``
(:class:`~orbitgrasp.sensing.feed.FlightSensorModel`) the loop also takes the gyro's instants and
reads the client filter's prediction in the capture window's hand-over (``Loop.set_flight``, handed
over per block by the feed); ``tests/test_estimation.py`` checks both loops through the window.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numpy as np

from .control import compiled
from .control.law import TaskReference
from .control.qp import DenseQP
from .control.unified import _FORCE_MODELS, APPROACH, POST_GRASP, UnifiedController
from .model.mjcf import TOOL
from .ports import Command
from .errors import LoopUnavailableError
from .plants.mujoco import CLEARANCE_RANGE, IMPULSE_COLUMNS as IMPULSES, MujocoPlant
from .sensing.feed import FlightSensorModel
from .sensing.noise import SensorModel

DONE, PYTHON, DIVERGED, BEFORE_PLANT, EVENT = 0, 1, 2, 3, 4  # statuses of _core.Loop.run
# the log's peak columns (mission.Recorder.PEAKS), in the order of Loop.take
PEAKS = ("peak_ee_position_error_m", "peak_ee_orientation_error_rad", "peak_joint_error_rad",
         "peak_thruster_torque_Nm", "peak_force_ratio", "peak_torque_ratio")


def unavailable_reason(ctrl, plant, sensors) -> str | None:
    """None if the compiled loop can fly this mission, else why not."""
    core = compiled._core
    if core is None or not getattr(core, "HAS_LOOP", False):
        return "orbitgrasp._core was built without its mission loop (see setup.py)"
    if not getattr(core, "LOOP_HAS_WINDOW", False):  # (run's window argument, take's limit hits)
        return "orbitgrasp._core's loop is older than orbitgrasp.fastloop (rebuild: python setup.py build_ext --inplace)"
    if type(ctrl) is not UnifiedController or ctrl.core != "compiled":
        return "the controller is not a UnifiedController on the compiled core"
    if type(plant) is not MujocoPlant:
        return "the plant is not a MujocoPlant"
    if plant.command_path is not None and not getattr(core, "HAS_ACTUATORS", False):
        return "orbitgrasp._core was built without the actuators' command path (actuation/nonideal.py)"
    if type(sensors) not in (SensorModel, FlightSensorModel):  # (the feed's rows are the loop's, sensing/feed.py)
        return "the sensor model is not a SensorModel"
    if type(sensors) is FlightSensorModel and not getattr(core, "HAS_FLIGHT", False):
        return "orbitgrasp._core's loop is older than the flight-sensing feed (rebuild: python setup.py build_ext --inplace)"
    cfg = ctrl.config
    if cfg.qp_backend != "daqp":
        return f"the QP backend is {cfg.qp_backend!r} (the loop solves with daqp)"
    if ctrl._user_reference is not None:
        return "the controller follows a user reference"
    return None


def _mujoco_functions() -> dict[str, int]:
    """Addresses of the MuJoCo C functions the loop calls, from the libmujoco the Python
    bindings loaded."""
    libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco*")))
    if not libs:
        raise LoopUnavailableError("libmujoco was not found next to the mujoco package")
    lib = ctypes.CDLL(libs[0])
    return {k: ctypes.cast(getattr(lib, f), ctypes.c_void_p).value
            for k, f in (("forward", "mj_forward"), ("step", "mj_step"), ("forward_skip", "mj_forwardSkip"),
                         ("runge_kutta", "mj_RungeKutta"), ("geom_distance", "mj_geomDistance"),
                         ("object_velocity", "mj_objectVelocity"), ("subtree_vel", "mj_subtreeVel"))}


def _buffer(a: np.ndarray, name: str) -> np.ndarray:
    """``a`` itself if the core can use it in place (else pybind11 would hand it a copy)."""
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable):
        raise LoopUnavailableError(f"{name}: not a writable C-ordered float64 buffer")
    return a


class CompiledLoop:
    """Drives ``_core.Loop`` for one mission (see the module docstring)."""

    def __init__(self, ctrl: UnifiedController, plant: MujocoPlant, F_max: np.ndarray,
                 sensors: SensorModel | None = None):
        self.ctrl, self.plant = ctrl, plant
        self.sensors = sensors if sensors is not None and sensors.active else None
        d, m = plant.data, plant.model
        views = {k: _buffer(getattr(d, k), f"MjData.{k}") for k in
                 ("qpos", "qvel", "qfrc_applied", "qfrc_constraint", "xmat", "xpos", "site_xmat", "site_xpos")}
        ints = lambda idx: [int(i) for i in np.atleast_1d(idx)]  # noqa: E731
        plant_spec = dict(
            views, base_id=plant.base_id, client_id=plant.client_id, ee_site=plant.ee_site,
            client_qpos=plant.client_qpos, client_dof=plant.client_dof, arm_qpos=ints(plant.arm_qpos),
            arm_dof=ints(plant.arm_dof), wheel_qpos=ints(plant.wheel_qpos), wheel_dof=ints(plant.wheel_dof),
            tau_dof=ints(plant.tau_dof), joint_torque_limit=np.asarray(plant.joint_torque_limit, float),
            wheel_torque_limit=np.asarray(plant.wheel_torque_limit, float),
            wheel_speed_limit=np.asarray(plant.wheel_speed_limit, float),
            model=m._address, data=d._address, stage_vel=int(mujoco.mjtStage.mjSTAGE_VEL), rk4=plant._rk4,
            substeps=plant.substeps, **_mujoco_functions(),
            # the monitor of MujocoPlant.step (impulses, clearance, joint limits)
            subtree_com=_buffer(d.subtree_com, "MjData.subtree_com"), control_period=float(plant.control_period),
            geom_xpos=_buffer(d.geom_xpos, "MjData.geom_xpos"), geom_rbound=np.asarray(m.geom_rbound, float),
            pairs=[int(g) for pair in plant.clearance_pairs for g in pair], distmax=float(CLEARANCE_RANGE),
            joint_lower=np.asarray(plant.joint_lower, float), joint_upper=np.asarray(plant.joint_upper, float),
            monitor_clearance=bool(plant.monitor_clearance),
            # the grasp pair's exemption (MujocoPlant.update_grasp_exemption)
            grasp_site=int(plant.grasp_site), grasp_pairs=[int(x) for x in plant.grasp_pairs],
            grasp_envelope=float(plant.grasp_envelope), grasp_exempt=_buffer(plant.grasp_exempt, "grasp exemption"),
            handle_geom=int(plant.handle_geom), handle_affinity=int(plant._handle_affinity), tool_bit=int(TOOL),
            geom_conaffinity=m.geom_conaffinity,
            # the log rows inside a block (Loop.set_rows: momentum, the base-client distance)
            subtree_linvel=_buffer(d.subtree_linvel, "MjData.subtree_linvel"),
            subtree_angmom=_buffer(d.subtree_angmom, "MjData.subtree_angmom"),
            distance_geoms=[int(g) for g in plant._geoms],
        )
        fq, tq, cfg = ctrl.force_qp, ctrl.torque_qp, ctrl.config
        f_rows = ctrl.force_rows()  # eqs. (21), (22): 6 per client of the set with robust-set
        t_rows = 3 + len(tq.wheel_rows) + (ctrl.r if cfg.wheel_speed_max is not None else 0)  # eq. (25) and more
        ctrl_spec = dict(
            F_c_max=np.asarray(fq.F_c_max, float), F_max=np.asarray(F_max, float),
            force_model=_FORCE_MODELS[fq.model], force_qp=bool(cfg.force_qp), torque_qp=bool(cfg.torque_qp),
            max_generalized_force=float(cfg.max_generalized_force),
            x_prev_force=_buffer(fq.qp_for_rows(f_rows).warm_start, "force QP warm start"),
            x_prev_torque=_buffer(tq.qp_for_rows(t_rows).warm_start, "torque QP warm start"),
            force_rows=f_rows, torque_rows=t_rows,
        )
        cp = plant.command_path
        if cp is not None:  # actuators that are not ideal (actuation/nonideal.py)
            if cp.tau is not None:
                ctrl_spec.update(actuator_lag_alpha=float(cp.alpha), actuator_lag_tau=_buffer(cp.tau, "the torque lag state"))
            if cp.ripple_phase is not None:
                ctrl_spec.update(actuator_ripple_amplitude=float(cp.spec.wheel_ripple.amplitude_fraction),
                                 actuator_ripple_periods=float(cp.spec.wheel_ripple.periods_per_revolution),
                                 actuator_ripple_phase=np.asarray(cp.ripple_phase, float))
            if cp.E_f is not None:
                ctrl_spec.update(actuator_E_f=np.asarray(cp.E_f, float), actuator_E_t=np.asarray(cp.E_t, float))
        if ctrl.r > 0:  # the torque QP's best-effort fallback (TorqueRedistributionQP._best_effort)
            key = t_rows - 3
            if key > 0 and (tq._fallback is None or tq._fallback.nc != key):
                tq._fallback = DenseQP(ctrl.r, key, tq._qp.backend)  # (what its first use would make)
            ctrl_spec.update(fallback_rows=key, wheel_rows=len(tq.wheel_rows),
                             x_prev_fallback=_buffer(tq._fallback.warm_start, "torque fallback warm start")
                             if key > 0 else np.zeros(ctrl.r))
        sn = self.sensors
        if sn is not None:
            if sn.n is None:
                sn._layout(ctrl.n, ctrl.r)
            if (sn.n, sn.r) != (ctrl.n, ctrl.r):
                raise LoopUnavailableError("the sensor model's sizes are not the controller's")
            ctrl_spec.update(sensor_sigma=np.asarray(sn.sigma, float), sensor_delay=_buffer(sn.delay, "sensor delay"),
                             sensor_state=sn.state, client_rate_scale=float(sn.spec.client_rate_scale),
                             base_attitude_noise=sn.spec.base_attitude_noise_deg > 0,
                             client_attitude_noise=sn.spec.client_attitude_noise_deg > 0)
        # [sensors.flight]: the loop takes the gyro's instants within its blocks (sensing/feed.py)
        self.flight = sn if isinstance(sn, FlightSensorModel) else None
        if self.flight is not None:
            self.flight.loop_takes_gyro = True
        self._none = np.zeros(0)
        self._no_normals = np.zeros((0, 1))
        self._loop = compiled._core.Loop(ctrl._core, plant_spec, ctrl_spec)
        # log rows inside a block (run(..., rows)): the loop writes the row's sources, _row reads them
        self.rows_ok = bool(getattr(compiled._core, "LOOP_HAS_ROWS", False))
        self.row_writer = None  # mission._record_row (set by run_mission)
        self._row_data, self._rows = None, ()
        self._block_refs = None  # the reference rows of the last block (_run_loop)
        if self.rows_ok:
            self._row_layout = self._layout(m.nq, m.nv, ctrl.n, ctrl.r)
        self._h = float(m.opt.timestep)
        self._post_ref_arrays = None
        self._window = None  # (t_check, deadline, tolerance): capture_window
        self._window_set = False
        self._t_handover = np.inf
        self.steps = 0  # control steps taken here
        # a plant stepped elsewhere (period_end, held_step): the periods ended since the last
        # take of the loop's bookkeeping, and the plant time of that take
        self._periods, self._period_t0 = 0, 0.0

    def capture_window(self, t_check: float, deadline: float, tol) -> None:
        """Run the approach's capture window here too (see the module docstring): capture checks
        from ``t_check`` on, the ``deadline``, the :class:`~orbitgrasp.plants.mujoco.CaptureTolerance`."""
        self._window = (float(t_check), float(deadline),
                        np.array([tol.position, tol.orientation, tol.velocity, tol.angular_velocity], float))

    def _set_window(self) -> None:
        """Hand the window and the hand-over reference's data to the loop (once the approach
        trajectory exists: after the first step)."""
        ctrl, traj = self.ctrl, self.ctrl._ee_traj
        c = ctrl.client_desc
        t_check, deadline, tol = self._window
        self._t_handover = float(traj.t0 + traj.t_a)  # (the hand-over reads the client after it)
        self._loop.set_window(t_check, deadline, tol, self._t_handover, float(ctrl.config.handover_time),
                              np.asarray(c.body.inertia, float), np.asarray(c.grasp_rotation, float),
                              np.asarray(c.grasp_translation, float))
        self._window_set = True

    # ------------------------------------------------------------------------------------------
    def plain_steps(self, count: int, t_check: float) -> int:
        """How many of the next ``count`` steps (from the plant's time on) are plain steps."""
        ctrl, plant = self.ctrl, self.plant
        if ctrl.steps == 0 or ctrl._user_reference is not None:
            return 0
        if ctrl.phase == POST_GRASP:
            return count if plant.grasped else 0
        if ctrl.phase != APPROACH or plant.grasped or ctrl._ee_traj is None:
            return 0
        if self._window is not None:  # the capture window and the hand-over run here
            if not self._window_set:
                self._set_window()
            return count
        # before the capture window and the reference's hand-over
        end = min(t_check, ctrl._ee_traj.t0 + ctrl._ee_traj.t_a)
        k = 0
        for t in self._step_times(count):
            if t >= end:
                break
            k += 1
        return k

    def _step_times(self, count: int):
        """The times of the next ``count`` steps, as MuJoCo advances its clock (one addition of
        the timestep per substep: the same floats)."""
        t, h, substeps = self.plant.data.time, self._h, self.plant.substeps
        for _ in range(count):
            yield t
            for _ in range(substeps):
                t += h

    def _measured_times(self, count: int, times: np.ndarray | None = None) -> np.ndarray:
        """The time stamps of what the controller sees at the next ``count`` steps: the plant's
        times (``times``, if given: those of :meth:`_step_times`), or with a sensor delay those of
        the delayed measurements (SensorModel.apply)."""
        if times is None:
            times = np.fromiter(self._step_times(count), float, count)
        sn = self.sensors
        if sn is None or sn.spec.delay_steps == 0:
            return times
        filled = int(sn.state[0])
        seen = np.concatenate([sn.delay[:filled, 0], times])
        return seen[[sn.delayed_index(i) for i in range(count)]]

    def _references(self, count: int, times: np.ndarray | None = None) -> tuple:
        """The reference arrays of the next ``count`` steps (post-grasp: the set-point's, one row)
        and the last step's :class:`TaskReference`; ``times``: the steps' plant times, if known."""
        ctrl = self.ctrl
        exc = ctrl._excitation if ctrl.phase == POST_GRASP else None  # (identification: a moving post-grasp reference)
        if ctrl.phase == POST_GRASP and (exc is None or self._measured_times(1)[0] >= exc.t_end):
            if self._post_ref_arrays is None or self._post_ref_arrays[0] is not ctrl._post_ref:
                r = ctrl._post_ref
                self._post_ref_arrays = (r, tuple(np.ascontiguousarray(np.asarray(x, float)[None]) for x in
                                                  (r.R_e, r.p_e, r.v_e, r.a_e, r.q_n, r.dq_n, r.ddq_n)))
            return self._post_ref_arrays[1], ctrl._post_ref
        n = ctrl.n
        out = (np.empty((count, 3, 3)), np.empty((count, 3)), np.empty((count, 6)), np.empty((count, 6)),
               np.empty((count, n)), np.empty((count, n)), np.empty((count, n)))
        if ctrl._ref_core is not None and ctrl.phase != POST_GRASP:  # the approach's references in one call (csrc/reference.hpp; post-grasp: the excitation's, below)
            ctrl._ref_core.fill(self._measured_times(count, times), *out)
            return out, TaskReference(*(x[-1].copy() for x in out))
        ref = None
        for i, t in enumerate(self._measured_times(count, times)):
            ref = ctrl.reference(t)
            for a, x in zip(out, (ref.R_e, ref.p_e, ref.v_e, ref.a_e, ref.q_n, ref.dq_n, ref.ddq_n)):
                a[i] = x
        return out, ref

    def _monitored(self, taken: tuple, t_start: float, plant_steps: int, lever0=None, thrust_done: int = 0) -> None:
        """The monitor's part of ``Loop.take`` (impulses, clearance) into the plant's bookkeeping;
        ``plant_steps``: how many plant steps the loop took (none: its last clearance is older
        than the plant's). On/off thrusters (``lever0``: :meth:`MujocoPlant.lever` before the
        steps): their impulse, constant thrust over the steps (the loop applied no base wrench), but
        for the first ``thrust_done`` (added up to the log rows inside the block: :meth:`_write_rows`)."""
        if plant_steps <= 0:  # (nothing stepped: no impulse, no clearance)
            return
        plant = self.plant
        if lever0 is not None:
            plant.add_thrust_impulse(*lever0, (plant_steps - thrust_done) * plant.control_period)
        impulse = plant.impulse
        for name, value in zip(IMPULSES, taken[10:15]):  # the monitor of MujocoPlant.step
            impulse[name] += value
        x, pair, after, last, steps, first, side = taken[15:22]
        if steps.any():  # joint-limit hits (MujocoPlant._monitor's; per row, rarely any)
            for j in np.flatnonzero(steps):
                if plant.limit_steps[j] == 0:
                    plant.limit_first_t[j] = t_start + first[j] * self._h * plant.substeps
                    plant.limit_side[j] = side[j]
                plant.limit_steps[j] += steps[j]
        plant.last_clearance = last
        plant.switch_contacts()
        if x < plant.min_clearance:
            plant.min_clearance, plant.min_clearance_pair = x, plant._pair_names[pair]
            plant.min_clearance_time = t_start + after * self._h * plant.substeps

    def _layout(self, nq: int, nv: int, n: int, r: int) -> dict[str, slice]:
        """The fields of a log row the loop writes (``Loop.set_rows``: their order), as slices."""
        N = 6 + n + r
        widths = (("t", 1), ("qpos", nq), ("qvel", nv), ("R_base", 9), ("R_client", 9), ("p_client", 3), ("p_ee", 3),
                  ("R_ee", 9), ("qfrc_client", 6), ("Gamma", N), ("applied", N), ("saturated", 1), ("F_e", 6),
                  ("flags", 4), ("ee_position", 3), ("ee_rotation", 9), ("q_err", n), ("F_e_nom", 6), ("F_c_est", 6),
                  ("dx_e", 3), ("manipulability", 1), ("orientation_error", 1), ("R_e", 9), ("p_e", 3), ("v_e", 6),
                  ("a_e", 6), ("q_n", n), ("dq_n", n), ("ddq_n", n), ("peaks", 6), ("imp_f", 3), ("imp_tau", 3),
                  ("imp_L", 3), ("imp_joint", n), ("imp_wheel", r), ("clearance", 1), ("linvel0", 3), ("angmom0", 3),
                  ("linvel_client", 3), ("angmom_client", 3), ("distance", 1), ("p_base", 3), ("com", 3))
        out, i = {}, 0
        for name, w in widths:
            out[name] = slice(i, i + w)
            i += w
        if i != self._loop.row_width:
            raise LoopUnavailableError(f"the loop's log row is {self._loop.row_width} wide, not {i} (rebuild the core)")
        return out

    def _write_rows(self, rec, post: bool, lever0=None) -> tuple[object, int]:
        """The log rows the last ``Loop.run`` wrote (``rows`` of :meth:`run`), in order, through
        :attr:`row_writer` (mission._record_row) with the same pieces the Python loop's row takes
        from the plant and the controller, made by the same functions (:meth:`MujocoPlant.measurement`,
        :meth:`MujocoPlant.wrench_from`, :meth:`MujocoPlant.momentum_from`,
        :meth:`UnifiedController.compiled_info`); the peaks and impulses since the previous row go
        to ``rec`` and the plant's impulse sums first; on/off thrusters (``lever0``: as :meth:`run`'s)
        add their impulse up to each row. Returns the lever and the block's steps from which the
        thrusters' impulse is still to be added (:meth:`_monitored`)."""
        data, self._row_data = self._row_data, None
        if data is None or not len(data):
            return lever0, 0
        plant, ctrl, L = self.plant, self.ctrl, self._row_layout
        n, thrust = ctrl.n, plant.thrusters is not None
        impulse, prev = plant.impulse, 0
        for step, row in zip(self._rows, data):
            x = {k: row[v] for k, v in L.items()}
            if lever0 is not None:  # (the thrust is constant within the block)
                lever = (x["R_base"].reshape(3, 3).copy(), x["p_base"] - x["com"])
                plant.add_thrust_impulse(*lever0, (step - prev) * plant.control_period, end=lever)
                lever0, prev = lever, step
            for name, value in zip(PEAKS, x["peaks"]):
                rec.peak(name, value)
            if thrust:  # (the thrust is the block's: a valve change ends a block)
                rec.peak("peak_thruster_torque_Nm", float(np.abs(plant.thrust_wrench[3:]).max()))
            for name, value in zip(IMPULSES, (x["imp_f"], x["imp_tau"], x["imp_L"], x["imp_joint"], x["imp_wheel"])):
                impulse[name] += value
            R_base, R_client = x["R_base"].reshape(3, 3), x["R_client"].reshape(3, 3)
            qvel = x["qvel"]
            wrench = plant.wrench_from(x["qfrc_client"], R_client, x["p_client"], x["R_ee"].reshape(3, 3),
                                       x["p_ee"]) if post else np.zeros(6)
            meas = plant.measurement(float(x["t"][0]), x["qpos"], qvel, R_base, R_client, wrench, post)
            ref = TaskReference(x["R_e"].reshape(3, 3), x["p_e"], x["v_e"], x["a_e"], x["q_n"], x["dq_n"], x["ddq_n"])
            f = x["flags"]
            info = ctrl.compiled_info(post, ref, x["F_e"], f[0] != 0, f[1] != 0, f[2] != 0, f[3] != 0, x["ee_position"],
                                      x["ee_rotation"].reshape(3, 3), x["q_err"], x["F_e_nom"], x["F_c_est"], x["dx_e"],
                                      float(x["manipulability"][0]), float(x["orientation_error"][0]))
            applied, saturated = self._plant_command(x["applied"], bool(x["saturated"][0]))
            mom = plant.momentum_from(x["linvel0"], x["angmom0"], x["linvel_client"], x["angmom_client"], R_base,
                                      qvel[plant._wheel_v])
            self.row_writer(rec, plant, meas, info, Command.from_generalized(x["Gamma"], n), applied, saturated,
                            post, mom, float(x["distance"][0]), float(x["clearance"][0]))
        return lever0, prev

    def _plant_command(self, applied: np.ndarray, saturated: bool) -> tuple[Command, bool]:
        """What acts on the plant after a compiled step with the clipped command ``applied``
        (generalized) and its ``saturated`` flag: with on/off thrusters the base part is what the
        open valves push (plants/mujoco.py)."""
        plant = self.plant
        a = Command.from_generalized(applied, self.ctrl.n)
        if plant.thrusters is None:
            return a, saturated
        return (Command(plant.thrust_wrench[0:3].copy(), plant.thrust_wrench[3:6].copy(), a.joint_torques, a.wheel_torques),
                plant.pulsed_saturated(np.concatenate([a.joint_torques, a.wheel_torques])))

    def wrench_sum(self) -> tuple[np.ndarray, int]:
        """The sum of the true grasp wrenches of the post-grasp steps this loop ran since the last
        call, and their number (the identification's mean F/T reading: sensing/identification.py)."""
        total, count = self._loop.take_wrench()
        return np.asarray(total, float), int(count)

    # -- a plant stepped elsewhere: the Basilisk engine (plants/basilisk_mission.py) keeps the
    # mirror's MjData at Basilisk's state and steps the controller here at every tick ----------
    def held_step(self, settle: bool, rec) -> tuple[int, Command | None]:
        """One plain step (:meth:`plain_steps`) stopped before its plant step, for a plant another
        simulator steps: its command is :attr:`applied`, the plant's period starts with it (the
        impulses' first half, at this state) and ends with :meth:`period_end`. Returns
        ``(status, command)``. With ``settle``, the bookkeeping of :meth:`run` (of the steps and
        periods since the last one), ``ctrl.info`` and the command, for a log row; without, the
        peaks and counters wait in the loop for the next :meth:`run` or :meth:`settle` (command
        None). Status ``PYTHON``: declined, nothing applied, settled (the Python step takes it)."""
        t_start = self._period_t0 if self._periods else self.plant.data.time
        post, window, last_ref, done, status = self._run_loop(1, True)
        if status == BEFORE_PLANT:
            self._loop.period_start()
            if not settle:
                return status, None
        return status, self._finish(rec, post, window, last_ref, done, status, t_start)

    @property
    def applied(self) -> np.ndarray:
        """The last step's clipped generalized command ``[f_b; tau_b; tau_joints; tau_wheels]``
        (base axes for the thrusters)."""
        return self._loop.applied

    def period_end(self) -> int:
        """The end of that period, once the plant's MjData holds its new state (after
        ``mj_forward``): the impulses' second half and the monitor, ``DONE`` or ``EVENT`` (an
        overlap: :meth:`settle`, then the plant's own monitor records it)."""
        self._periods += 1
        return self._loop.period_end()

    def settle(self, rec) -> None:
        """Fold what waits in the loop (:meth:`held_step` steps, :meth:`period_end` periods) into
        ``rec``, the controller, its QPs and the plant, as :meth:`run` does at its end."""
        self._finish(rec, False, False, None, 0, DONE, self._period_t0)

    def set_basilisk(self, state: int, forces: int, commands: list[int], r0, v0, n: float) -> None:
        """The Basilisk payloads for :meth:`basilisk_tick` (``Loop.set_basilisk``, csrc/loop.hpp):
        the state message's and the constraint forces' addresses (0: not yet known), one address
        per double of the command, the circular reference orbit (``n = 0``: none)."""
        self._loop.set_basilisk(int(state), int(forces), [int(a) for a in commands],
                                np.asarray(r0, float), np.asarray(v0, float), float(n))
        self._tick_time = np.zeros(1)
        n = self.ctrl.n
        self._tick_refs = (np.empty((1, 3, 3)), np.empty((1, 3)), np.empty((1, 6)), np.empty((1, 6)),
                           np.empty((1, n)), np.empty((1, n)), np.empty((1, n)))

    def basilisk_tick(self, t: float, grasped: bool, rec) -> int:
        """The tick after a held step in one call into the loop (``Loop.basilisk_tick``): the
        Basilisk state of time ``t`` into the plant's MjData, the period's end (:meth:`period_end`),
        the next plain step stopped before its plant step (:meth:`held_step` without settling) and
        its command into Basilisk's payloads. Returns ``BEFORE_PLANT`` (done), ``EVENT`` (synced, an
        overlap at the period's end: no step taken), ``PYTHON`` (synced, the step declined and
        settled: the Python step takes it), ``DIVERGED`` (the state is not finite) or -1 (the
        payloads are not as set: nothing done)."""
        ctrl, plant = self.ctrl, self.plant
        plant.data.time = t
        post = ctrl.phase == POST_GRASP
        window = self._window is not None and not post
        sn = self.sensors
        times = self._none
        if sn is not None or window:
            times = self._tick_time
            times[0] = t
        if not post and ctrl._ref_core is not None and (sn is None or sn.spec.delay_steps == 0):
            refs = self._tick_refs  # (the approach: _references' compiled rows; its TaskReference if settled)
            self._tick_time[0] = t
            ctrl._ref_core.fill(self._tick_time, *refs)
            self._tick_ref = None
        else:
            refs, self._tick_ref = self._references(1, times if times.size == 1 else None)
        if sn is not None:
            sn.reserve(1)
            normals = sn.block
        else:
            normals = self._no_normals
        status = self._loop.basilisk_tick(t, grasped, post, *refs, ctrl.torque_qp.tau_b_max, plant.force_limit,
                                          plant.torque_limit, times, normals, window)
        if status in (EVENT, PYTHON, BEFORE_PLANT):
            self._periods += 1
        if status == PYTHON:  # (as held_step: nothing applied, settled)
            self._finish(rec, post, window, None, 0, status, self._period_t0)
        return status

    def basilisk_settle(self, rec) -> Command:
        """After :meth:`basilisk_tick` returned ``BEFORE_PLANT``, what :meth:`held_step` with
        ``settle`` does after its step: the bookkeeping into ``rec``, the controller and the
        plant, ``ctrl.info``; returns the step's command (for its log row)."""
        post = self.ctrl.phase == POST_GRASP
        window = self._window is not None and not post
        last_ref = self._tick_ref
        if last_ref is None:  # (the compiled approach rows, as _references makes it)
            last_ref = TaskReference(*(x[-1].copy() for x in self._tick_refs))
        return self._finish(rec, post, window, last_ref, 1, BEFORE_PLANT, self._period_t0)

    def plant_step(self) -> int:
        """The plant step of a step that :meth:`run` stopped before it (``BEFORE_PLANT``), with the
        same bookkeeping as :meth:`MujocoPlant.step`: ``DONE``, ``DIVERGED`` or ``EVENT``."""
        plant = self.plant
        t_start = plant.data.time
        lever0 = plant.lever() if plant.thrusters is not None and plant.thrust.any() else None  # (none: no thrust)
        status = self._loop.plant_step()
        self._monitored(self._loop.take(), t_start, 1, lever0)  # (no control step: no peaks, no counters)
        if status == EVENT:
            plant._monitor(self._h * plant.substeps, limits=False)  # (the loop counted the limits)
        return status

    def _run_loop(self, count: int, before_plant: bool, rows=()) -> tuple[bool, bool, object, int, int]:
        """``Loop.run`` for the next ``count`` steps (with the log rows of the steps ``rows``:
        :meth:`run`): ``(post, window, last reference, done, status)``."""
        ctrl, plant = self.ctrl, self.plant
        post = ctrl.phase == POST_GRASP
        window = self._window is not None and not post
        sn = self.sensors
        times = np.fromiter(self._step_times(count), float, count) if sn is not None or window or rows else self._none
        refs, last_ref = self._references(count, times if times.size == count else None)
        self._block_refs = refs  # (a contact's row: _finish)
        if sn is not None:
            sn.reserve(count)
            normals = sn.block
        else:
            normals = self._no_normals
        if self.flight is not None:  # the gyro's instants and, in the window's hand-over, the client estimate
            self.flight.loop_block(self._loop, times, window and times[count - 1] > self._t_handover)
        self._rows = rows
        if rows:
            self._loop.set_rows(rows)
        done, status = self._loop.run(count, post, *refs, ctrl.torque_qp.tau_b_max, plant.force_limit,
                                      plant.torque_limit, before_plant, times, normals, window)
        if self.flight is not None:
            self.flight.loop_done(self._loop)
        self._row_data = self._loop.rows() if rows else None
        return post, window, last_ref, done, status

    def _take(self, rec, t_start: float, plant_steps: int, lever0=None, thrust_done: int = 0) -> int:
        """The loop's bookkeeping since its last take: peaks to ``rec``, QP counters, the monitor
        (:meth:`_monitored`, with the periods a plant stepped elsewhere ended); the steps it counted."""
        taken = self._loop.take()
        for name, value in zip(PEAKS, taken[:6]):
            rec.peak(name, value)
        steps, f_solves, f_failures, t_solves = taken[6:10]
        self._monitored(taken, t_start, plant_steps, lever0, thrust_done)
        ctrl = self.ctrl
        ctrl.force_qp.solves += f_solves
        ctrl.force_qp.failures += f_failures
        ctrl.torque_qp.solves += t_solves
        ctrl.torque_qp.failures += taken[22]
        self._periods, self._period_t0 = 0, self.plant.data.time
        return steps

    def run(self, count: int, before_plant: bool, rec, rows=()) -> tuple[int, int, Command | None]:
        """Run ``count`` plain steps (see :meth:`plain_steps`); with ``before_plant`` the last one
        stops before its plant step and its command is returned (``ctrl.info`` is set), for its
        log row. ``rows``: the steps of the block (increasing, >= 1, with :attr:`rows_ok`) whose log
        rows the loop writes (mission._record_row gets them here: :meth:`_write_rows`), so that the
        block need not end at them. Peaks go to ``rec``, counters to the controller and its QPs.
        Returns ``(steps done, status, command)``."""
        plant = self.plant
        t_start = plant.data.time if not self._periods else self._period_t0
        lever0 = plant.lever() if plant.thrusters is not None and plant.thrust.any() else None  # (none: no thrust)
        post, window, last_ref, done, status = self._run_loop(count, before_plant, rows)
        return done, status, self._finish(rec, post, window, last_ref, done, status, t_start, lever0)

    def _core_info(self, post: bool, window: bool, i: int):
        """``ctrl.info`` of the block's step ``i`` (its last one: the core and the loop hold its
        outputs), with that step's reference (:meth:`_references`' rows; in the capture window's
        hand-over the loop's own)."""
        ctrl, loop, core = self.ctrl, self._loop, self.ctrl._core
        if window:
            ref = TaskReference(np.array(loop.ref_R), np.array(loop.ref_p), np.array(loop.ref_v), np.array(loop.ref_a),
                                *(np.array(x[min(i, len(x) - 1)]) for x in self._block_refs[4:]))
        else:
            ref = TaskReference(*(np.array(x[min(i, len(x) - 1)]) for x in self._block_refs))
        return ctrl.compiled_info(post, ref, loop.F_e, loop.force_ok, loop.force_active, loop.torque_ok,
                                  loop.torque_active, core.ee_position, core.ee_rotation, core.q_err, core.F_e_nom,
                                  core.F_c_est, core.dx_e, core.manipulability(), core.orientation_error(ref.R_e))

    def _finish(self, rec, post, window, last_ref, done, status, t_start, lever0=None) -> Command | None:
        """:meth:`run`'s bookkeeping after ``Loop.run`` (:meth:`_take`, the plant's command, the
        controller's counters and, for a step stopped before its plant step, ``ctrl.info``): the
        command of that step, or None."""
        ctrl, plant, loop = self.ctrl, self.plant, self._loop
        lever0, thrust_done = self._write_rows(rec, post, lever0)  # (the rows within the block first: their peaks and impulses)
        steps = self._take(rec, t_start, done - (status == BEFORE_PLANT) + self._periods, lever0, thrust_done)
        cmd = None
        if steps:  # (done, and the held steps: held_step)
            plant.applied, plant.saturated = self._plant_command(loop.applied, bool(loop.saturated))
            # the base: what the open valves push (plants/mujoco.py), in the block's steps after its
            # last log row (a step stopped before its plant step: mission's, after its valves)
            after = done - (status == BEFORE_PLANT) - (thrust_done + 1 if thrust_done else 0)
            if plant.thrusters is not None and after > 0:
                rec.peak("peak_thruster_torque_Nm", float(np.abs(plant.thrust_wrench[3:]).max()))
        if status == EVENT:  # an overlap after the last step: the plant records it (the loop counted the limits)
            plant._monitor(self._h * plant.substeps, limits=False)
            if done and self._block_refs is not None:  # the contact's row: ctrl.info of the step that met it
                ctrl.info = self._core_info(post, window, done - 1)
        if status == BEFORE_PLANT:
            ctrl.steps += steps - 1  # finish_compiled_step counts the last one
            if window:  # the reference the loop used (the hand-over's blend)
                lr = last_ref
                last_ref = TaskReference(np.array(loop.ref_R), np.array(loop.ref_p), np.array(loop.ref_v),
                                         np.array(loop.ref_a), lr.q_n, lr.dq_n, lr.ddq_n)
            cmd = ctrl.finish_compiled_step(post, last_ref, loop.F_e, loop.force_ok, loop.force_active, loop.torque_ok,
                                            loop.torque_active)
        else:
            ctrl.steps += steps
        self.steps += steps
        return cmd
