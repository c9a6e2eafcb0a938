"""The ports between a plant and the controller: what the servicer measures at one control
instant (:class:`Measurement`) and what it commands (:class:`Command`).

Every plant (:mod:`orbitgrasp.plants`), sensor model (:mod:`orbitgrasp.sensing`) and controller
(:mod:`orbitgrasp.control`) meets the others only through these two types, so a plant does not
depend on the controller's module nor the controller on a plant's. SI units, the frames of
docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Measurement:
    """What the servicer measures at one control instant (SI units).

    Attributes:
        t: time (s).
        base_position: base origin in the world frame (m).
        base_quaternion: base attitude, unit quaternion (x, y, z, w), base-to-world.
        base_twist: ``[v; w]`` of the base origin in base axes (m/s, rad/s).
        joint_positions, joint_velocities: arm joints (rad, rad/s), n each.
        wheel_velocities: wheel rates relative to the base (rad/s), r.
        client_position, client_quaternion: client CoM frame in the world (estimate).
        client_twist: ``[v; w]`` of the client CoM in client axes (estimate).
        wrist_wrench: ``[f; tau]`` the client exerts on the end effector, end-effector axes,
            about its origin (N, Nm); zeros before grasp.
        grasped: the grasp (latch) is closed.
        wheel_positions: wheel angles (rad); they do not enter the dynamics.
    """

    t: float
    base_position: np.ndarray
    base_quaternion: np.ndarray
    base_twist: np.ndarray
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    wheel_velocities: np.ndarray
    client_position: np.ndarray
    client_quaternion: np.ndarray
    client_twist: np.ndarray
    wrist_wrench: np.ndarray = field(default_factory=lambda: np.zeros(6))
    grasped: bool = False
    wheel_positions: np.ndarray | None = None


@dataclass
class Command:
    """Actuator commands: base thruster force and torque (base axes, about the base origin),
    arm joint torques and wheel motor torques (N, Nm)."""

    base_force: np.ndarray
    base_torque: np.ndarray
    joint_torques: np.ndarray
    wheel_torques: np.ndarray

    def generalized(self) -> np.ndarray:
        """``Gamma = [f_b; tau_b; tau_n; tau_r]`` of eq. (1)."""
        return np.concatenate([self.base_force, self.base_torque, self.joint_torques, self.wheel_torques])

    @staticmethod
    def from_generalized(Gamma: np.ndarray, n: int) -> "Command":
        return Command(Gamma[:3].copy(), Gamma[3:6].copy(), Gamma[6 : 6 + n].copy(), Gamma[6 + n :].copy())
