"""Flight-like sensing: sensor models as data and the estimators that turn their streams into the
states the controller needs.

* :mod:`~orbitgrasp.sensing.sampling`: the sample clock, dropouts and latency every sensor shares.
* :mod:`~orbitgrasp.sensing.models`: client relative pose sensor, star tracker, gyro, base
  navigation, joint encoders, wheel tachometers, wrist F/T (pydantic models with documented
  defaults, each with an online process that turns a true signal into measurements).
* :mod:`~orbitgrasp.sensing.kalman`: the gated Kalman update (chi-square gate, Joseph form) and
  the consistency measures (NEES, 3-sigma fractions).
* :mod:`~orbitgrasp.sensing.delayed`: fusion of delayed measurements by re-propagation.
* :mod:`~orbitgrasp.sensing.client_filter`: error-state EKF of the tumbling client (pose, twist).
* :mod:`~orbitgrasp.sensing.attitude_filter`: multiplicative EKF of the base attitude and gyro bias.
* :mod:`~orbitgrasp.sensing.identification`: the grasped client's inertial parameters from the
  wrist F/T wrench and the end effector's motion (import it by its full path).

Not yet wired into the scenario schema or the mission loop (see the README).
"""

from .attitude_filter import AttitudeEstimate, AttitudeFilter, AttitudeFilterSettings, AttitudeMeasurement, GyroSample
from .client_filter import ClientEstimate, ClientFilter, ClientFilterSettings, PoseMeasurement
from .kalman import UpdateResult, consistency
from .models import (
    BaseNavigation,
    ClientPoseSensor,
    FlightSensors,
    Gyro,
    JointEncoders,
    StarTracker,
    WheelTachometers,
    WristForceTorque,
)
from .sampling import Sample, SensorProcess, Stream

__all__ = [
    "AttitudeEstimate", "AttitudeFilter", "AttitudeFilterSettings", "AttitudeMeasurement", "GyroSample",
    "ClientEstimate", "ClientFilter", "ClientFilterSettings", "PoseMeasurement",
    "UpdateResult", "consistency",
    "BaseNavigation", "ClientPoseSensor", "FlightSensors", "Gyro", "JointEncoders", "StarTracker",
    "WheelTachometers", "WristForceTorque",
    "Sample", "SensorProcess", "Stream",
]
