"""Task and nullspace-projected coordinates: eqs. (7) to (10) and (23).

Notation (``N = 6 + n + r``; ``v_s = [v_b, qdot_n, qdot_r]``):

* eq. (7): task Jacobian ``J_T = [J_e; J_n; J_r]`` with ``J_e = [J_b, J_m, 0]``,
  ``J_n = [0, I_n, 0]``, ``J_r = [0, 0, I_r]``.
* eq. (8): nullspace bases ``N_e`` (N x (n+r)) and ``N_en`` (N x r) in closed form::

      N_e = [[-J_b^-1 J_m, 0], [I_n, 0], [0, I_r]],     N_en = [[0], [0], [I_r]]

* eq. (9): extended Jacobian ``J_N = [J_e; Jbar_n; Jbar_r]`` with
  ``Jbar_n = J_n N_e N_e^{M+}`` and ``Jbar_r = J_r N_en N_en^{M+}``.
* eq. (10): ``N^{M+} = (N^T M N)^-1 N^T M`` and ``J^{M+} = M^-1 J^T (J M^-1 J^T)^-1``.
* eq. (23): ``Jbar_r = M_rr^-1 [M_br^T, M_mr^T (= 0), M_rr]``.

Structure used instead of generic pseudo-inverses (all derived from eqs. 8 to 10, each checked
against the generic formula in the tests): with ``G = N_e^T M N_e``,
``Jbar_n = [I 0] G^-1 N_e^T M``, ``Lambda_nn = ([G^-1]_nn)^-1``,
``Jbar_n^{M+} = N_e G^-1 [I; 0] Lambda_nn``, ``Lambda_rr = M_rr`` and ``Jbar_r^{M+} = N_en``, so
``J_N^-1 = [J_e^{M+}, Jbar_n^{M+}, N_en]`` needs one 6x6 and one (n+r)x(n+r) factorization.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.dynamics import RigidBodyTerms


def task_jacobian(Je: np.ndarray, n: int, r: int) -> np.ndarray:
    """``J_T`` of eq. (7) (N x N)."""
    N = 6 + n + r
    JT = np.zeros((N, N))
    JT[:6] = Je
    JT[6:, 6:] = np.eye(n + r)
    return JT


def task_jacobian_inverse(Je: np.ndarray, n: int, r: int) -> np.ndarray:
    """``J_T^-1 = [[J_b^-1, -J_b^-1 J_m, 0], [0, I_n, 0], [0, 0, I_r]]``."""
    N = 6 + n + r
    Jb_inv = np.linalg.inv(Je[:, :6])
    X = np.eye(N)
    X[:6, :6] = Jb_inv
    X[:6, 6 : 6 + n] = -Jb_inv @ Je[:, 6 : 6 + n]
    return X


def nullspace_bases(Je: np.ndarray, n: int, r: int) -> tuple[np.ndarray, np.ndarray]:
    """``N_e`` and ``N_en`` of eq. (8); ``J_e N_e = 0`` and ``[J_e; J_n] N_en = 0``.

    Full column rank by construction (identity blocks), whatever the arm's configuration: they
    need only ``J_b`` (an invertible adjoint map), not ``J_m``.
    """
    N = 6 + n + r
    Ne = np.zeros((N, n + r))
    Ne[:6, :n] = -np.linalg.solve(Je[:, :6], Je[:, 6 : 6 + n])
    Ne[6:, :] = np.eye(n + r)
    return Ne, Ne[:, n:].copy()


def dynamically_consistent_inverse(J: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``J^{M+} = M^-1 J^T (J M^-1 J^T)^-1`` (eq. 10), generic form (reference and tests)."""
    MinvJT = np.linalg.solve(M, J.T)
    return MinvJT @ np.linalg.inv(J @ MinvJT)


def nullspace_inverse(Nb: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``N^{M+} = (N^T M N)^-1 N^T M`` (eq. 10), generic form (reference and tests)."""
    return np.linalg.solve(Nb.T @ M @ Nb, Nb.T @ M)


@dataclass
class ProjectedCoordinates:
    """The kinematic quantities of eqs. (7) to (10), (23) at one state, and their time derivatives.

    Attributes (shapes for ``N = 6 + n + r``):
        JN, JN_inv (N x N): extended Jacobian of eq. (9) and its inverse.
        dJN, dJN_inv: their time derivatives (analytic).
        JT_inv, dJT_inv: inverse of J_T (eq. 7) and its derivative.
        Ne (N x (n+r)), dNe: basis of eq. (8) and its derivative; Nen = Ne[:, n:].
        Lambda_e (6x6), Lambda_n (n x n), Lambda_r (r x r): the blocks of Lambda, eq. (11).
    """

    n: int
    r: int
    JN: np.ndarray
    JN_inv: np.ndarray
    dJN: np.ndarray
    dJN_inv: np.ndarray
    JT_inv: np.ndarray
    dJT_inv: np.ndarray
    Ne: np.ndarray
    dNe: np.ndarray
    Lambda_e: np.ndarray
    Lambda_n: np.ndarray
    Lambda_r: np.ndarray

    @property
    def Nen(self) -> np.ndarray:
        return self.Ne[:, self.n :]

    @property
    def Jbar_n(self) -> np.ndarray:
        return self.JN[6 : 6 + self.n]

    @property
    def Jbar_r(self) -> np.ndarray:
        return self.JN[6 + self.n :]

    @property
    def Lambda(self) -> np.ndarray:
        """Block-diagonal ``Lambda = diag(Lambda_ee, Lambda_nn, Lambda_rr)`` of eq. (11)."""
        n, r = self.n, self.r
        L = np.zeros((6 + n + r, 6 + n + r))
        L[:6, :6] = self.Lambda_e
        L[6 : 6 + n, 6 : 6 + n] = self.Lambda_n
        L[6 + n :, 6 + n :] = self.Lambda_r
        return L


def projected_coordinates(t: RigidBodyTerms, n: int, r: int) -> ProjectedCoordinates:
    """Evaluate eqs. (7) to (10) and (23) and their analytic time derivatives.

    Inputs are the rigid-body terms of the phase's model (``M_s, C_s`` in the approach,
    ``M_sc, C_sc`` after grasp; by load independence ``N^T M_sc = N^T M_s`` the nullspace rows
    come out the same). ``dM/dt = C + C^T`` is used for the derivatives.
    """
    N = 6 + n + r
    M, Mdot, Je, dJe = t.M, t.Mdot, t.Je, t.dJe
    sn, sr = slice(6, 6 + n), slice(6 + n, N)

    # eq. (8) in closed form, and its derivative d/dt(-J_b^-1 J_m) = -J_b^-1 (dJ_m + dJ_b N_top).
    Jb_inv = np.linalg.inv(Je[:, :6])
    N_top = -Jb_inv @ Je[:, sn]
    Ne = np.zeros((N, n + r))
    Ne[:6, :n] = N_top
    Ne[6:, :] = np.eye(n + r)
    dNe = np.zeros((N, n + r))
    dNe[:6, :n] = -Jb_inv @ (dJe[:, sn] + dJe[:, :6] @ N_top)

    # eq. (9) with eq. (10): Jbar_n = [I 0] G^-1 N_e^T M, G = N_e^T M N_e.
    MNe = M @ Ne
    G = Ne.T @ MNe
    G_inv = np.linalg.inv(G)
    G_inv = 0.5 * (G_inv + G_inv.T)
    Jbar_n = G_inv[:n] @ MNe.T
    dG = dNe.T @ MNe + Ne.T @ Mdot @ Ne + MNe.T @ dNe
    dG_inv = -G_inv @ dG @ G_inv
    dJbar_n = dG_inv[:n] @ MNe.T + G_inv[:n] @ (dNe.T @ M + Ne.T @ Mdot)

    # eq. (23): Jbar_r = (N_en^T M N_en)^-1 N_en^T M = M_rr^-1 M[r, :].
    Mrr = M[sr, sr]
    if r:
        Jbar_r = np.linalg.solve(Mrr, M[sr])
        dJbar_r = np.linalg.solve(Mrr, Mdot[sr] - Mdot[sr, sr] @ Jbar_r)
    else:  # no wheels (or wheels locked): T3 is empty
        Jbar_r = dJbar_r = np.zeros((0, N))

    # Dynamically consistent inverses (eq. 10) in the structured form of the module docstring.
    MinvJeT = np.linalg.solve(M, Je.T)
    Lambda_e = np.linalg.inv(Je @ MinvJeT)
    Lambda_e = 0.5 * (Lambda_e + Lambda_e.T)
    Lambda_n = np.linalg.inv(G_inv[:n, :n])
    Lambda_n = 0.5 * (Lambda_n + Lambda_n.T)

    JN = np.vstack([Je, Jbar_n, Jbar_r])
    JN_inv = np.hstack([MinvJeT @ Lambda_e, Ne @ G_inv[:, :n] @ Lambda_n, Ne[:, n:]])
    dJN = np.vstack([dJe, dJbar_n, dJbar_r])
    dJN_inv = -JN_inv @ dJN @ JN_inv

    JT_inv = np.eye(N)
    JT_inv[:6, :6] = Jb_inv
    JT_inv[:6, sn] = N_top
    dJT = np.zeros((N, N))
    dJT[:6] = dJe
    dJT_inv = -JT_inv @ dJT @ JT_inv

    return ProjectedCoordinates(
        n=n,
        r=r,
        JN=JN,
        JN_inv=JN_inv,
        dJN=dJN,
        dJN_inv=dJN_inv,
        JT_inv=JT_inv,
        dJT_inv=dJT_inv,
        Ne=Ne,
        dNe=dNe,
        Lambda_e=Lambda_e,
        Lambda_n=Lambda_n,
        Lambda_r=0.5 * (Mrr + Mrr.T),
    )
