"""The client's CoM from its free motion before the grasp (issue 16: the robust force QP's set
at the grasp): ``sensing.identification.FreeMotionCoM`` on a simulated torque-free client, and
in the mission the set the QP guards contains the plant's client at every change."""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp.sensing.identification import FreeMotionCoM
from orbitgrasp.spatial import exp_so3, skew


def _free_motion(I, d, w0, T=20.0, dt=0.01, a_c=np.zeros(3), v_c=np.array([0.01, -0.02, 0.005])):
    """Torque-free client (inertia ``I`` about its CoM, body axes; CoM ``d`` from the body origin)
    by RK4 at 1 kHz, sampled every ``dt``: ``(t, R, v_origin_body, w_body)``."""
    Iinv = np.linalg.inv(I)
    R, w, h = np.eye(3), np.asarray(w0, float), 1e-3
    out = []
    f = lambda w: -Iinv @ np.cross(w, I @ w)  # noqa: E731
    every = int(round(dt / h))
    for k in range(int(round(T / h)) + 1):
        t = k * h
        if k % every == 0:
            vc = v_c + a_c * t
            v_o = vc - R @ np.cross(w, d)  # c = o + R d
            out.append((t, R.copy(), R.T @ v_o, w.copy()))
        k1 = f(w)
        k2 = f(w + 0.5 * h * k1)
        k3 = f(w + 0.5 * h * k2)
        k4 = f(w + h * k3)
        w_new = w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        R = R @ exp_so3(0.5 * h * (w + w_new))
        w = w_new
    return out


I_SIM = np.diag([70.0, 46.7, 70.0])  # a perturbed SIM client: y is a principal axis
SPIN = np.array([0.0, 0.05, 0.0])  # 2.865 deg/s about body y, as SIM


def _feed(est, samples, rng, sv, sw):
    for t, R, v, w in samples:
        est.add(t, R, v + rng.normal(0, sv, 3), w + rng.normal(0, sw, 3))


def test_a_steady_spin_gives_the_com_across_its_axis_and_nothing_along_it():
    """Spinning about body y (SIM's approach), the CoM's x and z come out within a few stated
    sigmas, the stated sigmas are honest over noise draws (normalized errors of mean square near
    1), and along y the estimate claims nothing: the interval keeps the declared bound."""
    d = np.array([0.2, -0.15, 0.12])
    samples = _free_motion(I_SIM, d, SPIN)
    sv, sw = 2e-4, 1e-4
    z2 = []
    for seed in range(12):
        est = FreeMotionCoM(sv, sw, 0.0, d_max=0.35)
        _feed(est, samples, np.random.default_rng(seed), sv, sw)
        dh, P = est.estimate()
        sd = np.sqrt(np.diag(P))
        assert sd[1] > 0.34 and sd[0] < 5e-3 and sd[2] < 5e-3
        z2.append(((dh - d) / sd)[[0, 2]] ** 2)
        c, h, ok = est.interval(4.0, np.zeros(3), np.full(3, 0.2))
        assert ok and h[1] == pytest.approx(0.2) and c[1] == pytest.approx(0.0)
        assert np.all(np.abs(c - d)[[0, 2]] <= h[[0, 2]] + 1e-12) and np.all(h[[0, 2]] < 0.02)
    z2 = np.array(z2)
    assert 0.2 < z2.mean() < 3.0, z2.mean()  # honest, if anything wide (the rate noise is a bound)


def test_a_tumble_gives_all_three_axes_and_an_orbit_like_drift_does_not_bias_it():
    """A tumble (10 deg/s about a non-principal axis) excites every component; a constant CoM acceleration
    (orbital relative motion over the approach) is an unknown of (FM), so it does not bias them."""
    d = np.array([-0.1, 0.18, 0.05])
    samples = _free_motion(np.diag([50.0, 60.0, 80.0]), d, [0.1, 0.15, 0.05], a_c=np.array([4e-6, -2e-6, 1e-6]))
    est = FreeMotionCoM(1e-4, 0.0, 0.0, d_max=0.35)
    _feed(est, samples, np.random.default_rng(1), 1e-4, 0.0)
    dh, P = est.estimate()
    sd = np.sqrt(np.diag(P))
    assert np.all(sd < 2e-3)
    assert np.all(np.abs(dh - d) < 4 * sd), (dh - d, sd)


def test_data_that_contradict_the_declared_bounds_are_not_used():
    """A CoM 0.3 m off where the scenario declares +-0.2 m: the interval says so (ok False) and
    returns the declared bound."""
    d = np.array([0.3, 0.0, 0.0])
    est = FreeMotionCoM(1e-4, 0.0, 0.0, d_max=0.35)
    _feed(est, _free_motion(I_SIM, d, SPIN), np.random.default_rng(2), 1e-4, 0.0)
    c, h, ok = est.interval(4.0, np.zeros(3), np.full(3, 0.2))
    assert not ok and np.allclose(c, 0.0) and np.allclose(h, 0.2)


def test_too_few_twists_claim_nothing():
    est = FreeMotionCoM()
    c, h, ok = est.interval(4.0, np.zeros(3), np.full(3, 0.2))
    assert ok and np.allclose(h, 0.2)


def _box(bodies):
    """Per dimension, the range the set's clients span: mass, moments (body axes), CoM."""
    m = np.array([b.mass for b in bodies])
    Ii = np.array([np.diag(b.inertia) for b in bodies])
    c = np.array([b.com for b in bodies])
    return (m.min(), m.max()), (Ii.min(0), Ii.max(0)), (c.min(0), c.max(0))


def test_the_set_the_qp_guards_holds_the_plants_client_at_every_change():
    """hard/uncertain_client (CoM 0.2 m off along client x, across SIM's spin axis y) flown to
    2.5 s after the grasp in the compiled loop: from the grasp on, the set is cut in CoM x and z
    to the free-motion bound (a few mm) and keeps the declared +-0.2 m along y; every set the QP
    is handed (at the grasp, then the blends to the F/T estimate) contains the plant's client."""
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.mission import run_mission
    from orbitgrasp.scenario import load_scenario

    sc = load_scenario("hard/uncertain_client")
    ctrl = UnifiedController.from_scenario(sc)
    truth = sc.plant_client.body
    seen = []
    orig = ctrl.set_client_set

    def record(bodies):
        orig(bodies)
        if ctrl.t_grasp is not None:
            seen.append((ctrl._t_now, _box(ctrl._set_bodies)))

    ostep = ctrl.step

    def step(m):
        ctrl._t_now = m.t
        return ostep(m)

    ctrl.set_client_set, ctrl.step = record, step
    r = run_mission(sc, controller=ctrl, duration=24.5)
    assert r.metrics["captured"] and r.metrics["mission_loop"] == "compiled"
    tg = ctrl.t_grasp
    assert seen and seen[0][0] == pytest.approx(tg, abs=2e-3)  # the cut set from the first post-grasp step
    (_, _, (clo, chi)) = seen[0][1]
    w = ctrl.config.client_uncertainty.com
    assert np.all((chi - clo)[[0, 2]] < 0.05 * 2 * w[[0, 2]]) and (chi - clo)[1] == pytest.approx(2 * w[1])
    assert r.metrics["client_id_time_s"] is not None  # (the blends to the F/T estimate are in `seen` too)
    I_true = np.diag(truth.inertia)
    tol_I = 1e-9 * I_true  # (the scenario's 69.99 and 46.67 are 0.006 kg m^2 inside the declared 58.33 +-20 %)
    for t, ((mlo, mhi), (ilo, ihi), (clo, chi)) in seen:
        assert mlo <= truth.mass <= mhi, (t - tg, mlo, mhi)
        assert np.all(ilo <= I_true + tol_I) and np.all(I_true <= ihi + tol_I), (t - tg, ilo, ihi)
        assert np.all(clo <= truth.com + 1e-12) and np.all(truth.com <= chi + 1e-12), (t - tg, clo, chi, truth.com)
    assert len(seen) > 10
