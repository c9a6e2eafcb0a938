"""The ``[orbit]`` table of a scenario: central body, classical orbital elements, epoch.

A scenario's ``[orbit]`` (:class:`orbitgrasp.scenario.ScenarioSpec`; Basilisk engine only: point-mass
gravity on every body and the gravity-gradient torques, :mod:`orbitgrasp.plants.basilisk`). Angles in degrees in the file (keys ``*_deg``),
radians inside (:meth:`OrbitSpec.state_vectors`). Example (SIM in a 500 km circular orbit)::

    [orbit]
    central_body = "earth"
    altitude_m = 500e3            # or semi_major_axis_m = 6878137.0
    eccentricity = 0.0
    inclination_deg = 51.6
    raan_deg = 0.0
    argument_of_periapsis_deg = 0.0
    true_anomaly_deg = 0.0
    epoch = "2026-01-01T00:00:00Z"
    predict_relative_motion = true  # the approach predicts the client with Clohessy-Wiltshire

``predict_relative_motion``: the controller's prediction of the client's free motion over the
approach (:class:`orbitgrasp.reference.ClientMotionPredictor`) adds the relative orbital motion
in the free-falling world frame (:class:`orbitgrasp.orbit.relative_motion.CWRelativeMotion`);
false: uniform motion, as without an orbit (the measured-frame handover after the approach
then absorbs the drift).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from ..schema import Strict


@dataclass(frozen=True)
class CentralBody:
    """A central body: gravitational parameter ``mu`` (m^3/s^2) and equatorial radius (m)."""

    name: str
    mu: float
    radius: float


# Earth: EGM2008 / WGS 84 values of GM and the equatorial radius
CENTRAL_BODIES = {"earth": CentralBody("earth", 3.986004418e14, 6378137.0)}


class OrbitSpec(Strict):
    """The servicer's orbit (its CoM at the epoch); the client starts near it."""

    central_body: Literal["earth"] = "earth"
    semi_major_axis_m: Annotated[float, Field(gt=0)] | None = None
    altitude_m: Annotated[float, Field(gt=0)] | None = None  # a circular-orbit shorthand: a = radius + altitude
    eccentricity: Annotated[float, Field(ge=0, lt=1)] = 0.0
    inclination_deg: Annotated[float, Field(ge=0, le=180)] = 0.0
    raan_deg: float = 0.0
    argument_of_periapsis_deg: float = 0.0
    true_anomaly_deg: float = 0.0
    epoch: datetime = datetime.fromisoformat("2026-01-01T00:00:00+00:00")
    # the approach predicts the client with Clohessy-Wiltshire in the free-falling frame; false: uniform motion
    predict_relative_motion: bool = True

    @model_validator(mode="after")
    def _one_size(self):
        if (self.semi_major_axis_m is None) == (self.altitude_m is None):
            raise ValueError("give exactly one of semi_major_axis_m and altitude_m")
        if self.periapsis_radius <= self.body.radius:
            raise ValueError(f"the periapsis ({self.periapsis_radius:.0f} m from the centre) is inside the central body "
                             f"(radius {self.body.radius:.0f} m)")
        return self

    @property
    def body(self) -> CentralBody:
        return CENTRAL_BODIES[self.central_body]

    @property
    def mu(self) -> float:
        """m^3/s^2."""
        return self.body.mu

    @property
    def semi_major_axis(self) -> float:
        """m."""
        return self.semi_major_axis_m if self.semi_major_axis_m is not None else self.body.radius + self.altitude_m

    @property
    def periapsis_radius(self) -> float:
        return self.semi_major_axis * (1.0 - self.eccentricity)

    @property
    def mean_motion(self) -> float:
        """rad/s."""
        return math.sqrt(self.mu / self.semi_major_axis**3)

    @property
    def period(self) -> float:
        """s."""
        return 2.0 * math.pi / self.mean_motion

    def state_vectors(self, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Inertial position and velocity (m, m/s) on the unperturbed (Keplerian) orbit ``t``
        seconds after the epoch, from the classical elements (perifocal to inertial:
        ``R_z(raan) R_x(i) R_z(argp)``, active rotations; Kepler's equation
        ``M = E - e sin E`` solved by Newton's method)."""
        a, e, mu = self.semi_major_axis, self.eccentricity, self.mu
        nu = math.radians(self.true_anomaly_deg)
        if t != 0.0:
            E0 = 2.0 * math.atan2(math.sqrt(1 - e) * math.sin(nu / 2), math.sqrt(1 + e) * math.cos(nu / 2))
            M = E0 - e * math.sin(E0) + self.mean_motion * t
            E = M
            for _ in range(30):
                dE = (E - e * math.sin(E) - M) / (1.0 - e * math.cos(E))
                E -= dE
                if abs(dE) < 1e-15:
                    break
            nu = 2.0 * math.atan2(math.sqrt(1 + e) * math.sin(E / 2), math.sqrt(1 - e) * math.cos(E / 2))
        p = a * (1.0 - e * e)
        r_pf = p / (1.0 + e * math.cos(nu)) * np.array([math.cos(nu), math.sin(nu), 0.0])
        v_pf = math.sqrt(mu / p) * np.array([-math.sin(nu), e + math.cos(nu), 0.0])
        O, i, w = (math.radians(x) for x in (self.raan_deg, self.inclination_deg, self.argument_of_periapsis_deg))

        def r3(x):
            return np.array([[math.cos(x), -math.sin(x), 0], [math.sin(x), math.cos(x), 0], [0, 0, 1]])

        def r1(x):
            return np.array([[1, 0, 0], [0, math.cos(x), -math.sin(x)], [0, math.sin(x), math.cos(x)]])

        Q = r3(O) @ r1(i) @ r3(w)
        return Q @ r_pf, Q @ v_pf
