"""The Basilisk engine (orbitgrasp.plants.basilisk): the same scene and state as the MuJoCo plant,
the controller as flight software seeing the current state, engine parity on the approach and
through the capture, the weld and its wrist wrench.

These tests need Basilisk (``pip install -e ".[basilisk]"``). Without it they skip, or FAIL when
``ORBITGRASP_REQUIRE_BASILISK=1`` (for CI that installs the extra).
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

from orbitgrasp import load_scenario
from orbitgrasp.ports import Command
from orbitgrasp.mission import build_plant, run_mission
from orbitgrasp.plants.mujoco import MujocoPlant
from orbitgrasp.plants import Plant
from orbitgrasp.scenario import bundled_scenario

HAVE_BASILISK = importlib.util.find_spec("Basilisk") is not None
REQUIRE_BASILISK = os.environ.get("ORBITGRASP_REQUIRE_BASILISK") == "1"


@pytest.fixture(autouse=True)
def _basilisk_present(request):
    if not HAVE_BASILISK and not request.node.name.startswith("test_without_basilisk"):
        if REQUIRE_BASILISK:
            pytest.fail("ORBITGRASP_REQUIRE_BASILISK=1 but Basilisk (bsk) is not installed: pip install -e \".[basilisk]\"")
        pytest.skip("Basilisk (bsk) is not installed: pip install -e \".[basilisk]\" "
                    "(ORBITGRASP_REQUIRE_BASILISK=1 makes this a failure)")


@pytest.fixture(scope="module")
def sim():
    return load_scenario("sim")


def _zero(n, r):
    return Command(np.zeros(3), np.zeros(3), np.zeros(n), np.zeros(r))


def _initial(plant, sc, client_rotation=None, client_position=None, client_twist=None):
    plant.reset(sc.base_rotation0, sc.base_position0, sc.q0_arm,
                sc.client_rotation0 if client_rotation is None else client_rotation,
                sc.client_position0 if client_position is None else client_position,
                sc.client_twist0 if client_twist is None else client_twist)


def test_without_basilisk_the_plant_raises_a_clear_error(sim, monkeypatch, tmp_path, capsys):
    """(Runs with or without bsk: Basilisk's import is made to fail.)"""
    import sys

    from orbitgrasp.errors import BasiliskUnavailableError, OrbitgraspError
    from orbitgrasp.plants.basilisk import BasiliskPlant

    for name in [m for m in sys.modules if m == "Basilisk" or m.startswith("Basilisk.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "Basilisk", None)  # import Basilisk... raises ImportError
    with pytest.raises(BasiliskUnavailableError, match=r'pip install -e "\.\[basilisk\]"') as exc:
        BasiliskPlant(sim.servicer, sim.client)
    assert isinstance(exc.value, OrbitgraspError)
    # the CLI: a one-line error (exit 2) before it makes a run folder
    from orbitgrasp.cli import main

    out = tmp_path / "run"
    assert main(["run", "sim_leo", "--duration", "0.1", "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()
    assert "pip install" in capsys.readouterr().err


def test_both_plants_implement_the_interface(sim):
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    assert isinstance(build_plant(sim), Plant)
    assert isinstance(build_basilisk_plant(sim), Plant)
    assert not isinstance(object(), Plant)


def test_the_basilisk_scene_is_the_mujoco_plants_with_the_capture_pose_on_the_weld(sim):
    import xml.etree.ElementTree as ET

    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    bp, mp = build_basilisk_plant(sim), build_plant(sim)
    a, b = ET.fromstring(bp.xml), ET.fromstring(mp.xml)
    weld_a, weld_b = a.find("./equality/weld"), b.find("./equality/weld")
    assert (weld_a.get("body1"), weld_a.get("body2"), weld_a.get("anchor")) == (f"link{sim.servicer.n}", "client", "0 0 0")
    assert weld_a.get("solref") == weld_b.get("solref") and weld_a.get("active") == "false"
    for w in (weld_a, weld_b):
        for key in ("relpose", "anchor"):
            w.attrib.pop(key, None)
    # the grasp pair's exemption for good (Basilisk compiles the scene once): no tool-handle contact
    from orbitgrasp.model.mjcf import TOOL

    handle_a, handle_b = a.find(".//geom[@name='handle']"), b.find(".//geom[@name='handle']")
    assert int(handle_b.get("conaffinity")) & TOOL and not int(handle_a.get("conaffinity")) & TOOL
    handle_a.set("conaffinity", handle_b.get("conaffinity"))
    assert ET.tostring(a) == ET.tostring(b)  # everything else is the same text


def test_the_compiled_weld_pose_is_what_the_mujoco_plant_sets_at_a_perfect_capture(sim):
    """With the client placed exactly on E (E = G), MujocoPlant.close_grasp writes the relative
    pose that the Basilisk scene's weld was compiled with."""
    import mujoco as mj

    from orbitgrasp.plants.basilisk import weld_at_predicted_capture

    mp = build_plant(sim)
    R_E = mp.data.site_xmat[mp.ee_site].reshape(3, 3).copy()
    p_E = mp.data.site_xpos[mp.ee_site].copy()
    R_C = R_E @ sim.client.grasp_rotation.T
    _initial(mp, sim, R_C, p_E - R_C @ sim.client.grasp_translation, np.zeros(6))
    mp.close_grasp()
    compiled = mj.MjModel.from_xml_string(weld_at_predicted_capture(mp.xml, sim.servicer, sim.client))
    wid = mj.mj_name2id(compiled, mj.mjtObj.mjOBJ_EQUALITY, "grasp")
    data_run, data_compiled = mp.model.eq_data[mp.weld_id], compiled.eq_data[wid]
    np.testing.assert_allclose(data_compiled[0:6], data_run[0:6], atol=1e-12)
    q1, q2 = data_compiled[6:10], data_run[6:10]
    assert min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) < 1e-12


def test_same_initial_state_and_free_motion(sim):
    """Reset to SIM's initial state, no commands for 0.5 s: Basilisk's RK4 and MuJoCo's agree."""
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    bp, mp = build_basilisk_plant(sim), build_plant(sim)
    _initial(bp, sim)
    m0b, m0m = bp.measure(), mp.measure()
    for f in ("base_position", "base_quaternion", "joint_positions", "client_position", "client_quaternion", "client_twist"):
        np.testing.assert_allclose(getattr(m0b, f), getattr(m0m, f), atol=1e-12, err_msg=f)
    for _ in range(500):
        bp.apply(_zero(bp.n, bp.r))
        mp.apply(_zero(mp.n, mp.r))
        bp.step()
        mp.step()
    assert bp.time == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(bp.mirror.data.qpos, mp.data.qpos, atol=1e-9)
    np.testing.assert_allclose(bp.mirror.data.qvel, mp.data.qvel, atol=1e-9)
    assert np.linalg.norm(mp.data.qpos - mp.model.qpos0) > 0.01  # (the client did move)


def test_flight_software_sees_the_state_of_its_tick(sim):
    """The controller module runs after the dynamics at every tick: what it reads at tick k is
    the state after k control periods (with the priorities reversed it would be k - 1)."""
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant, controller_module

    fsw_plant, step_plant = build_basilisk_plant(sim), build_basilisk_plant(sim)
    seen = []

    def module_step(t_ns):
        fsw_plant.sync(t_ns)
        seen.append((t_ns, fsw_plant.measure()))

    fsw_plant.add_flight_software(controller_module(module_step))
    _initial(fsw_plant, sim)
    _initial(step_plant, sim)
    fsw_plant.run_until(0.02)
    assert [t for t, _ in seen] == [k * 1_000_000 for k in range(21)]
    for k, (t_ns, m) in enumerate(seen):
        if k:
            step_plant.step()
        ref = step_plant.measure()
        assert m.t == pytest.approx(ref.t, abs=1e-12)
        # (to rounding: one tick of lag would be 5e-5 in the client attitude)
        np.testing.assert_allclose(m.client_quaternion, ref.client_quaternion, rtol=0, atol=1e-13)
        np.testing.assert_allclose(m.joint_positions, ref.joint_positions, rtol=0, atol=1e-13)
    assert not np.allclose(seen[0][1].client_quaternion, seen[-1][1].client_quaternion)


@pytest.mark.parametrize("integrator", ["RK4", "RK2"])
def test_engine_parity_on_the_approach(sim, integrator):
    """2 s of SIM's approach, same initial state: the end-effector and joint error histories of the
    two engines agree (to 1 % of their peaks; the issue asks for a factor 2), with either of
    Basilisk's integrators ([simulation] basilisk_integrator)."""
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission

    sc = load_scenario("sim", {"simulation": {"basilisk_integrator": integrator}})
    rb = run_basilisk_mission(sc, duration=2.0)
    rm = run_mission(sim, duration=2.0, loop="python")
    assert set(rb.log) == set(rm.log)
    np.testing.assert_allclose(rb.log["t"], rm.log["t"], atol=1e-9)
    for col in ("ee_position_error_m", "ee_orientation_error_rad"):
        eb, em = rb.log[col], rm.log[col]
        assert em.max() > 0
        assert np.abs(eb - em).max() <= 0.01 * em.max(), col
    for key in ("approach_max_ee_position_error_m", "approach_max_ee_orientation_error_deg",
                "approach_max_joint_tracking_error_deg"):
        assert 0.5 <= rb.metrics[key] / rm.metrics[key] <= 2.0, key
    assert rb.metrics["engine"] == "basilisk"
    # every step but the first (which starts the approach) is the compiled loop's C++ step on the mirror
    assert (rb.metrics["python_loop_steps"], rb.metrics["compiled_loop_steps"]) == (1, 1999)


def test_the_compiled_controller_step_flies_the_python_steps_mission(sim, monkeypatch):
    """The Basilisk flight software's controller step in C++ (fastloop on the mirror) and its
    Python step (control_step) fly the same approach (1 s; through the capture and after it the
    compiled step is checked against the MuJoCo plant by the capture test above)."""
    from orbitgrasp.plants import basilisk_mission as bm

    a = bm.run_basilisk_mission(sim, duration=1.0)
    monkeypatch.setattr(bm, "_compiled_step", lambda *args: None)
    b = bm.run_basilisk_mission(sim, duration=1.0)
    assert a.metrics["compiled_loop_steps"] == 999 and b.metrics["compiled_loop_steps"] == 0
    for col in ("ee_position_error_m", "joint_torque", "wheel_torque", "impulse_wheel"):
        np.testing.assert_allclose(a.log[col], b.log[col], rtol=1e-6, atol=1e-9 * (1 + np.abs(b.log[col]).max()), err_msg=col)


def test_the_tick_in_one_call_flies_the_held_steps_mission(monkeypatch):
    """The tick after a held step as one call into the compiled loop (``Loop.basilisk_tick``:
    sync, the period's end, the plain step, its command into the payloads) flies the mission of
    the held steps through Python (sync, ``period_end``, ``held_step``, ``write_generalized``),
    float for float, in orbit (the free-falling frame in C++ too); and it does take the ticks."""
    from orbitgrasp.fastloop import CompiledLoop
    from orbitgrasp.plants import basilisk_mission as bm

    leo = load_scenario("sim_leo")
    calls = []
    tick = CompiledLoop.basilisk_tick
    monkeypatch.setattr(CompiledLoop, "basilisk_tick", lambda self, *a: calls.append(tick(self, *a)) or calls[-1])
    a = bm.run_basilisk_mission(leo, duration=0.6)
    assert len(calls) > 400 and set(calls) == {3}  # (BEFORE_PLANT: every tick without a row or a torque update)
    taken = len(calls)
    monkeypatch.setattr(bm._MissionStep, "_configure_tick", lambda self: setattr(self, "_tick", False))
    b = bm.run_basilisk_mission(leo, duration=0.6)
    assert len(calls) == taken  # (the second run: none)
    assert a.metrics["compiled_loop_steps"] == b.metrics["compiled_loop_steps"] == 599
    for col in a.log:
        np.testing.assert_array_equal(a.log[col], b.log[col], err_msg=col)
    for key in ("approach_max_ee_position_error_m", "orbit_max_gravity_gradient_torque_Nm", "min_clearance_m"):
        assert a.metrics[key] == b.metrics[key], key


def test_weld_holds_and_its_wrench_matches_mujoco(sim):
    """The client placed with its grasp frame on the end effector, at rest; the grasp closed; the
    base pushed by its thrusters for 0.3 s with the arm holding its joints. The weld keeps G on
    E, the client is carried along, and the wrist wrench from Basilisk's joint constraint forces
    equals the MuJoCo plant's (its relative-pose weld is the same constraint here)."""
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    probe = build_plant(sim)
    R_E = probe.data.site_xmat[probe.ee_site].reshape(3, 3).copy()
    p_E = probe.data.site_xpos[probe.ee_site].copy()
    R_C = R_E @ sim.client.grasp_rotation.T
    p_C = p_E - R_C @ sim.client.grasp_translation
    bp, mp = build_basilisk_plant(sim), build_plant(sim)
    for p in (bp, mp):
        _initial(p, sim, R_C, p_C, np.zeros(6))
        assert p.capture_check().position_error < 1e-9
        p.close_grasp()
        assert p.grasped
    Kp, Kd = 400.0, 40.0  # N m/rad, N m s/rad: a joint hold, so that the arm carries the client
    wb, wm = [], []
    for k in range(300):
        for p, w in ((bp, wb), (mp, wm)):
            m = p.measure()
            w.append(m.wrist_wrench)
            tau = -Kp * (m.joint_positions - sim.q0_arm) - Kd * m.joint_velocities
            p.apply(Command(np.array([20.0, 0.0, 0.0]), np.zeros(3), tau, np.zeros(p.r)))
            p.step()
    chk = bp.capture_check()
    assert chk.position_error < 1e-4 and chk.orientation_error < 1e-3
    assert np.linalg.norm(bp.momentum()["client_linear"]) > 0.05 * 20.0 * 0.3  # carried along (N s; 6 N s applied)
    wb, wm = np.array(wb[10:]), np.array(wm[10:])  # after the first 10 ms
    assert np.abs(wm).max() > 1.0  # a wrench worth comparing (N, N m)
    np.testing.assert_allclose(wb, wm, atol=0.02 * np.abs(wm).max())


def test_capture_at_the_same_instant_on_both_engines():
    """SIM with a 6 s approach (for speed) through the capture and 1.5 s of stabilization: the
    same capture step on both engines, post-grasp force and torque ratios within 5 %."""
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission

    fast = load_scenario("sim", {"approach": {"duration_s": 6.0}})
    T = fast.approach_time + 1.5
    rb = run_basilisk_mission(fast, duration=T)
    rm = run_mission(fast, duration=T, loop="auto")
    assert rb.captured and rm.captured
    assert abs(rb.metrics["capture_time_s"] - rm.metrics["capture_time_s"]) <= fast.spec.simulation.control_period_s + 1e-9
    for key in ("post_grasp_max_force_ratio", "post_grasp_max_torque_ratio"):
        assert rm.metrics[key] > 0.1  # a load worth comparing
        assert rb.metrics[key] == pytest.approx(rm.metrics[key], rel=0.05), key


def test_the_identification_is_fed_on_basilisk_as_on_mujoco():
    """[client.identification] on Basilisk: the estimator takes the wrist wrench from Basilisk's
    constraint forces (the compiled steps' through the loop's sum) at the MuJoCo mission's
    instants: as many samples, the model's switch, an estimate near the plant's client."""
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission

    sc = load_scenario("hard/uncertain_client", {"approach": {"duration_s": 6.0}})
    T = sc.approach_time + 4.0
    rb = run_basilisk_mission(sc, duration=T)
    rm = run_mission(sc, duration=T, loop="auto")
    assert rb.captured and rm.captured
    assert rb.metrics["capture_time_s"] == pytest.approx(rm.metrics["capture_time_s"], abs=1.5e-3)
    assert rm.metrics["client_id_samples"] > 100
    assert rb.metrics["client_id_samples"] == rm.metrics["client_id_samples"]
    assert rb.metrics["client_id_time_s"] is not None and rm.metrics["client_id_time_s"] is not None
    assert rb.metrics["client_id_mass_error_rel"] < 0.05 and rb.metrics["client_id_com_error_m"] < 0.02


def test_a_missed_capture_ends_at_the_same_instant_on_both_engines():
    """The capture window is one implementation (mission.CaptureWindow, checked in C++ by the
    compiled loop on either engine): with a tolerance no step can meet, both engines end the
    mission "no capture" at the same step past the deadline, with the same log."""
    from orbitgrasp import mission
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission

    sc = load_scenario("sim", {"approach": {"duration_s": 2.0}, "capture": {"position_tolerance_m": 1e-12, "window_s": 0.05}})
    calls = []
    check = mission.CaptureWindow.check

    def spy(self, plant, t, before_close=None):
        calls.append(type(plant).__name__)
        return check(self, plant, t, before_close)

    mission.CaptureWindow.check = spy
    try:
        rb = run_basilisk_mission(sc, duration=3.0)
        rm = run_mission(sc, duration=3.0, loop="auto")
    finally:
        mission.CaptureWindow.check = check
    assert rb.outcome == rm.outcome == "no capture"
    assert {"BasiliskPlant", "MujocoPlant"} <= set(calls)
    # the C++ window handed back only the step past the deadline (and the first step of the mission)
    assert calls.count("BasiliskPlant") == calls.count("MujocoPlant") == 2
    np.testing.assert_allclose(rb.log["t"], rm.log["t"], atol=1e-9)
    assert 2.04 < rb.log["t"][-1] <= 2.06  # (rows every 10 ms; the deadline at 2.05 s)


def test_the_message_traffic_in_place_is_swigs(sim):
    """The per-tick message traffic through the payloads' memory (plants/basilisk.py _InPlace)
    is active on this Basilisk and carries what SWIG's wrappers carry: the commands the actuators
    read, the state, the constraint forces."""
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    bp = build_basilisk_plant(sim)
    _initial(bp, sim)
    ip = bp._in_place
    assert ip.commands is not None and ip.state is not None
    u = np.linspace(-1.0, 2.0, 6 + bp.n + bp.r)
    bp.write_generalized(u)
    back = np.concatenate([bp._force_msg.read().force_S, bp._torque_msg.read().torque_S,
                           [m.read().input for m in bp._joint_msgs]])
    np.testing.assert_array_equal(back, u)
    bp.apply_zero()
    for _ in range(3):
        bp.step()
    assert bp._state_checked and bp._in_place.state is not None  # (the first tick compared it with SWIG's)
    d = bp.mirror.data
    q, v = d.qpos.copy(), d.qvel.copy()
    bp._read_state_swig(d)
    np.testing.assert_array_equal(d.qpos, q)
    np.testing.assert_array_equal(d.qvel, v)
    # the constraint forces: grasped at a perfect capture, pushed, the client block through both paths
    probe = build_plant(sim)
    R_E = probe.data.site_xmat[probe.ee_site].reshape(3, 3).copy()
    R_C = R_E @ sim.client.grasp_rotation.T
    p_C = probe.data.site_xpos[probe.ee_site] - R_C @ sim.client.grasp_translation
    bp = build_basilisk_plant(sim)
    _initial(bp, sim, R_C, p_C, np.zeros(6))
    bp.close_grasp()
    for _ in range(5):
        bp.apply(Command(np.array([20.0, 0.0, 0.0]), np.zeros(3), np.zeros(bp.n), np.zeros(bp.r)))
        bp.step()
    assert bp._in_place.reactions not in (None, False)
    cd = bp.mirror.client_dof
    swig = np.fromiter(bp._reactions_reader().constraintForces, float, bp._nv)[cd : cd + 6]
    assert np.abs(swig).max() > 1e-3  # (a wrench that is not zero)
    np.testing.assert_array_equal(bp.mirror.data.qfrc_constraint[cd : cd + 6], swig)


def test_the_swig_fallback_of_the_in_place_traffic_flies_the_same(sim):
    """Where a part of the in-place traffic does not check out the plant keeps SWIG's path: with
    every part switched to it, 0.1 s pushed through a perfect-capture grasp gives the same wrist
    wrenches, bit for bit."""
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    probe = build_plant(sim)
    R_C = probe.data.site_xmat[probe.ee_site].reshape(3, 3) @ sim.client.grasp_rotation.T
    p_C = probe.data.site_xpos[probe.ee_site] - R_C @ sim.client.grasp_translation
    wrenches = []
    for swig in (False, True):
        bp = build_basilisk_plant(sim)
        _initial(bp, sim, R_C, p_C, np.zeros(6))
        if swig:
            bp._in_place.commands = bp._in_place.state = bp._in_place.gravity_gradient = None
            bp._in_place.reactions = False
        bp.close_grasp()
        w = []
        for _ in range(100):
            m = bp.measure()
            w.append(m.wrist_wrench)
            bp.apply(Command(np.array([20.0, 0.0, 0.0]), np.zeros(3), -50.0 * (m.joint_positions - sim.q0_arm), np.zeros(bp.r)))
            bp.step()
        assert bool(bp._in_place.reactions) is not swig
        wrenches.append(np.array(w))
    assert np.abs(wrenches[1]).max() > 0.01
    np.testing.assert_array_equal(wrenches[0], wrenches[1])


def test_unsupported_settings_are_clear_errors(sim):
    from orbitgrasp.errors import ScenarioError
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission

    hard = load_scenario(bundled_scenario("hard/thruster_failure"))
    with pytest.raises(ScenarioError, match="faults.thruster_torque_axis_failed"):
        run_basilisk_mission(hard, duration=0.01)
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    plant = build_basilisk_plant(sim)
    with pytest.raises(RuntimeError, match="reset"):
        plant.step()
    _initial(plant, sim)
    with pytest.raises(RuntimeError, match="once"):
        _initial(plant, sim)


def test_mujoco_plant_is_untouched_by_the_mirror(sim):
    """The Basilisk plant's MuJoCo mirror is its own MujocoPlant (no shared state)."""
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    bp = build_basilisk_plant(sim)
    assert isinstance(bp.mirror, MujocoPlant)
    mp = build_plant(sim)
    assert bp.mirror.data is not mp.data


# ------------------------------------------------------------------------------------------------
# In orbit: point-mass gravity on every body (NBodyGravity), the free-falling frame W, and the
# gravity-gradient torque on every body


def _coast(plant, seconds):
    zero = _zero(plant.n, plant.r)
    for _ in range(int(round(seconds / plant.control_period))):
        plant.apply(zero)
        plant.step()


def test_in_orbit_the_client_follows_two_body_motion_in_the_free_falling_frame(sim):
    """SIM in a 500 km orbit, no commands for 1 s: the (free) client moves as the two-body
    integration of its initial inertial state; in W it departs from the no-gravity motion by the
    tidal drift only (micrometres, not the metres of free fall)."""
    from scipy.integrate import solve_ivp

    from orbitgrasp.orbit import OrbitSpec
    from orbitgrasp.plants.basilisk_mission import build_basilisk_plant

    orbit = OrbitSpec(altitude_m=500e3, inclination_deg=51.6, true_anomaly_deg=20.0)
    bo, bn = build_basilisk_plant(sim, orbit=orbit), build_basilisk_plant(sim)
    _initial(bo, sim)
    _initial(bn, sim)
    T = 1.0
    _coast(bo, T)
    _coast(bn, T)
    r0, v0 = orbit.state_vectors(0.0)
    c0 = np.concatenate([r0 + sim.client_position0, v0 + sim.client_rotation0 @ sim.client_twist0[:3]])
    mu = orbit.mu
    sol = solve_ivp(lambda t, y: np.concatenate([y[3:], -mu * y[:3] / np.linalg.norm(y[:3]) ** 3]), (0, T), c0,
                    rtol=1e-13, atol=1e-10, method="DOP853")
    expected_w = sol.y[:3, -1] - orbit.state_vectors(T)[0]
    got_w = bo.measure().client_position
    tidal = expected_w - bn.measure().client_position
    assert 1e-7 < np.linalg.norm(tidal) < 1e-4  # the effect being measured (m)
    np.testing.assert_allclose(got_w, expected_w, rtol=0, atol=0.01 * np.linalg.norm(tidal))


def test_in_orbit_the_gravity_gradient_torque_acts_on_the_servicer(sim):
    """With and without the gravity-gradient torques, 0.5 s: the difference of the total angular
    momentum (world axes) is the integral of the torques (the bodies' torques, N m s)."""
    from orbitgrasp.orbit import OrbitSpec
    from orbitgrasp.plants.basilisk import BasiliskPlant

    orbit = OrbitSpec(altitude_m=500e3, inclination_deg=51.6)
    plants = [BasiliskPlant(sim.servicer, sim.client, 1e-3, orbit=orbit, gravity_gradient=g) for g in (True, False)]
    for p in plants:
        _initial(p, sim)
    impulse = np.zeros(3)
    zero = _zero(sim.servicer.n, sim.servicer.r)
    for _ in range(500):
        impulse += plants[0].gg_torques.sum(axis=0) * 1e-3  # held over the coming step
        for p in plants:
            p.apply(zero)
            p.step()
    dL = plants[0].momentum()["angular"] - plants[1].momentum()["angular"]
    assert np.linalg.norm(impulse) > 1e-5  # (N m s: the base's 2e-4 N m over 0.5 s)
    np.testing.assert_allclose(dL, impulse, rtol=0, atol=0.01 * np.linalg.norm(impulse))


def test_a_basilisk_run_replays_and_reports_like_a_mujoco_run(sim, tmp_path):
    """A Basilisk result written with the run folder's writers (log, bodies, scene, metrics) gives
    the replay page and the summary of a MuJoCo run: every body of the scene has its poses."""
    from orbitgrasp.analysis.logio import read_log, write_log
    from orbitgrasp.viz.replay import write_replay
    from orbitgrasp.cli import run_meta
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission
    from orbitgrasp.runio import mark, write_json

    res = run_basilisk_mission(sim, duration=0.3, record_poses=True)
    write_log(tmp_path / "log.parquet", res.log, run_meta(sim, res.metrics, variant="basilisk"))
    write_log(tmp_path / "bodies.parquet", res.poses, {"scenario": sim.name, "what": "world poses of every body"})
    (tmp_path / "scene.xml").write_text(res.scene_xml)
    write_json(tmp_path / "snapshots.json", res.snapshots)
    write_json(tmp_path / "metrics.json", res.metrics)
    mark(tmp_path, "complete")
    page = write_replay(tmp_path)
    html = page.read_text()
    assert page.stat().st_size > 10_000 and "client" in html and f"link{sim.servicer.n}" in html
    log, meta = read_log(tmp_path / "log.parquet")
    assert meta["variant"] == "basilisk"
    np.testing.assert_allclose(log["t"], res.log["t"])
    np.testing.assert_allclose(log["ee_position_error_m"], res.log["ee_position_error_m"])
    assert {"base.p", "client.p", f"link{sim.servicer.n}.q"} <= set(res.poses)


def test_the_mission_flies_in_orbit(sim):
    """run_basilisk_mission with an orbit: the approach starts as without (the free-falling frame),
    and the metrics report the gravity-gradient torque (the base's, about 2e-4 N m at 500 km)."""
    from orbitgrasp.orbit import OrbitSpec
    from orbitgrasp.plants.basilisk_mission import run_basilisk_mission

    res = run_basilisk_mission(sim, duration=0.5, orbit=OrbitSpec(altitude_m=500e3, inclination_deg=51.6))
    assert 1e-5 < res.metrics["orbit_max_gravity_gradient_torque_Nm"] < 1e-2
    assert res.metrics["approach_max_ee_position_error_m"] < 1e-5
    assert np.all(np.isfinite(res.log["base_position"])) and np.abs(res.log["base_position"]).max() < 10.0  # W, not ECI


# ------------------------------------------------------------------------------------------------
# The engine from the scenario and the CLI, Vizard, impulses, campaigns


def test_the_cli_runs_on_basilisk_and_writes_the_same_files_and_a_vizard_file(tmp_path):
    """``orbitgrasp run sim --engine basilisk --vizard``: the run folder of a MuJoCo run (log,
    bodies, scene, metrics, figures, replay, report) and a non-empty Vizard file."""
    import json

    from orbitgrasp.cli import main

    out = tmp_path / "run"
    assert main(["run", "sim", "--engine", "basilisk", "--vizard", "--duration", "0.3", "--out", str(out),
                 "--no-progress"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"log.parquet", "bodies.parquet", "scene.xml", "metrics.json", "fig5_tasks.png", "replay.html",
            "report.html", "vizard.bin"} <= names
    viz = (out / "vizard.bin").read_bytes()
    assert len(viz) > 1000
    sim = load_scenario("sim")
    bodies = ["base", "client"] + [f"link{k + 1}" for k in range(sim.servicer.n)] + [w.name for w in sim.servicer.wheels]
    for name in bodies + ["CUBE", "CYLINDER"]:  # every body as a (child) spacecraft, its geoms as shapes
        assert name.encode() in viz, name
    m = json.loads((out / "metrics.json").read_text())
    assert m["engine"] == "basilisk" and m["mission_loop"] == "basilisk flight software"
    assert m["min_clearance_m"] is not None and m["min_clearance_m"] > 0.05  # measured (SIM: 0.178 m)
    # --vizard on the MuJoCo engine: a one-line error (exit 2), no run folder
    assert main(["run", "sim", "--vizard", "--duration", "0.1", "--out", str(tmp_path / "no"), "--no-progress"]) == 2
    assert not (tmp_path / "no").exists()


def test_the_engine_comes_from_the_scenario_and_orbit_needs_basilisk():
    from orbitgrasp.errors import ScenarioError
    from orbitgrasp.mission import run_mission

    leo = load_scenario("sim_leo")
    assert leo.spec.simulation.engine == "basilisk" and leo.spec.orbit.altitude_m == 500e3
    with pytest.raises(ScenarioError, match="orbit"):
        load_scenario("sim_leo", {"simulation": {"engine": "mujoco"}})
    res = run_mission(load_scenario("sim", {"simulation": {"engine": "basilisk"}}), duration=0.05)
    assert res.metrics["engine"] == "basilisk"
    with pytest.raises(ScenarioError, match="orbit"):
        run_mission(leo, duration=0.05, engine="mujoco")


def test_impulses_are_measured_on_basilisk_as_on_mujoco(sim):
    """The log's impulse columns on Basilisk (accumulated on the mirror): finite, and their sums
    over 1 s of the approach are the MuJoCo plant's within 1 %."""
    from orbitgrasp.mission import run_mission

    rb = run_mission(sim, duration=1.0, engine="basilisk")
    rm = run_mission(sim, duration=1.0, loop="python")
    for key in ("impulse_base_force", "impulse_angular_com", "impulse_joint", "impulse_wheel"):
        b, m = rb.log[key].sum(axis=0), rm.log[key].sum(axis=0)
        assert np.all(np.isfinite(rb.log[key])), key
        assert np.linalg.norm(m) > 1e-6, key  # an impulse worth comparing
        np.testing.assert_allclose(b, m, rtol=0, atol=0.01 * np.linalg.norm(m), err_msg=key)


def test_a_two_case_basilisk_campaign_on_the_pool(tmp_path):
    """``engine = "basilisk"`` in a campaign: each worker process builds its own simulation."""
    from orbitgrasp.studies.campaign import load_campaign, make_executor, run_campaign

    camp = tmp_path / "c.toml"
    camp.write_text('name = "bsk"\nscenario = "sim"\nengine = "basilisk"\nduration_s = 0.1\n'
                    "[vary]\ngain_scale = [0.9, 1.0]\n")
    ex, close = make_executor(None, 2)
    try:
        table = run_campaign(load_campaign(camp), tmp_path / "out", executor=ex)
    finally:
        close()
    assert [r["status"] for r in table] == ["ok", "ok"], [r.get("error") for r in table]
    assert {r["engine"] for r in table} == {"basilisk"}
    assert table[0]["approach_max_ee_position_error_m"] != table[1]["approach_max_ee_position_error_m"]
