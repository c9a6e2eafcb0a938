"""The client's uncertainty set (model/uncertainty.py) pinned by hand: its validation, the body at
given offsets (mass, principal moments, CoM, principal axes), the cover's points and the samples
(issue 20: mutation testing of the robust set)."""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp.errors import DescriptionError
from orbitgrasp.model.description import RigidBody
from orbitgrasp.model.uncertainty import COVER_COM_LEVELS, ClientUncertainty
from orbitgrasp.spatial import exp_so3

NOMINAL = RigidBody(350.0, np.array([0.01, -0.02, 0.03]), np.diag([50.0, 60.0, 70.0]))


@pytest.mark.parametrize("name", ["principal_moi", "com", "axes"])
@pytest.mark.parametrize("bad", [[-0.1, 0.0, 0.0], [0.0, float("nan"), 0.0], [0.0, 0.0, float("inf")]])
def test_vector_bounds_must_be_finite_and_non_negative(name, bad):
    with pytest.raises(DescriptionError, match=f"^client uncertainty: {name} bounds must be finite and >= 0$"):
        ClientUncertainty(**{name: bad})


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_the_mass_bound_must_be_finite_and_non_negative(bad):
    with pytest.raises(DescriptionError, match="^client uncertainty: the mass bound must be finite and >= 0$"):
        ClientUncertainty(mass=bad)


def test_bounds_are_float_vectors_of_three_and_a_scalar_broadcasts_nowhere():
    u = ClientUncertainty(mass=2.0, principal_moi=[1, 2, 3], com=(0, 0, 1), axes=np.zeros((3, 1)))
    for x in (u.principal_moi, u.com, u.axes):
        assert x.shape == (3,) and x.dtype == np.float64
    np.testing.assert_array_equal(u.width, [2.0, 1.0, 2.0, 3.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        ClientUncertainty(com=[0.1, 0.2])


def test_the_body_at_given_offsets_is_the_hand_computed_one():
    u = ClientUncertainty()
    d = np.array([5.0, 1.0, -2.0, 3.0, 0.1, 0.2, -0.3, 0.0, 0.0, 0.0])
    b = u.body(NOMINAL, d)
    assert b.mass == 355.0
    np.testing.assert_allclose(b.com, [0.11, 0.18, -0.27], atol=1e-15)
    np.testing.assert_allclose(b.inertia, np.diag([51.0, 58.0, 73.0]), atol=1e-12)
    # the principal axes turned by phi: R diag(I0 + d) R^T with R = exp([phi]x)
    phi = np.array([0.05, -0.1, 0.2])
    d[7:10] = phi
    R = exp_so3(phi)
    np.testing.assert_allclose(u.body(NOMINAL, d).inertia, R @ np.diag([51.0, 58.0, 73.0]) @ R.T, atol=1e-12)
    # each axis alone (a slice that drops or adds a component is wrong here)
    for j in range(3):
        e = np.zeros(10)
        e[7 + j] = 0.3
        Rj = exp_so3(e[7:10])
        np.testing.assert_allclose(u.body(NOMINAL, e).inertia, Rj @ NOMINAL.inertia @ Rj.T, atol=1e-12)


def test_the_body_of_a_non_diagonal_nominal_uses_its_principal_axes():
    """A nominal inertia that is not diagonal: the moments are offset about its eigenvectors."""
    Q = exp_so3(np.array([0.3, -0.2, 0.5]))
    I0 = Q @ np.diag([50.0, 60.0, 70.0]) @ Q.T
    nom = RigidBody(100.0, np.zeros(3), I0)
    d = np.zeros(10)
    d[1:4] = [1.0, 2.0, 3.0]
    b = ClientUncertainty().body(nom, d)
    np.testing.assert_allclose(b.inertia, Q @ np.diag([51.0, 62.0, 73.0]) @ Q.T, atol=1e-9)
    # a nearly diagonal one (off-diagonal 1e-9 of 70): still its own eigenvectors, not the body axes
    I1 = np.diag([50.0, 60.0, 70.0])
    I1[0, 1] = I1[1, 0] = 7e-8
    b1 = ClientUncertainty().body(RigidBody(100.0, np.zeros(3), I1), d)
    ev, U = np.linalg.eigh(I1)
    np.testing.assert_allclose(b1.inertia, U @ np.diag(ev + [1.0, 2.0, 3.0]) @ U.T, atol=1e-12)
    assert b1.inertia[0, 1] > 7e-8  # (the offsets turn with the eigenvectors: not the body axes, where it would be 7e-8)


def test_offsets_vertices_and_cover():
    u = ClientUncertainty(mass=10.0, com=[0.1, 0.0, 0.0])
    off = u.offsets()
    np.testing.assert_array_equal(off[:, 0], [-10.0, -10.0, 10.0, 10.0])
    np.testing.assert_array_equal(off[:, 4], [-0.1, 0.1, -0.1, 0.1])
    assert not np.any(off[:, [1, 2, 3, 5, 6, 7, 8, 9]])
    cov = u.cover(NOMINAL)
    assert COVER_COM_LEVELS == 3 and len(cov) == 2 * 3
    np.testing.assert_allclose(sorted({round(b.com[0] - NOMINAL.com[0], 12) for b in cov}), [-0.1, 0.0, 0.1])
    assert sorted({b.mass for b in cov}) == [340.0, 360.0]
    assert len(ClientUncertainty().cover(NOMINAL)) == 1
    # the axes bounds are vertices (two values each), not a CoM grid, in the cover too
    ax = ClientUncertainty(axes=[0.1, 0.0, 0.0])
    assert len(ax.cover(NOMINAL)) == 2 and len(ax.offsets(5)) == 2
    with pytest.raises(DescriptionError, match=r"^client uncertainty vertex: mass must be a finite number > 0 kg, got -50.0 .*too wide\)$"):
        ClientUncertainty(mass=400.0).vertices(NOMINAL)


def test_samples_are_interior_and_reach_the_bounds():
    u = ClientUncertainty(mass=10.0, principal_moi=[1.0, 2.0, 3.0], com=[0.1, 0.2, 0.3])
    bs = u.sample(NOMINAL, np.random.default_rng(0), 300)
    dm = np.array([b.mass - NOMINAL.mass for b in bs])
    dc = np.array([b.com - NOMINAL.com for b in bs])
    dI = np.array([np.diag(b.inertia) - np.diag(NOMINAL.inertia) for b in bs])
    assert np.all(np.abs(dm) <= 10.0) and dm.max() > 9.0 and dm.min() < -9.0
    # the components are drawn independently (not one factor times the widths)
    assert np.abs(dm / 10.0 - dc[:, 0] / 0.1).max() > 0.5
    assert np.all(np.abs(dc) <= [0.1, 0.2, 0.3]) and np.all(np.abs(dc).max(axis=0) > 0.9 * np.array([0.1, 0.2, 0.3]))
    assert np.all(np.abs(dI) <= [1.0, 2.0, 3.0]) and np.all(np.abs(dI).max(axis=0) > 0.9 * np.array([1.0, 2.0, 3.0]))


def test_a_nearly_diagonal_nominal_inertia_is_diagonal_within_1e_12_relative():
    """Off-diagonal entries up to 1e-12 x the largest entry count as a diagonal inertia (the
    moments about the body axes: the result is diagonal); larger ones do not."""
    d = np.zeros(10)
    d[1:4] = [1.0, 2.0, 3.0]
    I0 = np.diag([50.0, 60.0, 70.0])
    I0[0, 1] = I0[1, 0] = 1e-13  # < 7e-11
    b = ClientUncertainty().body(RigidBody(100.0, np.zeros(3), I0), d)
    assert b.inertia[0, 1] == 0.0 and np.array_equal(np.diag(b.inertia), [51.0, 62.0, 73.0])
    I0[0, 1] = I0[1, 0] = 5e-9  # > 7e-11 (but inside numpy's default atol 1e-8)
    b = ClientUncertainty().body(RigidBody(100.0, np.zeros(3), I0), d)
    assert b.inertia[0, 1] > 4e-9


def _polytope_vertices(I0, w, eps):
    """The vertices of {|d_i| <= w_i, I_c - I_a - I_b <= -eps} by scipy's half-space intersection
    (an implementation independent of moment_vertices)."""
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection

    A, b = [], []
    for j in range(3):
        e = np.eye(3)[j]
        A += [e, -e]
        b += [w[j], w[j]]
    for c in range(3):
        a1, a2 = [k for k in range(3) if k != c]
        row = np.zeros(3)
        row[c], row[a1], row[a2] = 1.0, -1.0, -1.0
        A.append(row)
        b.append(-eps - (I0[c] - I0[a1] - I0[a2]))
    A, b = np.array(A), np.array(b)
    # an interior point: the Chebyshev centre
    norms = np.linalg.norm(A, axis=1)
    res = linprog([0, 0, 0, -1], A_ub=np.c_[A, norms], b_ub=b, bounds=[(None, None)] * 3 + [(0, None)])
    hs = HalfspaceIntersection(np.c_[A, -b], res.x[:3])
    return np.unique(np.round(hs.intersections, 9), axis=0)


def test_moment_vertices_are_the_box_corners_when_every_corner_is_a_rigid_body():
    from orbitgrasp.model.uncertainty import moment_vertices

    v = moment_vertices(np.array([50.0, 60.0, 70.0]), np.array([1.0, 2.0, 0.0]))
    np.testing.assert_array_equal(v, [[-1.0, -2.0, 0.0], [-1.0, 2.0, 0.0], [1.0, -2.0, 0.0], [1.0, 2.0, 0.0]])


@pytest.mark.parametrize("I0,w", [((1.0, 1.0, 1.0), (0.6, 0.6, 0.6)), ((1.0, 1.2, 2.0), (0.3, 0.2, 0.5)),
                                  ((3.0, 3.0, 5.0), (0.5, 0.5, 1.5))])
def test_moment_vertices_of_a_cut_box_equal_an_independent_half_space_intersection(I0, w):
    """A box the triangle inequality cuts: the vertices are those of the polytope (box and the
    three inequalities with their 1e-6 relative margin), as scipy finds them."""
    from orbitgrasp.model.uncertainty import TRIANGLE_MARGIN, moment_vertices

    I0, w = np.array(I0), np.array(w)
    assert TRIANGLE_MARGIN == 1e-6
    v = moment_vertices(I0, w)
    ref = _polytope_vertices(I0, w, 1e-6 * I0.sum())
    got = np.unique(np.round(v, 9), axis=0)
    assert len(v) == len(got)  # no vertex twice
    np.testing.assert_allclose(got, ref, atol=1e-8)
    for d in v:  # every vertex a rigid body
        I = I0 + d
        assert np.all(np.abs(d) <= w + 1e-12) and I.sum() - 2 * I.max() >= 1e-6 * I0.sum() - 1e-9


def test_moment_vertices_without_a_rigid_body_in_the_box_is_an_error():
    from orbitgrasp.model.uncertainty import moment_vertices

    with pytest.raises(DescriptionError, match="^client uncertainty: no principal moments in the bounds satisfy the triangle inequality$"):
        moment_vertices(np.array([1.0, 1.0, 5.0]), np.array([0.1, 0.1, 0.1]))


def test_offsets_moments_box_or_cut_box():
    """Without the nominal moments the moments' offsets are the box's corners (a bound of 1 kg m^2
    is a bound like any other); with them, the cut box's vertices (moment_vertices)."""
    from orbitgrasp.model.uncertainty import moment_vertices

    u = ClientUncertainty(principal_moi=[1.0, 2.0, 0.0])
    got = {tuple(r) for r in u.offsets()[:, 1:4]}
    assert got == {(-1.0, -2.0, 0.0), (-1.0, 2.0, 0.0), (1.0, -2.0, 0.0), (1.0, 2.0, 0.0)}
    c = ClientUncertainty(principal_moi=[0.3, 0.2, 0.5])
    off = c.offsets(2, np.array([1.0, 1.2, 2.0]))
    np.testing.assert_allclose(off[:, 1:4], moment_vertices(np.array([1.0, 1.2, 2.0]), np.array([0.3, 0.2, 0.5])))
    assert off.dtype == np.float64


def test_vertices_of_a_non_diagonal_nominal_cut_its_principal_moments():
    """A nominal inertia Q diag(1, 1.2, 2) Q^T (turned by 0.1 rad): the vertices' principal
    moments are (1, 1.2, 2) + the cut box's vertices, not diag(I0) + anything."""
    from orbitgrasp.model.uncertainty import moment_vertices

    Q = exp_so3(np.array([0.1, 0.0, 0.0]))
    nom = RigidBody(10.0, np.zeros(3), Q @ np.diag([1.0, 1.2, 2.0]) @ Q.T)
    u = ClientUncertainty(principal_moi=[0.3, 0.2, 0.5])
    bodies = u.vertices(nom)
    dm = moment_vertices(np.array([1.0, 1.2, 2.0]), np.array([0.3, 0.2, 0.5]))
    assert len(bodies) == len(dm)
    for b, d in zip(bodies, dm):
        np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(b.inertia)), np.sort([1.0, 1.2, 2.0] + d), atol=1e-9)


def test_principal_axes_follow_the_body_axes_not_the_ascending_order():
    """Moments (70, 50, 60) about x, y, z with a small product of inertia: column j of U is the
    principal axis nearest body axis j (U_jj > 0) and ev[j] the moment about it, not eigh's
    ascending order."""
    from orbitgrasp.model.uncertainty import principal_axes_near_body_axes

    I = np.diag([70.0, 50.0, 60.0])
    I[0, 1] = I[1, 0] = 0.1
    ev, U = principal_axes_near_body_axes(I)
    assert ev[0] > 70.0 and ev[1] < 50.0 and abs(ev[2] - 60.0) < 1e-12
    assert np.all(np.diag(U) > 0.99)
    np.testing.assert_allclose(U @ np.diag(ev) @ U.T, I, atol=1e-12)
    # a negative product of inertia: the axes turn the other way (U_01 > 0), the diagonal stays positive
    ev, U = principal_axes_near_body_axes(np.diag([70.0, 50.0, 60.0]) - np.array([[0, 0.1, 0], [0.1, 0, 0], [0, 0, 0]]))
    assert np.all(np.diag(U) > 0.99) and U[0, 1] > 0


def _tri_b(I0, c):
    """The right-hand side of the triangle row for moment c, as moment_vertices builds it."""
    a1, a2 = [k for k in range(3) if k != c]
    return -1e-6 * float(I0.sum()) - (I0[c] - I0[a1] - I0[a2])


def test_moment_vertices_keep_a_corner_within_the_tolerance_of_the_triangle_plane():
    """The corners pass with a tolerance of 1e-9 x max(1, sum of the moments): a corner 0.5 tol
    beyond the plane I_z <= I_x + I_y - eps (sum 900: tol 9e-7) and one exactly at tol are
    kept, the box is returned in its own order."""
    from orbitgrasp.model.uncertainty import moment_vertices

    I0 = np.array([300.0, 300.0, 300.0])
    tol = 1e-9 * 900.0
    wz = _tri_b(I0, 2) + 0.5 * tol
    np.testing.assert_array_equal(moment_vertices(I0, np.array([0.0, 0.0, wz])), [[0.0, 0.0, -wz], [0.0, 0.0, wz]])
    I0 = np.array([0.3, 0.3, 0.3])  # sum < 1: tol 1e-9
    wz = _tri_b(I0, 2) + 1e-9
    np.testing.assert_array_equal(moment_vertices(I0, np.array([0.0, 0.0, wz])), [[0.0, 0.0, -wz], [0.0, 0.0, wz]])


def test_moment_vertices_cut_a_corner_beyond_the_tolerance():
    """Sum of the moments 0.9 (< 1): tol 1e-9; a corner 1.5e-9 beyond the plane is cut to it."""
    from orbitgrasp.model.uncertainty import moment_vertices

    I0 = np.array([0.3, 0.3, 0.3])
    bz = _tri_b(I0, 2)
    v = moment_vertices(I0, np.array([0.0, 0.0, bz + 1.5e-9]))
    assert v[:, 2].max() <= bz + 1e-15 and np.isclose(v[:, 2].max(), bz, rtol=0, atol=1e-15)


def test_moment_vertices_tell_vertices_apart_beyond_the_tolerance():
    """Two vertices 4e-9 apart (a moment width of 2e-9; sum of the moments 0.6: tol 1e-9) are
    two vertices, not one (numpy's default atol 1e-8 would merge them)."""
    from orbitgrasp.model.uncertainty import moment_vertices

    v = moment_vertices(np.array([0.1, 0.2, 0.3]), np.array([0.05, 0.05, 2e-9]))
    assert len(v) == len(np.unique(v, axis=0))
    top = v[np.all(np.isclose(v[:, :2], [0.05, 0.05], rtol=0, atol=1e-12), axis=1)]
    assert sorted(top[:, 2].tolist()) == [-2e-9, 2e-9]


def test_moment_vertices_are_floats_for_integer_widths():
    from orbitgrasp.model.uncertainty import moment_vertices

    v = moment_vertices([50, 60, 70], [1, 2, 3])
    assert v.dtype == np.float64
    np.testing.assert_array_equal(v, [[x, y, z] for x in (-1.0, 1.0) for y in (-2.0, 2.0) for z in (-3.0, 3.0)])


def test_vertices_of_a_small_non_diagonal_nominal_cut_its_principal_moments():
    """A small client (moments ~1e-8 kg m^2) with a product of inertia 5e-9: it is not diagonal
    (5e-9 > 1e-12 x 2.5e-8), so the cut uses its principal moments (0.79, 2.21, 2.5) x 1e-8;
    a y width of 1.2e-8 breaks I_y <= I_x + I_z for them (not for diag(I0) = (1, 2, 2.5) x 1e-8)
    and every vertex is still a rigid body."""
    I = np.array([[1e-8, 5e-9, 0.0], [5e-9, 2e-8, 0.0], [0.0, 0.0, 2.5e-8]])
    bodies = ClientUncertainty(principal_moi=[0.0, 1.2e-8, 0.0]).vertices(RigidBody(1.0, np.zeros(3), I))
    ev = np.array([np.linalg.eigvalsh(b.inertia) for b in bodies])
    assert ev[:, 2].max() < 0.7929e-8 + 2.5e-8  # the largest moment is cut to I_x + I_z
    assert np.all(ev[:, 0] + ev[:, 1] >= ev[:, 2])


def test_vertices_of_a_nearly_diagonal_nominal_cut_its_diagonal_exactly():
    """Equal moments about x and y and an off-diagonal 1e-13 (inside 1e-12 x max): the moments
    cut are diag(I0) exactly, not eigh's (1 -+ 1e-13, its axes turned 45 deg), and the vertices'
    diagonals are diag(I0) + moment_vertices(diag(I0), w) bit for bit."""
    from orbitgrasp.model.uncertainty import moment_vertices

    I0 = np.diag([1.0, 1.0, 1.5])
    I0[0, 1] = I0[1, 0] = 1e-13
    w = np.array([1.0, 0.3, 0.3])  # cut by I_x <= I_y + I_z and I_z <= I_x + I_y
    bodies = ClientUncertainty(principal_moi=w).vertices(RigidBody(10.0, np.zeros(3), I0))
    dm = moment_vertices(np.array([1.0, 1.0, 1.5]), w)
    assert len(dm) == 12
    np.testing.assert_array_equal([np.diag(b.inertia) for b in bodies], np.array([1.0, 1.0, 1.5]) + dm)


def test_vertices_without_a_rigid_body_in_the_moments_box_name_the_bounds():
    """A nominal on the triangle inequality's edge (1 + 1 = 2) with no moment width: no offset
    keeps the 1e-6 margin, and the error says which bounds."""
    with pytest.raises(DescriptionError, match=r"^client uncertainty: no principal moments in the bounds satisfy the "
                                               r"triangle inequality \(the \[client.uncertainty\] bounds are too wide\)$"):
        ClientUncertainty().vertices(RigidBody(10.0, np.zeros(3), np.diag([1.0, 1.0, 2.0])))


def test_moment_vertices_keep_a_cut_box_vertex_exactly_at_the_tolerance():
    """Moments (0.35, 0.35, 0.1) (sum < 1: tol 1e-9), widths (0.25, 0, wz) with the box vertex
    (0.25, 0, wz) exactly tol beyond I_z <= I_x + I_y - eps (wz - 0.25 = b_z + tol, exact in
    binary): the box is cut (other corners are far beyond), and that vertex is kept as it is,
    not replaced by its neighbour on the plane 1e-9 below."""
    from orbitgrasp.model.uncertainty import moment_vertices

    I0 = np.array([0.35, 0.35, 0.1])
    edge = _tri_b(I0, 2) + 1e-9
    wz = edge + 0.25
    assert wz - 0.25 == edge
    v = moment_vertices(I0, np.array([0.25, 0.0, wz]))
    assert len(v) == 5 and any(np.array_equal(r, [0.25, 0.0, wz]) for r in v)


def test_client_set_holds_the_covers_bodies_and_blends_them_client_by_client():
    """The cover as arrays (ClientSet): its bodies are vertices()'s, ClientSet.of keeps them bit
    for bit, and blend() is the body-by-body convex combination (0: the first set, 1: the
    second), whose every client is a rigid body; sets of different sizes do not blend."""
    from orbitgrasp.model.uncertainty import ClientSet

    u = ClientUncertainty(mass=30.0, principal_moi=[5.0, 6.0, 7.0], com=[0.05, 0.0, 0.02], axes=[0.02, 0.0, 0.0])
    a = u.cover(NOMINAL)
    other = RigidBody(380.0, np.array([0.03, 0.0, -0.01]), np.diag([55.0, 58.0, 66.0]))
    b = ClientUncertainty(mass=3.0, principal_moi=[0.5, 0.6, 0.7], com=[0.005, 0.0, 0.002], axes=[0.02, 0.0, 0.0]).cover(other)
    assert isinstance(a, ClientSet) and len(a) == len(b) == 2 * 8 * 9 * 2
    again = ClientSet.of(list(a))
    for x, y in ((again.masses, a.masses), (again.coms, a.coms), (again.inertias, a.inertias)):
        np.testing.assert_array_equal(x, y)
    assert ClientSet.of(a) is a
    for s in (0.0, 0.3, 1.0):
        c = a.blend(b, s)
        for k in (0, 17, len(a) - 1):
            x, y, z = a[k], b[k], c[k]
            assert z.mass == (1 - s) * x.mass + s * y.mass
            np.testing.assert_array_equal(z.com, (1 - s) * x.com + s * y.com)
            np.testing.assert_array_equal(z.inertia, (1 - s) * x.inertia + s * y.inertia)
        ev = np.linalg.eigvalsh(c.inertias)
        assert np.all(ev[:, 0] > 0) and np.all(ev[:, 0] + ev[:, 1] >= ev[:, 2])
    np.testing.assert_array_equal(a.blend(b, 0.0).inertias, a.inertias)
    np.testing.assert_array_equal(a.blend(b, 1.0).masses, b.masses)
    with pytest.raises(ValueError, match="do not correspond"):
        a.blend(a[:3], 0.5)
