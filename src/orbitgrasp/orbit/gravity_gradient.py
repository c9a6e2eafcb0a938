"""Gravity-gradient torque on a rigid body in a central (point-mass) gravity field.

For a body of inertia ``I`` (about its CoM, body axes) whose CoM is at ``r`` from the centre of
the central body (gravitational parameter ``mu``), expanding the point-mass field to first order
in (body size / |r|) gives the torque about the CoM

    tau = 3 mu / R^3 * r_hat x (I r_hat),      R = |r|,  r_hat = r / R  (body axes)

(N m, with ``mu`` in m^3/s^2, ``R`` in m, ``I`` in kg m^2). It vanishes when ``r_hat`` is a
principal axis; in a circular orbit a body rotated by ``theta`` about the orbit normal from the
local vertical feels ``3 mu / (2 R^3) (I_x - I_y) sin(2 theta)`` about that normal (Hughes,
*Spacecraft Attitude Dynamics*, ch. 8). Basilisk's ``NBodyGravity`` applies the force on every
body but not this torque, so a Basilisk scene in orbit adds it per body.
"""

from __future__ import annotations

import numpy as np


def gravity_gradient_torque(mu: float, r: np.ndarray, inertia: np.ndarray, rotation: np.ndarray | None = None) -> np.ndarray:
    """Gravity-gradient torque about the CoM (N m, body axes).

    Args:
        mu: gravitational parameter of the central body, m^3/s^2.
        r: position of the body's CoM relative to the central body's centre, m: in body axes,
            or in world (inertial) axes if ``rotation`` is given.
        inertia: 3x3 inertia about the CoM in body axes, kg m^2.
        rotation: body-to-world rotation matrix ``R_WB`` (then ``r`` is in world axes).

    Batches: ``r`` of shape ``(k, 3)``, ``inertia`` ``(k, 3, 3)`` (and ``rotation`` ``(k, 3, 3)``)
    give the ``k`` torques at once, shape ``(k, 3)``. (With ``r`` and ``inertia`` both in world
    axes and no ``rotation``, the torque is in world axes: the formula does not depend on the
    axes it is written in.)
    """
    r = np.asarray(r, dtype=float)
    if rotation is not None:
        r = np.einsum("...ji,...j->...i", np.asarray(rotation, dtype=float), r)  # R^T r
    R = np.sqrt((r * r).sum(axis=-1))
    if not (np.isfinite(R).all() and (R > 0.0).all()):
        raise ValueError(f"the distance to the central body must be positive and finite, not {R}")
    u = r / R[..., None]
    Iu = (np.asarray(inertia, dtype=float) @ u[..., None])[..., 0]
    # u x Iu, by components (numpy's cross costs more than the rest on the Basilisk plant's 13 bodies)
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    vx, vy, vz = Iu[..., 0], Iu[..., 1], Iu[..., 2]
    cross = np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=-1)
    return (3.0 * mu / R**3)[..., None] * cross
