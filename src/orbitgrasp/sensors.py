"""Measurement errors between the plant's ground truth and the controller: white Gaussian noise
on every measured quantity and a delay of whole control steps (scenario ``[sensors]``)."""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from .control.unified import Measurement
from .spatial import exp_so3, quat_xyzw_from_rotation, rotation_from_quat_xyzw


class SensorModel:
    """Noise and delay; ``apply(m)`` returns what the controller sees at this step."""

    def __init__(self, spec):
        self.spec = spec
        self.rng = np.random.default_rng(spec.seed)
        self.buffer: collections.deque = collections.deque(maxlen=spec.delay_steps + 1)
        s = spec
        noise = {k: v for k, v in s.model_dump().items() if k not in ("delay_steps", "seed", "client_rate_scale")}
        # noise or delay on what the controller uses every step (a client rate scale alone changes
        # only the client twist, which the law reads at the phase switches and the hand-over)
        self.noisy = s.delay_steps > 0 or any(v > 0 for v in noise.values())
        self.active = self.noisy or s.client_rate_scale != 1.0

    def _n(self, sigma, size):
        return self.rng.normal(0.0, sigma, size) if sigma > 0 else np.zeros(size)

    def _quat(self, q, sigma_deg):
        if sigma_deg <= 0:
            return q
        R = exp_so3(self._n(math.radians(sigma_deg), 3)) @ rotation_from_quat_xyzw(q)
        return quat_xyzw_from_rotation(R)

    def apply(self, m: Measurement) -> Measurement:
        if not self.active:
            return m
        s = self.spec
        d2r = math.radians
        noisy = dataclasses.replace(
            m,
            base_position=m.base_position + self._n(s.base_position_noise_m, 3),
            base_quaternion=self._quat(m.base_quaternion, s.base_attitude_noise_deg),
            base_twist=m.base_twist + np.concatenate([self._n(s.base_velocity_noise_m_s, 3), self._n(d2r(s.base_rate_noise_deg_s), 3)]),
            joint_positions=m.joint_positions + self._n(d2r(s.joint_position_noise_deg), len(m.joint_positions)),
            joint_velocities=m.joint_velocities + self._n(d2r(s.joint_velocity_noise_deg_s), len(m.joint_velocities)),
            wheel_velocities=m.wheel_velocities + self._n(s.wheel_velocity_noise_rad_s, len(m.wheel_velocities)),
            client_position=m.client_position + self._n(s.client_position_noise_m, 3),
            client_quaternion=self._quat(m.client_quaternion, s.client_attitude_noise_deg),
            client_twist=np.concatenate([m.client_twist[:3] + self._n(s.client_velocity_noise_m_s, 3),
                                         s.client_rate_scale * m.client_twist[3:] + self._n(d2r(s.client_rate_noise_deg_s), 3)]),
            wrist_wrench=m.wrist_wrench + np.concatenate([self._n(s.force_noise_N, 3), self._n(s.torque_noise_Nm, 3)]) if m.grasped else m.wrist_wrench,
        )
        self.buffer.append(noisy)
        out = self.buffer[0]
        # the latch state and the time stamp of a delayed measurement are those it was taken at
        return out
