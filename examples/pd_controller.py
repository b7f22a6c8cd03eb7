"""A minimal controller through the project's controller interface (docs/controllers.md): PD on position with
gravity feed-forward, small-angle attitude PD underneath. Fly it with

    sitl-mission fly hover --controller examples.pd_controller:PDController        (from the checkout's root)
    sitl-mission compare hover --controllers SF-DOBC,examples.pd_controller:PDController --seeds 1-4
"""
from __future__ import annotations

import math

from offboard_ctrl.controllers import Controller, Reference, Setpoint
from offboard_ctrl.measurement import Measurement, to_paper_frame


class PDController(Controller):
    KP, KD = 2.0, 3.0                  # position loop, 1/s^2 and 1/s
    KP_ATT, KD_ATT = 100.0, 20.0       # attitude loop (omega 10 rad/s, critically damped)
    MAX_TILT_RAD = 0.5

    def __init__(self, vehicle, nominal_rate_hz: float = 500.0):
        self.vehicle = vehicle

    def reset(self) -> None:
        pass                           # a PD keeps no state

    def step(self, meas: Measurement, ref: Reference) -> Setpoint:
        if not meas.is_finite():
            return self.hover_setpoint("non-finite telemetry")
        st = to_paper_frame(meas)      # z-up world, Z-Y-X Euler angles, as Reference is
        m, g = self.vehicle.mass_kg, self.vehicle.gravity_m_s2
        acc = [self.KP * (r - p) - self.KD * v for r, p, v in zip(ref.pos_m, st.pos_m, st.vel_m_s)]
        phi, theta, psi = st.eta_rad
        c, s = math.cos(psi), math.sin(psi)
        ax_body, ay_body = c * acc[0] + s * acc[1], -s * acc[0] + c * acc[1]     # in the yaw frame
        clip = lambda a: max(-self.MAX_TILT_RAD, min(self.MAX_TILT_RAD, a))    # noqa: E731
        theta_des, phi_des = clip(math.atan2(ax_body, g)), clip(math.atan2(-ay_body, g))
        yaw_err = math.atan2(math.sin(ref.yaw_rad - psi), math.cos(ref.yaw_rad - psi))
        thrust = m * (g + acc[2]) / max(math.cos(phi) * math.cos(theta), 0.5)
        rates = st.eta_dot_rad_s
        inertia = self.vehicle.inertia_kg_m2
        torque = (inertia.x * (self.KP_ATT * (phi_des - phi) - self.KD_ATT * rates[0]),
                  inertia.y * (self.KP_ATT * (theta_des - theta) - self.KD_ATT * rates[1]),
                  inertia.z * (4.0 * yaw_err - 4.0 * rates[2]))
        return Setpoint(thrust, torque)
