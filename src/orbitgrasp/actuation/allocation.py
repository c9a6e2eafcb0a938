"""Thrust allocation: the base force and torque the controller commands, as thruster forces.

Given the layout's wrench map ``B`` (6 x N, :mod:`orbitgrasp.actuation.thrusters`), limits
``0 <= u_i <= f_max,i`` and the commanded base wrench ``w = [f; tau]`` (N, N m; base axes, about
the base frame origin: ``Command.base_force, base_torque``), find thrusts ``u``. Lexicographic:
**the wrench first, propellant second**.

1. **Exact, propellant-minimal** (the usual case, one QP)::

       min_u  sum_i u_i / (Isp_i g0)  +  eps/2 |u / f_max|^2
       s.t.   B u = w,   0 <= u <= f_max

   The first term is the propellant mass flow (kg/s); with one Isp it is the total thrust. The
   ``eps = 1e-6`` term (in the scaled variables ``x = u / f_max`` in [0, 1], with the propellant
   weights scaled to at most 1) makes the problem strictly convex for daqp; it changes the
   propellant by at most ``eps/2 * N`` of the largest weight times f_max, and for a small enough
   ``eps`` not at all (an LP's exact regularization). Tested against SciPy's LP.

2. **Saturation** (the equality rows are infeasible: ``w`` lies outside the attainable set
   ``A = {B u : 0 <= u <= f_max}``): **torque first, each direction preserved**. Two LPs::

       alpha_tau = max { a in [0, 1] : (b f, a tau) in A for some b in [0, 1] }
       alpha_f   = max { b in [0, 1] : (b f, alpha_tau tau) in A }

   then step 1 for ``w* = (alpha_f f, alpha_tau tau)``. So the realized torque is the commanded
   torque scaled by the largest factor the layout allows (the force may be given up for it),
   and the realized force is the commanded force scaled by the largest factor that still leaves
   that torque. Both keep their directions; neither is ever larger than commanded. Why torque
   first: the base attitude carries the arm (an attitude error moves the end effector by the
   lever arm), while a force shortfall only changes the stack's slow translation. The LPs are
   solved as QPs with the same ``eps`` regularization (``-a`` maximized), so the scales are
   within ~``eps`` of the LP optimum, on the safe (attainable) side.

For comparison, Basilisk's ``thrForceMapping`` maps a torque only, by a minimum-norm
pseudo-inverse made non-negative by subtracting the smallest thrust (for layouts in balanced
pairs), with no upper thrust limit; here the whole wrench, both limits and the propellant enter.

Both are dense QPs solved by daqp through :class:`orbitgrasp.control.qp.DenseQP` (the project's
one QP wrapper; warm-started from the previous solution). Any failure of step 1 (infeasible,
or the solver gave up) goes to step 2; if its first LP fails too (it is always feasible: all
thrusters off; never seen), all thrusters are off, counted in ``failures`` and flagged
``ok = False``. A non-finite or wrongly-sized command raises
:class:`~orbitgrasp.errors.ThrusterCommandError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.qp import DenseQP
from ..errors import ThrusterCommandError
from .thrusters import ThrusterLayout

EPS = 1e-6  # regularization of the scaled problems (see the module docstring)


@dataclass(frozen=True)
class Allocation:
    """What one allocation produced."""

    forces: np.ndarray  # (N,) thrusts u, N, in [0, f_max]
    wrench: np.ndarray  # (6,) realized [f; tau] = B u, N and N m
    exact: bool  # the commanded wrench was attainable (and is realized to solver tolerance)
    torque_scale: float  # alpha_tau: realized torque = alpha_tau * commanded torque (1 if exact)
    force_scale: float  # alpha_f: realized force = alpha_f * commanded force (1 if exact)
    propellant_rate: float  # sum_i u_i / (Isp_i g0), kg/s
    ok: bool  # False: a solver failure, all thrusters off


class ThrusterAllocator:
    """Base wrench -> thruster forces for one layout (see the module docstring)."""

    def __init__(self, layout: ThrusterLayout, backend: str = "daqp"):
        self.layout = layout
        n = layout.count
        self.n = n
        self._D = layout.max_force.copy()  # u = D x
        self._BD = layout.B * self._D  # wrench of the scaled variables
        w = layout.propellant_per_impulse * self._D
        self._g = w / w.max()
        self._C = np.vstack([self._BD, np.eye(n)])
        self._lo = np.zeros(6 + n)
        self._hi = np.concatenate([np.zeros(6), np.ones(n)])
        self._H = EPS * np.eye(n)
        self._exact = DenseQP(n, 6 + n, backend)
        # saturation stage 1 (x, a, b) and stage 2 (x, b): wrench rows, then bounds
        self._C_tau = np.zeros((6 + n + 2, n + 2))
        self._C_tau[:6, :n] = self._BD
        self._C_tau[6:, :] = np.eye(n + 2)
        self._C_f = np.zeros((6 + n + 1, n + 1))
        self._C_f[:6, :n] = self._BD
        self._C_f[6:, :] = np.eye(n + 1)
        self._stage_tau = DenseQP(n + 2, 6 + n + 2, backend)
        self._stage_f = DenseQP(n + 1, 6 + n + 1, backend)
        self._last_stage_x = np.zeros(n)  # the saturation stages' own allocation (a fallback)
        bound = np.abs(layout.B) @ layout.max_force  # no attainable wrench component exceeds these
        self._f_ref, self._t_ref = float(bound[:3].max()), float(bound[3:].max())
        self.solves = 0
        self.saturated = 0
        self.failures = 0

    def allocate(self, force, torque) -> Allocation:
        """Thrusts for the base force (N, 3) and torque (N m, 3), base axes, about the base origin."""
        f = np.asarray(force, dtype=float)
        t = np.asarray(torque, dtype=float)
        if f.shape != (3,) or t.shape != (3,):
            raise ThrusterCommandError(f"base force and torque must have 3 entries each (got {f.shape} and {t.shape})")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(t))):
            raise ThrusterCommandError("base force or torque is not finite")
        self.solves += 1
        w = np.concatenate([f, t])
        if not np.any(w):  # nothing commanded: all off, exactly (not to solver tolerance)
            return self._result(np.zeros(self.n), True, 1.0, 1.0)
        x = self._solve_exact(w)
        if x is not None:
            return self._result(x, True, 1.0, 1.0)
        self.saturated += 1
        a, b = self._saturation_scales(f, t)
        if a is None:
            self.failures += 1
            return self._result(np.zeros(self.n), False, 0.0, 0.0, ok=False)
        w_star = np.concatenate([b * f, a * t])
        x = self._solve_exact(w_star)
        if x is None:  # the scales sit on the boundary within solver tolerance: back off a hair
            a, b = a * (1 - 1e-7), b * (1 - 1e-7)
            x = self._solve_exact(np.concatenate([b * f, a * t]))
        if x is None:
            x = self._last_stage_x
        return self._result(x, False, a, b)

    # ------------------------------------------------------------------------------------------
    def _solve_exact(self, w: np.ndarray):
        lo, hi = self._lo.copy(), self._hi.copy()
        lo[:6] = w
        hi[:6] = w
        x, ok, _ = self._exact.solve(self._H, self._g, self._C, lo, hi)
        return np.clip(x, 0.0, 1.0) if ok else None

    def _saturation_scales(self, f: np.ndarray, t: np.ndarray):
        """``(alpha_tau, alpha_f)`` of the module docstring. The LPs run on the commands scaled
        down to the layout's trivial bounds (no attainable force component exceeds
        ``sum_j |B_ij| f_max,j``, nor any torque component), so that a command of 1e9 N is as
        well conditioned as one of 100 N: ``a = s_t a'``, ``b = s_f b'`` with ``a', b'`` in [0, 1]."""
        s_f = min(1.0, self._f_ref / max(np.abs(f).max(), 1e-300))
        s_t = min(1.0, self._t_ref / max(np.abs(t).max(), 1e-300))
        a, b = self._scaled_stages(s_f * f, s_t * t)
        if a is None:
            return None, None
        return (s_t * a if np.any(t) else 1.0), (s_f * b if np.any(f) else 1.0)

    def _scaled_stages(self, f: np.ndarray, t: np.ndarray):
        n = self.n
        # stage 1: maximize a over (x, a, b): BD x - (b f, a t) = 0
        C = self._C_tau
        C[:3, n] = 0.0
        C[:3, n + 1] = -f
        C[3:6, n] = -t
        C[3:6, n + 1] = 0.0
        lo = np.zeros(6 + n + 2)
        hi = np.concatenate([np.zeros(6), np.ones(n + 2)])
        g = np.zeros(n + 2)
        g[n] = -1.0
        g[:n] = EPS * self._g  # a touch of propellant: a unique, sensible x
        z, ok, _ = self._stage_tau.solve(EPS * np.eye(n + 2), g, C, lo, hi)
        if not ok:
            return None, None
        a = float(np.clip(z[n], 0.0, 1.0)) if np.any(t) else 1.0
        # stage 2: maximize b over (x, b): BD x - (b f, 0) = (0, a t)
        C = self._C_f
        C[:3, n] = -f
        C[3:6, n] = 0.0
        lo = np.concatenate([np.zeros(3), a * t, np.zeros(n + 1)])
        hi = np.concatenate([np.zeros(3), a * t, np.ones(n + 1)])
        g = np.zeros(n + 1)
        g[n] = -1.0
        g[:n] = EPS * self._g
        z2, ok, _ = self._stage_f.solve(EPS * np.eye(n + 1), g, C, lo, hi)
        if not ok:  # the torque stage's own solution is a valid fallback
            self._last_stage_x = np.clip(z[:n], 0.0, 1.0)
            b = float(np.clip(z[n + 1], 0.0, 1.0))
            return a, b
        self._last_stage_x = np.clip(z2[:n], 0.0, 1.0)
        b = float(np.clip(z2[n], 0.0, 1.0)) if np.any(f) else 1.0
        return a, b

    def _result(self, x: np.ndarray, exact: bool, a: float, b: float, ok: bool = True) -> Allocation:
        u = x * self._D
        return Allocation(
            forces=u,
            wrench=self.layout.B @ u,
            exact=exact,
            torque_scale=float(a),
            force_scale=float(b),
            propellant_rate=float(u @ self.layout.propellant_per_impulse),
            ok=ok,
        )
