"""Exception types of orbitgrasp.

Every error a user can provoke with bad input derives from :class:`OrbitgraspError`, so that the
command line can print one readable line and exit with status 2 instead of a traceback.
"""

from __future__ import annotations


class OrbitgraspError(Exception):
    """Base class of all errors raised on purpose by orbitgrasp."""


class ScenarioError(OrbitgraspError):
    """A scenario or campaign file is malformed or physically impossible.

    Attributes:
        source: the file (or ``"<string>"``) the data came from.
        field: dotted path of the offending field, e.g. ``"client.mass_kg"``.
        expected: what the field should have held.
    """

    def __init__(self, source: str, field: str, expected: str):
        self.source = str(source)
        self.field = field
        self.expected = expected
        where = f"{self.source}: {field}" if field else self.source
        super().__init__(f"{where}: {expected}")


class DescriptionError(OrbitgraspError):
    """A robot description (arm file, base, wheels, client) is invalid."""


class ControllerInputError(OrbitgraspError):
    """A measurement handed to the controller is malformed (wrong size, NaN, non-unit quaternion)."""


class OutputExistsError(OrbitgraspError):
    """An output folder exists and ``--force`` was not given."""


class GainError(OrbitgraspError):
    """Gains that cannot work, e.g. damping too stiff for the control period (see
    :func:`orbitgrasp.control.unified.check_sampling_stability`)."""
