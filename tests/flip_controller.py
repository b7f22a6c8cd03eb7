"""A deliberately bad controller for the crash tests: hover thrust and a steady roll torque, which flips the
vehicle within a second (`--controller tests.flip_controller:FlipController`)."""
from __future__ import annotations

from offboard_ctrl.controllers import Controller, Reference, Setpoint
from offboard_ctrl.measurement import Measurement


class FlipController(Controller):
    ROLL_SHARE = 0.5                   # of the vehicle's roll torque limit

    def __init__(self, vehicle, nominal_rate_hz: float = 500.0):
        self.vehicle = vehicle

    def reset(self) -> None:
        pass

    def step(self, meas: Measurement, ref: Reference) -> Setpoint:
        v = self.vehicle
        return Setpoint(v.mass_kg * v.gravity_m_s2, (self.ROLL_SHARE * v.max_torque_nm.roll, 0.0, 0.0))
