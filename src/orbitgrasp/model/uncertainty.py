"""The client's uncertainty set: every client the scenario declares possible (``[client.uncertainty]``).

A :class:`ClientUncertainty` is a box of symmetric bounds around the nominal client (SI units):

* ``mass``: ``m = m_0 + d_m``, ``|d_m| <= mass`` (kg);
* ``principal_moi``: ``I_i = I_0,i + d_i``, ``|d_i| <= principal_moi[i]`` (kg m^2), the moments
  about the nominal principal axes (the body axes when the nominal inertia is diagonal, as a
  scenario's ``principal_moi_kg_m2`` is; else the eigenvectors in ascending order);
* ``com``: ``c = c_0 + d_c``, ``|d_c,j| <= com[j]`` (m, client body axes);
* ``axes``: the principal axes turned by ``R = exp([phi]x)``, ``|phi_j| <= axes[j]`` (rad).

The robust force QP (:class:`orbitgrasp.control.qp.ForceLimitQP`, ``force_model =
"robust-set"``) enforces eq. (21) on the set's *cover* (:meth:`ClientUncertainty.cover`): the
box's vertices in mass, moments and axes, times a 3-point grid on each CoM axis; a bound of zero
adds no points, so a zero-width set has one point, the nominal client.
:meth:`ClientUncertainty.sample` draws interior clients (for the sufficiency check in
``tests/test_qp.py`` and docs/theory.md).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import DescriptionError
from ..spatial import exp_so3
from .description import MIN_BODY_VALUE, RigidBody, check_inertia

#: CoM grid points per axis of the robust force QP's cover (:meth:`ClientUncertainty.cover`)
COVER_COM_LEVELS = 3


@dataclass(frozen=True)
class ClientUncertainty:
    """Symmetric bounds around the nominal client (see the module docstring); SI units."""

    mass: float = 0.0
    principal_moi: np.ndarray = field(default_factory=lambda: np.zeros(3))
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axes: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        for name in ("principal_moi", "com", "axes"):
            x = np.asarray(getattr(self, name), dtype=float).reshape(3)
            if np.any(x < 0) or not np.all(np.isfinite(x)):
                raise DescriptionError(f"client uncertainty: {name} bounds must be finite and >= 0")
            object.__setattr__(self, name, x)
        if not np.isfinite(self.mass) or self.mass < 0:
            raise DescriptionError("client uncertainty: the mass bound must be finite and >= 0")

    @property
    def width(self) -> np.ndarray:
        """The 10 half-widths ``(mass, 3 moments, 3 CoM, 3 axes)``."""
        return np.concatenate([[self.mass], self.principal_moi, self.com, self.axes])

    def body(self, nominal: RigidBody, d: np.ndarray) -> RigidBody:
        """The client at the offsets ``d`` (10, see :attr:`width`) from ``nominal``."""
        ev, U = principal_axes(nominal.inertia)
        R = U @ exp_so3(d[7:10]) if np.any(d[7:10]) else U
        return RigidBody(nominal.mass + d[0], nominal.com + d[4:7], R @ np.diag(ev + d[1:4]) @ R.T)

    def offsets(self, com_levels: int = 2, moments: np.ndarray | None = None) -> np.ndarray:
        """The distinct cover offsets (K x 10): every sign combination of the nonzero bounds of
        mass and axes, the vertices of the moments' set, times a grid of ``com_levels`` values
        from ``-com`` to ``+com`` on each CoM axis of nonzero width (2: the box's vertices).

        ``moments``: the nominal principal moments. Given, the moments' set is the box cut by the
        triangle inequality (only clients that exist: :func:`moment_vertices`); else the box."""
        w = self.width
        axes_values = []
        for j in range(10):
            if j in (1, 2, 3):
                continue
            if w[j] == 0:
                axes_values.append([0.0])
            elif 4 <= j < 7:
                axes_values.append(list(np.linspace(-w[j], w[j], max(2, int(com_levels)))))
            else:
                axes_values.append([-w[j], w[j]])
        dm = (moment_vertices(np.asarray(moments, float), w[1:4]) if moments is not None
              else np.array(list(itertools.product(*[[-x, x] if x > 0 else [0.0] for x in w[1:4]]))))
        combos = np.array(list(itertools.product(*axes_values)), dtype=float)  # (mass, CoM, axes)
        n = len(dm)
        out = np.empty((len(combos) * n, 10))  # for each combination, every moment vertex
        out[:, 0] = np.repeat(combos[:, 0], n)
        out[:, 1:4] = np.tile(np.asarray(dm, dtype=float).reshape(n, 3), (len(combos), 1))
        out[:, 4:] = np.repeat(combos[:, 1:], n, axis=0)
        return out

    def vertices(self, nominal: RigidBody, com_levels: int = 2) -> "ClientSet":
        """The bodies at the cover's points (:meth:`offsets`; with ``com_levels = 2`` the box's
        vertices); raises :class:`DescriptionError` if one of them is not a rigid body (mass <= 0,
        a moment <= 0 or the triangle inequality broken): the set then claims clients that
        cannot exist.

        The same bodies as :meth:`body` at each offset, built for all offsets at once (one
        eigen-decomposition of the nominal inertia, batched products and checks): the controller
        rebuilds the cover at each identification update (432 clients in ~1 ms instead of ~30),
        and keeps them as arrays (:class:`ClientSet`)."""
        I0 = nominal.inertia
        ev, U = principal_axes(I0)
        try:
            offsets = self.offsets(com_levels, ev)
        except DescriptionError as exc:
            raise DescriptionError(f"{exc} (the [client.uncertainty] bounds are too wide)") from None
        K = len(offsets)
        R = np.broadcast_to(U, (K, 3, 3))
        turned = np.any(offsets[:, 7:10] != 0.0, axis=1)
        if np.any(turned):
            R = R.copy()
            R[turned] = U @ _exp_so3_many(offsets[turned, 7:10])
        D = ev + offsets[:, 1:4]
        inertias = np.einsum("kij,kj,klj->kil", R, D, R)
        masses = nominal.mass + offsets[:, 0]
        coms = nominal.com + offsets[:, 4:7]
        # check_inertia for all at once; the first body it would refuse gets its own message
        eig = np.linalg.eigvalsh(inertias)
        bad = ~(np.isfinite(masses) & (masses >= MIN_BODY_VALUE) & np.all(np.isfinite(inertias), axis=(1, 2))
                & (eig[:, 0] >= MIN_BODY_VALUE) & (eig[:, 0] + eig[:, 1] >= eig[:, 2] - 1e-9 * eig.sum(axis=1)))
        for k in np.flatnonzero(bad):
            try:
                check_inertia("client uncertainty vertex", masses[k], inertias[k])
            except DescriptionError as exc:
                raise DescriptionError(f"{exc} (the [client.uncertainty] bounds are too wide)") from None
        return ClientSet(masses, coms, inertias)

    def cover(self, nominal: RigidBody) -> "ClientSet":
        """The clients the robust force QP enforces eq. (21) on: the vertices in mass, moments
        and axes times a ``COVER_COM_LEVELS``-point grid per CoM axis (docs/theory.md, "Robust
        force limit", has why the CoM needs more than its two extremes)."""
        return self.vertices(nominal, COVER_COM_LEVELS)

    def sample(self, nominal: RigidBody, rng: np.random.Generator, n: int) -> list[RigidBody]:
        """``n`` clients drawn uniformly from the box."""
        return [self.body(nominal, rng.uniform(-1.0, 1.0, 10) * self.width) for _ in range(n)]


class ClientSet(Sequence):
    """Clients as arrays (``K`` of them, client body frame, SI units): ``masses`` (K), ``coms``
    (K x 3) and ``inertias`` about the CoM (K x 3 x 3); a sequence of :class:`RigidBody` (built
    on access). What the controller hands the robust force QP (:meth:`ClientUncertainty.cover`):
    arrays, so that the identification's blend moves the set without building a body per client
    (:meth:`blend`)."""

    __slots__ = ("masses", "coms", "inertias")

    def __init__(self, masses, coms, inertias):
        self.masses = np.asarray(masses, dtype=float).reshape(-1)
        K = len(self.masses)
        self.coms = np.asarray(coms, dtype=float).reshape(K, 3)
        self.inertias = np.asarray(inertias, dtype=float).reshape(K, 3, 3)

    @classmethod
    def of(cls, bodies) -> "ClientSet":
        """``bodies`` (a ClientSet, returned as it is, or :class:`RigidBody` objects) as arrays."""
        if isinstance(bodies, ClientSet):
            return bodies
        bodies = list(bodies)
        return cls(np.array([b.mass for b in bodies], float), np.array([b.com for b in bodies], float).reshape(-1, 3),
                   np.array([b.inertia for b in bodies], float).reshape(-1, 3, 3))

    def __len__(self) -> int:
        return len(self.masses)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return ClientSet(self.masses[k], self.coms[k], self.inertias[k])
        return RigidBody(float(self.masses[k]), self.coms[k].copy(), self.inertias[k].copy())

    def blend(self, other: "ClientSet", s: float) -> "ClientSet":
        """Client by client ``(1 - s) self + s other`` in mass, CoM and inertia about the CoM (a
        convex combination of rigid bodies is one: the pseudo-inertia is linear in them)."""
        if len(other) != len(self):
            raise ValueError(f"client sets of {len(self)} and {len(other)} clients do not correspond")
        return ClientSet((1 - s) * self.masses + s * other.masses, (1 - s) * self.coms + s * other.coms,
                         (1 - s) * self.inertias + s * other.inertias)


def principal_axes(I: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The principal moments and axes ``(ev, U)``, ``I = U diag(ev) U^T``, that the bounds on the
    moments refer to: the diagonal and the body axes when ``I`` is diagonal (to 1e-12 of its
    largest entry; a scenario's ``principal_moi_kg_m2``), else
    :func:`principal_axes_near_body_axes`."""
    I = np.asarray(I, dtype=float)
    if np.allclose(I, np.diag(np.diag(I)), atol=1e-12 * np.abs(I).max()):
        return np.diag(I).copy(), np.eye(3)
    return principal_axes_near_body_axes(I)


def principal_axes_near_body_axes(I: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition ``I = U diag(ev) U^T`` with column ``j`` of ``U`` the principal axis
    nearest to body axis ``j`` (and ``U_jj > 0``), so that the bounds on the moments keep their
    meaning (moment about x, y, z) for an inertia that is almost diagonal, e.g. an identified
    client expressed in the nominal client's axes; ascending order when no such assignment
    exists (an axis equally near two)."""
    ev, U = np.linalg.eigh(I)
    order = np.argmax(np.abs(U), axis=1)  # for body axis j, the eigenvector with the largest j-component
    if len(set(order.tolist())) == 3:
        ev, U = ev[order], U[:, order]
        U = U * np.sign(np.diag(U))
    return ev, U


def _exp_so3_many(phi: np.ndarray) -> np.ndarray:
    """``exp([phi_k]x)`` for each row of ``phi`` (K x 3): Rodrigues' formula, the series near 0
    (:func:`orbitgrasp.spatial.exp_so3` one at a time)."""
    th = np.linalg.norm(phi, axis=1)
    small = th < 1e-6
    ts = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    S = np.zeros((len(phi), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    return np.eye(3) + a[:, None, None] * S + b[:, None, None] * (S @ S)


#: the triangle inequality is imposed with this margin (relative to the sum of the moments)
TRIANGLE_MARGIN = 1e-6


def moment_vertices(moments: np.ndarray, width: np.ndarray) -> np.ndarray:
    """The vertices of the moment offsets ``d`` that a rigid body can have: the box
    ``|d_i| <= width_i`` cut by the triangle inequalities ``I_a + I_b >= I_c`` of
    ``I = moments + d`` (linear in ``d``, so the set is a convex polytope and its vertices span
    it). The box's own corners when they all pass; else every feasible intersection of three of
    its planes. Raises :class:`DescriptionError` if no offset gives a rigid body."""
    I0, w = np.asarray(moments, float), np.asarray(width, float)
    corners = np.array(list(itertools.product(*[[-x, x] if x > 0 else [0.0] for x in w])))
    eps = TRIANGLE_MARGIN * float(I0.sum())
    # rows A d <= b: the box, then I_c - I_a - I_b <= -eps for each c
    A, b = [], []
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        A += [e, -e]
        b += [w[j], w[j]]
    for c in range(3):
        a1, a2 = [k for k in range(3) if k != c]
        row = np.zeros(3)
        row[c], row[a1], row[a2] = 1.0, -1.0, -1.0
        A.append(row)
        b.append(-eps - (I0[c] - I0[a1] - I0[a2]))
    A, b = np.array(A), np.array(b)
    tol = 1e-9 * max(1.0, float(I0.sum()))
    if np.all(corners @ A.T <= b + tol):
        return corners
    pts = []
    for rows in itertools.combinations(range(len(A)), 3):
        M = A[list(rows)]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        d = np.linalg.solve(M, b[list(rows)])
        if np.all(A @ d <= b + tol) and not any(np.allclose(d, p, atol=tol) for p in pts):
            pts.append(d)
    if not pts:
        raise DescriptionError("client uncertainty: no principal moments in the bounds satisfy the triangle inequality")
    return np.array(pts)
