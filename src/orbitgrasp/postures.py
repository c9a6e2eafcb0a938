"""The load-time posture checks: do the mission's key postures put two bodies inside each other?

A scenario places the base from the initial joint angles and the end-effector pose (the paper
gives no base pose), so an arm other than the one the numbers were made for can put the base box
inside the client without any other sign. :func:`check_postures` measures, in the plant's own
collision geometry (:mod:`orbitgrasp.model.mjcf`, ``mj_geomDistance`` over
:func:`orbitgrasp.plants.mujoco.collision_pairs`), three postures:

* ``initial``: the state at t = 0 (the plant's reset);
* ``grasp``: the grasp joint angles with the end effector on the grasp frame of the client at its
  predicted pose at the end of the approach (torque-free motion, :class:`ClientMotionPredictor`);
* ``post-grasp goal``: the post-grasp joint goal (``approach.safe_joint_angles_deg``, else the
  grasp posture) holding the client rigidly where the grasp left it.

A pair closer than ``contact.posture_min_clearance_m`` (default 0: overlapping) raises
:class:`~orbitgrasp.errors.ScenarioError` naming the posture, both bodies and the distance.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .errors import DescriptionError, ScenarioError
from .reference import ClientMotionPredictor
from .spatial import quat_xyzw_from_rotation


def _place(plant, R_b, p_b, q_arm, R_c, p_c) -> None:
    plant.set_configuration(R_b, p_b, q_arm, R_c, p_c)
    mujoco.mj_kinematics(plant.model, plant.data)
    plant.update_grasp_exemption()  # (the tool on the handle: the grasp pair is exempt)


def _ee_in_base(plant, q_arm) -> tuple[np.ndarray, np.ndarray]:
    """The end-effector site's pose in base axes at joint angles ``q_arm``."""
    _place(plant, np.eye(3), np.zeros(3), q_arm, np.eye(3), np.full(3, 100.0))
    d = plant.data
    return d.site_xmat[plant.ee_site].reshape(3, 3).copy(), d.site_xpos[plant.ee_site].copy()


def posture_clearances(scenario, plant=None) -> dict[str, list[tuple[float, str, str]]]:
    """Every colliding pair's signed distance (m, smallest first, with both bodies) in each of
    the three postures (see the module docstring)."""
    from .mission import build_plant

    plant = plant or build_plant(scenario)
    out = {"initial": plant.clearance_report()}
    c = scenario.client
    t_a = scenario.approach_time
    pred = ClientMotionPredictor(
        c.body.inertia, c.grasp_rotation, c.grasp_translation, 0.0, scenario.client_position0,
        quat_xyzw_from_rotation(scenario.client_rotation0), scenario.client_twist0, t_a + 1.0,
    )
    g, cl = pred.grasp(t_a), pred.client(t_a)
    # the client in the grasp frame (fixed by the grasp)
    R_gc = g.R.T @ cl.R
    p_gc = g.R.T @ (cl.p - g.p)
    R_be, p_be = _ee_in_base(plant, scenario.q_grasp)
    R_b = g.R @ R_be.T  # base such that the end effector is on the grasp frame
    p_b = g.p - R_b @ p_be
    _place(plant, R_b, p_b, scenario.q_grasp, cl.R, cl.p)
    out["grasp"] = plant.clearance_report()
    q_goal = scenario.q_safe if scenario.q_safe is not None else scenario.q_grasp
    R_be, p_be = _ee_in_base(plant, q_goal)
    R_e, p_e = R_b @ R_be, R_b @ p_be + p_b  # the base stays, the client moves with the hand
    _place(plant, R_b, p_b, q_goal, R_e @ R_gc, p_e + R_e @ p_gc)
    out["post-grasp goal"] = plant.clearance_report()
    plant.reset(scenario.base_rotation0, scenario.base_position0, scenario.q0_arm,
                scenario.client_rotation0, scenario.client_position0, scenario.client_twist0)
    return out


def check_postures(scenario) -> dict[str, tuple[float, str, str]]:
    """Raise :class:`~orbitgrasp.errors.ScenarioError` if a posture puts two bodies closer than
    ``contact.posture_min_clearance_m``; return each posture's closest pair."""
    limit = scenario.spec.contact.posture_min_clearance_m
    field = {"initial": "initial.joint_angles_deg", "grasp": "approach.grasp_joint_angles_deg",
             "post-grasp goal": "approach.safe_joint_angles_deg" if scenario.q_safe is not None
             else "approach.grasp_joint_angles_deg"}
    closest = {}
    try:
        clearances = posture_clearances(scenario)
    except DescriptionError as exc:  # the scene itself (e.g. a body below MuJoCo's floor)
        field_ = "client" if "'client'" in str(exc) else "servicer"
        raise ScenarioError(scenario.source, field_, f"a scene the plant can build: {exc}") from None
    for name, pairs in clearances.items():
        x, b1, b2 = pairs[0]
        closest[name] = pairs[0]
        if x < limit:
            what = f"{-x:.3f} m inside each other" if x < 0 else f"{x:.3f} m apart (limit {limit:g} m)"
            raise ScenarioError(scenario.source, field[name],
                                f"a posture without overlapping bodies: in the {name} posture {b1} and {b2} are {what}")
    return closest
