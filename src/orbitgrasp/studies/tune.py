"""Gain tuning by linear analysis of the nominal closed loop (paper Sec. IV and its footnote 3).

"Initial estimates of the gains are obtained from a frequency-domain analysis using the
linearized closed-loop dynamics about the initial and final configurations of the servicer";
the linearization drops task T3 (the wheels are locked: :meth:`ServicerDescription.with_wheels_locked`,
``r = 0``), and the gains are judged on step responses (tracking, approach gains) and impulse
responses (compliance, post-grasp gains).

Closed loop, per task, about a fixed configuration at rest (eqs. 13 to 15 with the Coriolis
decoupling of eq. 12; the ``mu`` terms vanish at rest), T1 and T2 decoupled::

    T1:  Lambda_ee e'' + D_e e' + K_e e = 0      D_e = diag(K_De),  K_e = diag(K_Pe_lin, K_Pe_rot / 2)
    T2:  Lambda_nn q'' + D_n q' + K_n q = 0      K_n = diag(K_Pn),  D_n = K_Dn (+ base damping)

* ``e`` is the end-effector pose error, world axes: position (m) and rotation vector (rad). The
  controller's orientation error is the quaternion vector part ``sin(angle/2) axis`` and ``E -> I``
  for small errors, hence the factor 1/2 on the rotational stiffness.
* ``D_n``: double diagonalization (``K_Dn = None``) against ``Lambda_nn`` with the phase's damping
  ratio, scaled as ``S^1/2 D_DD S^1/2`` (``dd_scale``), or the explicit diagonal ``K_Dn``. A base
  damping ``B`` (HIL post-grasp) projected into the end-effector nullspace adds
  ``P^T B P`` with ``P = [J_N^-1]_{base, n}``: at ``v_e = 0`` the base twist is ``v_b = P q'``.
* Approach: servicer model (``M_s``); post-grasp: the combined model (``M_sc``) with the client's
  grasp frame on the end effector. Only ``Lambda_ee`` changes after the grasp: ``Lambda_nn`` is
  load independent (``N_e^T M_sc = N_e^T M_s``), which :func:`analyse` checks.
* Configurations: "initial" is ``q0_arm`` at the scenario's initial base pose; "final" is
  ``q_grasp`` at the same base pose (the base pose at the grasp is only known from a
  simulation; it rotates the world-axis responses but not the modes for isotropic gains).

Discrete-time check: a zero-order hold at period ``dt`` keeps the pure damping
``Lambda x'' = -D x'`` stable only if ``rho = dt max eig(Lambda^-1 D) < 2`` (``> 1``: it rings).

Responses are exact for the linear system: ``z(t) = expm(A t) z(0)`` on a time grid (no
integration error), with ``A = [[0, I], [-Lambda^-1 K, -Lambda^-1 D]]``; the grid's step doubles
every octave of time, so that poles from ~0.001 to ~1000 1/s are all resolved.

Public API: :func:`analyse` (-> :class:`TuneReport`), :func:`quadratic_modes`,
:func:`sampling_ratio`, :func:`step_response`, :func:`impulse_response`, :func:`format_report`,
:func:`fig_tune`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
import scipy.linalg as sl

from ..control.coordinates import projected_coordinates
from ..control.law import double_diagonalization_damping
from ..control.unified import largest_damping
from ..model.dynamics import ServicerDynamics
from ..model.pinocchio_model import ServicerModel, attach_client, build_servicer_model

PHASES = ("approach", "post-grasp")
CONFIGURATIONS = ("initial", "final")
TASKS = ("T1", "T2")
T1_LABELS = ("x", "y", "z", "rx", "ry", "rz")
T1_UNITS = ("m", "m", "m", "rad", "rad", "rad")

SETTLING_BAND = 0.02  # 2 % settling band
SHAPE_MATCH_OK = 0.99  # below: a real pole pair of different mode shapes (flagged "~")
RISE_LOW, RISE_HIGH = 0.1, 0.9


# --------------------------------------------------------------------------------------------
# Modes of the quadratic eigenproblem


@dataclass(frozen=True)
class Mode:
    """One mode of ``(s^2 Lambda + s D + K) x = 0``.

    ``w_n = |s|`` (rad/s) and ``zeta = -Re(s) / |s|`` for a complex pair (``poles`` holds the
    one with ``Im s > 0``); an over-damped mode is a pair of real poles ``s1, s2`` with
    ``w_n = sqrt(s1 s2)`` and ``zeta = -(s1 + s2) / (2 w_n) >= 1`` (``poles`` holds both).
    A rigid mode (``K`` singular) has ``w_n = 0`` and ``zeta = inf``.

    ``shape_match``: for a real pair, ``|x_1^T Lambda x_2|`` of the two poles' unit mode shapes
    (1 for a complex pair). It is 1 for proportional damping; well below 1 the damping is not
    proportional, the two real poles have different shapes and ``w_n, zeta`` of the pair are only
    indicative (the poles themselves are exact).
    """

    w_n: float
    zeta: float
    poles: tuple[complex, ...]
    shape_match: float = 1.0

    @property
    def overdamped(self) -> bool:
        return len(self.poles) == 2

    @property
    def decay_rate(self) -> float:
        """Slowest exponential decay rate of the mode, ``min -Re(s)`` (1/s)."""
        return float(min(-p.real for p in self.poles))


def state_matrix(Lambda: np.ndarray, D: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``A`` of ``z' = A z`` with ``z = [x; x']``: ``[[0, I], [-Lambda^-1 K, -Lambda^-1 D]]``."""
    m = Lambda.shape[0]
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = np.eye(m)
    A[m:, :m] = -np.linalg.solve(Lambda, K)
    A[m:, m:] = -np.linalg.solve(Lambda, D)
    return A


def quadratic_modes(Lambda: np.ndarray, D: np.ndarray, K: np.ndarray, tol: float = 1e-7) -> list[Mode]:
    """Modes of ``(s^2 Lambda + s D + K) x = 0``, sorted by natural frequency.

    Complex pairs give one :class:`Mode` each. Real poles are paired into over-damped modes by
    their mode shapes (for proportional damping both poles of a mode share one shape and shapes
    of distinct modes are ``Lambda``-orthogonal): the pairs of largest ``|x_a^T Lambda x_b|``
    (normalized) are matched first; :attr:`Mode.shape_match` tells how well the pair matched.
    """
    Lambda, D, K = (np.asarray(a, dtype=float) for a in (Lambda, D, K))
    m = Lambda.shape[0]
    s, V = sl.eig(state_matrix(Lambda, D, K))
    scale = np.maximum(np.abs(s), 1e-300)
    is_real = np.abs(s.imag) <= tol * scale
    modes = [Mode(float(abs(p)), float(-p.real / abs(p)), (complex(p),)) for p in s[~is_real & (s.imag > 0)]]
    idx = list(np.flatnonzero(is_real))
    if idx:
        X = np.real(V[:m, idx])
        nrm = np.sqrt(np.maximum(np.einsum("ij,ik,kj->j", X, Lambda, X), 1e-300))
        X = X / nrm
        C = np.abs(X.T @ Lambda @ X)
        np.fill_diagonal(C, -1.0)
        left = list(range(len(idx)))
        while len(left) >= 2:
            sub = C[np.ix_(left, left)]
            a, b = np.unravel_index(np.argmax(sub), sub.shape)
            ia, ib = left[a], left[b]
            s1, s2 = float(s[idx[ia]].real), float(s[idx[ib]].real)
            prod = s1 * s2
            w = math.sqrt(prod) if prod > 0 else 0.0
            zeta = -(s1 + s2) / (2.0 * w) if w > 0 else math.inf
            p = tuple(sorted((complex(s1), complex(s2)), key=lambda z: -z.real))
            modes.append(Mode(w, zeta, p, float(min(sub[a, b], 1.0))))
            left = [k for k in left if k not in (ia, ib)]
    return sorted(modes, key=lambda md: md.w_n)


def sampling_ratio(Lambda: np.ndarray, D: np.ndarray, dt: float) -> float:
    """``rho = dt max eig(Lambda^-1 D)``: the zero-order-hold limit of pure damping is 2."""
    return float(dt * np.max(np.real(np.linalg.eigvals(np.linalg.solve(Lambda, D)))))


# --------------------------------------------------------------------------------------------
# Time responses (exact for the linear system)


def _simulate(A: np.ndarray, Z0: np.ndarray, duration: float, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact free response ``Z(t) = expm(A t) Z0`` on a grid that resolves fast and slow poles.

    The grid is uniform within octaves ``[0, t0]``, ``[t0, 2 t0]``, ..., ``[duration / 2, duration]``
    (``t0 <= 1 ms`` and ``<= 0.05 / max |s|``) with about ``samples / octaves`` points each, so its
    step doubles from one octave to the next: one ``expm(A h)`` per octave, then
    ``z_{k+1} = expm(A h) z_k`` (exact up to rounding). Returns ``t`` and ``Z`` (``len(t), 2m, k``).
    """
    w_max = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 1.0
    t0 = min(duration * 1e-4, 0.05 / max(w_max, 1e-9), 1e-3)
    n_oct = max(1, math.ceil(math.log2(duration / t0)))
    t0 = duration / 2.0**n_oct
    per = max(32, math.ceil(samples / (n_oct + 1)))
    t = [np.zeros(1)]
    Z = [Z0[None]]
    z = Z0
    for j in range(n_oct + 1):
        start = 0.0 if j == 0 else t0 * 2.0 ** (j - 1)
        h = (t0 if j == 0 else start) / per
        Phi = sl.expm(A * h)
        seg = np.empty((per,) + Z0.shape)
        for i in range(per):
            z = Phi @ z
            seg[i] = z
        t.append(start + h * np.arange(1, per + 1))
        Z.append(seg)
    return np.concatenate(t), np.concatenate(Z)


def auto_duration(Lambda, D, K, minimum: float = 10.0, factor: float = 8.0, cap: float = 3600.0) -> float:
    """A horizon long enough to settle: ``factor / (slowest decay rate)``, within ``[minimum, cap]``."""
    sig = [md.decay_rate for md in quadratic_modes(Lambda, D, K) if md.decay_rate > 1e-12]
    if not sig:
        return cap
    return float(np.clip(factor / min(sig), minimum, cap))


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level`` (linear interpolation), NaN if never."""
    k = np.flatnonzero(y >= level)
    if k.size == 0:
        return math.nan
    k = int(k[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (level - y0) / (y1 - y0) * (t[k] - t[k - 1]))


def _settling_time(t: np.ndarray, dev: np.ndarray, band: float) -> float:
    """Time after which ``|dev| <= band`` for good (crossing interpolated linearly); NaN if not
    settled at the end of ``t``."""
    a = np.abs(dev)
    out = np.flatnonzero(a > band)
    if out.size == 0:
        return float(t[0])
    k = int(out[-1])
    if k == len(t) - 1:
        return math.nan
    a0, a1 = a[k], a[k + 1]
    return float(t[k] + (a0 - band) / (a0 - a1) * (t[k + 1] - t[k]))


@dataclass
class StepResponse:
    """Unit step of the reference in each coordinate, from rest: ``e(0) = e_i``, ``e'(0) = 0``.

    ``x[:, j, i]``: coordinate ``j`` of the output for a unit step in coordinate ``i``
    (``x = step - e``: 0 to 1 on the diagonal, the cross-coupling off it); ``error`` is ``e``.
    Per step axis ``i``: ``rise_time`` (10 % to 90 %, s), ``overshoot_pct`` (%),
    ``settling_time`` (2 % band, s; NaN if not settled within ``t``) and ``cross_coupling``
    (largest ``|x_j|``, ``j != i`` of the same unit, per unit step).
    """

    t: np.ndarray
    x: np.ndarray
    rise_time: np.ndarray
    overshoot_pct: np.ndarray
    settling_time: np.ndarray
    cross_coupling: np.ndarray
    units: tuple[str, ...] = ()

    @property
    def error(self) -> np.ndarray:
        return np.eye(self.x.shape[1])[None] - self.x


@dataclass
class ImpulseResponse:
    """Response to a unit initial velocity in each coordinate (an impulse ``Lambda e_i``), at rest
    position: ``x(0) = 0``, ``x'(0) = e_i``: the compliance of the task.

    ``x[:, j, i]``, ``force[:, j, i]``: displacement and restoring force ``F = D x' + K x`` (the
    controller pushes ``-F``) of coordinate ``j``. Per axis ``i`` (own coordinate):
    ``peak_displacement``, ``peak_time``, ``peak_force`` (``max |F_i|``, at ``t = 0`` it is
    ``D_ii``) and ``settling_time`` (``|x_i|`` within 2 % of its peak for good; NaN if not).
    Units per unit initial velocity: displacement m (rad) per m/s (rad/s), force N (Nm) per m/s (rad/s).
    """

    t: np.ndarray
    x: np.ndarray
    force: np.ndarray
    peak_displacement: np.ndarray
    peak_time: np.ndarray
    peak_force: np.ndarray
    settling_time: np.ndarray
    units: tuple[str, ...] = ()


def _same_unit(units, m):
    u = tuple(units) if units else ("",) * m
    return np.array([[u[i] == u[j] and i != j for i in range(m)] for j in range(m)])


def _linear_system(Lambda, D, K, duration):
    """Matrices as 2-D float arrays, their size, the state matrix and the horizon."""
    Lambda, D, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (Lambda, D, K))
    if duration is None:
        duration = auto_duration(Lambda, D, K)
    return Lambda, D, K, Lambda.shape[0], state_matrix(Lambda, D, K), duration


def step_response(Lambda, D, K, duration: float | None = 10.0, samples: int = 2001,
                  units: tuple[str, ...] = ()) -> StepResponse:
    """Exact unit-step responses of ``Lambda e'' + D e' + K e = 0`` (``e = step - x``), every axis.

    ``duration=None`` picks :func:`auto_duration`.
    """
    Lambda, D, K, m, A, duration = _linear_system(Lambda, D, K, duration)
    t, Z = _simulate(A, np.vstack([np.eye(m), np.zeros((m, m))]), duration, samples)
    e = Z[:, :m, :]
    x = np.eye(m)[None] - e
    rise = np.full(m, math.nan)
    over = np.zeros(m)
    settle = np.full(m, math.nan)
    cross = np.zeros(m)
    mask = _same_unit(units, m)
    for i in range(m):
        y = x[:, i, i]
        t10, t90 = _first_crossing(t, y, RISE_LOW), _first_crossing(t, y, RISE_HIGH)
        rise[i] = t90 - t10
        over[i] = max(0.0, float(np.max(y)) - 1.0) * 100.0
        settle[i] = _settling_time(t, y - 1.0, SETTLING_BAND)
        others = mask[:, i]
        cross[i] = float(np.max(np.abs(x[:, others, i]))) if others.any() else 0.0
    return StepResponse(t, x, rise, over, settle, cross, tuple(units))


def impulse_response(Lambda, D, K, duration: float | None = None, samples: int = 2001,
                     units: tuple[str, ...] = ()) -> ImpulseResponse:
    """Exact responses of ``Lambda x'' + D x' + K x = 0`` to ``x(0) = 0``, ``x'(0) = e_i``, every axis.

    ``duration=None`` picks :func:`auto_duration`.
    """
    Lambda, D, K, m, A, duration = _linear_system(Lambda, D, K, duration)
    t, Z = _simulate(A, np.vstack([np.zeros((m, m)), np.eye(m)]), duration, samples)
    x, v = Z[:, :m, :], Z[:, m:, :]
    F = D[None] @ v + K[None] @ x
    peak = np.zeros(m)
    tpk = np.zeros(m)
    fpk = np.zeros(m)
    settle = np.full(m, math.nan)
    for i in range(m):
        xi = np.abs(x[:, i, i])
        k = int(np.argmax(xi))
        peak[i], tpk[i] = xi[k], t[k]
        fpk[i] = float(np.max(np.abs(F[:, i, i])))
        settle[i] = _settling_time(t, x[:, i, i], SETTLING_BAND * peak[i]) if peak[i] > 0 else 0.0
    return ImpulseResponse(t, x, F, peak, tpk, fpk, settle, tuple(units))


# --------------------------------------------------------------------------------------------
# Linearization of the scenario


@dataclass
class TaskAnalysis:
    """The linearized closed loop of one task at one phase and configuration, and its responses.

    ``Lambda, D, K`` in SI units (T1: m, rad, world axes; T2: rad), ``labels``/``units`` per
    coordinate, ``modes`` (:func:`quadratic_modes`), ``rho`` (:func:`sampling_ratio`).
    ``step`` is set for the approach phase (tracking), ``impulse`` for the post-grasp phase
    (compliance). ``damping_law`` says how ``D`` was made (see :func:`damping_law`).
    """

    phase: str
    configuration: str
    task: str
    labels: tuple[str, ...]
    units: tuple[str, ...]
    Lambda: np.ndarray
    D: np.ndarray
    K: np.ndarray
    modes: list[Mode]
    rho: float
    step: StepResponse | None = None
    impulse: ImpulseResponse | None = None
    damping_law: str = ""


@dataclass
class TuneReport:
    """Everything :func:`analyse` found for one scenario.

    ``tasks[(phase, configuration, task)]`` is a :class:`TaskAnalysis`.
    ``load_independence[configuration]``: ``max |Lambda_nn(M_sc) - Lambda_nn(M_s)| / max |Lambda_nn(M_s)|``.
    ``wheel_lock_effect[(phase, configuration)]``: relative change of ``(Lambda_ee, Lambda_nn)``
    between the model with free wheels (the controller's) and the locked one used here.
    """

    scenario: str
    dt: float
    n: int
    r: int
    tasks: dict[tuple[str, str, str], TaskAnalysis]
    load_independence: dict[str, float]
    wheel_lock_effect: dict[tuple[str, str], tuple[float, float]]
    notes: list[str] = field(default_factory=list)

    def get(self, phase: str, configuration: str, task: str) -> TaskAnalysis:
        return self.tasks[(phase, configuration, task)]


def t1_stiffness(K_Pe) -> np.ndarray:
    """``K_e = diag(K_Pe_lin, K_Pe_rot / 2)`` on ``[position; rotation vector]`` (small errors)."""
    k = np.asarray(K_Pe, dtype=float)
    return np.diag(np.concatenate([k[:3], k[3:] / 2.0]))


def t2_damping(gains, Lambda_nn: np.ndarray, P_base: np.ndarray | None = None) -> np.ndarray:
    """``D_n`` of a phase: DD (scaled ``S^1/2 D S^1/2``) or explicit, plus ``P^T B P`` for a base
    damping ``B`` (see the module docstring); as the controller computes it."""
    K_Pn = np.diag(np.asarray(gains.K_Pn, dtype=float))
    if gains.K_Dn is None:
        Dn = double_diagonalization_damping(Lambda_nn, K_Pn, gains.dd_ratio)
        if gains.dd_scale is not None:
            s = np.sqrt(np.asarray(gains.dd_scale, dtype=float))
            Dn = s[:, None] * Dn * s[None, :]
    else:
        Dn = np.diag(np.asarray(gains.K_Dn, dtype=float))
    B = getattr(gains, "base_damping", None)
    if P_base is not None and B is not None and np.any(np.asarray(B) > 0):
        Dn = Dn + P_base.T @ (np.asarray(B, dtype=float)[:, None] * P_base)
    return 0.5 * (Dn + Dn.T)


def damping_law(gains, task: str) -> str:
    """How the task's damping matrix is made, in words (for the report)."""
    if task == "T1":
        return "D = diag(K_De)"
    if gains.K_Dn is None:
        law = f"D = K_Dn = DD(zeta = {gains.dd_ratio:g})"
        if gains.dd_scale is not None and np.any(np.asarray(gains.dd_scale) != 1.0):
            law = f"D = K_Dn = S^1/2 DD(zeta = {gains.dd_ratio:g}) S^1/2, S = diag({', '.join(f'{x:g}' for x in gains.dd_scale)})"
    else:
        law = "D = K_Dn = diag(" + ", ".join(f"{x:g}" for x in gains.K_Dn) + ")"
    B = getattr(gains, "base_damping", None)
    if B is not None and np.any(np.asarray(B) > 0):
        law += " + P^T B P (base damping B in the nullspace of T1)"
    return law


def _models(scenario, lock_wheels: bool) -> tuple[ServicerModel, ServicerModel]:
    desc = scenario.servicer.with_wheels_locked() if lock_wheels else scenario.servicer
    sm = build_servicer_model(desc)
    client_T_grasp = pin.SE3(scenario.client.grasp_rotation, scenario.client.grasp_translation)
    scm = attach_client(sm, scenario.client, client_T_grasp.inverse())
    return sm, scm


def _blocks(model: ServicerModel, q: np.ndarray):
    t = ServicerDynamics(model).evaluate(q, np.zeros(model.nv))
    pc = projected_coordinates(t, model.n, model.r)
    P_base = pc.JN_inv[:6, 6 : 6 + model.n].copy()
    return pc.Lambda_e.copy(), pc.Lambda_n.copy(), P_base


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def analyse(scenario, *, step_duration: float | None = None, impulse_duration: float | None = None,
            samples: int = 2001, lock_wheels: bool = True) -> TuneReport:
    """Linearized closed loops of T1 and T2, both phases, at the initial and final configuration.

    Approach phase: ``M_s`` with the approach gains, plus step responses; post-grasp phase:
    ``M_sc`` with the post-grasp gains, plus impulse responses. Durations ``None`` choose a
    horizon from the slowest pole (:func:`auto_duration`, at least 10 s). ``lock_wheels``
    (footnote 3: T3 eliminated) may be switched off to linearize the model with free wheels.
    """
    n = scenario.servicer.n
    dt = float(scenario.spec.simulation.control_period_s)
    sm, scm = _models(scenario, lock_wheels)
    free = _models(scenario, False) if lock_wheels and scenario.servicer.r > 0 else None
    quat = pin.Quaternion(np.asarray(scenario.base_rotation0, dtype=float)).coeffs()
    configs = {"initial": np.asarray(scenario.q0_arm, float), "final": np.asarray(scenario.q_grasp, float)}
    phase_model = {"approach": (sm, scenario.gains_approach), "post-grasp": (scm, scenario.gains_post)}
    joint_labels = tuple(f"q{i + 1}" for i in range(n))

    tasks: dict[tuple[str, str, str], TaskAnalysis] = {}
    load_ind: dict[str, float] = {}
    lock_eff: dict[tuple[str, str], tuple[float, float]] = {}
    Lnn: dict[tuple[str, str], np.ndarray] = {}
    for cfg, q_arm in configs.items():
        for k, (phase, (model, gains)) in enumerate(phase_model.items()):
            q = model.configuration(scenario.base_position0, quat, q_arm)
            Lee, Ln, P_base = _blocks(model, q)
            Lnn[(phase, cfg)] = Ln
            if free is not None:
                mf = free[k]
                Lee_f, Ln_f, _ = _blocks(mf, mf.configuration(scenario.base_position0, quat, q_arm))
                lock_eff[(phase, cfg)] = (_rel(Lee, Lee_f), _rel(Ln, Ln_f))
            # T1
            K1, D1 = t1_stiffness(gains.K_Pe), np.diag(np.asarray(gains.K_De, float))
            # T2
            K2 = np.diag(np.asarray(gains.K_Pn, float))
            D2 = t2_damping(gains, Ln, P_base)
            for task, L, D, K, labels, units in (
                ("T1", Lee, D1, K1, T1_LABELS, T1_UNITS),
                ("T2", Ln, D2, K2, joint_labels, ("rad",) * n),
            ):
                ta = TaskAnalysis(phase, cfg, task, labels, units, L, D, K, quadratic_modes(L, D, K),
                                  sampling_ratio(L, D, dt), damping_law=damping_law(gains, task))
                if phase == "approach":
                    ta.step = step_response(L, D, K, step_duration, samples, units)
                else:
                    ta.impulse = impulse_response(L, D, K, impulse_duration, samples, units)
                tasks[(phase, cfg, task)] = ta
        load_ind[cfg] = _rel(Lnn[("post-grasp", cfg)], Lnn[("approach", cfg)])

    notes = []
    for key, ta in tasks.items():
        if ta.rho >= 2.0:
            notes.append(f"{key[0]} {key[1]} {key[2]}: rho = {ta.rho:.2f} >= 2: unstable at dt = {dt:g} s")
        elif ta.rho > 1.0:
            notes.append(f"{key[0]} {key[1]} {key[2]}: rho = {ta.rho:.2f} > 1: the sampled loop rings")
    for cfg, d in load_ind.items():
        if d > 1e-8:
            notes.append(f"{cfg}: Lambda_nn differs after the grasp by {d:.2e} (load independence violated)")
    return TuneReport(scenario.name, dt, n, scenario.servicer.r, tasks, load_ind, lock_eff, notes)


# --------------------------------------------------------------------------------------------
# Text


def _f(x: float, width: int = 8, prec: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return f"{'>T':>{width}}"
    if math.isinf(x):
        return f"{'inf':>{width}}"
    ax = abs(x)
    if ax != 0 and (ax >= 10 ** (width - prec - 2) or ax < 10 ** (-prec)):
        return f"{x:>{width}.{max(prec - 1, 1)}e}"
    return f"{x:>{width}.{prec}f}"


def _mode_cells(md: Mode | None) -> str:
    if md is None:
        return " " * 46
    if md.overdamped:
        flag = " ~" if md.shape_match < SHAPE_MATCH_OK else ""
        poles = f"real {md.poles[0].real:.3g}, {md.poles[1].real:.3g}{flag}"
    else:
        p = md.poles[0]
        poles = f"{p.real:.3g} +- {abs(p.imag):.3g}j"
    return f"{_f(md.w_n, 10)} {_f(md.zeta, 8, 3)}  {poles:<25}"


def _task_title(ta: TaskAnalysis) -> str:
    if ta.task == "T1":
        return f"T1 end effector: Lambda_ee (6x6), K = diag(K_Pe_lin, K_Pe_rot/2), {ta.damping_law or 'D = diag(K_De)'}"
    m = len(ta.labels)
    return f"T2 joints: Lambda_nn ({m}x{m}), K = diag(K_Pn), {ta.damping_law or 'D = K_Dn'}"


def _format_task(ta: TaskAnalysis, dt: float) -> list[str]:
    ok = "ok" if ta.rho < 1 else ("RINGS" if ta.rho < 2 else "UNSTABLE")
    out = [f"  {_task_title(ta)}",
           f"    rho = dt * max eig(Lambda^-1 D) = {ta.rho:.3f} at dt = {dt * 1e3:g} ms ({ok}; limit 2)"]
    if ta.task == "T1" and ta.rho > 0:  # rho is linear in D = diag(K_De)
        K_De = np.diag(ta.D)
        out.append(f"    largest K_De at this period: below {largest_damping(K_De, ta.rho)} (rho = 2); "
                   f"{largest_damping(K_De, ta.rho, 1.0)} without ringing (rho = 1)")
    m = len(ta.labels)
    if ta.step is not None:
        s = ta.step
        out.append(f"    {'mode':>4} {'w_n[rad/s]':>10} {'zeta':>8}  {'poles [1/s]':<25}| {'step':<5}"
                   f"{'rise[s]':>8} {'OS[%]':>7} {'set2%[s]':>9} {'cross':>7}")
        for i in range(m):
            md = ta.modes[i] if i < len(ta.modes) else None
            out.append(f"    {i + 1:>4} {_mode_cells(md)}| {ta.labels[i]:<5}{_f(s.rise_time[i])} "
                       f"{_f(s.overshoot_pct[i], 7, 1)} {_f(s.settling_time[i], 9, 2)} {_f(s.cross_coupling[i], 7, 3)}")
        out.append(f"    (unit step of the reference from rest, horizon {s.t[-1]:.0f} s; rise 10-90 %; OS overshoot;"
                   f" '>T' = not reached in the horizon; cross = largest same-unit off-axis response per unit step)")
    if ta.impulse is not None:
        r = ta.impulse
        out.append(f"    {'mode':>4} {'w_n[rad/s]':>10} {'zeta':>8}  {'poles [1/s]':<25}| {'v0':<5}"
                   f"{'x_pk':>8} {'t_pk[s]':>8} {'F_pk':>8} {'set2%[s]':>9}")
        for i in range(m):
            md = ta.modes[i] if i < len(ta.modes) else None
            out.append(f"    {i + 1:>4} {_mode_cells(md)}| {ta.labels[i]:<5}{_f(r.peak_displacement[i])} "
                       f"{_f(r.peak_time[i], 8, 2)} {_f(r.peak_force[i], 8, 1)} {_f(r.settling_time[i], 9, 1)}")
        if ta.task == "T1":
            unit = "x_pk in m (rad) per m/s (rad/s); F_pk = max|D v + K x| in N (Nm) per m/s (rad/s)"
        else:
            unit = "x_pk in rad per rad/s; F_pk = max|D v + K x| in Nm per rad/s"
        out.append(f"    (unit initial velocity from rest, horizon {r.t[-1]:.0f} s; {unit};"
                   f" settling: |x| within 2 % of x_pk; '>T' = not settled in the horizon)")
    return out


def format_report(report: TuneReport) -> str:
    """Plain-text tables per phase, configuration and task: modes, rho, step/impulse summaries."""
    rp = report
    lines = [
        f"Gain tuning analysis: scenario '{rp.scenario}' (n = {rp.n} joints; wheels locked, T3 eliminated;"
        f" linearized at rest, footnote 3)",
        "Modes of (s^2 Lambda + s D + K) x = 0, sorted by w_n; over-damped modes are two real poles,"
        " w_n = sqrt(s1 s2), zeta = -(s1+s2)/(2 w_n).",
        "'~': the two real poles have different mode shapes (non-proportional damping): w_n, zeta of"
        " that pair are indicative only, the poles are exact.",
        "Left of '|': the modes; right of '|': the response to a step (impulse) in each axis; a row's"
        " mode and axis are unrelated.",
    ]
    for phase in PHASES:
        gains_txt = "approach gains, servicer model M_s, step responses" if phase == "approach" else \
            "post-grasp gains, combined model M_sc, impulse responses"
        for cfg in CONFIGURATIONS:
            where = "q0_arm" if cfg == "initial" else "q_grasp"
            lines.append("")
            lines.append(f"== {phase} | {cfg} configuration ({where}, initial base pose) | {gains_txt} ==")
            for task in TASKS:
                key = (phase, cfg, task)
                if key in rp.tasks:
                    lines.extend(_format_task(rp.tasks[key], rp.dt))
    lines.append("")
    lines.append("Checks:")
    for cfg, d in rp.load_independence.items():
        lines.append(f"  load independence, {cfg}: max|Lambda_nn(M_sc) - Lambda_nn(M_s)| / max|Lambda_nn| = {d:.1e}")
    for (phase, cfg), (de, dn) in rp.wheel_lock_effect.items():
        lines.append(f"  wheels locked vs free, {phase} {cfg}: Lambda_ee changes by {de:.1e}, Lambda_nn by {dn:.1e} (relative)")
    slow = min(((ta.modes[0].w_n, k) for k, ta in rp.tasks.items() if ta.modes), default=None)
    if slow is not None:
        (w, (ph, cfg, task)) = slow
        lines.append(f"  slowest mode: w_n = {w:.3g} rad/s (period {2 * math.pi / w:.0f} s), {ph} {cfg} {task}"
                     if w > 0 else f"  rigid mode (w_n = 0) in {ph} {cfg} {task}")
    for phase in PHASES:
        decay = [(md.decay_rate, k) for k, ta in rp.tasks.items() if k[0] == phase for md in ta.modes]
        if decay:
            sig, (ph, cfg, task) = min(decay)
            tau = f"time constant {1 / sig:.0f} s" if sig > 0 else "no decay"
            lines.append(f"  slowest pole, {phase}: -{sig:.3g} 1/s ({tau}), {cfg} {task}")
    for k, ta in rp.tasks.items():
        r = ta.step if ta.step is not None else ta.impulse
        bad = [ta.labels[i] for i in range(len(ta.labels)) if math.isnan(r.settling_time[i])]
        if bad:
            lines.append(f"  not settled to 2 % within {r.t[-1]:.0f} s: {', '.join(bad)} ({k[0]} {k[1]} {k[2]})")
    for note in rp.notes:
        lines.append(f"  NOTE: {note}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Figure


def _styles(k: int):
    """Colour and line style per curve: isotropic axes give identical curves, the styles keep
    them apart."""
    from matplotlib import colormaps

    if k <= 10:
        cmap = colormaps["tab10"]
        cols = [cmap(i) for i in range(k)]
    else:
        cmap = colormaps["viridis"]
        cols = [cmap(i / max(k - 1, 1)) for i in range(k)]
    dashes = ["-", "--", ":", "-."]
    return [(cols[i], dashes[i % len(dashes)]) for i in range(k)]


def fig_tune(report: TuneReport, path: str | Path, t_min: float = 1e-2) -> Path:
    """PNG of the step responses (approach) and impulse responses (post-grasp) of T1 (translation
    and rotation panels) and T2 (one line per joint) at the initial and final configuration.

    Rows: approach initial, approach final, post-grasp initial, post-grasp final; columns: T1
    translation, T1 rotation, T2. Only each axis' own response is drawn (the cross-coupling is in
    the text report). Time axes are logarithmic from ``t_min`` (s) to the horizon, because the
    modes of one task span two to four decades.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rp = report
    rows = [(ph, cfg) for ph in PHASES for cfg in CONFIGURATIONS]
    fig = Figure(figsize=(17, 4.2 * len(rows)), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), 3, squeeze=False)
    fig.suptitle(f"Scenario '{rp.scenario}': linearized closed loop at rest, wheels locked (T3 eliminated), "
                 f"dt = {rp.dt * 1e3:g} ms\n"
                 "rows 1-2: unit step of the reference with the approach gains (tracking); "
                 "rows 3-4: unit initial velocity with the post-grasp gains (compliance)",
                 fontsize=13)
    for r, (phase, cfg) in enumerate(rows):
        t1 = rp.tasks.get((phase, cfg, "T1"))
        t2 = rp.tasks.get((phase, cfg, "T2"))
        panels = []
        if t1 is not None:
            panels.append((t1, range(0, 3), "T1 translation"))
            panels.append((t1, range(3, 6), "T1 rotation"))
        if t2 is not None:
            panels.append((t2, range(len(t2.labels)), "T2 joints"))
        for c, (ta, idx, what) in enumerate(panels):
            ax = axes[r, c]
            idx = list(idx)
            sty = _styles(len(idx))
            unit = ta.units[idx[0]]
            if ta.step is not None:
                resp, t = ta.step.x, ta.step.t
                kind = "step"
                ylabel = {"m": "position [m] for a 1 m step", "rad": "angle [rad] for a 1 rad step"}[unit]
                ax.axhspan(1 - SETTLING_BAND, 1 + SETTLING_BAND, color="0.85", zorder=0)  # 2 % band
                ax.axhline(1.0, color="0.45", lw=0.8, ls="--", zorder=0)
            else:
                resp, t = ta.impulse.x, ta.impulse.t
                kind = "impulse"
                ylabel = {"m": "displacement [m] for 1 m/s", "rad": "angle [rad] for 1 rad/s"}[unit]
                ax.axhline(0.0, color="0.45", lw=0.8, zorder=0)
            keep = t >= t_min
            for k, i in enumerate(idx):
                col, ls = sty[k]
                ax.plot(t[keep], resp[keep, i, i], color=col, ls=ls, lw=1.6, label=ta.labels[i])
            ax.set_xscale("log")
            ax.set_xlim(t_min, t[-1])
            ax.grid(True, which="major", alpha=0.45)
            ax.grid(True, which="minor", alpha=0.12)
            ax.set_xlabel("time [s] (log scale)")
            ax.set_ylabel(ylabel)
            slowest = ta.modes[0].w_n if ta.modes else math.nan
            fastest = ta.modes[-1].w_n if ta.modes else math.nan
            band = " (grey: 2 % band)" if ta.step is not None else ""
            ax.set_title(f"{phase}, {cfg} config.: {what}, {kind}{band}\n"
                         f"modes w_n = {slowest:.3g} to {fastest:.3g} rad/s, "
                         f"dt·max eig(Λ⁻¹D) = {ta.rho:.3f}", fontsize=11)
            legend_rows = math.ceil(len(idx) / 7)
            lo, hi = ax.get_ylim()
            ax.set_ylim(lo, hi + (0.06 + 0.12 * legend_rows) * (hi - lo))  # room for the legend
            ax.legend(fontsize=9, loc="upper left", ncol=math.ceil(len(idx) / legend_rows), framealpha=0.9,
                      handlelength=2.2, columnspacing=1.0, borderaxespad=0.3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


# --------------------------------------------------------------------------------------------
# Proposal


@dataclass
class GainProposal:
    """Gains proposed for one phase, and the linear closed loop they give.

    T1: ``K_De,i = 2 zeta sqrt(Lambda_ii K_ii)`` with ``Lambda_ii`` the largest diagonal entry of
    ``Lambda_ee`` over both configurations and ``K_ii`` from ``K_Pe`` (rotation: ``K_Pe / 2``,
    :func:`t1_stiffness`); with ``bandwidth_hz`` also ``K_Pe`` from ``K_ii = Lambda_ii (2 pi f)^2``.
    ``Lambda_ee`` is not diagonal, so this diagonal damping gives some modes less than ``zeta``:
    it is then raised uniformly until every mode of both configurations has at least ``zeta``,
    and scaled down, if needed, until the sampled loop does not ring (``rho <= 1``,
    :func:`sampling_ratio`; ``limited_by_sampling``). T2: double diagonalization with ratio ``zeta``
    (exact for every mode); with ``bandwidth_hz`` also ``K_Pn,i = [Lambda_nn]_ii (2 pi f)^2``.
    ``min_zeta`` and ``max_rho`` are those of the proposal's modes at both configurations.
    """

    phase: str
    zeta: float
    K_Pe: list[float]
    K_De: list[float]
    K_Pn: list[float]
    dd_ratio: float
    min_zeta_T1: float
    max_rho_T1: float
    min_zeta_T1_now: float
    limited_by_sampling: bool


def propose_gains(report: TuneReport, scenario, zeta: dict[str, float], bandwidth_hz: dict[str, float | None] | None = None
                  ) -> list[GainProposal]:
    """A :class:`GainProposal` per phase (``zeta``/``bandwidth_hz`` keyed by ``"approach"``,
    ``"post-grasp"``) from the linearized loops of :func:`analyse`."""
    bandwidth_hz = bandwidth_hz or {}
    gains_of = {"approach": scenario.gains_approach, "post-grasp": scenario.gains_post}
    out = []
    for phase in PHASES:
        g, z, f = gains_of[phase], float(zeta[phase]), bandwidth_hz.get(phase)
        T1 = [report.get(phase, cfg, "T1") for cfg in CONFIGURATIONS]
        T2 = [report.get(phase, cfg, "T2") for cfg in CONFIGURATIONS]
        lam = np.max([np.diag(ta.Lambda) for ta in T1], axis=0)
        K_Pe = np.asarray(g.K_Pe, float).copy()
        if f:
            k = lam * (2 * math.pi * f) ** 2
            K_Pe = np.concatenate([k[:3], 2 * k[3:]])
        K1 = t1_stiffness(K_Pe)
        D = 2 * z * np.sqrt(lam * np.diag(K1))

        def min_zeta(D):
            return min((md.zeta for ta in T1 for md in quadratic_modes(ta.Lambda, np.diag(D), K1)), default=z)

        for _ in range(30):  # the coupling of Lambda_ee lowers some modes' ratio: raise D uniformly
            zm = min_zeta(D)
            if not math.isfinite(zm) or zm >= z * (1 - 1e-3):
                break
            D = D * min(z / zm, 4.0)
        rho = max(sampling_ratio(ta.Lambda, np.diag(D), report.dt) for ta in T1)
        limited = rho > 1.0
        if limited:
            D = D / rho
        modes = [md for ta in T1 for md in quadratic_modes(ta.Lambda, np.diag(D), K1)]
        now = [md for ta in T1 for md in ta.modes]
        K_Pn = np.asarray(g.K_Pn, float).copy()
        if f:
            K_Pn = np.max([np.diag(ta.Lambda) for ta in T2], axis=0) * (2 * math.pi * f) ** 2
        out.append(GainProposal(
            phase, z, [float(x) for x in K_Pe], [float(x) for x in D], [float(x) for x in K_Pn], z,
            min((md.zeta for md in modes), default=float("nan")),
            max(sampling_ratio(ta.Lambda, np.diag(D), report.dt) for ta in T1),
            min((md.zeta for md in now), default=float("nan")), limited))
    return out


def _toml_list(v) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


def proposal_toml(proposals: list[GainProposal], scenario) -> str:
    """A scenario file that ``extends`` the analysed one with the proposed gains (fly it with
    ``orbitgrasp run FILE``). T2's double-diagonalization scale is reset to 1, so that every T2
    mode has the asked ratio."""
    src = Path(scenario.source).resolve()
    lines = [f"# Gains proposed by 'orbitgrasp tune' for scenario '{scenario.name}' (linearized closed loop;",
             "# see orbitgrasp.studies.tune.GainProposal). Fly them: orbitgrasp run THIS_FILE",
             f'name = "{scenario.name}-tuned"', f'extends = "{src}"', ""]
    for p in proposals:
        key = "approach" if p.phase == "approach" else "post_grasp"
        lines += [f"[gains.{key}]  # zeta = {p.zeta:g}: min T1 damping ratio {p.min_zeta_T1:.3g} "
                  f"(now {p.min_zeta_T1_now:.3g}), rho = {p.max_rho_T1:.3g}"
                  + (" (damping limited by the control period)" if p.limited_by_sampling else ""),
                  f"K_Pe = {_toml_list(p.K_Pe)}", f"K_De = {_toml_list(p.K_De)}", f"K_Pn = {_toml_list(p.K_Pn)}",
                  f"K_Dn = {{ damping_ratio = {p.dd_ratio:g}, scale = {_toml_list([1.0] * len(p.K_Pn))} }}", ""]
    return "\n".join(lines)
