"""Client identification in the mission (issue 16): the controller's switch of its post-grasp
model and of the robust force QP's set to the estimate, and the mission's hand-off and metrics."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.control.unified import UnifiedController
from orbitgrasp.model.dynamics import ServicerDynamics
from orbitgrasp.scenario import load_scenario
from orbitgrasp.sensing.identification import InertialEstimate, params_from_body

sys.path.insert(0, str(Path(__file__).parent))
from test_compiled import _initial, example  # noqa: E402

SCENARIO = "hard/uncertain_client"
# a tight force limit and a moving stack: the robust force QP binds, so the set and the model matter
TIGHT = {"qp": {"F_c_max": [0.3, 0.3, 0.3, 0.1, 0.1, 0.1]}}


def _grasped(sc, core):
    """A controller one step into the post-grasp phase and the (fixed) measurement it saw."""
    ctrl = UnifiedController.from_scenario(sc, core=core)
    q0, v0, c0 = _initial(sc, ctrl.model, np.random.default_rng(4), 0.05)
    plant = example.PinocchioPlant(ctrl.model.model, q0, v0)
    n = ctrl.n
    ctrl.step(plant.measurement(0.0, n, c0))
    ee = ServicerDynamics(ctrl.model).ee_placement(plant.q)
    w_T_c = ee * pin.SE3(sc.client.grasp_rotation, sc.client.grasp_translation).inverse()
    c_state = (np.array(w_T_c.translation), pin.Quaternion(w_T_c.rotation).coeffs().copy(), np.zeros(6))
    m = plant.measurement(0.001, n, c_state)
    m.grasped = True
    ctrl.step(m)
    assert ctrl.phase == "post-grasp"
    return ctrl, m


def _estimate(sc, ctrl):
    """A confident estimate: the plant's client of the scenario as grasped (sensor frame)."""
    pi = params_from_body(sc.plant_client.body, ctrl._ee_T_client)
    from orbitgrasp.sensing.identification import body_from_params

    mass, com, inertia = body_from_params(pi)
    return InertialEstimate(pi, np.zeros(6), mass, com, inertia, np.eye(16), 0.002, 0.001, 0.005, True, 500, False)


@pytest.mark.parametrize("core", ["compiled", "reference"])
def test_switch_to_the_estimate_moves_the_torques_in_small_steps(core):
    """Same measurement, the blend's updates one after the other: no update moves Gamma by more
    than 5 % of what an instant switch to the estimate does, and the blend ends at the instant
    switch's Gamma (model and set both moved)."""
    sc = load_scenario(SCENARIO, TIGHT)
    ctrl, m = _grasped(sc, core)
    est = _estimate(sc, ctrl)
    G0 = ctrl.step(m).generalized()
    assert ctrl.info.force_qp_active
    inst, m_inst = _grasped(sc, core)
    inst._use_client(inst._blend_targets(est, 0.0), 1.0)
    G_inst = inst.step(m_inst).generalized()
    jump = np.linalg.norm(G_inst - G0)
    assert jump > 1e-4 * np.linalg.norm(G0), "the estimate does not change the command: nothing tested"
    ctrl.client_estimate = est
    ctrl._blend = ctrl._blend_targets(est, 0.0)
    period = ctrl.config.identification.period
    G_prev, worst, t = G0, 0.0, 0.0
    while ctrl._blend is not None:
        t += period
        ctrl._blend_step(t)
        G = ctrl.step(m).generalized()
        worst = max(worst, np.linalg.norm(G - G_prev))
        G_prev = G
    assert worst <= 0.05 * jump, (worst, jump)
    assert np.linalg.norm(G_prev - G_inst) <= 1e-6 * np.linalg.norm(G_inst)
    # the set moved to the estimate: its clients' masses are within the shrunk bounds
    masses = np.array([b.mass for b in ctrl._set_bodies])
    assert np.all(np.abs(masses - est.mass) <= 4.0 * est.mass_rel_std * est.mass * (1 + 1e-9))


def test_the_set_shrinks_to_the_estimate_per_dimension():
    """Once switched, each bound of the robust set is the estimate's 4 sigma where that is
    tighter than the declared bound, and the declared bound where it is not (a moment the motion
    did not excite keeps it): the set's CoM and mass spreads shrink, one moment's does not."""
    sc = load_scenario(SCENARIO)
    ctrl, m = _grasped(sc, "compiled")
    u0 = ctrl.config.client_uncertainty.width
    spread0 = _spreads(ctrl._set_bodies)
    est = _estimate(sc, ctrl)
    C = np.zeros((10, 10))
    C[0, 0] = (0.002 * est.mass) ** 2
    C[1:4, 1:4] = np.eye(3) * 0.001**2
    C[4:, 4:] = np.eye(6) * 0.1**2
    C[4, 4] = 40.0**2  # I_xx (sensor axes) unknown: its moment keeps the declared bound
    est = InertialEstimate(est.params, est.bias, est.mass, est.com, est.inertia, np.eye(16), 0.002, 0.001 * np.sqrt(3),
                           0.05, False, 500, False, mass_com_confident=True, cov_mci=C)
    target = ctrl._blend_targets(est, 0.0)
    w1 = target["w"][1]
    assert w1[0] == pytest.approx(4 * 0.002 * est.mass)
    assert np.allclose(w1[4:7], 0.004)
    R = np.array(ctrl._ee_T_client.rotation)
    x_axis = int(np.argmax(np.abs(R.T @ np.array([1.0, 0.0, 0.0]))))  # the client axis along sensor x
    assert w1[1 + x_axis] == pytest.approx(u0[1 + x_axis])
    assert np.all(np.delete(w1[1:4], x_axis) < 0.1 * np.delete(u0[1:4], x_axis))
    ctrl._use_client(target, 1.0)
    spread1 = _spreads(ctrl._set_bodies)
    assert spread1["mass"] < 0.1 * spread0["mass"] and spread1["com"] < 0.1 * spread0["com"]


def _spreads(bodies):
    return {"mass": np.ptp([b.mass for b in bodies]), "com": np.ptp(np.array([b.com for b in bodies]), axis=0).max()}


def test_a_zero_width_nominal_dimension_is_handled(monkeypatch):
    """The blend from a set without moment bounds to the estimate's (which has them) changes
    the set's size: both paths still agree on Gamma."""
    sc = load_scenario(SCENARIO, {**TIGHT, "client": {"uncertainty": {"principal_moi_rel": 0.0}}})
    out = []
    for core in ("compiled", "reference"):
        ctrl, m = _grasped(sc, core)
        K0 = len(ctrl._set_bodies)
        ctrl._use_client(ctrl._blend_targets(_estimate(sc, ctrl), 0.0), 0.5)
        assert len(ctrl._set_bodies) == 8 * K0
        out.append(ctrl.step(m).generalized())
    assert np.linalg.norm(out[0] - out[1]) <= 1e-9 * np.linalg.norm(out[1])


def test_five_seconds_after_the_grasp_the_estimate_meets_the_issue_bounds():
    """Issue 16: hard/uncertain_client (the plant's client 20 % heavier, moments +-20 %, CoM 0.2 m
    off the handle axis; F/T noise 0.2 N, 0.1 Nm per 1 kHz reading) flown to 5 s after the grasp
    in the compiled loop: the model switched to the estimate, mass within 2 %, CoM within 1 cm,
    inertia within 5 %, and the force and torque ratios <= 1.03."""
    from orbitgrasp.mission import run_mission

    sc = load_scenario(SCENARIO)
    r = run_mission(sc, duration=27.0)  # (the grasp closes at 22.0 s)
    m = r.metrics
    assert m["captured"] and m["mission_loop"] == "compiled"
    assert 21.5 < m["capture_time_s"] < 22.1
    assert m["client_id_time_s"] is not None and 0.3 < m["client_id_time_s"] < 3.0
    assert m["client_id_mass_error_rel"] < 0.02 and m["client_id_com_error_m"] < 0.01, m
    assert m["client_id_inertia_error_rel"] < 0.05, m
    assert m["post_grasp_max_force_ratio"] <= 1.03 and m["post_grasp_max_torque_ratio"] <= 1.03


def test_the_compiled_loop_follows_the_excitation_after_the_grasp(monkeypatch):
    """Every post-grasp reference the compiled loop hands its core during the excitation is the
    controller's (``UnifiedController.reference``: the excited set-point), not the approach
    trajectory's compiled one (a merge regression: the inertia's excitation never reached the
    plant and hard/uncertain_client's inertia stayed 18.6 % off)."""
    from orbitgrasp import fastloop
    from orbitgrasp.control.unified import POST_GRASP
    from orbitgrasp.mission import run_mission

    sc = load_scenario(SCENARIO)
    ctrl = UnifiedController.from_scenario(sc)
    seen = []
    orig = fastloop.CompiledLoop._references

    def spy(self, count, times=None):
        out, ref = orig(self, count, times)
        if self.ctrl.phase == POST_GRASP and self.ctrl._excitation is not None:
            seen.append((self._measured_times(count, times) if len(out[0]) == count else None, out))
        return out, ref

    monkeypatch.setattr(fastloop.CompiledLoop, "_references", spy)
    r = run_mission(sc, controller=ctrl, duration=23.0, loop="compiled")
    assert r.metrics["captured"] and ctrl._excitation is not None
    exc, checked, moved = ctrl._excitation, 0, 0.0
    for ts, out in seen:
        if ts is None:
            continue
        for i, t in enumerate(ts):
            want = ctrl.reference(t)
            for got, w in zip(out, (want.R_e, want.p_e, want.v_e, want.a_e)):
                assert np.allclose(got[i], w, rtol=0, atol=1e-9), (t, got[i], w)
            checked += 1
            moved = max(moved, float(np.abs(exc.theta(t)).max()))
    assert checked > 100 and moved > 0.1 * exc.A, (checked, moved)
