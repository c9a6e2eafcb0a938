"""The attainable wrench set of a thruster layout, and boxes inside it (linear programs).

A layout with wrench map ``B`` (6 x N, :attr:`~orbitgrasp.actuation.thrusters.ThrusterLayout.B`)
and thrust limits ``0 <= u_i <= u_max,i`` (N) produces exactly the base wrenches::

    A = { B u : 0 <= u <= u_max }                       (a zonotope: the image of a box)

``A`` is convex, contains 0 (all thrusters off) and is compact. Three questions are answered here
with LPs (SciPy's HiGHS; this runs once per layout, not in the control loop):

* :func:`max_scale` -- the largest ``s`` with ``s w`` in ``A`` for a given wrench ``w``
  (``s >= 1``: ``w`` is attainable). Because ``A`` is convex and contains 0, ``s w`` is in ``A``
  for every ``s`` in ``[0, s_max]`` and for no larger ``s``.
* :func:`axis_authority` -- ``s_max`` for the 12 signed unit wrenches ``+-e_i``: the largest
  force along (torque about) each signed base axis with the other five components zero, in N and
  N m. The positive span (conic hull) of B's columns is all of R^6 exactly when all 12 are
  positive. If the cone holds every ``+-e_i``, it holds ``x = sum_i |x_i| (sign(x_i) e_i)`` for
  every ``x`` (a convex cone is closed under non-negative sums). Conversely, if the cone is R^6,
  each ``+-e_i = B u`` with some ``u >= 0``, and ``s (+-e_i) = B (s u)`` is in ``A`` for
  ``s = min_j u_max,j / u_j > 0``. So 12 LPs decide the positive-spanning (Gale) condition and
  name the missing direction.
* :func:`attainable_torque_box` -- half-widths ``h`` of an axis-aligned torque box that the
  layout can produce *whatever torque in the box and whatever force in a given force box are
  asked at once*: ``F x T`` inside ``A`` where ``F = [-f_box, f_box]`` and ``T = [-h, h]``.
  A box is the convex hull of its vertices and ``A`` is convex, so ``F x T`` lies in ``A`` iff its
  ``2^3 x 2^3`` vertices do. With ``h = s c`` (``c``: the box's shape, by default each torque
  axis' own authority at zero force) one LP over ``s`` and one thrust vector per vertex::

      max s   s.t.   B u_j = (f_j, s c * t_j),   0 <= u_j <= u_max,   j = 1..64 (8 if f_box = 0)

  gives the largest such box (``f_j``, ``t_j``: the vertex signs). docs/theory.md ("Attainable
  thruster torque") has the derivation and its use as ``tau_b,max`` of eq. (25).

Units: whatever units ``B`` and ``u_max`` carry (N and m in orbitgrasp): wrenches ``[f; tau]`` in
N and N m, base axes, torque about the base frame origin.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linprog

AXIS_NAMES = ("fx", "fy", "fz", "tau_x", "tau_y", "tau_z")


def _linprog(c, A_eq, b_eq, bounds):
    """``min c^T z, A_eq z = b_eq, bounds`` by HiGHS: its default (dual simplex), and if that
    reports numerical trouble (nearly degenerate layouts do), its interior-point and primal-dual
    simplex variants. Returns SciPy's result with status 0 (solved) or 2 (infeasible)."""
    res = None
    for method in ("highs", "highs-ipm", "highs-ds"):
        res = linprog(c, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method=method)
        if res.status in (0, 2):
            return res
    raise RuntimeError(f"attainable-set LP failed: {res.message}")


def signed_axes() -> list[tuple[str, np.ndarray]]:
    """The 12 signed unit wrenches ``(name, e)`` in the order ``+fx, -fx, +fy, ..., -tau_z``."""
    out = []
    for i, name in enumerate(AXIS_NAMES):
        for sign in (1.0, -1.0):
            e = np.zeros(6)
            e[i] = sign
            out.append(((("+" if sign > 0 else "-") + name), e))
    return out


def max_scale(B: np.ndarray, u_max: np.ndarray, w: np.ndarray, s_cap: float | None = None) -> float:
    """Largest ``s >= 0`` (at most ``s_cap`` if given) with ``s w = B u`` for some
    ``0 <= u <= u_max``. ``w = 0`` gives ``inf`` (or ``s_cap``)."""
    B = np.asarray(B, float)
    u_max = np.asarray(u_max, float)
    w = np.asarray(w, float)
    m, n = B.shape
    if not np.any(w):
        return float("inf") if s_cap is None else float(s_cap)
    # variables (u, s') with w = |w|_inf w_hat: maximize s' subject to B u - s' w_hat = 0
    # (the unit direction keeps the LP conditioned for any magnitude of w); s = s' / |w|_inf
    norm = float(np.abs(w).max())
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_eq = np.hstack([B, -(w / norm)[:, None]])
    bounds = [(0.0, float(b)) for b in u_max] + [(0.0, None if s_cap is None else s_cap * norm)]
    res = _linprog(c, A_eq, np.zeros(m), bounds)
    if res.status != 0:  # pragma: no cover - the problem is always feasible (u = 0, s = 0)
        raise RuntimeError(f"attainable-set LP failed: {res.message}")
    return max(0.0, float(res.x[-1])) / norm


def axis_authority(B: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """The largest force (N) along / torque (N m) about each signed base axis with the other five
    wrench components zero: 12 values in the order of :func:`signed_axes`."""
    return np.array([max_scale(B, u_max, e) for _, e in signed_axes()])


def attainable_torque_box(
    B: np.ndarray, u_max: np.ndarray, force_box: np.ndarray | None = None, shape: np.ndarray | None = None
) -> np.ndarray:
    """Half-widths ``h`` (N m, 3) of the largest torque box ``|tau_i| <= h_i`` of shape ``shape``
    such that every torque in it can be produced together with every force ``|f_i| <=
    force_box_i`` (N; default 0: pure torques). Returns zeros if the force box alone is not
    attainable.

    ``shape`` (3, positive) fixes the box's proportions; by default each torque axis' authority at
    zero force, the smaller of its two signs (:func:`axis_authority`), so ``h = s * shape`` with
    ``s <= 1`` and ``s = 1`` when those per-axis maxima are attainable all at once.
    """
    B = np.asarray(B, float)
    u_max = np.asarray(u_max, float)
    m, n = B.shape
    fb = np.zeros(3) if force_box is None else np.asarray(force_box, float)
    if fb.shape != (3,) or np.any(fb < 0) or not np.all(np.isfinite(fb)):
        raise ValueError("force_box must be 3 non-negative finite numbers (N)")
    if shape is None:
        auth = axis_authority(B, u_max)[6:].reshape(3, 2)
        shape = auth.min(axis=1)
    shape = np.asarray(shape, float)
    if shape.shape != (3,) or np.any(shape <= 0) or not np.all(np.isfinite(shape)):
        raise ValueError("the box shape must be 3 positive finite numbers")
    f_vertices = [np.array(v) * fb for v in itertools.product((1.0, -1.0), repeat=3)] if np.any(fb) else [np.zeros(3)]
    t_signs = [np.array(v) for v in itertools.product((1.0, -1.0), repeat=3)]
    vertices = [(f, t) for f in f_vertices for t in t_signs]
    k = len(vertices)
    # variables: u_1 .. u_k (n each), then s
    nv = k * n + 1
    c = np.zeros(nv)
    c[-1] = -1.0
    A_eq = np.zeros((6 * k, nv))
    b_eq = np.zeros(6 * k)
    for j, (f, t) in enumerate(vertices):
        rows = slice(6 * j, 6 * j + 6)
        A_eq[rows, j * n : (j + 1) * n] = B
        A_eq[6 * j + 3 : 6 * j + 6, -1] = -shape * t
        b_eq[6 * j : 6 * j + 3] = f
    bounds = [(0.0, float(b)) for b in u_max] * k + [(0.0, None)]
    res = _linprog(c, A_eq, b_eq, bounds)
    if res.status == 2:  # infeasible: the force box itself is outside A
        return np.zeros(3)
    return max(0.0, float(res.x[-1])) * shape
