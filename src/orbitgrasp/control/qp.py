"""The two QP adaptations of the nominal controller (Sec. III-C): eqs. (19) to (25).

* :class:`ForceLimitQP`, post-grasp, eqs. (19) to (22)::

      min_{F'_e}  1/2 (F'_e - F_e)^T Q_c (F'_e - F_e)
      s.t.        |F_c,i| <= F_c,max,i   with F_c = S F'_e + f           (19), (21)
                  v_e^T (F'_e - E K_Pe dx_e) <= 0                          (22)

  ``F_c`` is limited component-wise in the end-effector (interface) axes. ``S, f`` come from
  eq. (5) (:func:`orbitgrasp.model.dynamics.constraint_wrench_map`, the default "full" model) or
  from the first-order approximation ``F_c ~ -F'_e`` (``S = -I, f = 0``, the paper's HIL choice).
  ``"robust"`` imposes both boxes at once: the full model where it is right, the first-order one
  (which does not depend on the client's parameters) as a guard against client model errors.
  ``"robust-set"`` imposes (21) with the map of every client of a cover of the scenario's
  ``[client.uncertainty]`` set (6 rows per client; docs/theory.md, "Robust force limit").
  The strict inequality of (22) is imposed as ``<= 0``, which the nominal damping satisfies.

* :class:`TorqueRedistributionQP`, both phases, eqs. (23) to (25)::

      min_{F'_r}  1/2 (Gbar + Jbar_r^T F'_r)^T Q_Gamma (Gbar + Jbar_r^T F'_r)     (24)
      s.t.        |tau_b,i| <= tau_b,max,i                                         (25)
                  |tau_r,j| <= tau_r,max,j   (wheel motor limits, where finite)
                  |qdot_r + h (a0 + M_rr^-1 F'_r)| <= w_max   (wheel speed limits, optional)

  The speed rows use ``M^-1 Jbar_r^T = N_en M_rr^-1`` (the wheel acceleration that F'_r causes is
  exactly ``M_rr^-1 F'_r``) and look ``h`` seconds ahead; near the limit they stop the wheels
  from taking more momentum, so the thrusters take over (desaturation).

  Only r variables (eq. 23: ``Jbar_r^T F'_r`` touches the base torque and the wheel torques
  only). ``Q_Gamma = diag(0_3, Q_tau_b I_3, 0_n, Q_tau_r I_r)``; a Tikhonov term
  ``1e-9 (1 + max diag H) I`` makes the minimizer unique when ``Q_tau_r = 0`` (approach): the
  minimum-norm wheel torques. The QP is posed in the rotated variables of the SVD of ``B_t``
  (see :meth:`TorqueRedistributionQP.solve`), where that small term is not lost to rounding.

Fallbacks (documented in docs/theory.md); each one is counted in ``failures`` and flagged in
the log, and no NaN ever leaves these classes:

* force QP infeasible or failed: the nominal ``F'_e`` of eq. (15) (the stable nominal law);
* torque QP infeasible (the base torque demand exceeds what the thrusters' limit and the wheels'
  motor limits can give together): the best effort ``min |tau_b|^2`` subject to the wheel motor
  limits only, i.e. the wheels take all they can and the thrusters the rest (the plant then
  saturates them); if that fails too, the nominal ``F'_r``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:
    import daqp as _daqp
except ImportError:  # pragma: no cover - optional backend
    _daqp = None
import proxsuite

INF = 1e20
_DAQP_LAYOUT = ("C", "W")


@dataclass
class QPResult:
    x: np.ndarray
    ok: bool
    active: bool  # a limiting constraint is active (|slack| small)
    iterations: int = 0


class DenseQP:
    """``min 1/2 x^T H x + g^T x  s.t.  l <= C x <= u`` for small dense problems, warm-started.

    ``backend``: ``"daqp"`` (dual active set; exact, fastest at these sizes) or ``"proxsuite"``
    (proximal ALM). See ``benchmarks/`` for the measurement behind the default.
    """

    def __init__(self, nx: int, nc: int, backend: str = "daqp", working_set: bool = False):
        self.nx, self.nc, self.backend = nx, nc, backend
        self._x_prev = np.zeros(nx)
        self._sense = np.zeros(nc, dtype=np.int32)
        # many rows, few variables (the robust force QP): daqp by constraint generation, the
        # compiled core's WorkingSetQP (csrc/qp.hpp; the compiled mission loop solves with the same
        # one); without the core, daqp on every row (the same optimum)
        self._ws = None
        if working_set and backend == "daqp":
            core = _working_set_core()
            if core is not None:
                self._ws = core.WorkingSetQP(nx, nc)
        if backend == "proxsuite":
            self._qp = proxsuite.proxqp.dense.QP(nx, 0, nc)
            self._qp.settings.eps_abs = 1e-9
            self._qp.settings.verbose = False
            self._initialized = False
        elif backend == "daqp":
            if _daqp is None:
                raise ImportError("daqp is not installed; use backend='proxsuite'")
        else:
            raise ValueError(f"unknown QP backend {backend!r}")

    def solve(self, H, g, C, l, u) -> tuple[np.ndarray, bool, int]:
        if self._ws is not None:
            x, ok, it = self._ws.solve(H, g, C, l, u, self._x_prev)
            ok = bool(ok) and math.isfinite(x.sum())
        elif self.backend == "daqp":
            try:  # daqp takes C-ordered, writable float64 buffers (it does not write them)
                x, _f, flag, info = _daqp.solve(H, g, C, u, l, self._sense, primal_start=self._x_prev)
            except ValueError:  # another layout: copy into one daqp takes
                req = _DAQP_LAYOUT
                x, _f, flag, info = _daqp.solve(
                    np.require(H, float, req), np.require(g, float, req), np.require(C, float, req),
                    np.require(u, float, req), np.require(l, float, req), self._sense,
                    primal_start=self._x_prev,
                )
            ok = flag == 1 and math.isfinite(x.sum())
            it = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        else:
            qp = self._qp
            if not self._initialized:
                qp.init(H, g, None, None, C, l, u)
                qp.solve()
                # warm start only once a previous result exists (proxsuite 0.8 crashes otherwise)
                qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                self._initialized = True
            else:
                qp.update(H=H, g=g, C=C, l=l, u=u)
                qp.solve()
            x = np.array(qp.results.x)
            ok = qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED and np.all(np.isfinite(x))
            it = int(qp.results.info.iter)
        if ok:  # into the one buffer: the compiled mission loop warm-starts from the same array
            self._x_prev[:] = x
        return x, bool(ok), it

    @property
    def warm_start(self) -> np.ndarray:
        """The warm-start buffer (the last successful solution), shared with the compiled loop."""
        return self._x_prev


def _working_set_core():
    """orbitgrasp._core if it has the constraint-generation QP (WorkingSetQP), else None."""
    try:
        from .. import _core
    except ImportError:  # pragma: no cover - the numpy-only install
        return None
    return _core if getattr(_core, "HAS_WORKING_SET_QP", False) else None


FORCE_MODELS = ("full", "first-order", "robust", "robust-set")


class ForceLimitQP:
    """Interaction-force limitation of the post-grasp phase, eqs. (19) to (22).

    ``model`` (``[qp] force_model``): ``"full"`` (eq. 19 with the nominal client), ``"first-order"``
    (``S = -I, f = 0``), ``"robust"`` (both of these boxes at once) or ``"robust-set"`` (eq. 21
    for every client of the cover of the scenario's ``[client.uncertainty]`` set,
    :meth:`orbitgrasp.model.uncertainty.ClientUncertainty.cover`: :meth:`solve` gets the stacked
    maps ``S_k, f_k`` of :func:`orbitgrasp.model.dynamics.constraint_wrench_maps`).
    """

    #: robust-set: the limit of the cover's rows is tightened by this fraction when the cover has
    #: more than one client (the residual curvature between the cover's points; docs/theory.md)
    SET_MARGIN = 0.005

    def __init__(self, F_c_max: np.ndarray, model: str = "full", backend: str = "daqp"):
        self.F_c_max = np.asarray(F_c_max, dtype=float)
        if np.any(self.F_c_max <= 0):
            raise ValueError("F_c,max must be positive")
        if model not in FORCE_MODELS:
            raise ValueError("force model must be one of " + ", ".join(repr(m) for m in FORCE_MODELS))
        self.model = model
        self.Q = np.diag(1.0 / self.F_c_max**2)
        self._qp = DenseQP(6, 13 if model == "robust" else 7, backend)
        self._qps: dict[int, DenseQP] = {}  # robust-set: by row count (6 per client + 1)
        self.failures = 0
        self.solves = 0

    def solve(
        self, F_e: np.ndarray, S: np.ndarray, f: np.ndarray, R_ee: np.ndarray, v_e: np.ndarray, stiffness_wrench: np.ndarray
    ) -> QPResult:
        """Return F_e* given the nominal F_e, the map ``F_c = S F'_e + f`` (world axes),
        the end-effector rotation (limits apply in its axes), ``v_e`` and ``E K_Pe dx_e``.

        ``S`` (K x 6 x 6) and ``f`` (K x 6) may stack K maps (``"robust-set"``): eq. (21) is then
        imposed for each, rows ``6k .. 6k+5`` for map ``k`` (with ``K > 1`` at
        ``(1 - SET_MARGIN) F_c,max``), and eq. (22) is row ``6K``."""
        if self.model == "first-order":
            S, f = -np.eye(6), np.zeros(6)
        S, f = np.asarray(S, float), np.asarray(f, float)
        if S.ndim == 2:
            S, f = S[None], f[None]
        K = S.shape[0]
        Rt = R_ee.T
        C = np.empty((6 * K + 1, 6))
        BS = C[: 6 * K].reshape(K, 6, 6)  # B S_k with B = diag(R^T, R^T)
        BS[:, :3] = Rt @ S[:, :3]
        BS[:, 3:] = Rt @ S[:, 3:]
        C[6 * K] = v_e
        Bf = np.concatenate([f[:, :3] @ R_ee, f[:, 3:] @ R_ee], axis=1).reshape(-1)
        lim = np.tile(self.F_c_max * (1.0 - self.SET_MARGIN) if K > 1 else self.F_c_max, K)
        l = np.concatenate([-lim - Bf, [-INF]])
        u = np.concatenate([lim - Bf, [float(v_e @ stiffness_wrench)]])
        if self.model == "robust":  # add the first-order box |B F'_e| <= F_c,max
            B = np.zeros((6, 6))
            B[:3, :3] = Rt
            B[3:, 3:] = Rt
            C = np.vstack([C, -B])
            l = np.concatenate([l, -self.F_c_max])
            u = np.concatenate([u, self.F_c_max])
        return self.solve_problem(F_e, self.Q, -self.Q @ F_e, C, l, u, Bf)

    def solve_problem(self, F_e, H, g, C, l, u, Bf) -> QPResult:
        """Solve the assembled problem ``min 1/2 x^T H x + g^T x, l <= C x <= u`` (rows
        ``0 .. len(Bf)-1``: ``B F_c = C x + Bf`` for each map, 6 rows each) and apply the
        fallback; shared by both controller paths."""
        self.solves += 1
        x, ok, it = self.qp_for_rows(C.shape[0]).solve(H, g, C, l, u)
        if not ok:
            self.failures += 1
            return QPResult(F_e.copy(), False, False, it)
        nf = len(Bf)
        Fc = C[:nf] @ x + Bf
        lim = self.F_c_max * (1.0 - self.SET_MARGIN) if nf > 6 else self.F_c_max
        active = bool(np.any(np.abs(Fc) >= np.tile(lim, nf // 6) * (1 - 1e-6)))
        return QPResult(x, True, active, it)

    def solve_on_core(self, core, model_code: int) -> QPResult:
        """Steps 5-7 on the compiled core (``UnifiedController._step_compiled``) after its
        ``nominal()``: robust-set by the core's constraint generation on rows computed client by
        client (``_core.robust_set_solve``, csrc/robust_set.hpp: the optimum of the stacked
        problem without stacking it; the compiled mission loop calls the same function), else
        the core's stacked rows (``force_problem``) through :meth:`solve_problem`."""
        F_e = core.F_e_nom.copy()
        if self.model == "robust-set":
            qp = self.qp_for_rows(6 * core.set_size() + 1)
            solve = getattr(_working_set_core(), "robust_set_solve", None)
            if qp._ws is not None and solve is not None:
                self.solves += 1
                x, ok, it, active = solve(core, qp._ws, self.F_c_max, qp.warm_start)
                if not ok or not math.isfinite(float(np.sum(x))):
                    self.failures += 1
                    return QPResult(F_e, False, False, it)
                return QPResult(np.array(x, dtype=float), True, bool(active), it)
        core.force_problem(self.F_c_max, model_code)
        return self.solve_problem(F_e, core.fH, core.fg, core.fC, core.fl, core.fu, core.Bf)

    def qp_for_rows(self, nc: int) -> DenseQP:
        """The solver (and warm start) of the problem with ``nc`` rows; made on first use."""
        if nc == self._qp.nc:
            return self._qp
        qp = self._qps.get(nc)
        if qp is None:  # robust-set: 6 rows per client, by constraint generation
            qp = self._qps[nc] = DenseQP(6, nc, self._qp.backend, working_set=self.model == "robust-set")
        return qp


class TorqueRedistributionQP:
    """Thruster/wheel torque redistribution, eqs. (23) to (25), over the r wheel coordinates."""

    TIKHONOV = 1e-9  # relative weight of |F'_r|^2: makes the minimizer unique when Q_tau_r = 0

    def __init__(self, n: int, r: int, tau_b_max: np.ndarray, wheel_torque_max: np.ndarray | None = None, backend: str = "daqp"):
        self.n, self.r = n, r
        self.tau_b_max = np.asarray(tau_b_max, dtype=float)
        wt = np.full(r, np.inf) if wheel_torque_max is None else np.asarray(wheel_torque_max, dtype=float)
        self.wheel_rows = np.flatnonzero(np.isfinite(wt) & (wt < 1e8))
        self.wheel_torque_max = wt
        self._qp = DenseQP(r, 3 + len(self.wheel_rows), backend)
        self._fallback: DenseQP | None = None
        self._qps: dict[int, DenseQP] = {}  # by row count (the wheel-speed rows add r)
        self.failures = 0
        self.solves = 0

    def solve(self, Gamma_bar: np.ndarray, Jbar_r: np.ndarray, Q_tau_b: float, Q_tau_r: float, F_r_nominal: np.ndarray,
              speed=None) -> QPResult:
        """F_r* for ``Gamma = Gamma_bar + Jbar_r^T F_r``.

        ``speed``: optional ``(qdot_r, a0, M_rr, w_max, h)`` for the wheel-speed rows.

        The QP is solved in the rotated variables ``y = V^T F'_r`` of the SVD
        ``B_t = U [Sigma 0] V^T`` (same minimizer, ``V`` is orthogonal): there ``B_t V = U [Sigma 0]``
        is built exactly, so with ``Q_tau_r = 0`` the Hessian is diagonal and its Tikhonov part is
        not drowned by the rounding of ``B_t^T B_t`` (which moved F'_r by 1e-7 relative).
        """
        n, r = self.n, self.r
        Bt = Jbar_r[:, 3:6].T  # d tau_b / d F_r  (3 x r)
        Bw = Jbar_r[:, 6 + n :].T  # d tau_r / d F_r  (= I_r by eq. 23)
        tb, tw = Gamma_bar[3:6], Gamma_bar[6 + n :]
        U, sv, Vt = np.linalg.svd(Bt)
        V = Vt.T
        BtV = np.zeros((3, r))
        k = len(sv)
        BtV[:, :k] = U[:, :k] * sv
        BwV = Bw @ V
        H = Q_tau_b * BtV.T @ BtV + Q_tau_r * BwV.T @ BwV
        H = H + self.TIKHONOV * (1.0 + np.max(np.diag(H))) * np.eye(r)
        g = Q_tau_b * BtV.T @ tb + Q_tau_r * BwV.T @ tw
        rows = [BtV]
        l = [-self.tau_b_max - tb]
        u = [self.tau_b_max - tb]
        if len(self.wheel_rows):
            rows.append(BwV[self.wheel_rows])
            l.append(-self.wheel_torque_max[self.wheel_rows] - tw[self.wheel_rows])
            u.append(self.wheel_torque_max[self.wheel_rows] - tw[self.wheel_rows])
        if speed is not None:
            wr, a0, Mrr, wmax, h = speed
            rows.append(np.linalg.inv(Mrr) @ V)
            l.append((-wmax - wr) / h - a0)
            u.append((wmax - wr) / h - a0)
        return self.solve_problem(H, g, np.vstack(rows), np.concatenate(l), np.concatenate(u), BtV, tb, tw, F_r_nominal, V)

    def solve_problem(self, H, g, C, l, u, Bt, tb, tw, F_r_nominal, V) -> QPResult:
        """Solve the assembled problem in ``y`` (rows 0-2: the thruster torques
        ``tau_b = tb + Bt y``, then the wheel rows), apply the fallback and return
        ``F'_r = V y``; shared by both controller paths."""
        self.solves += 1
        y, ok, it = self.qp_for_rows(C.shape[0]).solve(H, g, C, l, u)
        if not ok:
            self.failures += 1
            y = self._best_effort(Bt, tb, tw, V.T @ F_r_nominal, C[3:], l[3:], u[3:])
            return QPResult(V @ y, False, True, it)
        tau_b = tb + Bt @ y
        active = bool((np.abs(tau_b) >= self.tau_b_max * (1 - 1e-6)).any())
        return QPResult(V @ y, True, active, it)

    def qp_for_rows(self, nc: int) -> DenseQP:
        """The solver (and warm start) of the problem with ``nc`` rows: 3 + wheel motor rows, and
        r more with the wheel-speed rows; made on first use."""
        if nc == self._qp.nc:
            return self._qp
        qp = self._qps.get(nc)
        if qp is None:
            qp = self._qps[nc] = DenseQP(self.r, nc, self._qp.backend)
        return qp

    def _best_effort(self, Bt, tb, tw, F_r_nominal, C_w, l_w, u_w) -> np.ndarray:
        """Fallback: ``min |tau_b|^2`` within the wheels' limits (motor torque, and speed where
        given: rows ``C_w, l_w, u_w``), i.e. the wheels take what they can and the thrusters the
        rest; without the speed rows if even those conflict; nominal F_r if all fails. In the
        variables of :meth:`solve_problem` (``Bt`` and the rows as given there)."""
        r = self.r
        H = Bt.T @ Bt
        H = H + self.TIKHONOV * (1.0 + np.max(np.diag(H))) * np.eye(r)
        g = Bt.T @ tb
        if not len(C_w):
            x = np.linalg.solve(H, -g)
            return x if np.all(np.isfinite(x)) else F_r_nominal.copy()
        key = C_w.shape[0]
        if self._fallback is None or self._fallback.nc != key:
            self._fallback = DenseQP(r, key, self._qp.backend)
        x, ok, _ = self._fallback.solve(H, g, C_w, l_w, u_w)
        if ok:
            return x
        nw = len(self.wheel_rows)
        if nw and nw < key:  # the speed rows conflict with the motor limits: keep the latter
            fb = DenseQP(r, nw, self._qp.backend)
            x, ok, _ = fb.solve(H, g, C_w[:nw], l_w[:nw], u_w[:nw])
            if ok:
                return x
        return F_r_nominal.copy()
