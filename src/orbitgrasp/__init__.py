"""orbitgrasp: unified control of an orbital manipulator for the approach and grasping of a
free-floating satellite (Vijayan, De Stefano, Dietrich, Ott).

The public API::

    from orbitgrasp import load_scenario, UnifiedController, initial_measurement
    scenario = load_scenario("sim")                 # or a path to a TOML file
    ctrl = UnifiedController.from_scenario(scenario)
    cmd = ctrl.step(initial_measurement(scenario))  # then once per control period (1 kHz)

``orbitgrasp.mission.run_mission(scenario)`` flies the mission in MuJoCo.
"""

from .control.unified import ControllerConfig, PhaseGains, UnifiedController
from .ports import Command, Measurement
from .errors import ControllerInputError, DescriptionError, OrbitgraspError, ScenarioError
from .initial import initial_measurement
from .scenario import Scenario, load_scenario

__version__ = "0.1.0"

__all__ = [
    "Command",
    "ControllerConfig",
    "ControllerInputError",
    "DescriptionError",
    "Measurement",
    "OrbitgraspError",
    "PhaseGains",
    "Scenario",
    "ScenarioError",
    "UnifiedController",
    "initial_measurement",
    "load_scenario",
]
