"""The post-grasp momentum dump of on/off thrusters (actuation/dump.py): the on-time plans, the
measure / fire states against a stack whose momentum the test keeps, the wiring into
PulsedThrusters and the scenario, and the controller's stack momentum. (The shipped scenario's
joint settling with the dump: tests/test_thrusters_mission.py.)"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from orbitgrasp.actuation.dump import MomentumDump, plan_on_times
from orbitgrasp.actuation.pulsed import PulsedThrusters
from orbitgrasp.errors import ScenarioError
from orbitgrasp.scenario import load_scenario
from orbitgrasp.spatial import rotation_from_quat_xyzw

DT = 0.001


@pytest.fixture(scope="module")
def layout():
    return load_scenario("sim_pulsed").thruster_layout  # 16 x 22 N, 50 ms period, 10 ms minimum on-time


def _rounding_bound(lay) -> np.ndarray:
    """Per wrench row: what rounding each on-time to the nearest DT can move the impulse by."""
    return np.abs(lay.B * lay.max_force) @ np.full(lay.count, DT / 2) + 1e-9


def _check_on_times(lay, tau):
    assert tau.shape == (lay.count,)
    on = tau > 0
    assert np.all(tau[on] >= lay.min_on_time[on] - 1e-12) and np.all(tau <= lay.valve_period + 1e-12)
    assert np.allclose(tau / DT, np.rint(tau / DT), atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_a_plan_flies_the_impulse_up_to_the_rounding_with_valid_on_times(layout, seed):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1.5, 1.5, 3)
    for size in (0.01, 0.05, 0.2, 0.6):  # N s: from a twentieth of the 0.22 N s impulse bit to a few
        J = rng.normal(size=3)
        J *= size / np.linalg.norm(J)
        w = np.concatenate([J, np.cross(c, J)])
        tau = plan_on_times(layout, w, DT)
        assert tau is not None
        _check_on_times(layout, tau)
        realized = layout.B @ (layout.max_force * tau)
        assert np.all(np.abs(realized - w) <= _rounding_bound(layout))


def test_an_impulse_below_the_impulse_bit_is_flown_by_opposing_pulses(layout):
    """0.02 N s along x: a tenth of one thruster's minimum impulse bit. One period of the plain
    modulator would fire nothing or a whole bit; the plan fires opposing bits that differ by it."""
    w = np.array([0.02, 0, 0, 0, 0, 0])
    tau = plan_on_times(layout, w, DT)
    realized = layout.B @ (layout.max_force * tau)
    assert abs(realized[0] - 0.02) <= 0.5 * 22.0 * DT * np.count_nonzero(tau)
    push = layout.directions[:, 0] * layout.max_force * tau
    assert push[push > 0].sum() >= 0.22 - 1e-9 and push[push < 0].sum() <= -0.2  # both ways
    # a large impulse needs no opposing pulse: nothing fires against it
    tau = plan_on_times(layout, np.array([0, 0, 1.5, 0, 0, 0]), DT)
    assert np.all(layout.directions[tau > 0, 2] > 0.5)


class Stack:
    """A coasting stack for the dump: its momentum changes only by the thrusters' impulse."""

    def __init__(self, p, R, c, noise=0.0, seed=0):
        self.p, self.R, self.c, self.noise = np.asarray(p, float), R, np.asarray(c, float), noise
        self.rng = np.random.default_rng(seed)
        self.L = np.zeros(3)  # angular impulse about the centre of mass (world axes)
        self.reads = 0

    def __call__(self):
        self.reads += 1
        return self.p + self.noise * self.rng.normal(size=3), self.R, self.c

    def fire(self, lay, tau):
        w = lay.B @ (lay.max_force * tau)  # base axes, about the base origin
        self.p = self.p + self.R @ w[:3]
        self.L = self.L + self.R @ (w[3:] - np.cross(self.c, w[:3]))


def _fly(dump, stack, lay, periods=400):
    fired = []
    for j in range(periods):
        tau = dump.period(j * lay.valve_period, stack) if dump.active else None
        if tau is not None:
            _check_on_times(lay, tau)
            stack.fire(lay, tau)
            fired.append(tau)
    return fired


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_the_dump_removes_the_momentum_without_turning_the_stack(layout, noise):
    R = rotation_from_quat_xyzw(np.array([0.1, -0.3, 0.2, 0.9]) / np.linalg.norm([0.1, -0.3, 0.2, 0.9]))
    stack = Stack([0.4, -0.3, 1.1], R, [0.3, 1.2, 0.9], noise)  # ~1.2 N s, sim_pulsed's transient
    dump = MomentumDump(layout, DT, [15.0, 15.0, 15.0])
    assert dump.tolerance == pytest.approx(2 * 22.0 * DT) and dump.n_avg == 20
    dump.start(0.0)
    fired = _fly(dump, stack, layout)
    assert dump.state == "done" and 1 <= dump.fired <= 2 and not dump.failed
    assert np.linalg.norm(stack.p) <= dump.tolerance + 3 * noise  # (the estimate is a mean of 20 reads)
    assert dump.estimates[-1][1] <= dump.tolerance
    # the angular momentum about the centre of mass: only the rounding
    assert np.linalg.norm(stack.L) <= 2 * np.linalg.norm(_rounding_bound(layout)) * len(fired)
    # each period's mean thruster torque within half of eq. (25)'s box (plus one rounding)
    for tau in fired:
        torque = (layout.B @ (layout.max_force * tau))[3:] / layout.valve_period
        assert np.all(np.abs(torque) <= 7.5 + _rounding_bound(layout)[3:] / layout.valve_period)
    # nothing is read after the dump
    reads = stack.reads
    _fly(dump, stack, layout, 50)
    assert stack.reads == reads and dump.metrics()["thruster_dump_rounds"] == dump.fired


def test_the_dump_does_not_fire_below_its_tolerance_and_averages_before_it_fires(layout):
    stack = Stack([0.03, 0, 0], np.eye(3), [0, 1, 1])
    dump = MomentumDump(layout, DT, [15.0] * 3)
    dump.start(0.0)
    assert _fly(dump, stack, layout) == [] and dump.fired == 0 and stack.reads == dump.n_avg
    stack = Stack([1.0, 0, 0], np.eye(3), [0, 1, 1])
    dump = MomentumDump(layout, DT, [15.0] * 3)
    dump.start(0.0)
    for j in range(dump.n_avg - 1):
        assert dump.period(j * 0.05, stack) is None
    dump.restart_measurement()  # (a pulse of the hold-off: the mean starts again)
    for j in range(dump.n_avg - 1):
        assert dump.period(j * 0.05, stack) is None
    assert dump.period(1.0, stack) is not None and dump.state == "fire"


def test_the_rounds_are_limited(layout):
    """A stack whose momentum the thrusters do not change (a wrong model): the dump gives up."""
    class Deaf(Stack):
        def fire(self, lay, tau):
            pass

    stack = Deaf([1.0, 0.5, 0], np.eye(3), [0, 1, 1])
    dump = MomentumDump(layout, DT, [15.0] * 3, rounds=3)
    dump.start(0.0)
    _fly(dump, stack, layout)
    assert dump.state == "done" and dump.fired == 3 and dump.estimates[-1][1] > 1.0


def test_pulsed_thrusters_begin_the_dump_with_the_hold_off(layout):
    p = PulsedThrusters(layout, DT, 0.1)
    p.set_hold_off(0, 0.5, 0.5)
    p.set_dump([15.0] * 3)
    stack = Stack([0.0, 0.0, 0.8], np.eye(3), [0.2, 1.0, 0.8])
    k, P = 0, p.P
    while p.hold_off_time is None:
        assert not p.needs_stack
        p.new_period(k, k * DT, np.zeros(3), np.zeros(3), stack)
        k += P
    assert p.hold_off_time == pytest.approx(0.5) and p.needs_stack
    fired = 0
    while p.needs_stack:
        u = p.new_period(k, k * DT, np.array([3.0, 0, 0]), np.zeros(3), stack)  # (below the hold-off's 11 N)
        tau = p.periods[-1][4]
        if tau.any():
            fired += 1
            stack.fire(layout, tau)
            assert np.allclose(p.periods[-1][1], p.periods[-1][2])  # (the plan is the period's command)
            assert np.array_equal(u, np.where(tau > 0, layout.max_force, 0.0))
        k += P
    assert fired >= 1 and np.linalg.norm(stack.p) <= p.dump.tolerance
    m = p.metrics(k * DT)
    assert m["thruster_dump_rounds"] >= 1 and m["thruster_dump_residual_Ns"] <= p.dump.tolerance
    assert m["thruster_dump_end_s"] > m["thruster_hold_off_time_s"]
    # after it the hold-off alone: the 3 N command fires nothing, a large one fires
    assert not p.new_period(k, k * DT, np.array([3.0, 0, 0]), np.zeros(3), None).any()
    assert p.new_period(k + P, (k + P) * DT, np.array([40.0, 0, 0]), np.zeros(3), None).any()


def test_the_dump_needs_the_hold_off_and_pulsed_thrusters():
    s = load_scenario("sim_pulsed")
    assert s.spec.servicer.thrusters.post_grasp_momentum_dump
    with pytest.raises(ScenarioError, match="needs post_grasp_hold_off_s"):
        load_scenario("sim_pulsed", {"servicer": {"thrusters": {"post_grasp_hold_off_s": None, "post_grasp_hold_off_fraction": None}}})
    with pytest.raises(ScenarioError, match="the dump are for model = 'pulsed'"):
        load_scenario("sim", {"servicer": {"thrusters": {"post_grasp_momentum_dump": True}}})


def test_the_controllers_stack_momentum_is_mass_times_velocity_for_a_translating_servicer():
    from orbitgrasp.control.unified import UnifiedController
    from orbitgrasp.mission import build_plant

    sc = load_scenario("sim")
    ctrl = UnifiedController.from_scenario(sc)
    m = build_plant(sc).measure()
    v = np.array([0.01, -0.02, 0.005])  # base axes
    m = dataclasses.replace(m, base_twist=np.concatenate([v, np.zeros(3)]), joint_velocities=np.zeros(ctrl.n),
                            wheel_velocities=np.full(ctrl.r, 50.0))  # (spinning wheels carry no linear momentum)
    p, R, c = ctrl.stack_momentum(m)
    d = ctrl.servicer_desc
    mass = (d.base.body.mass + sum(j.body.mass for j in d.arm.joints) + sum(w.mass for w in d.wheels)
            + (d.arm.mount_body.mass if d.arm.mount_body is not None else 0.0))
    assert np.allclose(R, rotation_from_quat_xyzw(m.base_quaternion))
    assert np.allclose(p, mass * (R @ v), rtol=1e-9)
    # a turning base: the centre of mass moves by w x c (base axes)
    w = np.array([0.0, 0.0, 0.02])
    m = dataclasses.replace(m, base_twist=np.concatenate([np.zeros(3), w]))
    p2, _, c2 = ctrl.stack_momentum(m)
    assert np.allclose(c2, c) and np.allclose(p2, mass * (R @ np.cross(w, c)), rtol=1e-9)
