"""Fusion of delayed measurements by re-propagation from a short history.

A measurement that is valid at ``t_m`` but arrives at ``t_m + latency`` must be fused *at*
``t_m``: fusing it as if it were valid on arrival puts the whole motion of the latency into the
estimate as an error (a client tumbling at 10 deg/s turns 1 deg in 100 ms). The estimators of
this package therefore keep every event (a measurement or, for the attitude filter, a gyro
sample that drives the prediction) of the last ``history_s`` seconds, in order of its time of
validity, each with a copy of the filter state after it. An event that arrives late is inserted
at its time: the filter is restored to the state after the last earlier event, propagated to
``t_m``, updated, and every later event is applied again on top (exact for a linear filter; for
the EKF it relinearizes the later updates about the better state). This is the "re-propagation"
(or "filter re-run") form of latency compensation; the price is a copy of the state per event
and the replay of the events newer than ``t_m`` (none, for a single sensor of constant latency).

An event older than the history's first state is *stale*: it is not fused (the result says so).

Subclasses implement ``_snapshot() -> object``, ``_restore(obj)``, ``_propagate(t, covariance=True)`` (advance
the posterior from ``self.t`` to ``t >= self.t``, with or without its covariance; no events in
between) and ``_apply(event)`` (fuse
the event at ``self.t == event.t``; returns an :class:`~orbitgrasp.sensing.kalman.UpdateResult`
or ``None``), and read the estimate at any later time with :meth:`DelayedFusionFilter._extrapolated`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

from ..errors import EstimatorError
from .kalman import UpdateResult


@dataclass
class _Entry:
    t: float
    event: Any
    state: Any  # the filter state after the event


class DelayedFusionFilter:
    """Event history, insertion of late events and replay (module docstring)."""

    def __init__(self, t0: float, history_s: float):
        if not (math.isfinite(t0) and math.isfinite(history_s) and history_s >= 0.0):
            raise EstimatorError(f"the initial time and the history length must be finite (history >= 0 s), got {t0!r}, {history_s!r}")
        self.t = float(t0)  # time of the posterior: the latest event's time of validity
        self.history_s = float(history_s)
        self._root = (self.t, None)  # (time, state) before the oldest entry; state None: taken lazily
        self._entries: list[_Entry] = []
        self._times: list[float] = []  # the entries' times, for bisect
        self.replayed_events = 0  # events applied a second time because an older one came late (a counter for logs)
        self._version = 0  # changes whenever the posterior changes (for the extrapolation cache)
        self._cache: dict[bool, tuple] = {}  # covariance propagated? -> (version, t, state)

    # -- subclass interface ------------------------------------------------------------------
    def _snapshot(self):
        raise NotImplementedError

    def _restore(self, state) -> None:
        raise NotImplementedError

    def _propagate(self, t: float) -> None:
        raise NotImplementedError

    def _apply(self, event) -> UpdateResult | None:
        raise NotImplementedError

    # -- events --------------------------------------------------------------------------------
    def _process(self, event) -> UpdateResult | None:
        """Fuse ``event`` (with attribute ``t``, its time of validity, s) wherever it belongs."""
        t_e = float(event.t)
        if not math.isfinite(t_e):
            raise EstimatorError(f"event time must be finite, got {event.t!r}")
        if self._root[1] is None:
            self._root = (self.t, self._snapshot())
        if t_e < self._root[0]:
            return UpdateResult(t_e, "stale", math.nan, math.nan)
        self._version += 1
        i = bisect.bisect_right(self._times, t_e)
        if i < len(self._entries):  # late: restore the state before it, replay the later ones
            t_prev, state = (self._entries[i - 1].t, self._entries[i - 1].state) if i > 0 else self._root
            self._restore(state)
            self.t = t_prev
        result = self._step(event)
        later = self._entries[i:]
        self._entries[i:] = [_Entry(t_e, event, self._snapshot())]
        self._times[i:] = [t_e]
        for entry in later:
            self._step(entry.event)
            self._entries.append(_Entry(entry.t, entry.event, self._snapshot()))
            self._times.append(entry.t)
        self.replayed_events += len(later)
        self._prune()
        return result

    def _step(self, event):
        if event.t > self.t:
            self._propagate(float(event.t), True)
            self.t = float(event.t)
        return self._apply(event)

    def _prune(self) -> None:
        """Forget the entries older than ``history_s`` before the latest one (the newest of them
        becomes the root, so events back to ``t - history_s`` can still be inserted)."""
        horizon = self.t - self.history_s
        k = bisect.bisect_left(self._times, horizon)
        if k > 0:
            e = self._entries[k - 1]
            self._root = (e.t, e.state)
            del self._entries[:k]
            del self._times[:k]

    def _extrapolated(self, t: float, covariance: bool = True):
        """The filter state propagated from the posterior to ``t >= self.t`` (s), without changing
        the filter (``covariance=False``: the state only, the covariance left at the posterior's);
        calls with increasing ``t`` continue from the previous one (one short propagation per
        call at a control rate)."""
        t = float(t)
        if not t >= self.t:
            raise EstimatorError(f"an estimate is asked for at t = {t} s, before the filter's latest measurement at {self.t} s")
        cache = self._cache.get(covariance)
        own = self._snapshot(), self.t
        try:
            if cache is not None and cache[0] == self._version and cache[1] <= t:
                self._restore(cache[2])
                self.t = cache[1]
            self._propagate(t, covariance)
            self.t = t
            out = self._snapshot()
            self._cache[covariance] = (self._version, t, out)
        finally:
            self._restore(own[0])
            self.t = own[1]
        return out
