"""Actuators that are not ideal (scenario ``[actuators]``): what the plant applies differs from
what the controller commands. Each effect is a table of its own; an absent table is the ideal
actuator (the default of every scenario but sim_flight and hil_hardware). Defaults and the
figures they come from: docs/assumptions.md, "Actuators that are not ideal".

* ``[actuators.joint_friction]``: Coulomb and viscous friction in every arm joint,
  ``tau_f = -c_c sign(qdot) - c_v qdot`` (N m), as MuJoCo's own ``dof_frictionloss`` (a soft
  friction constraint, so the Coulomb part holds a joint at rest without chattering) and
  ``dof_damping``. ``c_c`` is a fraction of each joint's rated torque.
* ``[actuators.wheel_friction]``: the same in the wheel bearings (absolute values, N m and
  N m s/rad).
* ``[actuators.joint_torque_lag]``: the joint torque loop's first-order lag of bandwidth
  ``f_b``: ``tau_k = tau_(k-1) + alpha (tau_cmd,k - tau_(k-1))``, ``alpha = 1 - exp(-2 pi f_b dt)``
  per control period ``dt`` (exact for a command held over the period).
* ``[actuators.wheel_ripple]``: wheel motor torque ripple ``tau = tau_cmd (1 + a sin(p theta + phi))``
  with ``p`` periods per revolution of the wheel angle ``theta`` (cogging and commutation).
* ``[actuators.thruster_error]``: the base thruster wrench is ``(I + E_f) f_cmd`` and
  ``(I + E_t) tau_cmd``: each ``E = diag(s) + S(m)``, a scale factor error ``s`` (1 sigma
  ``scale_error``) and a small misalignment rotation ``m`` (1 sigma ``misalignment_deg``), drawn
  once per run from ``seed``.

Friction acts inside MuJoCo, so both mission loops fly it. The lag, the ripple and the thruster
error are applied after the limits by :meth:`orbitgrasp.plants.mujoco.MujocoPlant.apply` and,
with the same equations, by the compiled loop (csrc/loop.hpp ``command_path``, which shares the
lag state :attr:`CommandPath.tau`); a core built without it (no ``HAS_ACTUATORS``) leaves such a
scenario to the Python loop. The torque lag starts from zero torque (the arm at rest).
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import Field

from ..schema import NonNegative, Positive
from ..schema import Strict
from ..spatial import skew

Fraction = Annotated[float, Field(ge=0, le=1)]


class JointFriction(Strict):
    """Coulomb and viscous friction in every arm joint (what the joint torque loop leaves)."""

    coulomb_fraction_of_rated: Fraction = 0.001  # c_c / the joint's rated torque
    viscous_Nms_rad: NonNegative = 0.1


class WheelFriction(Strict):
    """Coulomb and viscous friction in the reaction-wheel bearings."""

    coulomb_Nm: NonNegative = 0.02
    viscous_Nms_rad: NonNegative = 1e-4


class JointTorqueLag(Strict):
    """First-order lag of the joint torque loop (bandwidth in Hz)."""

    bandwidth_hz: Annotated[float, Field(gt=0, le=1e5)] = 50.0


class WheelRipple(Strict):
    """Wheel motor torque ripple: a fraction of the command, periodic in the wheel angle."""

    amplitude_fraction: Fraction = 0.02
    periods_per_revolution: Annotated[int, Field(ge=1, le=1000)] = 6


class ThrusterError(Strict):
    """Thruster wrench error: scale factor (1 sigma, fraction) and misalignment (1 sigma, deg), drawn once."""

    scale_error: Fraction = 0.02
    misalignment_deg: Annotated[float, Field(ge=0, le=10)] = 0.5


class ActuatorSpec(Strict):
    """``[actuators]`` (module docstring)."""

    joint_friction: JointFriction | None = None
    wheel_friction: WheelFriction | None = None
    joint_torque_lag: JointTorqueLag | None = None
    wheel_ripple: WheelRipple | None = None
    thruster_error: ThrusterError | None = None
    seed: int = 0

    @property
    def in_apply(self) -> bool:
        """Does the plant's command path (not MuJoCo) model something (lag, ripple, thruster error)?"""
        return self.joint_torque_lag is not None or self.wheel_ripple is not None or self.thruster_error is not None


def set_friction(model, spec: ActuatorSpec, arm_dof, wheel_dof, rated_joint_torque) -> None:
    """Joint and wheel friction into MuJoCo's ``dof_frictionloss`` and ``dof_damping``."""
    if spec.joint_friction is not None:
        f = spec.joint_friction
        model.dof_frictionloss[arm_dof] = f.coulomb_fraction_of_rated * np.asarray(rated_joint_torque, float)
        model.dof_damping[arm_dof] = f.viscous_Nms_rad
    if spec.wheel_friction is not None:
        model.dof_frictionloss[wheel_dof] = spec.wheel_friction.coulomb_Nm
        model.dof_damping[wheel_dof] = spec.wheel_friction.viscous_Nms_rad


class CommandPath:
    """The lag, ripple and thruster error between the clipped command and the plant (module
    docstring); ``n`` joints, ``r`` wheels, ``dt`` the control period (s)."""

    def __init__(self, spec: ActuatorSpec, n: int, r: int, dt: float):
        self.spec, self.n, self.r = spec, n, r
        lag = spec.joint_torque_lag
        self.alpha = None if lag is None else 1.0 - math.exp(-2.0 * math.pi * lag.bandwidth_hz * dt)
        self.tau = np.zeros(n) if lag is not None else None  # the joint torque acting (lag state; from 0 at rest)
        rng = np.random.default_rng(spec.seed)
        rp = spec.wheel_ripple
        self.ripple_phase = rng.uniform(0.0, 2.0 * math.pi, r) if rp is not None else None
        te = spec.thruster_error
        if te is not None:
            def err():
                return np.diag(rng.normal(0.0, te.scale_error, 3)) + skew(rng.normal(0.0, math.radians(te.misalignment_deg), 3))
            self.E_f, self.E_t = np.eye(3) + err(), np.eye(3) + err()
        else:
            self.E_f = self.E_t = None

    def reset(self) -> None:
        if self.tau is not None:
            self.tau.fill(0.0)  # (in place: the compiled loop shares the buffer)

    def __call__(self, a: np.ndarray, wheel_angles: np.ndarray) -> np.ndarray:
        """``[f_b; tau_b; tau_n; tau_r]`` acting, from the clipped command ``a`` (a new array)."""
        a = a.copy()
        n = self.n
        if self.alpha is not None:
            tau = self.tau
            tau[:] = tau + self.alpha * (a[6 : 6 + n] - tau)
            a[6 : 6 + n] = tau
        if self.ripple_phase is not None:
            rp = self.spec.wheel_ripple
            a[6 + n :] *= 1.0 + rp.amplitude_fraction * np.sin(rp.periods_per_revolution * wheel_angles + self.ripple_phase)
        if self.E_f is not None:
            a[0:3] = self.E_f @ a[0:3]
            a[3:6] = self.E_t @ a[3:6]
        return a
