"""Rotations, quaternions and twists: the one place that fixes the conventions.

See ``docs/conventions.md`` for the prose. In short:

* Quaternions inside orbitgrasp are **scalar-last** ``(x, y, z, w)`` (Pinocchio's and SciPy's
  order). MuJoCo stores **scalar-first** ``(w, x, y, z)``; convert only with
  :func:`quat_wxyz_to_xyzw` / :func:`quat_xyzw_to_wxyz`.
* Twists are ordered **linear then angular**, ``[v; w]``; wrenches **force then torque**.
* Euler angles appear only at the edges (scenario files, reports), in degrees, as
  **intrinsic XYZ** (``R = Rx(phi) Ry(theta) Rz(psi)``), and are converted once by
  :func:`rotation_from_euler_xyz_deg`.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrix S(w) such that ``S(w) @ x == np.cross(w, x)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` for 3-vectors (``np.cross`` is an order of magnitude slower on tiny arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotation_from_euler_xyz_deg(angles_deg) -> np.ndarray:
    """Rotation matrix from intrinsic XYZ Euler angles in degrees (the paper's Table II)."""
    return Rotation.from_euler("XYZ", np.asarray(angles_deg, dtype=float), degrees=True).as_matrix()


def euler_xyz_deg_from_rotation(R: np.ndarray) -> np.ndarray:
    """Intrinsic XYZ Euler angles in degrees of a rotation matrix (for reports only)."""
    return Rotation.from_matrix(R).as_euler("XYZ", degrees=True)


def euler_xyz_deg_from_quats(q_xyzw: np.ndarray) -> np.ndarray:
    """Intrinsic XYZ Euler angles in degrees of an array of quaternions (x, y, z, w), (T, 4)."""
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_euler("XYZ", degrees=True)


def quat_xyzw_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix."""
    q = pin.Quaternion(np.asarray(R, dtype=float)).coeffs().copy()
    return q if q[3] >= 0.0 else -q


def rotation_from_quat_xyzw(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    q = np.asarray(q, dtype=float)
    return pin.Quaternion(q[3], q[0], q[1], q[2]).normalized().toRotationMatrix()


def rotation_tuple_from_quat_xyzw(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """Rotation matrix of the quaternion (x, y, z, w), normalized here, as a row-major 9-tuple.

    The matrix of :func:`rotation_from_quat_xyzw` (to rounding) in plain floats: for per-step
    code, where building arrays would cost more than the arithmetic.
    """
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    return (
        1.0 - (tyy + tzz), txy - twz, txz + twy,
        txy + twz, 1.0 - (txx + tzz), tyz - twx,
        txz - twy, tyz + twx, 1.0 - (txx + tyy),
    )


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) to orbitgrasp/Pinocchio (x, y, z, w)."""
    return np.array([q[1], q[2], q[3], q[0]])


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """orbitgrasp/Pinocchio (x, y, z, w) to MuJoCo (w, x, y, z)."""
    return np.array([q[3], q[0], q[1], q[2]])


def quaternion_error(R_des: np.ndarray, R: np.ndarray) -> tuple[float, np.ndarray]:
    """Orientation error as the unit quaternion of ``R_des R^T`` (world frame).

    Returns ``(eta, eps)``: scalar and vector part, with ``eta >= 0`` (shortest rotation). For a
    small error, ``eps`` is half the rotation vector, in world axes, that takes R to R_des. This is
    the ``Delta eta, Delta epsilon`` of the paper's eq. (15).
    """
    q = quat_xyzw_from_rotation(R_des @ R.T)
    return float(q[3]), q[:3].copy()


def rotation_angle(R: np.ndarray) -> float:
    """Angle in rad of a rotation matrix, in [0, pi]:
    ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, i.e. ``atan2(sin, cos)``, which keeps full
    precision near 0 (``arccos`` of the trace alone resolves only about 1e-8 rad there)."""
    x, y, z = R[2][1] - R[1][2], R[0][2] - R[2][0], R[1][0] - R[0][1]
    s = 0.5 * math.sqrt(x * x + y * y + z * z)
    c = 0.5 * (R[0][0] + R[1][1] + R[2][2] - 1.0)
    return math.atan2(float(s), float(c))


def exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix exp(S(phi)) of a rotation vector phi (rad)."""
    return pin.exp3(np.asarray(phi, dtype=float))


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix."""
    return pin.log3(np.asarray(R, dtype=float))


def rotation_aligning_z(axis: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector ``axis``.

    Used to place a revolute joint about z (a reaction wheel) along an arbitrary axis.
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, a)
    x /= np.linalg.norm(x)
    y = np.cross(a, x)
    return np.column_stack([x, y, a])
