"""Actuators that are not ideal ([actuators], actuation/nonideal.py) in the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbitgrasp.actuation.nonideal import ActuatorSpec, CommandPath
from orbitgrasp.errors import ScenarioError
from orbitgrasp.mission import build_plant
from orbitgrasp.ports import Command
from orbitgrasp.scenario import load_scenario


def test_absent_tables_are_the_ideal_actuator():
    sc = load_scenario("sim")
    assert sc.spec.actuators == ActuatorSpec() and not sc.spec.actuators.in_apply
    plant = build_plant(sc)
    assert plant.command_path is None
    assert np.all(plant.model.dof_frictionloss == 0) and np.all(plant.model.dof_damping == 0)
    with pytest.raises(ScenarioError, match="bandwidth_hz"):
        load_scenario("sim", overrides={"actuators": {"joint_torque_lag": {"bandwidth_hz": -1.0}}})


def test_the_torque_lag_is_a_first_order_step_response_and_the_plant_applies_it():
    sc = load_scenario("sim", overrides={"actuators": {"joint_torque_lag": {"bandwidth_hz": 20.0}}})
    plant = build_plant(sc)
    n, r, dt = plant.n, plant.r, sc.spec.simulation.control_period_s
    cmd = Command(np.zeros(3), np.zeros(3), np.full(n, 2.0), np.zeros(r))
    alpha = 1.0 - math.exp(-2.0 * math.pi * 20.0 * dt)
    for k in range(1, 30):
        plant.apply(cmd)
        assert np.allclose(plant.applied.joint_torques, 2.0 * (1.0 - (1.0 - alpha) ** k), rtol=1e-12)
        plant.step()
    assert not plant.saturated  # the lag is not a saturation
    # the time constant: 63 % after 1 / (2 pi f_b)
    k63 = math.ceil(1.0 / (2.0 * math.pi * 20.0) / dt)
    assert abs((1 - (1 - alpha) ** k63) - (1 - math.exp(-1))) < 0.05


def test_thruster_error_ripple_and_friction():
    spec = ActuatorSpec.model_validate({"thruster_error": {}, "wheel_ripple": {"amplitude_fraction": 0.05}, "seed": 3})
    path = CommandPath(spec, 7, 4, 1e-3)
    a = np.concatenate([[10.0, 0, 0], [0, 5.0, 0], np.zeros(7), np.ones(4)])
    out = path(a, np.zeros(4))
    f = out[0:3]
    assert abs(np.linalg.norm(f) / 10.0 - 1.0) < 0.1 and 0 < math.degrees(math.acos(f[0] / np.linalg.norm(f))) < 5
    assert np.array_equal(out, CommandPath(spec, 7, 4, 1e-3)(a, np.zeros(4)))  # drawn once from the seed
    th = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    rip = np.array([path(a, np.full(4, x))[-1] for x in th])
    assert abs(rip.mean() - 1.0) < 1e-9 and abs(rip.max() - 1.05) < 1e-3  # zero-mean, of its amplitude
    sc = load_scenario("sim", overrides={"actuators": {"joint_friction": {}, "wheel_friction": {"coulomb_Nm": 0.03}}})
    plant = build_plant(sc)
    assert np.allclose(plant.model.dof_frictionloss[plant.arm_dof], 0.001 * np.asarray(plant.joint_torque_limit))
    assert np.allclose(plant.model.dof_frictionloss[plant.wheel_dof], 0.03)
    assert np.allclose(plant.model.dof_damping[plant.arm_dof], 0.1)
    # Coulomb friction holds a joint against a torque below it (MuJoCo's friction constraint is
    # soft: it creeps, but far less than the free joint)
    def moved(p):
        q0 = p.measure().joint_positions
        small = np.zeros(p.n)
        small[-1] = 0.5 * 0.001 * p.joint_torque_limit[-1]
        for _ in range(200):
            p.apply(Command(np.zeros(3), np.zeros(3), small, np.zeros(p.r)))
            p.step()
        return abs(p.measure().joint_positions[-1] - q0[-1])

    assert moved(plant) < 0.1 * moved(build_plant(load_scenario("sim")))
