"""A scenario's initial state as the controller's :class:`~orbitgrasp.control.unified.Measurement`:
the first input of a control loop that is not orbitgrasp's own (another simulator, a test bench).

The scenario holds the initial state in resolved form (:class:`~orbitgrasp.scenario.Scenario`):
``base_position0`` (m, W), ``base_rotation0`` (3x3, B to W), ``q0_arm`` (rad),
``client_position0``, ``client_rotation0`` and ``client_twist0`` (``[v; w]`` in C axes); the
servicer starts at rest and the latch open (docs/conventions.md, Sec. 1.1). The Measurement wants
unit quaternions ``(x, y, z, w)`` instead of the matrices; this module converts, once.
"""

from __future__ import annotations

import numpy as np

from .ports import Measurement
from .spatial import quat_xyzw_from_rotation


def initial_measurement(scenario, t: float = 0.0) -> Measurement:
    """The measurement at the scenario's initial state (what ``MujocoPlant.measure()`` returns
    right after the reset), at time ``t`` (s).

    The servicer is at rest (base twist, joint and wheel rates zero), the arm at
    ``initial.joint_angles_deg``, the client at its initial pose with its initial spin, no
    wrist wrench, not grasped.
    """
    n, r = scenario.servicer.n, scenario.servicer.r
    return Measurement(
        t=float(t),
        base_position=np.array(scenario.base_position0, dtype=float),
        base_quaternion=quat_xyzw_from_rotation(np.asarray(scenario.base_rotation0, dtype=float)),
        base_twist=np.zeros(6),
        joint_positions=np.array(scenario.q0_arm, dtype=float),
        joint_velocities=np.zeros(n),
        wheel_velocities=np.zeros(r),
        client_position=np.array(scenario.client_position0, dtype=float),
        client_quaternion=quat_xyzw_from_rotation(np.asarray(scenario.client_rotation0, dtype=float)),
        client_twist=np.array(scenario.client_twist0, dtype=float),
        wrist_wrench=np.zeros(6),
        grasped=False,
        wheel_positions=np.zeros(r),
    )
