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
        self.source = _printable(str(source))
        self.field = _printable(field)
        self.expected = _printable(expected)
        where = f"{self.source}: {self.field}" if self.field else self.source
        super().__init__(f"{where}: {self.expected}")


def _printable(text: str) -> str:
    """One line: control characters (a newline in a key, say) shown escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class DescriptionError(OrbitgraspError):
    """A robot description (arm file, base, wheels, client) is invalid."""


class ControllerInputError(OrbitgraspError):
    """A measurement handed to the controller is malformed (wrong size, NaN, non-unit quaternion)."""


class OutputExistsError(OrbitgraspError):
    """An output folder exists and ``--force`` was not given."""


class GainError(OrbitgraspError):
    """Gains that cannot work, e.g. damping too stiff for the control period (see
    :func:`orbitgrasp.control.unified.check_sampling_stability`)."""


class PlantDivergedError(OrbitgraspError):
    """The simulated plant's state is no longer finite (a command or time step it cannot take)."""


class LoopUnavailableError(OrbitgraspError):
    """``run_mission(loop="compiled")`` (``orbitgrasp run --loop compiled``) was asked for, but the
    compiled mission loop does not apply to this mission (the message says why)."""


class ThrusterLayoutError(ScenarioError):
    """A thruster layout that cannot fly the base: some force or torque direction lies outside
    the positive span of its wrench map (:func:`orbitgrasp.actuation.thrusters.check_layout`),
    or its entries disagree (e.g. two valve periods).

    Attributes (besides :class:`ScenarioError`'s): ``direction``, the unit wrench
    ``[f; tau]`` (base axes) the layout cannot produce, or None; ``axis``, its name (``"+fx"``,
    ``"-tau_z"``, ...), or ``""``.
    """

    def __init__(self, source: str, field: str, expected: str, direction=None, axis: str = ""):
        super().__init__(source, field, expected)
        self.direction = direction
        self.axis = axis


class ThrusterCommandError(OrbitgraspError):
    """A command handed to the thruster allocation or modulation is malformed (wrong size, NaN or
    inf, a thruster force outside ``[0, f_max]``)."""

class SensorInputError(OrbitgraspError):
    """A true signal handed to a sensor model is malformed (wrong shape, NaN, time going backwards),
    or a sensor model's parameters are inconsistent (``orbitgrasp.sensing.models``)."""


class EstimatorError(OrbitgraspError):
    """A state estimator (``orbitgrasp.sensing``) was given a malformed measurement or initial
    state (wrong size, NaN, a covariance that is not symmetric positive definite), or asked to run
    backwards in time."""


class Terminated(KeyboardInterrupt):
    """The process received SIGTERM or SIGHUP (a scheduler, ``timeout``, CI, a closed terminal).

    A :class:`KeyboardInterrupt`, so that every clean-up written for Ctrl-C also runs for it; the
    command line marks the run folder ``incomplete: terminated`` and exits with 128 + the signal
    number. Attributes: ``signum``, ``signame``.
    """

    def __init__(self, signum: int):
        import signal

        self.signum = int(signum)
        self.signame = signal.Signals(signum).name
        super().__init__(self.signame)


class BasiliskUnavailableError(OrbitgraspError):
    """The Basilisk engine was asked for but Basilisk (PyPI ``bsk``, the optional extra
    ``basilisk``) is not installed."""
