"""Drive the orbitgrasp controller with a plant of your own: here Pinocchio's forward dynamics
of the servicer (eq. 1, F_c = 0), integrated by this script with RK4 on the configuration
manifold. Nothing of MuJoCo is used: this is how the controller goes into another simulator or a
real-time loop.

    python examples/pinocchio_plant.py            # 5 s of the SIM approach, prints the errors
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from orbitgrasp import Measurement, UnifiedController, load_scenario


class PinocchioPlant:
    """Free-flying servicer integrated with RK4 (ABA for the accelerations)."""

    def __init__(self, model: pin.Model, q: np.ndarray, v: np.ndarray):
        self.model, self.data = model, model.createData()
        self.q, self.v = q.copy(), v.copy()

    def _acc(self, q, v, tau):
        return pin.aba(self.model, self.data, q, v, tau)

    def step(self, tau: np.ndarray, dt: float) -> None:
        m, q, v = self.model, self.q, self.v
        k1v, k1a = v, self._acc(q, v, tau)
        q2 = pin.integrate(m, q, k1v * dt / 2)
        k2v, k2a = v + k1a * dt / 2, None
        k2a = self._acc(q2, k2v, tau)
        q3 = pin.integrate(m, q, k2v * dt / 2)
        k3v = v + k2a * dt / 2
        k3a = self._acc(q3, k3v, tau)
        q4 = pin.integrate(m, q, k3v * dt)
        k4v = v + k3a * dt
        k4a = self._acc(q4, k4v, tau)
        self.q = pin.integrate(m, q, (k1v + 2 * k2v + 2 * k3v + k4v) * dt / 6)
        self.v = v + (k1a + 2 * k2a + 2 * k3a + k4a) * dt / 6

    def measurement(self, t: float, n: int, client) -> Measurement:
        q, v = self.q, self.v
        return Measurement(
            t=t,
            base_position=q[0:3].copy(),
            base_quaternion=q[3:7] / np.linalg.norm(q[3:7]),
            base_twist=v[0:6].copy(),
            joint_positions=q[7 : 7 + n].copy(),
            joint_velocities=v[6 : 6 + n].copy(),
            wheel_velocities=v[6 + n :].copy(),
            wheel_positions=q[7 + n :].copy(),
            client_position=client[0],
            client_quaternion=client[1],
            client_twist=client[2],
        )


def main(duration: float = 5.0) -> dict:
    scenario = load_scenario("sim")
    ctrl = UnifiedController.from_scenario(scenario)
    sm = ctrl.model
    q0 = sm.configuration(scenario.base_position0, pin.Quaternion(scenario.base_rotation0).coeffs(), scenario.q0_arm)
    plant = PinocchioPlant(sm.model, q0, np.zeros(sm.nv))
    # This example predicts the client from its initial estimate only (it does not simulate it).
    client = (scenario.client_position0, pin.Quaternion(scenario.client_rotation0).coeffs(), scenario.client_twist0)
    dt = scenario.spec.simulation.control_period_s
    worst = {"position_m": 0.0, "orientation_deg": 0.0, "joint_deg": 0.0}
    for k in range(int(duration / dt)):
        cmd = ctrl.step(plant.measurement(k * dt, sm.n, client))
        plant.step(cmd.generalized(), dt)
        info = ctrl.info
        worst["position_m"] = max(worst["position_m"], info.position_error)
        worst["orientation_deg"] = max(worst["orientation_deg"], np.degrees(info.orientation_error))
        worst["joint_deg"] = max(worst["joint_deg"], np.degrees(np.abs(info.joint_error).max()))
    return worst


if __name__ == "__main__":
    for key, value in main().items():
        print(f"max {key}: {value:.3g}")
