"""Simpler strategies to compare the unified controller with (paper Fig. 2 and Sec. II).

* ``free-floating`` approach: base unactuated (no thrusters, no wheel torques); the arm alone
  tracks the grasp point through the generalized Jacobian of the free-floating system
  [Umetani and Yoshida 1989] with a computed-torque law. With ``Gamma = S^T tau`` (S selects the
  arm joints) the end-effector acceleration is ``dv_e/dt = A tau + b`` with
  ``A = J_e M^-1 S^T`` (= J* H*^-1: generalized Jacobian times inverse generalized inertia) and
  ``b = dJ_e/dt v - J_e M^-1 C v``. The law::

      tau = A^T (A A^T + lambda^2 I)^-1 (a_des - b) - (I - A^+ A) D qdot
      a_des = dv_e^d/dt + K_d dv_e + K_p E dx_e

  with acceleration-level gains ``K_p = w^2``, ``K_d = 2 w`` (``w = 2 rad/s``), damped least
  squares ``lambda = 1e-3`` and a nullspace joint damping ``D = 5 Nms/rad``.
* ``parallel-posture``: after the grasp, the joint task as a plain joint-space PD applied *in
  parallel* with the end-effector task, ``Gamma_T2 = J_n^T (K_Pn dq + K_Dn ddq)``, instead of in
  its dynamically consistent nullspace; it loads the grasp interface (Sec. II, Fig. 2 right).
  (Applied during the approach too, it spoils the end-effector tracking, 1.2 cm and 8 deg on SIM,
  and the grasp is missed.)
* ``thrusters-only``: wheels locked (see
  :meth:`orbitgrasp.model.description.ServicerDescription.with_wheels_locked`).
* ``pulsed``: the unified controller with the base wrench flown by on/off thrusters: the
  scenario takes the thruster settings of the shipped ``sim_pulsed`` scenario
  (:data:`PULSED_SCENARIO`; its tables other than ``name``, ``description``, ``extends`` and
  ``[simulation]``), see :mod:`orbitgrasp.actuation.pulsed`.

:func:`manipulability` is Yoshikawa's measure of the arm, ``sqrt(det(J_m J_m^T))``.
"""

from __future__ import annotations

import numpy as np

VARIANTS = ("unified", "no-force-qp", "no-torque-qp", "free-floating", "parallel-posture", "thrusters-only", "pulsed")
PULSED_SCENARIO = "sim_pulsed"  # the shipped scenario whose settings make the ``pulsed`` variant


def pulsed_overrides() -> dict:
    """The scenario overrides of the ``pulsed`` variant: what :data:`PULSED_SCENARIO` changes
    in the scenario it extends (thrusters, and the QP settings that go with them)."""
    from ..scenario import _read_toml, bundled_scenario

    data = _read_toml(bundled_scenario(PULSED_SCENARIO))
    return {k: v for k, v in data.items() if k not in ("name", "description", "extends", "simulation")}

FF_OMEGA = 2.0
FF_LAMBDA = 1e-3
FF_NULL_DAMPING = 5.0


def manipulability(Je: np.ndarray, n: int) -> float:
    """Yoshikawa's manipulability ``sqrt(det(J_m J_m^T))`` of the arm part of J_e."""
    Jm = Je[:, 6 : 6 + n]
    d = np.linalg.det(Jm @ Jm.T)
    return float(np.sqrt(max(d, 0.0)))


def free_floating_torques(terms, n: int, ref, err, v: np.ndarray) -> np.ndarray:
    """Generalized force of the free-floating computed-torque approach (module docstring)."""
    N = terms.M.shape[0]
    Minv_JeT = np.linalg.solve(terms.M, terms.Je.T)
    A = Minv_JeT[6 : 6 + n].T  # J_e M^-1 S^T  (6 x n)
    b = terms.dJe @ v - terms.Je @ np.linalg.solve(terms.M, terms.C @ v)
    kp, kd = FF_OMEGA**2, 2.0 * FF_OMEGA
    a_des = ref.a_e + kd * err.dv_e + kp * (err.E @ err.dx_e)
    AAt = A @ A.T + FF_LAMBDA**2 * np.eye(6)
    tau = A.T @ np.linalg.solve(AAt, a_des - b)
    A_pinv = A.T @ np.linalg.solve(AAt, np.eye(6))
    tau += (np.eye(n) - A_pinv @ A) @ (-FF_NULL_DAMPING * v[6 : 6 + n])
    Gamma = np.zeros(N)
    Gamma[6 : 6 + n] = tau
    return Gamma
