"""Orbital environment of the mission: the orbit of the servicer (:mod:`.config`, the scenario's
``[orbit]`` table), the gravity-gradient torque on a rigid body (:mod:`.gravity_gradient`) and the
Clohessy-Wiltshire (Hill) relative translation of a client near the servicer
(:mod:`.relative_motion`). SI units throughout."""

from .config import CENTRAL_BODIES, OrbitSpec
from .gravity_gradient import gravity_gradient_torque
from .relative_motion import CWRelativeMotion, cw_propagate, cw_state_transition, hill_frame, mean_motion, relative_state_hill

__all__ = [
    "CENTRAL_BODIES", "CWRelativeMotion", "OrbitSpec", "gravity_gradient_torque", "cw_propagate", "cw_state_transition", "hill_frame",
    "mean_motion", "relative_state_hill",
]
