"""Plants: the simulated servicer and client the mission loop drives.

:mod:`~orbitgrasp.plants.interface` states what the mission loop needs of a plant (the
:class:`~orbitgrasp.plants.interface.Plant` protocol). Implementations:

* :class:`orbitgrasp.plants.mujoco.MujocoPlant` -- MuJoCo, stepped by orbitgrasp (the default engine);
* :class:`orbitgrasp.plants.basilisk.BasiliskPlant` -- Basilisk's ``MJScene`` (optional extra
  ``basilisk``; imported on demand, so this package imports without Basilisk).
"""

from .interface import Plant

__all__ = ["Plant"]
