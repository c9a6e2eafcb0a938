"""The post-grasp momentum dump of on/off thrusters: remove the stack's linear momentum with a few
planned pulses before the thrusters are left to coast (docs/assumptions.md Sec. 15, "The
momentum dump"; docs/theory.md, "On/off thrusters").

Why: the capture transient of an on/off-thruster mission ends with the controller's base-force
command below the deadband, so the thrusters leave some linear momentum ``p`` (about 1 N s on
``sim_pulsed``) in the stack. The post-grasp task holds the client where it was grasped, so the
base carries that momentum around the held client, the arm winds out of its posture, and the
joints never settle. The controller's own base command cannot remove it: the commands that
would are below the deadband, and flying them through the modulator limit-cycles (Sec. 15).

What: a supervisor of the valves (not of the control law, which is not changed) that, once the
transient is over (the post-grasp hold-off's quiet time, :meth:`PulsedThrusters.set_hold_off`),
alternates two states until the momentum is gone:

1. **measure**: for ``n_avg`` valve periods the valves fly only what the hold-off lets through
   (nothing, unless a disturbance), and the stack's linear momentum ``p_j`` (world axes) is
   estimated at each period start from what the controller measures and its post-grasp stack
   model (``UnifiedController.stack_momentum``); without thrust ``p`` is constant, so the mean
   ``p_bar`` of the ``n_avg`` samples is the estimate (sensor noise averaged). A pulse that the
   hold-off lets through restarts the mean. If ``|p_bar| <= tolerance``, or ``rounds`` rounds
   were fired, the dump is over (the hold-off alone from then on).
2. **fire**: the impulse ``J = -p_bar`` (in base axes at that instant) with the angular impulse
   ``c x J`` about the base origin (``c``: the stack's centre of mass from the base origin, base
   axes), so that the stack's angular momentum about its centre of mass is unchanged: the dump
   only stops the translation. It is flown in ``n`` valve periods (each plans what is left of the round's impulse over the
   periods left, so the rounding of one is made up in the next), ``n`` the smallest with
   a mean torque per period ``|c x J| / (n T) <= torque_share * torque_limit`` (the thrusters'
   torque stays within eq. (25)'s box averaged per valve period). Each period's on-times are
   one plan (:func:`plan_on_times`): the propellant-minimal on-times ``0 <= tau_i <= T`` with
   ``B (f_max tau) = [J; c x J] / n`` (an LP), then every on-time between 0 and ``t_min`` raised
   to ``t_min`` and the LP solved again (opposing thrusters take up the extra), until every
   on-time is 0 or at least ``t_min``; rounded to the control period. So a dump fires impulses
   below the minimum impulse bit ``f_max t_min`` exactly, at the cost of opposing pulses: the
   realized impulse differs from the plan by the rounding only (at most ``f_max dt / 2`` per
   thruster), not by half a minimum impulse bit.

The next measurement then sees what the rounding and the model left, and fires again if that is
above the tolerance. The defaults: ``n_avg`` = 1 s of valve periods, ``tolerance`` = 2 on-time
quanta of the largest thruster (``2 f_max dt``; 0.044 N s on ``sim_pulsed``), 4 rounds,
``torque_share`` = 0.5.
"""

from __future__ import annotations

import math

import numpy as np

from .attainable import _linprog
from .thrusters import ThrusterLayout

#: the defaults (module docstring): averaging time (s), rounds, torque share, tolerance in on-time quanta
AVERAGE_S = 1.0
ROUNDS = 4
TORQUE_SHARE = 0.5
TOLERANCE_QUANTA = 2


def plan_on_times(layout: ThrusterLayout, impulse: np.ndarray, control_period: float) -> np.ndarray | None:
    """On-times (s, one per thruster, each 0 or in ``[t_min, T]``, multiples of ``control_period``)
    whose impulse ``B (f_max tau)`` is the wanted ``impulse = [J; L]`` (N s, N m s; base axes,
    about the base origin) up to the rounding, propellant-minimal among the LPs of the module
    docstring; None if no such on-times exist within one valve period."""
    F, T, t_min = layout.max_force, layout.valve_period, layout.min_on_time
    A = layout.B * F  # impulse per second of on-time
    cost = layout.mass_flow
    lb = np.zeros(layout.count)
    for _ in range(layout.count + 1):
        res = _linprog(cost, A, np.asarray(impulse, float), list(zip(lb, np.full(layout.count, T))))
        if res.status != 0:
            return None
        tau = np.asarray(res.x, float)
        short = (tau > 1e-9) & (tau < t_min - 1e-12) & (lb < t_min)
        if not short.any():
            break
        lb[short] = t_min[short]
    tau = np.where(tau > 1e-9, np.maximum(tau, t_min), 0.0)
    q = np.rint(tau / control_period) * control_period
    return np.where(q > 0, np.clip(q, t_min, T), 0.0)


class MomentumDump:
    """The measure / fire states of one mission's dump (module docstring). ``period(t, stack)``
    at every valve period start while :attr:`active`; ``stack()`` returns the estimate
    ``(p (3,) N s world axes, R_WB (3, 3), c (3,) m base axes from the base origin)``."""

    def __init__(self, layout: ThrusterLayout, control_period: float, torque_limit, *,
                 tolerance: float | None = None, average_s: float = AVERAGE_S, rounds: int = ROUNDS,
                 torque_share: float = TORQUE_SHARE):
        self.layout = layout
        self.dt = float(control_period)
        self.T = layout.valve_period
        self.tolerance = float(TOLERANCE_QUANTA * layout.max_force.max() * self.dt if tolerance is None else tolerance)
        self.n_avg = max(1, int(round(average_s / self.T)))
        self.rounds = int(rounds)
        self.torque_cap = torque_share * float(np.min(np.asarray(torque_limit, float)))
        self.state = "idle"  # idle -> measure <-> fire -> done
        self._samples: list[np.ndarray] = []
        self._want = np.zeros(6)  # the round's impulse not yet planned (N s, N m s)
        self._left = 0  # the round's periods left
        self.start_time = self.end_time = None
        self.fired = 0  # rounds fired
        self.impulse = 0.0  # N s: |J| summed over the rounds
        self.estimates: list[tuple[float, float]] = []  # (t, |p_bar|) at each measurement's end
        self.failed = False  # a plan had no solution (the dump ended there)

    @property
    def active(self) -> bool:
        return self.state in ("measure", "fire")

    def start(self, t: float) -> None:
        if self.state == "idle":
            self.state, self.start_time = "measure", float(t)

    def restart_measurement(self) -> None:
        """A pulse the hold-off let through changed the momentum: average afresh."""
        self._samples.clear()

    def period(self, t: float, stack) -> np.ndarray | None:
        """The on-times of the period that starts at ``t`` if the dump fires in it, else None
        (the valves fly the hold-off's command)."""
        if self.state == "fire":
            if self._left > 0:
                plan = self._fire_period()
                if plan is not None:
                    return plan
            self.state = "measure"
        if self.state != "measure":
            return None
        p, R, c = stack()
        self._samples.append(np.asarray(p, float))
        if len(self._samples) < self.n_avg:
            return None
        p_bar = np.mean(self._samples, axis=0)
        self._samples.clear()
        size = float(np.linalg.norm(p_bar))
        self.estimates.append((float(t), size))
        if size <= self.tolerance or self.fired >= self.rounds:
            self.state, self.end_time = "done", float(t)
            return None
        J = -np.asarray(R, float).T @ p_bar
        L = np.cross(np.asarray(c, float), J)
        n = max(1, math.ceil(np.linalg.norm(L) / (self.T * self.torque_cap) - 1e-12))
        self._want, self._left = np.concatenate([J, L]), n
        plan = self._fire_period()
        if plan is None:
            self.state, self.end_time = "done", float(t)
            return None
        self.fired += 1
        self.impulse += size
        self.state = "fire"
        return plan

    def _fire_period(self) -> np.ndarray | None:
        """The on-times of the next of the round's periods: what is left of the round's impulse
        over the periods left (so one period's rounding is made up in the next), or None (and
        :attr:`failed`) if no plan exists."""
        plan = plan_on_times(self.layout, self._want / self._left, self.dt)
        if plan is None:
            self.failed = True
            self._left = 0
            return None
        self._want = self._want - self.layout.B @ (self.layout.max_force * plan)
        self._left -= 1
        return plan

    def metrics(self) -> dict:
        last = self.estimates[-1][1] if self.estimates else None
        return {"thruster_dump_rounds": self.fired, "thruster_dump_impulse_Ns": self.impulse,
                "thruster_dump_residual_Ns": last, "thruster_dump_end_s": self.end_time}
