"""When a sensor samples, which samples are lost, and when each one arrives.

Every sensor model of :mod:`orbitgrasp.sensing.models` is run by a :class:`SensorProcess`: it is
fed the true signal at the plant's times ``t_0 < t_1 < ...`` (s) and

* samples at its own rate ``f`` (Hz): sample ``k`` is due at ``t_start + k / f``; it is taken at
  the first plant time ``t_i >= t_start + k / f - 1e-9 s`` and stamped with that ``t_i`` (its
  **time of validity**). A sensor faster than the plant samples once per plant step.
* loses samples (dropouts) by a two-state Markov chain on the sample index: a delivered sample is
  followed by a lost one with probability ``a``, a lost one by a delivered one with probability
  ``b = 1 / L``, so bursts of lost samples last ``L`` samples on average and the stationary lost
  fraction is ``p = a / (a + b)``, i.e. ``a = p / (L (1 - p))`` (needs ``a <= 1``). ``L = 1`` gives
  independent losses with probability ``p``.
* delivers each kept sample ``latency_s`` after its time of validity: it is returned by the first
  :meth:`SensorProcess.step` call at a plant time ``>= t_valid + latency_s - 1e-9 s``, with both
  time stamps (the estimator needs the time of validity to fuse it correctly).

The measurement itself (noise, bias, quantization, outliers) is made by the subclass's
``_measure``; the draws come from the caller's :class:`numpy.random.Generator`, so a stream is
reproducible from a seed. Draws are made for lost samples too, so the noise of sample ``k`` does
not depend on the dropout pattern.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import SensorInputError

_TIME_EPS = 1e-9  # s: tolerance of the sample and arrival instants against the plant's clock


@dataclass(frozen=True)
class Sample:
    """One measurement: ``values`` were valid at ``t`` (s) and arrive at ``t_arrival`` (s).

    ``outlier`` tells (for logs and tests; an estimator must not read it) that a gross error was
    injected into this sample.
    """

    t: float
    t_arrival: float
    values: dict[str, np.ndarray]
    outlier: bool = False


@dataclass(frozen=True)
class Stream:
    """Every scheduled sample of a run, in order of its time of validity.

    ``values[name]`` has one row per scheduled sample; rows of lost samples are NaN.
    ``delivered`` marks the samples that arrived (within the run), ``outlier`` the injected gross
    errors, ``dropped`` the samples lost by the dropout chain.
    """

    t: np.ndarray
    t_arrival: np.ndarray
    values: dict[str, np.ndarray]
    delivered: np.ndarray
    dropped: np.ndarray
    outlier: np.ndarray

    def samples(self) -> list[Sample]:
        """The delivered samples as :class:`Sample` objects, in order of arrival."""
        idx = np.flatnonzero(self.delivered)
        idx = idx[np.argsort(self.t_arrival[idx], kind="stable")]
        return [
            Sample(float(self.t[i]), float(self.t_arrival[i]), {k: v[i] for k, v in self.values.items()}, bool(self.outlier[i]))
            for i in idx
        ]


@dataclass
class _Scheduled:
    t: float
    values: dict[str, np.ndarray]
    outlier: bool
    dropped: bool


class SensorProcess:
    """Online sensor: :meth:`step` takes the truth at one plant time and returns what arrives.

    Subclasses implement
    ``_measure(t, dt, truth) -> (values, outlier)`` for a sample taken at ``t`` (s), ``dt`` (s)
    after the previous one (``1 / rate`` for the first).
    """

    def __init__(self, rate_hz: float, latency_s: float, rng: np.random.Generator, *, t_start: float = 0.0,
                 dropout_probability: float = 0.0, dropout_burst_samples: float = 1.0):
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise SensorInputError(f"sensor rate must be a positive number of Hz, got {rate_hz!r}")
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise SensorInputError(f"sensor latency must be >= 0 s, got {latency_s!r}")
        self.rate_hz = float(rate_hz)
        self.latency_s = float(latency_s)
        self.rng = rng
        self.t_start = float(t_start)
        self._p_loss = dropout_transition(dropout_probability, dropout_burst_samples)
        self._lost = False
        self._k = 0  # index of the next sample
        self._t_last: float | None = None  # plant time of the previous step call
        self._t_prev_sample: float | None = None
        self._queue: collections.deque[_Scheduled] = collections.deque()
        self.n_samples = 0  # samples taken (delivered or lost)
        self.history: list[_Scheduled] | None = None  # every scheduled sample, kept only by stream()

    @property
    def next_sample_time(self) -> float:
        return self.t_start + self._k / self.rate_hz

    @property
    def next_event_time(self) -> float:
        """The next instant (s) at which :meth:`step` has something to do: the next sample, or
        the arrival of the oldest sample on its way."""
        t = self.next_sample_time
        return min(t, self._queue[0].t + self.latency_s) if self._queue else t

    def step(self, t: float, truth) -> list[Sample]:
        """Feed the true signal at plant time ``t`` (s); return the samples arriving now."""
        t = float(t)
        if not math.isfinite(t) or (self._t_last is not None and t <= self._t_last):
            raise SensorInputError(f"sensor time must increase: got {t!r} after {self._t_last!r}")
        self._t_last = t
        if t >= self.next_sample_time - _TIME_EPS:
            dt = 1.0 / self.rate_hz if self._t_prev_sample is None else t - self._t_prev_sample
            self._t_prev_sample = t
            values, outlier = self._measure(t, dt, truth)
            for name, v in values.items():
                if not np.all(np.isfinite(v)):
                    raise SensorInputError(f"{type(self).__name__}: the true signal gives a non-finite {name} at t = {t} s")
            if self._p_loss is not None:
                a, b = self._p_loss
                self._lost = self.rng.random() < ((1.0 - b) if self._lost else a)
            s = _Scheduled(t, values, outlier, self._lost)
            self.n_samples += 1
            if self.history is not None:
                self.history.append(s)
            if not s.dropped:
                self._queue.append(s)
            # a sensor slower than the plant takes one sample per due instant; if the plant step is
            # longer than the sensor period, the missed instants are skipped (one sample per step)
            self._k = max(self._k + 1, math.floor((t - self.t_start) * self.rate_hz + _TIME_EPS) + 1)
        out = []
        while self._queue and self._queue[0].t + self.latency_s <= t + _TIME_EPS:
            s = self._queue.popleft()
            out.append(Sample(s.t, t, s.values, s.outlier))
        return out

    def _measure(self, t: float, dt: float, truth) -> tuple[dict[str, np.ndarray], bool]:
        raise NotImplementedError

    def stream(self, times, truths) -> Stream:
        """Run the process over a whole true signal: ``times`` (M,) increasing (s) and ``truths``,
        one truth per time (what :meth:`step` takes). Returns every scheduled sample."""
        times = np.asarray(times, dtype=float)
        if times.ndim != 1:
            raise SensorInputError(f"times must be a 1-D array, got shape {times.shape}")
        if self.history is None:
            self.history = []
        first = len(self.history)
        arrival: dict[float, float] = {}
        for t, truth in zip(times, truths, strict=True):
            for s in self.step(t, truth):
                arrival[s.t] = s.t_arrival
        hist = self.history[first:]
        n = len(hist)
        t_valid = np.array([s.t for s in hist], dtype=float)
        dropped = np.array([s.dropped for s in hist], dtype=bool)
        delivered = np.array([s.t in arrival for s in hist], dtype=bool)
        t_arr = np.array([arrival.get(s.t, s.t + self.latency_s) for s in hist], dtype=float)
        values = {}
        for name, v0 in (hist[0].values.items() if hist else ()):
            a = np.full((n, *np.shape(v0)), np.nan)
            for i, s in enumerate(hist):
                if not s.dropped:
                    a[i] = s.values[name]
            values[name] = a
        return Stream(t_valid, t_arr, values, delivered, dropped, np.array([s.outlier for s in hist], dtype=bool))


def dropout_transition(probability: float, burst_samples: float) -> tuple[float, float] | None:
    """``(a, b)`` of the dropout chain (module docstring) for a lost fraction ``probability`` and a
    mean burst length ``burst_samples``; ``None`` for no dropouts."""
    p, L = float(probability), float(burst_samples)
    if not (0.0 <= p < 1.0) or not (L >= 1.0) or not math.isfinite(L):
        raise SensorInputError(f"dropout probability must be in [0, 1) and the burst length >= 1 sample, got {p!r}, {L!r}")
    if p == 0.0:
        return None
    a = p / (L * (1.0 - p))
    if a > 1.0:
        raise SensorInputError(
            f"a lost fraction of {p} with bursts of {L} samples is impossible (it needs p <= L / (L + 1) = "
            f"{L / (L + 1):.3f}); use longer bursts")
    return a, 1.0 / L
