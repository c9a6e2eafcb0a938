"""The compiled path of the controller: a thin wrapper around ``orbitgrasp._core`` (csrc/core.hpp).

The C++ core evaluates the same equations as the numpy reference path (coordinates.py: eqs. 7
to 10 and 23; decoupling.py: eqs. 11 to 14; law.py: eq. 15; model/dynamics.py: eqs. 4, 5 and
19; the problem data of qp.py: eqs. 19 to 25) on preallocated workspaces, with the rigid-body
terms from Pinocchio's own algorithms called from C++ on a joint-by-joint copy of the Python
model (:func:`model_spec`). It never forms ``mu`` in full: ``F'`` and ``Gamma`` need only its
block diagonal ``mu_bar`` and products with vectors (``mu v_N = J_N^-T (M dJ_N^-1/dt + C J_N^-1)
v_N``). In ``UnifiedController.step`` the QPs are solved by the same
:class:`~orbitgrasp.control.qp.DenseQP` as the reference path, so fallbacks and counters are
shared; the compiled mission loop (:mod:`orbitgrasp.fastloop`) solves them with daqp's C library
from the same warm-start buffers and hands a failed torque QP back to them.

``UnifiedController(..., config.core)``: ``"compiled"`` (raise if the core is missing),
``"reference"`` (numpy), ``"auto"`` (the default: compiled if built, else reference with a logged
warning). ``tests/test_compiled.py`` checks that both give the same ``Gamma`` (1e-10 relative)
on the same states in both phases.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

try:  # (after pinocchio: the core links the libpinocchio_default that import loaded)
    from .. import _core

    UNAVAILABLE_REASON = None
except ImportError as _exc:  # installed with ORBITGRASP_NO_CORE=1, or a core that does not load
    _core = None
    UNAVAILABLE_REASON = f"{type(_exc).__name__}: {_exc}"

# joint kinds understood by the core (csrc/core.hpp, Terms::build)
_KINDS = {"JointModelFreeFlyer": 0, "JointModelRevoluteUnaligned": 1, "JointModelRZ": 2}


class CoreUnavailableError(ImportError):
    """The compiled core was not built (see setup.py); use ``core = "reference"``."""


def available() -> bool:
    """True if ``orbitgrasp._core`` was built and imports (else ``UNAVAILABLE_REASON`` says why)."""
    return _core is not None


def model_spec(model: pin.Model, frame_id: int) -> tuple[list, int, np.ndarray, np.ndarray]:
    """A Pinocchio model as the core's joint list: ``(kind, parent, axis, R, p, mass, lever, I)``
    per joint (placement in the parent joint's frame, the joint's whole rigid inertia), and the
    frame whose Jacobian the controller needs (parent joint, rotation, translation)."""
    joints = []
    for i in range(1, model.njoints):
        jm = model.joints[i]
        name = jm.shortname()
        if name not in _KINDS:
            raise ValueError(f"joint {model.names[i]!r}: {name} is not supported by the compiled core")
        axis = np.asarray(jm.extract().axis, float) if name == "JointModelRevoluteUnaligned" else np.zeros(3)
        X, I = model.jointPlacements[i], model.inertias[i]
        joints.append((_KINDS[name], int(model.parents[i]), axis, np.array(X.rotation), np.array(X.translation),
                       float(I.mass), np.array(I.lever), np.array(I.inertia)))
    f = model.frames[frame_id]
    return joints, int(f.parentJoint), np.array(f.placement.rotation), np.array(f.placement.translation)


def new_core(servicer_model: pin.Model, ee_frame: int, n: int, r: int):
    """A core for a servicer with ``n`` joints and ``r`` wheels (its approach model set)."""
    if _core is None:
        raise CoreUnavailableError(f"orbitgrasp._core is not available ({UNAVAILABLE_REASON}); installed with "
                                   "ORBITGRASP_NO_CORE=1? Reinstall with a C++ compiler (README, Install)")
    core = _core.Core(n, r)
    core.set_servicer(*model_spec(servicer_model, ee_frame))
    return core


def set_post_grasp(core, combined: pin.Model, ee_frame: int, client: pin.Model, grasp_frame: int,
                   ee_T_client: pin.SE3) -> None:
    """Give the core the post-grasp models: the combined tree of eq. (6) and the client."""
    core.set_combined(*model_spec(combined, ee_frame))
    core.set_client(*model_spec(client, grasp_frame), np.array(ee_T_client.rotation), np.array(ee_T_client.translation))
