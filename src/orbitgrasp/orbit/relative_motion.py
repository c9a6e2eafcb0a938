"""Relative translation of a free body (the client) near a chief (the servicer) in a circular
orbit: the Clohessy-Wiltshire (Hill) equations and their closed-form state transition matrix.

Hill frame H (also LVLH): origin at the chief's CoM; ``x`` radial (away from the central body),
``y`` along-track (completing the triad, along the velocity for a circular orbit), ``z`` along
the orbit normal ``r x v``. It rotates at the mean motion ``n = sqrt(mu / a^3)`` about ``z``. For a
relative position ``rho = [x, y, z]`` small against the orbit radius, unforced,

    x'' - 3 n^2 x - 2 n y' = 0,     y'' + 2 n x' = 0,     z'' + n^2 z = 0

whose solution ``[rho; rho'](t) = Phi(t) [rho; rho'](0)`` is (``c = cos nt``, ``s = sin nt``)

    x  = (4 - 3c) x0 + s/n x0' + 2/n (1 - c) y0'
    y  = 6 (s - nt) x0 + y0 - 2/n (1 - c) x0' + (4s - 3nt)/n y0'
    z  = c z0 + s/n z0'
    x' = 3 n s x0 + c x0' + 2 s y0'
    y' = -6 n (1 - c) x0 - 2 s x0' + (4c - 3) y0'
    z' = -n s z0 + c z0'

(Clohessy and Wiltshire 1960; Vallado, *Fundamentals of Astrodynamics*, sec. 6.8). Velocities
``rho'`` are rates seen in the rotating frame H. Units: m, m/s, s, rad/s.
"""

from __future__ import annotations

import math

import numpy as np


def mean_motion(mu: float, a: float) -> float:
    """Mean motion ``n = sqrt(mu / a^3)`` (rad/s) of an orbit of semi-major axis ``a`` (m)."""
    if not (mu > 0 and a > 0):
        raise ValueError(f"mu and a must be positive (mu = {mu}, a = {a})")
    return math.sqrt(mu / a**3)


def cw_state_transition(n: float, t: float) -> np.ndarray:
    """The 6x6 Clohessy-Wiltshire state transition matrix ``Phi(t)`` of ``[x, y, z, x', y', z']``
    in the Hill frame (module docstring) for mean motion ``n`` (rad/s) and time ``t`` (s)."""
    c, s, nt = math.cos(n * t), math.sin(n * t), n * t
    return np.array([
        [4 - 3 * c, 0, 0, s / n, 2 * (1 - c) / n, 0],
        [6 * (s - nt), 1, 0, -2 * (1 - c) / n, (4 * s - 3 * nt) / n, 0],
        [0, 0, c, 0, 0, s / n],
        [3 * n * s, 0, 0, c, 2 * s, 0],
        [-6 * n * (1 - c), 0, 0, -2 * s, 4 * c - 3, 0],
        [0, 0, -n * s, 0, 0, c],
    ])


def cw_propagate(state: np.ndarray, n: float, t: float) -> np.ndarray:
    """Relative state ``[rho; rho']`` (Hill frame, m, m/s) after ``t`` seconds of free motion."""
    return cw_state_transition(n, t) @ np.asarray(state, dtype=float)


def hill_frame(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotation ``R_IH`` whose columns are the Hill axes (radial, along-track, normal) in the
    inertial frame, for the chief at ``r`` with velocity ``v`` (inertial, m, m/s)."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    x = r / np.linalg.norm(r)
    z = np.cross(r, v)
    z /= np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def relative_state_hill(r_chief, v_chief, r_deputy, v_deputy) -> np.ndarray:
    """The deputy's state ``[rho; rho']`` relative to the chief in the chief's Hill frame, from
    inertial positions and velocities (m, m/s). ``rho' = R_IH^T (dv - omega x dr)`` with the
    frame's rate ``omega = (r x v) / |r|^2`` (exact for any chief orbit)."""
    r_c, v_c = np.asarray(r_chief, float), np.asarray(v_chief, float)
    dr = np.asarray(r_deputy, float) - r_c
    dv = np.asarray(v_deputy, float) - v_c
    R = hill_frame(r_c, v_c)
    omega = np.cross(r_c, v_c) / r_c.dot(r_c)
    return np.concatenate([R.T @ dr, R.T @ (dv - np.cross(omega, dr))])


class CWRelativeMotion:
    """The free motion of a point (the client's CoM) in a **free-falling, non-rotating** frame W
    whose origin moves on a circular reference orbit (the frame of a Basilisk run in orbit,
    :mod:`orbitgrasp.plants.basilisk`), by Clohessy-Wiltshire: the W state at ``t0`` goes into the
    Hill frame of the reference orbit at ``t0`` (``R_WH(t0)`` from :func:`hill_frame`; the frame
    turns at ``omega = n z_H``), is propagated by :func:`cw_state_transition` and comes back:

        p = R rho,   v = R (rho' + omega x rho),   a = R (rho'' + 2 omega x rho' + omega x (omega x rho))

    with ``R = R_WH(t0) R_z(n (t - t0))`` and the CW accelerations
    ``rho'' = [3 n^2 x + 2 n y', -2 n x', -n^2 z]``. Without an orbit the motion would be uniform
    (``p0 + v0 (t - t0)``); the difference is the tidal drift, ``O(n^2 |p0| t^2)``.

    ``orbit``: an :class:`~orbitgrasp.orbit.config.OrbitSpec` (the eccentricity is neglected:
    CW is the linearization about a circular orbit of the mean motion ``n``). Units m, m/s, s.
    """

    def __init__(self, orbit, t0: float, position, velocity):
        self.n = n = float(orbit.mean_motion)
        r, v = orbit.state_vectors(float(t0))
        self.R0 = hill_frame(r, v)
        self.t0 = float(t0)
        p0, v0 = np.asarray(position, float), np.asarray(velocity, float)
        rho = self.R0.T @ p0
        rho_dot = self.R0.T @ v0 - np.cross([0.0, 0.0, n], rho)
        self.x0 = np.concatenate([rho, rho_dot])

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration in W (m, m/s, m/s^2) at time ``t`` (s).

        (Per control step: the closed form on floats, ``Phi(t) x0`` of :func:`cw_state_transition`
        written out, ``omega = n z`` so ``omega x u = n (-u_y, u_x, 0)``.)"""
        n, tau = self.n, float(t) - self.t0
        x0, y0, z0, xd0, yd0, zd0 = self.x0.tolist()
        c, s = math.cos(n * tau), math.sin(n * tau)
        nt = n * tau
        x = (4 - 3 * c) * x0 + s / n * xd0 + 2 * (1 - c) / n * yd0
        y = 6 * (s - nt) * x0 + y0 - 2 * (1 - c) / n * xd0 + (4 * s - 3 * nt) / n * yd0
        z = c * z0 + s / n * zd0
        xd = 3 * n * s * x0 + c * xd0 + 2 * s * yd0
        yd = -6 * n * (1 - c) * x0 - 2 * s * xd0 + (4 * c - 3) * yd0
        zd = -n * s * z0 + c * zd0
        xdd, ydd, zdd = 3 * n * n * x + 2 * n * yd, -2 * n * xd, -n * n * z
        # in the Hill axes of t0 turned by nt about z: H(t) components -> W
        vx, vy, vz = xd - n * y, yd + n * x, zd  # rho' + omega x rho
        ax = xdd - 2 * n * yd - n * n * x  # rho'' + 2 omega x rho' + omega x (omega x rho)
        ay = ydd + 2 * n * xd - n * n * y
        az = zdd
        R = self.R0 @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return R @ np.array([x, y, z]), R @ np.array([vx, vy, vz]), R @ np.array([ax, ay, az])
