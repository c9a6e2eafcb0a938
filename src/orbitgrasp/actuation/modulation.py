"""Pulse modulation: thruster force commands -> on/off valve commands, once per valve period.

A thruster is either off or at ``f_max``. Once per valve period ``T`` (s) the modulator takes the
commanded force ``c_k`` in ``[0, f_max]`` (N; the allocation's output: e.g. of the controller's
command averaged over the previous period, one period late, or sampled at the period start --
the plant integration chooses) and decides the on-time ``tau_k`` of period ``k``: the valve opens at the start of the
period and closes after ``tau_k``, with ``tau_k = 0`` or ``t_min <= tau_k <= T``. The realized
impulse of the period is ``f_max tau_k``; the commanded one is ``c_k T``.

**Deadband (Schmitt trigger).** Per thruster, :class:`SchmittTrigger` with levels
``0 <= c_off <= c_on`` (N): the thruster is *armed* once ``c_k >= c_on`` and disarmed once
``c_k <= c_off``; in between it keeps its state. While disarmed, the command is dropped (counted
in :attr:`PulseModulator.dropped_impulse`, not accumulated) and the valve stays shut. So a
command that wanders inside the band below ``c_on`` -- sensor noise passed through the control
law and the allocation -- fires nothing, while a command that once crossed ``c_on`` is flown
down to ``c_off`` without chattering at a single threshold.

**Remainder (sigma-delta) tracking.** While armed, the impulse not yet flown is carried::

    e_0 = 0,   tau*_k = (c_k T + e_k) / f_max          (the on-time that would clear the error)
    tau_k = 0                    if tau*_k < t_min / 2
          = t_min                if t_min / 2 <= tau*_k < t_min
          = q(tau*_k)            if t_min <= tau*_k <= T    (q: the nearest multiple of the
                                                             resolution delta, if one is given)
          = T                    if tau*_k > T
    e_{k+1} = e_k + c_k T - f_max tau_k                     (commanded minus realized impulse)

Small commands give one ``t_min`` pulse every few periods (pulse-frequency modulation), larger
ones a pulse of width ``c T / f_max`` every period (pulse-width modulation), the largest a valve
held open.

**Bound.** With ``0 <= c_k <= f_max``, ``delta <= t_min`` and ``t_min, T`` multiples of
``delta``: ``|e_k| <= f_max t_min / 2`` for all ``k`` (half the minimum impulse bit). By
induction on ``|e_k| <= E = f_max t_min / 2``, with ``e_{k+1} = f_max (tau*_k - tau_k)``:

* ``tau*_k < t_min/2``, ``tau_k = 0``: if ``tau*_k >= 0`` then ``0 <= e_{k+1} < E``; if
  ``tau*_k < 0`` (``e_k < 0``) then ``e_k <= e_{k+1} = e_k + c_k T < 0``, so ``|e_{k+1}| <= |e_k|``.
* ``t_min/2 <= tau*_k < t_min``, ``tau_k = t_min``: ``-E <= e_{k+1} < 0``.
* ``t_min <= tau*_k <= T``: ``|e_{k+1}| <= f_max delta / 2 <= E`` (0 without a resolution).
* ``tau*_k > T``, ``tau_k = T``: ``e_{k+1} > 0`` and ``e_{k+1} = e_k + (c_k - f_max) T <= e_k``.

So, at every period boundary, ``|sum_j c_j T - sum_j f_max tau_j| <= f_max t_min / 2`` over the
armed periods; adding the disarmed periods, the realized impulse falls short of the commanded
one by at most that plus :attr:`PulseModulator.dropped_impulse`. Within a period the running
error can be larger by up to ``f_max T`` (the impulse is flown at the start of the period). The
remainder is kept while disarmed, so the bound holds across arming and disarming.

**Minimum on-time.** Each opening starts at a period start and lasts ``tau_k >= t_min``, or runs
on into the next period (``tau_k = T``); so every contiguous open interval lasts at least
``t_min``. A pulse is a contiguous open interval (:attr:`PulseModulator.pulses` counts them).

Compared with Basilisk's ``thrFiringRemainder`` (which keeps only sub-minimum remainders and
drops what exceeds the period) this carries the whole error, so the bound above holds with
saturation too; its ``thrFiringSchmitt`` uses the on/off levels on the duty cycle without a
remainder. Here the two are combined (the trigger gates the remainder tracking).
"""

from __future__ import annotations

import numpy as np

from ..errors import ThrusterCommandError
from .thrusters import ThrusterLayout

#: default arming level of the deadband, a fraction of f_max (disarm at half of it);
#: docs/assumptions.md, Sec. 15
DEADBAND_ON = 0.01


class SchmittTrigger:
    """Per-component hysteresis on non-negative magnitudes: armed once ``x >= on``, disarmed once
    ``x <= off`` (``0 <= off <= on``), otherwise unchanged. Starts disarmed."""

    def __init__(self, on_level, off_level):
        self.on = np.atleast_1d(np.asarray(on_level, dtype=float)).copy()
        self.off = np.broadcast_to(np.asarray(off_level, dtype=float), self.on.shape).copy()
        if np.any(self.off < 0) or np.any(self.off > self.on) or not np.all(np.isfinite(self.on)):
            raise ValueError("Schmitt levels need 0 <= off <= on (finite)")
        self.armed = np.zeros(self.on.shape, dtype=bool)

    def update(self, x) -> np.ndarray:
        """Update with the magnitudes ``x``; return the armed mask (a copy)."""
        x = np.asarray(x, dtype=float)
        self.armed = (x >= self.on) | (self.armed & (x > self.off))
        return self.armed.copy()

    def reset(self):
        self.armed[:] = False


class PulseModulator:
    """On/off valve commands for N thrusters at one valve period (see the module docstring).

    Args:
        max_force: (N,) thrust while open, N.
        min_on_time: (N,) minimum on-time ``t_min``, s (``<= period``).
        period: the valve period ``T``, s.
        resolution: optional on-time quantum ``delta`` (s), e.g. the control period when the
            plant can switch a valve only at control steps; ``t_min`` and ``T`` must be
            multiples of it.
        on_level, off_level: the deadband's levels (N, scalar or (N,)); default
            ``DEADBAND_ON f_max`` and half the arming level (docs/assumptions.md, Sec. 15).
            ``on_level = 0`` disables the deadband.
    """

    def __init__(self, max_force, min_on_time, period: float, resolution: float | None = None,
                 on_level=None, off_level=None):
        self.f_max = np.atleast_1d(np.asarray(max_force, dtype=float)).copy()
        n = self.f_max.size
        self.t_min = np.broadcast_to(np.asarray(min_on_time, dtype=float), (n,)).copy()
        self.T = float(period)
        if not (np.all(self.f_max > 0) and np.all(np.isfinite(self.f_max))):
            raise ValueError("max_force must be positive and finite")
        if not (self.T > 0 and np.all(self.t_min > 0) and np.all(self.t_min <= self.T * (1 + 1e-12))):
            raise ValueError("need 0 < min_on_time <= period")
        self.delta = None if resolution is None else float(resolution)
        if self.delta is not None:
            if not (0 < self.delta <= self.t_min.min()):
                raise ValueError("the resolution must be positive and at most the minimum on-time")
            for name, v in (("period", np.array([self.T])), ("min_on_time", self.t_min)):
                m = v / self.delta
                if np.any(np.abs(m - np.round(m)) > 1e-9 * np.maximum(1.0, m)):
                    raise ValueError(f"{name} must be a multiple of the resolution {self.delta} s")
        on = DEADBAND_ON * self.f_max if on_level is None else np.broadcast_to(np.asarray(on_level, float), (n,))
        off = 0.5 * on if off_level is None else np.broadcast_to(np.asarray(off_level, float), (n,))
        self.trigger = SchmittTrigger(on, off)
        self.reset()

    @classmethod
    def for_layout(cls, layout: ThrusterLayout, **kwargs) -> "PulseModulator":
        """A modulator with the layout's thrusts, minimum on-times and valve period."""
        return cls(layout.max_force, layout.min_on_time, layout.valve_period, **kwargs)

    @property
    def bound(self) -> np.ndarray:
        """The tracking bound ``f_max t_min / 2`` (N s) of each thruster."""
        return 0.5 * self.f_max * self.t_min

    def reset(self):
        n = self.f_max.size
        self.remainder = np.zeros(n)  # e_k, N s: commanded (armed) minus realized impulse
        self.on_time = np.zeros(n)  # tau_k of the current period, s
        self.pulses = np.zeros(n, dtype=np.int64)
        self.periods = 0
        self.commanded_impulse = np.zeros(n)  # sum c_k T over all periods, N s
        self.realized_impulse = np.zeros(n)  # sum f_max tau_k, N s
        self.dropped_impulse = np.zeros(n)  # sum c_k T over disarmed periods, N s
        self.total_on_time = np.zeros(n)
        self._open_at_end = np.zeros(n, dtype=bool)
        self.trigger.reset()

    def step(self, force_cmd) -> np.ndarray:
        """The on-times (s, (N,)) of the next valve period for the commanded forces (N)."""
        c = np.asarray(force_cmd, dtype=float)
        if c.shape != self.f_max.shape:
            raise ThrusterCommandError(f"expected {self.f_max.size} thruster forces, got shape {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ThrusterCommandError("thruster force command is not finite")
        tol = 1e-6 * self.f_max
        if np.any(c < -tol) or np.any(c > self.f_max + tol):
            i = int(np.argmax(np.maximum(-c, c - self.f_max)))
            raise ThrusterCommandError(f"thruster {i}: commanded force {c[i]:.6g} N outside [0, {self.f_max[i]:.6g}] N")
        c = np.clip(c, 0.0, self.f_max)
        T = self.T
        armed = self.trigger.update(c)
        impulse = c * T
        self.commanded_impulse += impulse
        self.dropped_impulse += np.where(armed, 0.0, impulse)
        want = (np.where(armed, impulse, 0.0) + self.remainder) / self.f_max  # tau*_k
        tau = np.zeros_like(want)
        mid = armed & (want >= 0.5 * self.t_min) & (want < self.t_min)
        tau[mid] = self.t_min[mid]
        wide = armed & (want >= self.t_min)
        w = np.minimum(want[wide], T)
        if self.delta is not None:
            w = np.clip(np.round(w / self.delta) * self.delta, self.t_min[wide], T)
        tau[wide] = w
        new_error = self.remainder + np.where(armed, impulse, 0.0) - self.f_max * tau
        self.remainder = np.where(armed, new_error, self.remainder)
        starts = (tau > 0) & ~self._open_at_end
        self.pulses += starts
        self._open_at_end = tau >= T * (1 - 1e-12)
        self.on_time = tau
        self.realized_impulse += self.f_max * tau
        self.total_on_time += tau
        self.periods += 1
        return tau.copy()

    def valve_open(self, elapsed: float) -> np.ndarray:
        """The valve states ``elapsed`` seconds (``0 <= elapsed < T``) into the current period."""
        return self.on_time > elapsed + 1e-12

    def duty_cycle(self) -> np.ndarray:
        """Fraction of the elapsed time each valve was open."""
        return self.total_on_time / max(self.periods * self.T, 1e-300)
