"""The Kalman measurement update shared by the estimators, with a chi-square innovation gate.

For an error state ``dx ~ N(0, P)``, a residual ``r = H dx + n``, ``n ~ N(0, R)``:

* innovation covariance ``S = H P H^T + R``, normalized innovation squared
  ``NIS = r^T S^-1 r``, chi-square distributed with ``m = len(r)`` degrees of freedom when the
  filter is consistent;
* gate: the update is applied only if ``NIS <= chi2.ppf(p_gate, m)`` (else the measurement is
  an outlier and the state and covariance are left unchanged);
* gain ``K = P H^T S^-1``, correction ``dx = K r``, covariance in Joseph form
  ``P+ = (I - K H) P (I - K H)^T + K R K^T`` (symmetric positive definite in floating point
  also for a gain that is not exactly optimal).

``S`` is factored once by Cholesky (``scipy.linalg.cho_factor``); a non-positive-definite ``S``
raises :class:`~orbitgrasp.errors.EstimatorError`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import EstimatorError


@dataclass(frozen=True)
class UpdateResult:
    """What happened to one measurement.

    ``status``: ``"accepted"``, ``"rejected"`` (outside the gate), ``"stale"`` (older than the
    filter's history), ``"reinitialized"`` (the pose was reset from it after too many rejections).
    ``nis`` and ``gate`` are NaN for a stale measurement.
    """

    t: float
    status: str
    nis: float
    gate: float

    @property
    def accepted(self) -> bool:
        return self.status in ("accepted", "reinitialized")


@functools.lru_cache(maxsize=64)
def gate_threshold(dof: int, probability: float) -> float:
    """``chi2.ppf(probability, dof)``: the NIS below which a consistent filter's innovation lies
    with that probability."""
    import scipy.stats  # (here: scipy.stats costs ~0.4 s of every `import orbitgrasp`)

    return float(scipy.stats.chi2.ppf(probability, dof))


def kalman_update(P: np.ndarray, H: np.ndarray, r: np.ndarray, R: np.ndarray, gate: float):
    """One gated update (module docstring). Returns ``(dx, P_plus, nis)``; ``dx`` is ``None``
    (and ``P_plus is P``) if the NIS exceeds ``gate``."""
    S = H @ P @ H.T + R
    try:
        cho = scipy.linalg.cho_factor(0.5 * (S + S.T), check_finite=True)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise EstimatorError(f"innovation covariance is not positive definite or not finite ({e})") from None
    nis = float(r @ scipy.linalg.cho_solve(cho, r))
    if not nis <= gate:
        return None, P, nis
    K = scipy.linalg.cho_solve(cho, H @ P).T  # P H^T S^-1 (P and S symmetric)
    dx = K @ r
    A = np.eye(P.shape[0]) - K @ H
    P_plus = A @ P @ A.T + K @ R @ K.T
    return dx, 0.5 * (P_plus + P_plus.T), nis


def check_covariance(P, n: int, what: str) -> np.ndarray:
    """``P`` as an ``n x n`` symmetric positive definite array, else :class:`EstimatorError`."""
    P = np.asarray(P, dtype=float)
    if P.shape != (n, n) or not np.all(np.isfinite(P)):
        raise EstimatorError(f"{what}: expected a finite {n}x{n} covariance, got shape {P.shape}")
    if not np.allclose(P, P.T, rtol=1e-9, atol=1e-15 * max(1.0, float(np.abs(P).max()))):
        raise EstimatorError(f"{what}: the covariance is not symmetric")
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise EstimatorError(f"{what}: the covariance is not positive definite") from None
    return 0.5 * (P + P.T)


def check_vector(x, n: int, what: str) -> np.ndarray:
    """``x`` as a finite float array of length ``n``, else :class:`EstimatorError`."""
    x = np.asarray(x, dtype=float)
    if x.shape != (n,) or not np.all(np.isfinite(x)):
        raise EstimatorError(f"{what}: expected {n} finite numbers, got {np.array2string(np.asarray(x).ravel(), threshold=8)}")
    return x


def check_rotation(R, what: str) -> np.ndarray:
    """``R`` as a 3x3 rotation matrix (orthonormal to 1e-6, det +1), else :class:`EstimatorError`."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise EstimatorError(f"{what}: expected a 3x3 rotation matrix")
    return R


def consistency(errors: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For errors (N, n) and covariances (N, n, n): the NEES ``e^T P^-1 e`` per sample (N,) and,
    per component, the fraction of samples with ``|e_i| <= 3 sqrt(P_ii)`` (n,)."""
    errors, covariances = np.asarray(errors, float), np.asarray(covariances, float)
    nees = np.einsum("ni,ni->n", errors, np.linalg.solve(covariances, errors[..., None])[..., 0])
    sig = np.sqrt(np.einsum("nii->ni", covariances))
    return nees, np.mean(np.abs(errors) <= 3.0 * sig, axis=0)
