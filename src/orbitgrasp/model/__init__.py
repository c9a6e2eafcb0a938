"""Rigid-body model of the servicer and the client (paper Sec. II, eqs. 1 to 6).

* :mod:`~orbitgrasp.model.description`: the hardware as data (base, arm, wheels, tool, client).
* :mod:`~orbitgrasp.model.pinocchio_model`: the controller's Pinocchio models built from it.
* :mod:`~orbitgrasp.model.dynamics`: M, C, J_e, dJ_e/dt, client terms, eqs. (5) and (6).
* :mod:`~orbitgrasp.model.mjcf`: the plant's MuJoCo scene built from the same description.
"""

from .description import (
    ArmDescription,
    ArmJoint,
    BaseDescription,
    ClientDescription,
    RigidBody,
    ServicerDescription,
    WheelDescription,
    load_arm,
    pyramid_wheels,
    orthogonal_wheels,
)
from .pinocchio_model import ServicerModel, build_servicer_model, build_client_model

__all__ = [
    "ArmDescription",
    "ArmJoint",
    "BaseDescription",
    "ClientDescription",
    "RigidBody",
    "ServicerDescription",
    "WheelDescription",
    "load_arm",
    "pyramid_wheels",
    "orthogonal_wheels",
    "ServicerModel",
    "build_servicer_model",
    "build_client_model",
]
