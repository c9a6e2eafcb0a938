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
