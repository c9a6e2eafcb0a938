"""Dynamics in nullspace-projected and task coordinates: eqs. (11) to (14).

* eq. (11): ``Lambda dv_N/dt + mu v_N = F`` with ``Lambda = J_N^-T M J_N^-1`` (block diagonal),
  ``mu = J_N^-T (M d/dt(J_N^-1) + C J_N^-1)`` and ``F = J_N^-T Gamma``.
* eq. (12): Coriolis decoupling ``F = F' + (mu - mu_bar) v_N``, ``mu_bar = diag(mu_ee, mu_nn, mu_rr)``.
  Power preserving: ``v_N^T (mu - mu_bar) v_N = 0`` because ``dLambda/dt = mu + mu^T`` is block
  diagonal.
* eq. (14): with ``v_N = J_N J_T^-1 v_T``: ``Lambda' = Lambda J_N J_T^-1`` and
  ``mu' = mu_bar J_N J_T^-1 + Lambda d/dt(J_N J_T^-1)``, both lower block triangular. (The paper
  prints ``Lambda' = J_N J_T^-1``; the factor ``Lambda`` follows from substituting into eq. 13.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.dynamics import RigidBodyTerms
from .coordinates import ProjectedCoordinates


def block_diagonal_part(A: np.ndarray, n: int, r: int) -> np.ndarray:
    """Keep the (e, e), (n, n), (r, r) diagonal blocks of an N x N matrix; zero the rest."""
    out = np.zeros_like(A)
    for s in (slice(0, 6), slice(6, 6 + n), slice(6 + n, 6 + n + r)):
        out[s, s] = A[s, s]
    return out


@dataclass
class ProjectedDynamics:
    """``Lambda``, ``mu``, ``mu_bar`` (eq. 11, 12) and ``Lambda'``, ``mu'`` (eq. 14) at one state."""

    Lambda: np.ndarray
    mu: np.ndarray
    mu_bar: np.ndarray
    Lambda_task: np.ndarray
    mu_task: np.ndarray
    v_N: np.ndarray
    F_mu: np.ndarray  # (mu - mu_bar) v_N, eq. (12)


def projected_dynamics(t: RigidBodyTerms, pc: ProjectedCoordinates, v: np.ndarray) -> ProjectedDynamics:
    """Evaluate eqs. (11), (12) and (14) from the rigid-body terms and the coordinates."""
    Lambda = pc.Lambda
    mu = pc.JN_inv.T @ (t.M @ pc.dJN_inv + t.C @ pc.JN_inv)
    mu_bar = block_diagonal_part(mu, pc.n, pc.r)
    v_N = pc.JN @ v
    F_mu = (mu - mu_bar) @ v_N
    P = pc.JN @ pc.JT_inv
    dP = pc.dJN @ pc.JT_inv + pc.JN @ pc.dJT_inv
    return ProjectedDynamics(
        Lambda=Lambda,
        mu=mu,
        mu_bar=mu_bar,
        Lambda_task=Lambda @ P,
        mu_task=mu_bar @ P + Lambda @ dP,
        v_N=v_N,
        F_mu=F_mu,
    )
