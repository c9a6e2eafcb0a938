"""On/off thrusters for the servicer base: layouts as data, allocation, attainable set, modulation.

The paper flies a continuous base wrench (its future work: "discretized thrust control on the
servicer base"). This package is the foundation of that extension::

    from orbitgrasp.actuation import load_layout, ThrusterAllocator, PulseModulator
    layout = load_layout("sim")                       # 16 thrusters in four pods (data/thrusters/sim.toml)
    alloc = ThrusterAllocator(layout)
    a = alloc.allocate(cmd.base_force, cmd.base_torque)   # a.forces in [0, f_max], a.wrench = B a.forces
    mod = PulseModulator.for_layout(layout)
    on_times = mod.step(a.forces)                     # once per valve period: 0 or [t_min, T] each
    box = layout_torque_box(layout)                   # thruster-torque bounds for eq. (25)

* :mod:`.thrusters` -- the layout (positions, directions, f_max, t_min, valve period, Isp), the
  wrench map ``B`` and the refusal of layouts that cannot produce some direction;
* :mod:`.attainable` -- the attainable wrench set (LPs): authority per axis, torque boxes;
* :mod:`.allocation` -- wrench -> thrusts (daqp QPs: the wrench first, then propellant);
* :mod:`.modulation` -- thrusts -> valve on-times (Schmitt deadband, remainder tracking);
* :mod:`.pulsed` -- the mission's valve periods and pulse metrics; :mod:`.dump` -- the
  post-grasp momentum dump (planned on-times against the stack's estimated linear momentum).
"""

from __future__ import annotations

import numpy as np

from .allocation import Allocation, ThrusterAllocator
from .attainable import attainable_torque_box, axis_authority, max_scale
from .modulation import PulseModulator, SchmittTrigger
from .thrusters import LayoutSpec, ThrusterEntry, ThrusterLayout, build_layout, check_layout, load_layout, parse_layout


def layout_torque_box(layout: ThrusterLayout, force_box=None, shape=None) -> np.ndarray:
    """Thruster-torque half-widths (N m, base axes) the layout can always produce, with any force
    in ``force_box`` (N) at the same time: :func:`.attainable.attainable_torque_box` on its ``B``."""
    return attainable_torque_box(layout.B, layout.max_force, force_box, shape)


__all__ = [
    "Allocation",
    "LayoutSpec",
    "PulseModulator",
    "SchmittTrigger",
    "ThrusterAllocator",
    "ThrusterEntry",
    "ThrusterLayout",
    "attainable_torque_box",
    "axis_authority",
    "build_layout",
    "check_layout",
    "layout_torque_box",
    "load_layout",
    "max_scale",
    "parse_layout",
]
