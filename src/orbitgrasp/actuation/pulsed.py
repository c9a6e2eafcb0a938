"""The base wrench flown by on/off thrusters in a mission: allocation and modulation at the valve
period, the valve pattern at every control step, and what it cost.

The mission loop (:func:`orbitgrasp.mission.run_mission`) runs the controller at the control rate
``dt``; with ``[servicer.thrusters] model = "pulsed"`` the plant does not apply the commanded
base wrench but the thrust of the valves that are open. Once per valve period ``T = P dt``
(``P`` an integer), at its first control step ``k_0 = j P``:

1. the controller's base force and torque of that step (``Command.base_force``,
   ``base_torque``; B axes, about B's origin) are the period's command ``w_j`` (sampled at the
   period start: both mission loops see it, step for step);
2. :class:`~orbitgrasp.actuation.allocation.ThrusterAllocator` turns ``w_j`` into thrusts
   ``c_j`` in ``[0, f_max]`` (the wrench first, then propellant; saturation torque first);
3. :class:`~orbitgrasp.actuation.modulation.PulseModulator` (resolution ``dt``) turns ``c_j``
   into on-times ``tau_j`` (0, or ``t_min <= tau_j <= T``; multiples of ``dt``): thruster ``i``
   is open during the steps ``k_0 <= k < k_0 + tau_j,i / dt``.

The realized wrench of period ``j`` is ``B f_max tau_j / T`` averaged over the period; the
commanded-vs-realized error is ``w_j`` minus that (force in N, torque in N m), kept per period.
So the valve pattern changes only at period starts and at the steps where a valve closes; the
compiled mission loop runs the steps in between without Python (:meth:`next_change`).

After the grasp (``[servicer.thrusters]`` ``post_grasp_*``): the deadband's post-grasp level,
the hold-off (:meth:`PulsedThrusters.set_hold_off`: once no valve has opened for a quiet time,
the arming level rises for the rest of the mission) and, beginning with it, the momentum dump
(:meth:`PulsedThrusters.set_dump`, :mod:`orbitgrasp.actuation.dump`): in the periods it fires,
its planned on-times are flown instead of the command.

Propellant: thruster ``i`` burns ``f_max,i / (Isp_i g0)`` kg/s while open, so a period costs
``sum_i f_max,i tau_j,i / (Isp_i g0)``. The plant's base mass stays constant (a 360 kg base
burns tens of grams per mission: 1e-4 of its mass).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ThrusterLayoutError
from .allocation import ThrusterAllocator
from .modulation import DEADBAND_ON, PulseModulator
from .thrusters import G0, ThrusterLayout

#: the pulse metrics of a mission (:meth:`PulsedThrusters.metrics`), for docs and reports
METRIC_KEYS = (
    "thruster_pulses", "thruster_pulses_per_s", "thruster_pulses_per_s_at_rest", "propellant_kg", "total_impulse_Ns", "thruster_duty_cycle_mean", "thruster_duty_cycle_max",
    "thrust_force_error_rms_N", "thrust_force_error_max_N", "thrust_torque_error_rms_Nm", "thrust_torque_error_max_Nm",
    "thruster_torque_period_max_Nm", "thrust_saturated_periods", "valve_periods", "thruster_hold_off_time_s",
    "thruster_dump_rounds", "thruster_dump_impulse_Ns", "thruster_dump_residual_Ns", "thruster_dump_end_s",
)


def steps_per_period(layout: ThrusterLayout, control_period: float, source: str = "<layout>") -> int:
    """``P = T / dt``: the valve period and the minimum on-times must be whole control periods
    (the plant switches a valve between control steps), else ThrusterLayoutError."""
    where = "servicer.thrusters.layout"
    P = layout.valve_period / control_period
    if abs(P - round(P)) > 1e-9 * max(1.0, P) or round(P) < 1:
        raise ThrusterLayoutError(source, where, f"a valve period that is a whole number of control periods "
                                  f"({control_period:g} s; got {layout.valve_period:g} s)")
    m = layout.min_on_time / control_period
    if np.any(np.abs(m - np.round(m)) > 1e-9 * np.maximum(1.0, m)):
        raise ThrusterLayoutError(source, where, f"minimum on-times that are whole control periods ({control_period:g} s)")
    return int(round(P))


class PulsedThrusters:
    """Allocation, modulation and the valve pattern of one mission (see the module docstring)."""

    def __init__(self, layout: ThrusterLayout, control_period: float, deadband_fraction: float | None = None,
                 source: str = "<layout>"):
        self.layout = layout
        self.dt = float(control_period)
        self.P = steps_per_period(layout, control_period, source)
        self.allocator = ThrusterAllocator(layout)
        on = (DEADBAND_ON if deadband_fraction is None else float(deadband_fraction)) * layout.max_force
        self.modulator = PulseModulator.for_layout(layout, resolution=self.dt, on_level=on)
        self.k0 = None  # first step of the current period
        self.next_close = 0  # no valve pattern changes before this step within the period
        self.on_steps = np.zeros(layout.count, dtype=np.int64)
        self._zero = np.zeros(layout.count)
        self._hold = None  # the pending hold-off (set_hold_off): (quiet since step, quiet steps, arming fraction)
        self.hold_off_time = None  # s: when the hold-off began
        self.dump = None  # the momentum dump that begins with the hold-off (set_dump; actuation/dump.py)
        self.periods: list[tuple] = []  # (t, commanded wrench (6,), realized mean wrench (6,), exact, on-times (N,))

    def set_deadband(self, fraction: float) -> None:
        """New arming level ``fraction f_max`` (disarm at half of it) from the next period on; the
        triggers' states and the remainders are kept."""
        trig = self.modulator.trigger
        trig.on = float(fraction) * self.layout.max_force
        trig.off = 0.5 * trig.on

    def set_hold_off(self, k: int, quiet_s: float, fraction: float) -> None:
        """The post-grasp hold-off (docs/assumptions.md Sec. 15): once no valve has opened for
        ``quiet_s`` seconds, counted from step ``k`` or from the end of the last pulse after it,
        the arming level becomes ``fraction f_max`` (disarm at half of it) for the rest of the
        mission, from the period that starts then (:attr:`hold_off_time`)."""
        self._hold = (int(k), int(round(float(quiet_s) / self.dt)), float(fraction))

    def set_dump(self, torque_limit, **kwargs) -> None:
        """Begin the hold-off with a momentum dump (:class:`~orbitgrasp.actuation.dump.MomentumDump`,
        ``torque_limit``: the thrusters' torque box of eq. (25), N m): while it is active,
        :meth:`new_period` needs ``stack`` and flies the dump's plans instead of the command."""
        from .dump import MomentumDump

        self.dump = MomentumDump(self.layout, self.dt, torque_limit, **kwargs)

    @property
    def needs_stack(self) -> bool:
        """The dump is measuring or firing: :meth:`new_period` reads its ``stack`` estimate."""
        return self.dump is not None and self.dump.active

    # ------------------------------------------------------------------------------------------
    def is_period_start(self, k: int) -> bool:
        return k % self.P == 0

    def new_period(self, k: int, t: float, force, torque, stack=None) -> np.ndarray:
        """Start the period at step ``k`` (time ``t``) for the commanded base force and torque;
        the thrusts of step ``k``. ``stack``: the dump's estimate of the stack (a callable,
        :class:`~orbitgrasp.actuation.dump.MomentumDump`), read only while :attr:`needs_stack`.
        In a period the dump fires, its plan is flown and recorded as the period's command."""
        if self._hold is not None and k >= self._hold[0] + self._hold[1]:  # quiet long enough: the hold-off
            self.set_deadband(self._hold[2])
            self._hold = None
            self.hold_off_time = t
            if self.dump is not None:
                self.dump.start(t)
        plan = self.dump.period(t, stack) if self.needs_stack else None
        if plan is not None:
            tau, a = plan, None
        else:
            a = self.allocator.allocate(force, torque)
            tau = self.modulator.step(a.forces)
            if self.needs_stack and tau.any():
                self.dump.restart_measurement()
        self.k0 = k
        self.on_steps = np.rint(tau / self.dt).astype(np.int64)
        if self._hold is not None and self.on_steps.any():  # (the quiet time counts from the end of this pulse)
            self._hold = (k + int(self.on_steps.max()), *self._hold[1:])
        ends = self.on_steps[self.on_steps > 0]
        self.next_close = k + int(ends.min()) if ends.size else k + self.P  # the first valve to close
        realized = self.layout.B @ (self.layout.max_force * tau) / self.modulator.T
        if a is None:  # a dump period: its plan (rounded) is what the thrusters were commanded
            self.periods.append((t, realized.copy(), realized, True, tau))
        else:
            self.periods.append((t, np.concatenate([force, torque]), realized, a.exact, tau))
        return self.thrust_at(k)

    def thrust_at(self, k: int) -> np.ndarray:
        """Thrusts (N, one per thruster) during step ``k`` of the current period."""
        if self.k0 is None:
            return self._zero
        return np.where(k - self.k0 < self.on_steps, self.layout.max_force, 0.0)

    def changed_at(self, k: int) -> np.ndarray | None:
        """The thrusts of step ``k`` if a valve closes at ``k`` (within the current period), else None."""
        if k < self.next_close or self.k0 is None:
            return None
        u = self.thrust_at(k)
        later = self.on_steps[self.k0 + self.on_steps > k]
        self.next_close = self.k0 + int(later.min()) if later.size else self.k0 + self.P
        return u

    def next_change(self, k: int) -> int:
        """The first step after ``k`` at which the valve pattern may change (a closing valve or
        the next period's start)."""
        nxt = (k // self.P + 1) * self.P
        if self.k0 is not None:
            ends = self.k0 + self.on_steps
            later = ends[ends > k]
            if later.size:
                nxt = min(nxt, int(later.min()))
        return nxt

    @property
    def saturated(self) -> bool:
        """The current period's command was outside the attainable set (allocation saturated)."""
        return bool(self.periods) and not self.periods[-1][3]

    # ------------------------------------------------------------------------------------------
    def metrics(self, t_end: float, t_rest: float | None = None) -> dict:
        """The pulse metrics (:data:`METRIC_KEYS`) of a mission that ended at ``t_end`` (s);
        ``t_rest``: the instant from which the stack is at rest (pulses per second after it),
        or None. Rates are per second of the mission (from its first valve period)."""
        lay, mod = self.layout, self.modulator
        n = len(self.periods)
        out = dict.fromkeys(METRIC_KEYS)
        out["valve_periods"] = n
        out["thruster_hold_off_time_s"] = self.hold_off_time
        if self.dump is not None:
            out.update(self.dump.metrics())
        t = np.array([p[0] for p in self.periods])
        duration = t_end - t[0] if n else 0.0
        if n == 0 or duration <= 0:
            return out
        cmd = np.array([p[1] for p in self.periods])
        real = np.array([p[2] for p in self.periods])
        tau = np.array([p[4] for p in self.periods])
        starts = _pulse_starts(tau, mod.T)
        out["thruster_pulses"] = int(starts.sum())
        out["thruster_pulses_per_s"] = float(starts.sum(axis=0).max() / duration)
        if t_rest is not None and t_rest < t_end:
            after = t >= t_rest
            out["thruster_pulses_per_s_at_rest"] = float(starts[after].sum(axis=0).max() / (t_end - t_rest))
        impulse = tau * lay.max_force  # (periods, N) N s
        out["total_impulse_Ns"] = float(impulse.sum())
        out["propellant_kg"] = float((impulse @ lay.propellant_per_impulse).sum())
        duty = tau.sum(axis=0) / (n * mod.T)
        out["thruster_duty_cycle_mean"] = float(duty.mean())
        out["thruster_duty_cycle_max"] = float(duty.max())
        ef = np.linalg.norm(cmd[:, :3] - real[:, :3], axis=1)
        et = np.linalg.norm(cmd[:, 3:] - real[:, 3:], axis=1)
        out["thrust_force_error_rms_N"] = float(math.sqrt(np.mean(ef**2)))
        out["thrust_force_error_max_N"] = float(ef.max())
        out["thrust_torque_error_rms_Nm"] = float(math.sqrt(np.mean(et**2)))
        out["thrust_torque_error_max_Nm"] = float(et.max())
        out["thruster_torque_period_max_Nm"] = float(np.abs(real[:, 3:]).max())
        out["thrust_saturated_periods"] = int(sum(not p[3] for p in self.periods))
        return out

    def table(self) -> dict[str, np.ndarray]:
        """The per-period record: ``t`` (s), ``commanded`` and ``realized`` (mean) base wrench
        (periods, 6; N, N m; B axes), ``exact`` (0/1), ``on_time`` (periods, N; s)."""
        if not self.periods:
            return {"t": np.zeros(0), "commanded": np.zeros((0, 6)), "realized": np.zeros((0, 6)),
                    "exact": np.zeros(0), "on_time": np.zeros((0, self.layout.count))}
        return {"t": np.array([p[0] for p in self.periods]), "commanded": np.array([p[1] for p in self.periods]),
                "realized": np.array([p[2] for p in self.periods]),
                "exact": np.array([float(p[3]) for p in self.periods]), "on_time": np.array([p[4] for p in self.periods])}


def _pulse_starts(tau: np.ndarray, T: float) -> np.ndarray:
    """(periods, N) booleans: a pulse (a contiguous open interval) starts in this period: the
    valve opens and was not held open to the end of the previous period."""
    opened = tau > 0
    held = np.zeros_like(opened)
    held[1:] = tau[:-1] >= T * (1 - 1e-12)
    return opened & ~held


def ideal_propellant_kg(log: dict, isp_s: float) -> float:
    """What ideal (continuous) thrusters of specific impulse ``isp_s`` (s) would burn for the
    base force of a run's log: ``int |f_b| dt / (Isp g0)`` (kg), by the rectangle rule on the
    log rows (``t``, ``base_force``; rows every ``log_every`` steps). The lower bound of any
    layout: the torque is free (couples), and no thruster pushes against another."""
    t = np.asarray(log["t"], float)
    f = np.linalg.norm(np.asarray(log["base_force"], float), axis=1)
    if len(t) < 2:
        return 0.0
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    return float(np.sum(f * dt) / (isp_s * G0))
