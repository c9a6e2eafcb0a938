"""Measurement errors between the plant's ground truth and the controller: white Gaussian noise
on every measured quantity and a delay of whole control steps (scenario ``[sensors]``).

The model is numeric so that the Python mission loop and the compiled one (csrc/loop.hpp, which
applies the same model in C++) share it and consume the same random stream:

* the noise: every control step takes the next row ``z`` of ``K = 30 + 2n + r`` standard normal
  draws (layout :data:`NOISE_SLOTS`) from blocks drawn with ``numpy.random.Generator``
  (``default_rng(seed)``); quantity ``x`` gets ``x + sigma_x z_x``, an attitude
  ``R <- exp(S(sigma z)) R``; the slots of a zero sigma (and of the wrist wrench before the grasp)
  are drawn and not used, so the stream does not depend on which path took a step;
* the delay: the noisy measurements as rows of ``L = 34 + 2n + 2r`` floats (layout
  :data:`ROW_FIELDS`) in a buffer of ``delay_steps + 1`` rows; the controller gets the oldest
  row (the first ``delay_steps`` steps: the first measurement), with the time stamp and latch
  state it was taken with.
"""

from __future__ import annotations

import math

import numpy as np

from ..ports import Measurement
from ..spatial import exp_so3, quat_xyzw_from_rotation, rotation_from_quat_xyzw

# standard-normal slots per step, in order (name, size: 3, or "n", "r"); sigma from the spec field
NOISE_SLOTS = (
    ("base_position_noise_m", 3), ("base_attitude_noise_deg", 3), ("base_velocity_noise_m_s", 3),
    ("base_rate_noise_deg_s", 3), ("joint_position_noise_deg", "n"), ("joint_velocity_noise_deg_s", "n"),
    ("wheel_velocity_noise_rad_s", "r"), ("client_position_noise_m", 3), ("client_attitude_noise_deg", 3),
    ("client_velocity_noise_m_s", 3), ("client_rate_noise_deg_s", 3), ("force_noise_N", 3), ("torque_noise_Nm", 3),
)
_DEGREES = {"base_attitude_noise_deg", "base_rate_noise_deg_s", "joint_position_noise_deg",
            "joint_velocity_noise_deg_s", "client_attitude_noise_deg", "client_rate_noise_deg_s"}
# one delay-buffer row: (Measurement field, size); "t" and "grasped" as floats
ROW_FIELDS = (
    ("t", 1), ("grasped", 1), ("base_position", 3), ("base_quaternion", 4), ("base_twist", 6),
    ("joint_positions", "n"), ("joint_velocities", "n"), ("wheel_velocities", "r"), ("wheel_positions", "r"),
    ("client_position", 3), ("client_quaternion", 4), ("client_twist", 6), ("wrist_wrench", 6),
)
BLOCK_ROWS = 4096  # rows of standard normals drawn at a time


def _sizes(fields, n: int, r: int) -> list[tuple[str, int]]:
    return [(name, n if s == "n" else r if s == "r" else s) for name, s in fields]


class SensorModel:
    """Noise and delay; ``apply(m)`` returns what the controller sees at this step.

    ``n``, ``r``: the servicer's joints and wheels (the sizes of the rows; taken from the first
    measurement when not given)."""

    def __init__(self, spec, n: int | None = None, r: int | None = None):
        self.spec = spec
        self.rng = np.random.default_rng(spec.seed)
        s = spec
        noise = {k: v for k, v in s.model_dump().items() if k not in ("delay_steps", "seed", "client_rate_scale", "flight")}
        # noise or delay on what the controller uses every step (a client rate scale alone changes
        # only the client twist, which the law reads at the phase switches and the hand-over)
        self.noisy = s.delay_steps > 0 or any(v > 0 for v in noise.values())
        self.active = self.noisy or s.client_rate_scale != 1.0
        self.n = self.r = None
        if n is not None and r is not None:
            self._layout(n, r)

    def _layout(self, n: int, r: int) -> None:
        self.n, self.r = n, r
        s = self.spec
        slots = _sizes(NOISE_SLOTS, n, r)
        self.sigma = np.concatenate([np.full(k, math.radians(getattr(s, f)) if f in _DEGREES else getattr(s, f))
                                     for f, k in slots])
        self.noise_slices, i = {}, 0
        for f, k in slots:
            self.noise_slices[f] = slice(i, i + k)
            i += k
        self.row_slices, i = {}, 0
        for f, k in _sizes(ROW_FIELDS, n, r):
            self.row_slices[f] = slice(i, i + k)
            i += k
        self.K, self.L = len(self.sigma), i
        self.block = np.empty((0, self.K))  # standard normals; rows [cursor:] not yet used
        # the delay buffer (rows oldest first) and [rows filled, block cursor]: shared with the
        # compiled loop, which updates them in place
        self.delay = np.zeros((s.delay_steps + 1, self.L))
        self.state = np.zeros(2, dtype=np.int64)

    # ------------------------------------------------------------------------------------------
    def reserve(self, rows: int) -> None:
        """Make sure ``rows`` unused rows of normals are in the block (draws more if not: the
        stream continues where it was, the remaining rows first)."""
        c = int(self.state[1])
        left = self.block.shape[0] - c
        if left >= rows:
            return
        fresh = self.rng.standard_normal((max(BLOCK_ROWS, rows - left), self.K))
        self.block = np.ascontiguousarray(np.concatenate([self.block[c:], fresh]))
        self.state[1] = 0

    def _next_normals(self) -> np.ndarray:
        self.reserve(1)
        c = int(self.state[1])
        self.state[1] = c + 1
        return self.block[c]

    def encode(self, m: Measurement) -> np.ndarray:
        """One row of the delay buffer from a measurement."""
        row = np.empty(self.L)
        for f, sl in self.row_slices.items():
            v = getattr(m, f)
            if f == "wheel_positions" and v is None:
                v = np.zeros(self.r)
            row[sl] = v
        return row

    def decode(self, row: np.ndarray) -> Measurement:
        """The measurement of one row of the delay buffer."""
        kw = {f: row[sl].copy() for f, sl in self.row_slices.items()}
        kw["t"] = float(row[0])
        kw["grasped"] = bool(row[1] != 0.0)
        return Measurement(**kw)

    def delayed_index(self, i: int) -> int:
        """Which of (the rows in the buffer, then the next steps' measurements) the controller
        sees at the i-th next step (see :meth:`apply`)."""
        filled, d = int(self.state[0]), self.spec.delay_steps
        return max(0, filled + i + 1 - (d + 1))

    def apply(self, m: Measurement) -> Measurement:
        if not self.active:
            return m
        if self.n is None:
            self._layout(len(m.joint_positions), len(m.wheel_velocities))
        s, z, ns = self.spec, self._next_normals() * self.sigma, self.noise_slices
        row = self.encode(m)
        rs = self.row_slices

        def att(q, f):
            if getattr(s, f) <= 0:
                return q
            return quat_xyzw_from_rotation(exp_so3(z[ns[f]]) @ rotation_from_quat_xyzw(q))

        row[rs["base_position"]] += z[ns["base_position_noise_m"]]
        row[rs["base_quaternion"]] = att(m.base_quaternion, "base_attitude_noise_deg")
        tw = row[rs["base_twist"]]
        tw[:3] += z[ns["base_velocity_noise_m_s"]]
        tw[3:] += z[ns["base_rate_noise_deg_s"]]
        row[rs["joint_positions"]] += z[ns["joint_position_noise_deg"]]
        row[rs["joint_velocities"]] += z[ns["joint_velocity_noise_deg_s"]]
        row[rs["wheel_velocities"]] += z[ns["wheel_velocity_noise_rad_s"]]
        row[rs["client_position"]] += z[ns["client_position_noise_m"]]
        row[rs["client_quaternion"]] = att(m.client_quaternion, "client_attitude_noise_deg")
        ct = row[rs["client_twist"]]
        ct[:3] += z[ns["client_velocity_noise_m_s"]]
        ct[3:] = s.client_rate_scale * ct[3:] + z[ns["client_rate_noise_deg_s"]]
        if m.grasped:
            w = row[rs["wrist_wrench"]]
            w[:3] += z[ns["force_noise_N"]]
            w[3:] += z[ns["torque_noise_Nm"]]
        # the delay buffer: append, the oldest row is what the controller sees
        filled, buf = int(self.state[0]), self.delay
        if filled < buf.shape[0]:
            buf[filled] = row
            self.state[0] = filled + 1
        else:
            buf[:-1] = buf[1:].copy()
            buf[-1] = row
        # the latch state and the time stamp of a delayed measurement are those it was taken at
        return self.decode(buf[0])
