"""The plant interface: what the mission loop (:func:`orbitgrasp.mission.run_mission`, its compiled
fast path :mod:`orbitgrasp.fastloop`, the replays and the metrics) uses of a plant.

:class:`Plant` is a structural :class:`typing.Protocol`: :class:`orbitgrasp.plants.mujoco.MujocoPlant`
and :class:`orbitgrasp.plants.basilisk.BasiliskPlant` satisfy it without inheriting from it
(``isinstance(plant, Plant)`` checks the names at run time; ``tests/test_basilisk.py`` checks both).

Frames, orders and units are those of ``docs/conventions.md``: SI units; world frame W (inertial,
no gravity unless an orbit is simulated); twists ``[v; w]``, wrenches ``[f; tau]``; quaternions
``(x, y, z, w)``, base-to-world.

One control step of the mission loop, in this order::

    meas = plant.measure()                      # state at plant.time
    if not plant.grasped and t >= t_a:          # capture window
        if plant.capture_check().within(tol):
            plant.close_grasp(); meas = plant.measure()
    plant.apply(controller.step(meas))          # zero-order hold for one control period
    ... log: plant.applied, plant.saturated, plant.momentum(), plant.base_client_distance()
    plant.step()                                # advance one control period

The compiled loop of :mod:`orbitgrasp.fastloop` is specific to the MuJoCo plant (it steps
MuJoCo's ``mjData`` in C++: ``model``, ``data``, the index arrays and limits of ``MujocoPlant``);
it is not part of this interface, and a plant without it runs the Python loop.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # (annotations only: no import cycle with the MuJoCo plant / the controller)
    from ..ports import Command, Measurement
    from .mujoco import CaptureCheck


@runtime_checkable
class Plant(Protocol):
    """A simulated servicer (base, arm of ``n`` joints, ``r`` reaction wheels) and client.

    Attributes:
        n, r: numbers of arm joints and of wheels.
        control_period: s; :meth:`step` advances the plant by this much.
        xml: the MJCF scene text the plant simulates (written to the run folder for replays).
        applied: the :class:`~orbitgrasp.control.unified.Command` acting during the current
            control period, after clipping to the limits (N, Nm; thruster force and torque in
            base axes B about B's origin).
        saturated: whether ``applied`` differs from the last commanded value.
        grasped: whether the grasp (weld) is closed.
        force_limit, torque_limit: per-axis thruster limits (N, Nm, base axes); assignable (a
            failed thruster axis sets its torque limit to 0).
    """

    n: int
    r: int
    control_period: float
    xml: str
    applied: "Command"
    saturated: bool
    grasped: bool
    force_limit: np.ndarray
    torque_limit: np.ndarray

    def reset(self, base_rotation, base_position, q_arm, client_rotation, client_position, client_twist_local) -> None:
        """Servicer at rest at the pose ``(R_WB, p_WB)`` (rotation matrix, m, W) with arm joint
        angles ``q_arm`` (rad); client at ``(R_WC, p_WC)`` with the twist ``[v; w]`` of its CoM
        in C axes (m/s, rad/s). Grasp open, time 0."""
        ...

    @property
    def time(self) -> float:
        """Simulated time, s."""
        ...

    def measure(self) -> "Measurement":
        """The ground-truth :class:`~orbitgrasp.control.unified.Measurement` at :attr:`time`
        (base twist in B axes, client twist in C axes, ``wrist_wrench`` = :meth:`interface_wrench`
        once grasped, else zeros). Arrays are new (the caller may keep them)."""
        ...

    def apply(self, cmd: "Command") -> None:
        """Hold ``cmd`` for the next control period (zero-order hold), clipped per axis to the
        thruster, joint and wheel torque limits; a wheel at its speed limit gets no torque that
        would spin it faster. Sets :attr:`applied` and :attr:`saturated`."""
        ...

    def step(self) -> None:
        """Advance one control period. Raises :class:`~orbitgrasp.errors.PlantDivergedError` if
        the state is no longer finite."""
        ...

    def capture_check(self) -> "CaptureCheck":
        """Pose and velocity of the end effector E relative to the client's grasp frame G (m,
        rad, m/s, rad/s; world axes): position error, rotation angle of ``R_G R_E^T``, relative
        linear and angular speeds."""
        ...

    def close_grasp(self) -> None:
        """Close the grasp (a rigid weld between the last arm link and the client); sets
        :attr:`grasped`."""
        ...

    def interface_wrench(self) -> np.ndarray:
        """Ground-truth grasp wrench ``[f; tau]`` (N, Nm) the client exerts on the end effector,
        **E axes**, about E's origin; zeros before the grasp."""
        ...

    def momentum(self) -> dict[str, np.ndarray]:
        """Momenta in world axes: ``linear`` (total, N s), ``angular`` (total, about the system
        CoM, N m s), ``wheels`` (the wheels' spin relative to the base, N m s),
        ``client_linear``, ``client_angular`` (the client's, about its CoM)."""
        ...

    def body_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World pose ``(R, p)`` (rotation matrix, m) of every body by its MJCF name."""
        ...

    def base_client_distance(self) -> float:
        """Minimum distance between the base box and the client box (m; negative: overlap)."""
        ...
