"""Shared fixtures: the bundled scenarios, their models, and random states."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from orbitgrasp.model import build_servicer_model
from orbitgrasp.model.description import ArmDescription, RigidBody, ServicerDescription, merge_bodies, orthogonal_wheels
from orbitgrasp.model.dynamics import ServicerDynamics
from orbitgrasp.model.pinocchio_model import attach_client
from orbitgrasp.scenario import load_scenario


@pytest.fixture(scope="session")
def sim():
    return load_scenario("sim")


@pytest.fixture(scope="session")
def hil():
    return load_scenario("hil")


def random_state(model, rng, speed=0.3):
    """A reproducible random (q, v): base anywhere, joints within +-1.5 rad, wheels anywhere."""
    quat = rng.normal(size=4)
    q = model.configuration(rng.normal(size=3), quat / np.linalg.norm(quat),
                            rng.uniform(-1.5, 1.5, size=model.n), rng.uniform(-3, 3, size=model.r))
    v = rng.normal(size=model.nv) * speed
    return q, v


def six_joint_servicer(scenario) -> ServicerDescription:
    """The HIL servicer with its arm cut after joint 6 (end effector on joint 6) and 3 wheels."""
    arm = scenario.servicer.arm
    j = list(arm.joints[:6])
    # a 2 kg capture tool on joint 6 (without one the wrist is too light for K_De at 1 kHz)
    tool = RigidBody(2.0, np.array([0.0, 0.0, 0.08]), np.diag([0.03, 0.03, 0.03]))
    j[5] = dataclasses.replace(j[5], body=merge_bodies(j[5].body, tool, np.eye(3), np.zeros(3)))
    j = tuple(j)
    cut = ArmDescription(joints=j, mount_body=arm.mount_body, ee_rotation=np.eye(3),
                         ee_translation=np.array([0.0, 0.0, 0.15]), source="lwr4[:6]")
    return dataclasses.replace(scenario.servicer, arm=cut, wheels=orthogonal_wheels(0.3, 4.0, 0.15, 0.08))


@pytest.fixture(scope="session")
def sim_run():
    """The bundled SIM mission flown once, whole (130 s), for every test that checks its outcome
    (tests/test_mission.py: Table III bounds, momentum; tests/test_plant_truth.py: clearance,
    rest, the momentum balance of its log). Read-only: a test must not change the result.

    Its users run on one xdist worker (the group :data:`SHARED_FLIGHT_GROUP`, set below), so
    the flight happens once per test run, not once per file that needs it."""
    from orbitgrasp.mission import run_mission

    return run_mission(load_scenario("sim"))


SHARED_FLIGHT_GROUP = "sim_mission"


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Distribution under ``--dist loadgroup`` (pyproject): every test goes to a worker with the
    rest of its file (as ``loadfile``: module fixtures are computed once), except that the users
    of the session fixture ``sim_run`` form one group, so the 130 s mission is flown once."""
    # an xdist worker runs with dist = "no" and loadgroup = True; without xdist (e.g. tools/mutation.py)
    # there is nothing to group
    if not (getattr(config.option, "loadgroup", False) or getattr(config.option, "dist", None) == "loadgroup"):
        return
    for item in items:
        if any(m.name == "xdist_group" for m in item.iter_markers()):
            continue
        group = SHARED_FLIGHT_GROUP if "sim_run" in getattr(item, "fixturenames", ()) else item.path.name
        item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def sim_models(sim):
    """Servicer model, combined model with the client attached, client model (SIM)."""
    sm = build_servicer_model(sim.servicer)
    ee_T_client = pin.SE3(np.eye(3), np.array([0.05, -0.02, 1.0]))
    sc = attach_client(sm, sim.client, ee_T_client)
    return sm, sc, ee_T_client


def evaluate(model, q, v):
    return ServicerDynamics(model).evaluate(q, v)
