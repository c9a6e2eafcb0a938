"""Approach references: start at rest, continuous, end on the moving grasp frame."""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp.reference import ApproachTrajectory, ClientMotionPredictor, JointTrajectory, quintic_blend, time_warp
from orbitgrasp.spatial import log_so3, rotation_from_euler_xyz_deg


@pytest.fixture
def traj():
    I = np.diag([360.0, 362.95, 264.94])
    pred = ClientMotionPredictor(I, rotation_from_euler_xyz_deg([10, 20, 30]), np.array([0.2, 0.1, -1.0]), 0.0,
                                 np.array([1, 2, 3.0]), np.array([0, 0, 0, 1.0]),
                                 np.array([0.01, 0, 0, 0.01, 0.05, 0.02]), 60.0)  # tumbling
    return pred, ApproachTrajectory(pred, rotation_from_euler_xyz_deg([-10, 5, 7]), np.array([0.5, 0.3, 1.0]), 20.0)


def test_blends():
    for f in (quintic_blend, time_warp):
        s0, ds0, dds0 = f(0.0)
        assert (s0, ds0, dds0) == (0.0, 0.0, 0.0)
        s1, ds1, dds1 = f(1.0)
        assert s1 == 1.0 and dds1 == 0.0
    assert time_warp(1.0)[1] == 1.0 and quintic_blend(1.0)[1] == 0.0
    u = np.linspace(0, 1, 101)
    assert np.all(np.diff([time_warp(x)[0] for x in u]) > 0)  # monotone


def test_starts_at_rest_on_the_initial_pose(traj):
    _, tr = traj
    f = tr(0.0)
    np.testing.assert_allclose(f.p, [0.5, 0.3, 1.0], atol=1e-12)
    np.testing.assert_allclose(f.R, rotation_from_euler_xyz_deg([-10, 5, 7]), atol=1e-9)
    np.testing.assert_allclose(f.v, 0.0, atol=1e-15)
    np.testing.assert_allclose(f.a, 0.0, atol=1e-15)


def test_arrives_on_the_grasp_frame_with_its_motion(traj):
    pred, tr = traj
    for t in (20.0, 23.0, 40.0):
        g, f = pred.grasp(t), tr(t)
        np.testing.assert_allclose(f.p, g.p, atol=1e-12)
        np.testing.assert_allclose(f.R, g.R, atol=1e-12)
        np.testing.assert_allclose(f.v, g.v, atol=1e-12)
        np.testing.assert_allclose(f.a, g.a, atol=1e-12)


@pytest.mark.parametrize("t", [0.7, 5.0, 12.3, 19.5, 25.0])
def test_velocity_and_acceleration_are_the_derivatives(traj, t):
    pred, tr = traj
    h = 1e-5
    fp, fm, f = tr(t + h), tr(t - h), tr(t)
    np.testing.assert_allclose((fp.p - fm.p) / (2 * h), f.v[:3], atol=1e-8)
    np.testing.assert_allclose(log_so3(fp.R @ fm.R.T) / (2 * h), f.v[3:], atol=1e-8)
    np.testing.assert_allclose((fp.v - fm.v) / (2 * h), f.a, atol=1e-7)


def test_client_prediction_conserves_momentum(traj):
    pred, _ = traj
    L = [pred.client(t).R @ pred.I @ pred.client(t).R.T @ pred.client(t).v[3:] for t in (0.0, 17.0, 55.0)]
    np.testing.assert_allclose(L[1], L[0], atol=1e-9)
    np.testing.assert_allclose(L[2], L[0], atol=1e-9)


def test_joint_trajectory():
    jt = JointTrajectory(np.zeros(3), np.array([1.0, -1.0, 0.5]), 10.0)
    q, dq, ddq = jt(0.0)
    assert np.all(q == 0) and np.all(dq == 0) and np.all(ddq == 0)
    q, dq, ddq = jt(10.0)
    np.testing.assert_allclose(q, [1, -1, 0.5])
    np.testing.assert_allclose(dq, 0, atol=1e-12)
    h = 1e-6
    np.testing.assert_allclose((jt(4 + h)[0] - jt(4 - h)[0]) / (2 * h), jt(4)[1], atol=1e-8)


# --- the compiled evaluation (csrc/reference.hpp) against the float code above ---------------------

def _compiled_core():
    from orbitgrasp.control import compiled

    core = compiled._core
    if core is None or not getattr(core, "HAS_REFERENCE", False):
        pytest.skip("orbitgrasp._core without ApproachReference (rebuild: python setup.py build_ext --inplace)")
    return core


def _compare_times(t0: float, t_a: float, horizon: float, boundaries) -> np.ndarray:
    """Times before t0, along the approach, after t_a and beyond the horizon, plus the dense
    output's segment boundaries (and their neighbours), shuffled so that the segment search runs."""
    t = np.concatenate([np.linspace(t0 - 1.0, t0 + t_a, 1501), np.linspace(t0 + t_a, t0 + horizon + 5.0, 501),
                        [t0, t0 + t_a, t0 + t_a - 1e-12, t0 + horizon], np.asarray(boundaries) + t0,
                        np.nextafter(np.asarray(boundaries) + t0, np.inf)])
    return np.concatenate([np.sort(t), np.random.default_rng(3).permutation(t)])


@pytest.mark.parametrize("tumbling", [False, True])
def test_compiled_reference_agrees_with_the_float_code(tumbling):
    """ApproachReference (C++) gives ApproachTrajectory's and JointTrajectory's outputs to 1e-12
    (per component) at every time, in order and out of order."""
    from orbitgrasp.reference import CompiledApproach

    core = _compiled_core()
    I = np.diag([360.0, 362.95, 264.94])
    twist = np.array([0.01, -0.02, 0.005, 0.01, 0.05, 0.02]) * (8.0 if tumbling else 1.0)
    t0 = 0.37
    pred = ClientMotionPredictor(I, rotation_from_euler_xyz_deg([10, 20, 30]), np.array([0.2, 0.1, -1.0]), t0,
                                 np.array([1, 2, 3.0]), np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9]),
                                 twist, 30.0)
    tr = ApproachTrajectory(pred, rotation_from_euler_xyz_deg([-10, 5, 7]), np.array([0.5, 0.3, 1.0]), 20.0)
    jt = JointTrajectory(np.linspace(-1, 1, 7), np.linspace(0.5, -0.3, 7), 20.0, t0)
    ca = CompiledApproach.build(core, tr, jt)
    times = _compare_times(t0, 20.0, 30.0, pred._ts)
    k = len(times)
    out = (np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 6)), np.empty((k, 6)),
           np.empty((k, 7)), np.empty((k, 7)), np.empty((k, 7)))
    ca.fill(times, *out)
    worst = 0.0
    for i, t in enumerate(times):
        f = tr(t)
        expected = (f.R, f.p, f.v, f.a, *jt(t))
        single = ca(t)
        got_single = (single[0].R, single[0].p, single[0].v, single[0].a, *single[1:])
        g = pred.grasp(t)
        cg = ca.grasp(t)
        for e, a, b in zip(expected + (g.R, g.p, g.v, g.a), tuple(x[i] for x in out) + (cg.R, cg.p, cg.v, cg.a),
                           got_single + (cg.R, cg.p, cg.v, cg.a)):
            worst = max(worst, float(np.abs(a - e).max()), float(np.abs(b - e).max()))
    assert worst <= 1e-12
    # (the test can fail: another approach time is told apart)
    other = CompiledApproach.build(core, ApproachTrajectory(pred, tr.predictor.grasp(t0).R, np.array([0.5, 0.3, 1.0]),
                                                            20.0), jt)
    assert np.abs(other(5.0)[0].R - tr(5.0).R).max() > 1e-3


def test_compiled_reference_leaves_the_orbital_motion_to_python():
    """A predictor with a relative_motion (orbit.relative_motion) is not evaluated by the core."""
    from orbitgrasp.reference import CompiledApproach

    core = _compiled_core()

    class Drift:  # a CoM motion the core does not know
        def __init__(self, t0, p0, v0):
            self.t0, self.p0, self.v0 = t0, p0, v0

        def state(self, t):
            return self.p0 + self.v0 * (t - self.t0), self.v0, np.zeros(3)

    pred = ClientMotionPredictor(np.diag([3.0, 2, 1]), np.eye(3), np.zeros(3), 0.0, np.zeros(3),
                                 np.array([0, 0, 0, 1.0]), np.zeros(6), 10.0, relative_motion=Drift)
    tr = ApproachTrajectory(pred, np.eye(3), np.ones(3), 5.0)
    assert CompiledApproach.build(core, tr, JointTrajectory(np.zeros(7), np.ones(7), 5.0)) is None
    assert CompiledApproach.build(None, tr, JointTrajectory(np.zeros(7), np.ones(7), 5.0)) is None


def test_the_compiled_controller_takes_its_reference_from_the_core():
    """On the compiled core UnifiedController.reference is the compiled evaluation (equal to the
    float classes it was built from); on the numpy path there is none."""
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.mission import build_plant
    from orbitgrasp.reference import CompiledApproach
    from orbitgrasp.scenario import load_scenario

    _compiled_core()
    sc = load_scenario("sim")
    m = build_plant(sc).measure()
    ctrl = UnifiedController.from_scenario(sc, core="compiled")
    ctrl.step(m)
    assert isinstance(ctrl._ref_core, CompiledApproach)
    for t in (0.0, 0.5, 10.0, 19.999, 20.0, 25.0, 500.0):
        r, f, q = ctrl.reference(t), ctrl._ee_traj(t), ctrl._q_traj(t)
        for a, b in zip((r.R_e, r.p_e, r.v_e, r.a_e, r.q_n, r.dq_n, r.ddq_n), (f.R, f.p, f.v, f.a, *q)):
            assert np.abs(a - b).max() <= 1e-12
    numpy_ctrl = UnifiedController.from_scenario(sc, core="reference")
    numpy_ctrl.step(m)
    assert numpy_ctrl._ref_core is None
    ctrl.reset()
    assert ctrl._ref_core is None  # (a new mission plans its own)
