"""The hardware descriptions pinned (issue 20): the rigid-body checks at their boundaries, the
wheel layouts' every field, and the wheels-locked servicer against the parallel-axis theorem
written out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp.errors import DescriptionError
from orbitgrasp.model.description import RigidBody, check_inertia, orthogonal_wheels
from orbitgrasp.scenario import load_scenario


def _fails(mass, I, match):
    with pytest.raises(DescriptionError) as exc:
        check_inertia("body x", mass, I)
    assert str(exc.value).startswith("body x: ") and match in str(exc.value), str(exc.value)


def test_check_inertia_at_its_boundaries():
    I = np.diag([1.0, 1.0, 1.0])
    _fails(0.0, I, "mass must be a finite number > 0 kg, got 0.0")
    _fails(float("nan"), I, "mass must be a finite number > 0 kg")
    _fails(1.0, np.eye(2), "inertia must be a finite 3x3 matrix")
    _fails(1.0, np.diag([1.0, np.inf, 1.0]), "inertia must be a finite 3x3 matrix")
    # symmetry: 1e-12 of the largest entry (at least 1e-12 absolute)
    A = np.diag([0.5, 0.5, 0.5])
    A[0, 1] = 1.5e-12
    _fails(1.0, A, "inertia must be symmetric")
    A[0, 1] = 1e-9
    _fails(1.0, A, "inertia must be symmetric")
    A[0, 1] = 1e-3
    _fails(1.0, A, "inertia must be symmetric")
    B = np.diag([1e4, 1e4, 1e4])
    B[0, 1] = 1e-9  # within 1e-12 x 1e4
    check_inertia("big", 1.0, B)
    _fails(1.0, np.diag([1.0, 0.0, 1.0]), "inertia must be positive definite")
    # the triangle inequality I1 + I2 >= I3, with a relative tolerance of 1e-9 of the sum
    _fails(1.0, np.diag([0.5, 1.0, 1.6]), "violate the triangle inequality I1 + I2 >= I3")
    check_inertia("flat", 1.0, np.diag([1.0, 1.0, 2.0 + 2e-9]))  # within 1e-9 x 4
    _fails(1.0, np.diag([1.0, 1.0, 2.0 + 1e-8]), "triangle")
    check_inertia("ints", 1, [[2, 0, 0], [0, 3, 0], [0, 0, 4]])


def test_orthogonal_wheels_every_field():
    w = orthogonal_wheels(0.3, 4.0, 0.12, 0.07, torque_limit=2.5, speed_limit=600.0)
    assert [x.name for x in w] == ["wheel1", "wheel2", "wheel3"]
    for i, x in enumerate(w):
        np.testing.assert_array_equal(x.axis, np.eye(3)[i])
        np.testing.assert_array_equal(x.position, 0.3 * np.eye(3)[i])
        assert (x.mass, x.axial_inertia, x.transverse_inertia, x.torque_limit, x.speed_limit) == (4.0, 0.12, 0.07, 2.5, 600.0)
    hil = load_scenario("hil")
    spec = hil.spec.servicer.wheels
    assert all(x.torque_limit == spec.torque_limit_Nm and x.speed_limit == spec.speed_limit_rad_s for x in hil.servicer.wheels)


def test_servicer_check_names_the_bad_part(sim):
    import dataclasses

    s = sim.servicer
    s.check()
    bad_base = dataclasses.replace(s, base=dataclasses.replace(s.base, body=RigidBody(-1.0, np.zeros(3), np.eye(3))))
    with pytest.raises(DescriptionError, match=r"^base: mass"):
        bad_base.check()
    w0 = dataclasses.replace(s.wheels[0], axial_inertia=1.0, transverse_inertia=0.1)
    with pytest.raises(DescriptionError, match=r"^wheel wheel1: principal moments"):
        dataclasses.replace(s, wheels=(w0,) + s.wheels[1:]).check()


def test_wheels_locked_servicer_is_the_parallel_axis_sum(sim):
    s = sim.servicer
    locked = s.with_wheels_locked()
    assert locked.r == 0 and locked.wheels == () and locked.n == s.n and locked.arm is s.arm
    assert s.r == 4  # the original is unchanged
    b = s.base.body
    masses = [b.mass] + [w.mass for w in s.wheels]
    coms = [b.com] + [np.asarray(w.position, float) for w in s.wheels]
    m = sum(masses)
    c = sum(mi * ci for mi, ci in zip(masses, coms)) / m
    # inertias about their own CoM in base axes: the rotor's axial moment along its axis
    Is = [b.inertia]
    for w in s.wheels:
        a = np.asarray(w.axis, float)
        Is.append(w.axial_inertia * np.outer(a, a) + w.transverse_inertia * (np.eye(3) - np.outer(a, a)))
    I = sum(Ii + mi * (np.dot(ci - c, ci - c) * np.eye(3) - np.outer(ci - c, ci - c)) for Ii, mi, ci in zip(Is, masses, coms))
    lb = locked.base.body
    assert lb.mass == pytest.approx(m, rel=1e-14)
    np.testing.assert_allclose(lb.com, c, atol=1e-14)
    np.testing.assert_allclose(lb.inertia, I, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(locked.base.half_extents, s.base.half_extents)


def test_check_inertia_floor_is_inclusive_and_named():
    """The plant's floor MIN_BODY_VALUE = 1e-15 (kg, kg m^2): a value exactly on it is accepted,
    one below is refused with its own message, also when only the smallest moment is below."""
    from orbitgrasp.model.description import MIN_BODY_VALUE

    assert MIN_BODY_VALUE == 1e-15
    check_inertia("b", 1e-15, np.eye(3))
    check_inertia("b", 1.0, np.diag([1e-15, 1e-15, 1e-15]))
    with pytest.raises(DescriptionError, match=r"^b: mass must be at least 1e-15 kg \(the plant's floor\), got 5e-16$"):
        check_inertia("b", 5e-16, np.eye(3))
    with pytest.raises(DescriptionError, match=r"^b: principal moments must be at least 1e-15 kg m\^2 \(the plant's floor\), got "):
        check_inertia("b", 1.0, np.diag([5e-16, 1.0, 1.0]))
