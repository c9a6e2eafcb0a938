"""The compiled mission loop (orbitgrasp.fastloop, csrc/loop.hpp) flies the same mission as the
Python loop; its QP solver (daqp's C library) returns what daqp's Python module returns."""

from __future__ import annotations

import numpy as np
import pytest

from orbitgrasp import fastloop
from orbitgrasp.control import compiled
from orbitgrasp.control.qp import DenseQP
from orbitgrasp.mission import run_mission
from orbitgrasp.plants.mujoco import IMPULSE_COLUMNS
from orbitgrasp.scenario import bundled_scenario, load_scenario


def test_loop_is_built():
    """The core is built with its loop (setup.py fetched daqp's C sources): not a skip."""
    assert compiled.available() and compiled._core.HAS_LOOP


def _random_qp(rng, nx, nc, scale=1.0):
    A = rng.normal(size=(nx, nx))
    H = A @ A.T + 0.1 * np.eye(nx)
    g = rng.normal(size=nx) * scale
    C = rng.normal(size=(nc, nx))
    x0 = rng.normal(size=nx)
    c0 = C @ x0  # feasible around x0; some rows tight enough to bind
    w = rng.uniform(0.01, 1.0, size=nc)
    return H, g, C, c0 - w, c0 + w


@pytest.mark.parametrize("nx,nc", [(6, 7), (6, 13), (4, 7), (3, 3)])
def test_daqp_in_c_equals_daqp_from_python(nx, nc):
    """Same problems, same warm starts, one after the other (the warm start carries over): the
    same solutions (to rounding: daqp's wheel and this build come from different compilers, and
    daqp is compiled with -fassociative-math), flags and iteration counts; constraints met and
    some of them active."""
    rng = np.random.default_rng(nx * 100 + nc)
    py_qp, c_qp = DenseQP(nx, nc), compiled._core.DaqpQP(nx, nc)
    x_prev = np.zeros(nx)
    active, worst = 0, 0.0
    for trial in range(60):
        H, g, C, l, u = _random_qp(rng, nx, nc, scale=1.0 + 10 * (trial % 3))
        if trial % 10 == 9:  # infeasible: l > u on one row
            l, u = l.copy(), u.copy()
            l[0], u[0] = 1.0, -1.0
        x_py, ok_py, it_py = py_qp.solve(H, g, C, l, u)
        x_c, ok_c, it_c = c_qp.solve(H, g, C, l, u, x_prev)
        assert ok_c == ok_py and it_c == it_py
        err = float(np.max(np.abs(x_prev - py_qp.warm_start))) / max(1.0, float(np.max(np.abs(x_prev))))
        assert err <= 1e-12
        worst = max(worst, err)
        if ok_py:
            assert np.max(np.abs(x_c - x_py)) <= 1e-12 * max(1.0, float(np.max(np.abs(x_py))))
            Cx = C @ x_c
            assert np.all(Cx >= l - 1e-9) and np.all(Cx <= u + 1e-9)
            active += int(np.any(np.isclose(Cx, l, atol=1e-9) | np.isclose(Cx, u, atol=1e-9)))
    assert active > 10
    print(f"largest difference, relative: {worst:.1e}")


FLAGS = ("saturated", "force_qp_active", "torque_qp_active")


def _compare(a, b, rtol=1e-8, flips=0.002):
    """Two missions' logs, column by column (absolute tolerance scaled by the column); of the 0/1
    flags at most the fraction ``flips`` of the rows may differ."""
    assert a.outcome == b.outcome and a.captured == b.captured
    assert set(a.log) == set(b.log)
    for name in a.log:
        x, y = a.log[name], b.log[name]
        assert x.shape == y.shape, name
        if name in FLAGS:  # 0/1 at a threshold: a command equal to its limit to 1e-14 may flip
            assert np.mean(x != y) <= flips, name
            continue
        scale = max(float(np.max(np.abs(x))), 1e-12)
        err = float(np.max(np.abs(x - y))) if x.size else 0.0
        assert err <= rtol * scale + 1e-13, f"{name}: {err:.3e} (scale {scale:.3e})"


@pytest.fixture(scope="module")
def sim():
    return load_scenario("sim")


@pytest.mark.slow
def test_compiled_loop_flies_the_python_loop_mission(sim):
    """SIM through capture (t = 20 s) and 2.5 s of stabilization with both QPs binding: every
    log column, the capture and the counters agree; almost every step ran compiled."""
    a = run_mission(sim, duration=23.0, loop="python")
    b = run_mission(sim, duration=23.0, loop="compiled")
    assert a.captured and a.metrics["mission_loop"] == "python" and b.metrics["mission_loop"] == "compiled"
    assert b.metrics["compiled_loop_steps"] > 0.9 * 23000
    _compare(a, b)
    post = a.log["post_grasp"] > 0
    assert a.log["force_qp_active"][post].any() and a.log["torque_qp_active"][post].any()
    for key in ("force_qp_solves", "torque_qp_solves", "force_qp_failures", "torque_qp_failures",
                "controller_faults", "capture_time_s"):
        if key in a.metrics:
            assert a.metrics[key] == pytest.approx(b.metrics[key], rel=1e-9), key


@pytest.mark.slow
def test_an_infeasible_torque_qp_takes_its_fallback_in_the_compiled_loop(sim):
    """With 2 Nm wheels the torque QP is infeasible just after capture (docs/assumptions.md): the
    compiled loop applies the documented best-effort fallback itself (no step goes back to
    Python for it), with the Python loop's result and failure count."""
    sc = load_scenario("sim", {"servicer": {"wheels": {"torque_limit_Nm": 2.0}}})
    a = run_mission(sc, duration=21.5, loop="python")
    b = run_mission(sc, duration=21.5, loop="compiled")
    assert a.metrics["torque_qp_failures"] > 0
    assert b.metrics["torque_qp_failures"] == a.metrics["torque_qp_failures"]
    assert b.metrics["python_loop_steps"] <= 2
    post = a.log["post_grasp"] > 0
    assert not a.log["torque_qp_ok"][post].all()
    _compare(a, b)


@pytest.mark.slow
def test_wheel_speed_rows_and_a_client_rate_error_in_the_compiled_loop():
    """The hard cases with the torque QP's wheel-speed rows (infeasible for 0.26 s after capture:
    the fallback, in the compiled loop) and with a 10 % error of the measured client rate (no
    noise: the loop applies; the capture window and its hand-over reference run compiled until
    the deadline) fly the Python loop's missions."""
    ws = load_scenario(bundled_scenario("hard/wheel_saturation"))
    a, b = run_mission(ws, duration=21.0, loop="python"), run_mission(ws, duration=21.0, loop="compiled")
    assert a.metrics["torque_qp_failures"] > 100 and b.metrics["python_loop_steps"] <= 2
    assert b.metrics["torque_qp_failures"] == a.metrics["torque_qp_failures"]
    _compare(a, b)
    mg = load_scenario(bundled_scenario("hard/missed_grasp"))
    a, b = run_mission(mg, duration=26.0, loop="python"), run_mission(mg, duration=26.0, loop="compiled")
    assert a.outcome == "no capture" and b.metrics["python_loop_steps"] <= 2
    _compare(a, b)


@pytest.mark.slow
def test_compiled_loop_with_sensor_noise_and_delay_flies_the_python_loop_mission():
    """hard/noise (noise on every measured quantity, a one-step delay) through capture and 2 s
    of stabilization: the compiled loop applies the sensor model to the same rows of the seeded
    stream as the Python loop, so both fly the same mission; the noise is really there (the
    noise-free mission differs) and reproducible from the seed."""
    sc = load_scenario(bundled_scenario("hard/noise"))
    a = run_mission(sc, duration=22.0, loop="python")
    b = run_mission(sc, duration=22.0, loop="compiled")
    assert a.captured and b.metrics["mission_loop"] == "compiled"
    assert b.metrics["compiled_loop_steps"] > 0.9 * 22000
    # (the noisy thruster command sits on its limit more often just after capture: 7 of 2200
    # rows flip "saturated" with every column equal to 1e-10)
    _compare(a, b, flips=0.005)
    c = run_mission(sc, duration=22.0, loop="compiled")
    assert np.array_equal(b.log["q"], c.log["q"])  # the seed fixes the stream
    quiet = load_scenario("sim")
    d = run_mission(quiet, duration=2.0, loop="compiled")
    k = len(d.log["joint_torque"])
    assert np.max(np.abs(d.log["joint_torque"] - b.log["joint_torque"][:k])) > 1e-6


def test_sensor_model_rows_are_one_stream_whoever_draws_them():
    """SensorModel.reserve draws more rows without changing the stream: the rows taken one by
    one equal one draw of them all from the seed."""
    from orbitgrasp.sensing.noise import SensorModel

    spec = load_scenario(bundled_scenario("hard/noise")).spec.sensors
    m = SensorModel(spec, 7, 3)
    m.reserve(5)
    first = m.block[:5].copy()
    m.state[1] = 3
    m.reserve(5000)  # the 2 unused rows first, then new ones
    rest = m.block[:5000]
    ref = np.random.default_rng(spec.seed).standard_normal((5 + 4998, m.K))
    assert np.array_equal(first, ref[:5]) and np.array_equal(rest, ref[3 : 3 + 5000])


def test_loop_argument_is_checked(sim):
    with pytest.raises(ValueError, match="loop must be"):
        run_mission(sim, duration=0.01, loop="fast")


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_a_plant_diverging_inside_the_compiled_loop_ends_the_mission(sim, loop):
    """A plant step that leaves a non-finite state (here: the timestep spoiled at t = 1 s) ends
    the mission with outcome "plant diverged" and keeps the log, in either loop."""
    from orbitgrasp.mission import build_plant

    plant = build_plant(sim)

    def spoil(t, t_end):
        if t >= 1.0:
            plant.model.opt.timestep = float("nan")

    r = run_mission(sim, plant=plant, duration=2.0, progress=spoil, loop=loop)
    assert r.outcome == "plant diverged" and r.metrics["mission_loop"] == loop
    assert 0.9 <= r.log["t"][-1] <= 1.05 and np.all(np.isfinite(r.log["base_position"]))


@pytest.mark.parametrize("simulation", [{"physics_substeps": 2}, {"integrator": "Euler"},
                                        {"integrator": "implicitfast", "physics_substeps": 3}])
def test_compiled_loop_with_other_integrators_and_substeps(simulation):
    """The loop's MuJoCo calls (mj_step for Euler and implicitfast, RK4 stages otherwise) and its
    step times (one timestep per substep) follow the plant's settings."""
    sc = load_scenario("sim", {"simulation": simulation})
    a, b = run_mission(sc, duration=3.0, loop="python"), run_mission(sc, duration=3.0, loop="compiled")
    assert b.metrics["compiled_loop_steps"] == 2999
    _compare(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sim", "hard/pulsed_noise"])
def test_log_rows_written_inside_the_blocks_are_the_rows_of_blocks_that_end_at_them(name, monkeypatch):
    """The compiled loop's log rows inside a block (Loop.set_rows, CompiledLoop._write_rows)
    against the same mission whose blocks end at every row (the row then read from the plant and
    the controller by mission._record): the same log, to the bit but for the impulse sums (added
    in another order; the on/off thrusters' over other intervals); most rows came from inside a
    block. Through the capture window,
    the grasp and the first second after it (both QPs binding); with on/off thrusters, sensor
    noise and delay."""
    sc = load_scenario(name)
    written = []
    write = fastloop.CompiledLoop._write_rows

    def counting(self, rec, post, lever0=None):
        written.append(0 if self._row_data is None else len(self._row_data))
        return write(self, rec, post, lever0)

    monkeypatch.setattr(fastloop.CompiledLoop, "_write_rows", counting)
    a = run_mission(sc, duration=21.0, loop="compiled")
    init = fastloop.CompiledLoop.__init__

    def without_rows(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.rows_ok = False

    monkeypatch.setattr(fastloop.CompiledLoop, "__init__", without_rows)
    b = run_mission(sc, duration=21.0, loop="compiled")
    assert a.captured and b.captured and a.metrics["capture_time_s"] == b.metrics["capture_time_s"]
    assert sum(written) > 0.7 * len(a.log["t"])
    assert set(a.log) == set(b.log)
    impulses = set(IMPULSE_COLUMNS)
    assert impulses <= set(a.log)
    for k in a.log:
        if k in impulses:  # (sums in another order; on/off thrusters: the trapezoidal rule over other intervals)
            x, y = a.log[k], b.log[k]
            assert np.max(np.abs(x - y)) <= 1e-6 * np.max(np.abs(y)) + 1e-15, k
        else:
            assert np.array_equal(a.log[k], b.log[k], equal_nan=True), k
    for k, v in a.metrics.items():
        if k not in ("wall_time_s", "realtime_factor") and not isinstance(v, float):
            assert v == b.metrics[k], k
