"""PRIVATE STAND-IN for branch `setpath` (offboard_ctrl/setpoint_path.py, envelope.py, targets.py): the API of
/work/notes/design10.md, minimal, so the autopilot links can be written and tested before that branch lands.
Deleted at the merge. Pure."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from vehicle_interface.frames import frd_from_flu
from vehicle_interface.vehicle import VehicleParams

ATT_IGNORE_RATES = 1 | 2 | 4
ATT_IGNORE_ATTITUDE = 128


class AutopilotSetpoint(NamedTuple):
    type_mask: int
    q_wxyz: tuple
    body_rates_frd_rad_s: tuple
    thrust_01: float


class SetpointPath:
    """Rates + thrust: omega_sp = omega + T J^-1 (tau - omega x J omega) (FRD), thrust_01 linear through hover."""

    def __init__(self, vehicle: VehicleParams, hover_thrust_01: float, horizon_s: float = 0.02):
        self.vehicle, self.hover_01, self.horizon_s = vehicle, hover_thrust_01, horizon_s
        self.weight_n = vehicle.mass_kg * vehicle.gravity_m_s2

    def convert(self, meas, thrust_n: float, torque_flu_nm) -> AutopilotSetpoint:
        j = self.vehicle.inertia_kg_m2
        jd = (j.x, j.y, j.z)
        w = meas.omega_frd_rad_s
        tau = frd_from_flu(torque_flu_nm)
        jw = (jd[0] * w[0], jd[1] * w[1], jd[2] * w[2])
        cross = (w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2], w[0] * jw[1] - w[1] * jw[0])
        rates = tuple(w[i] + self.horizon_s * (tau[i] - cross[i]) / jd[i] for i in range(3))
        thrust = min(max(self.hover_01 * thrust_n / self.weight_n, 0.0), 1.0)
        return AutopilotSetpoint(ATT_IGNORE_ATTITUDE, (1.0, 0.0, 0.0, 0.0), rates, thrust)


@dataclass(frozen=True)
class EnvelopeLimits:
    max_tilt_deg: float = 45.0
    max_rate_rad_s: float = 4.0
    box_half_m: tuple = (20.0, 20.0, 15.0)       # north, east, up around the takeoff point


class SafetyEnvelope:
    def __init__(self, limits: EnvelopeLimits, centre_ned_m=(0.0, 0.0, 0.0)):
        self.limits, self.centre = limits, tuple(centre_ned_m)

    def check(self, meas, setpoint: AutopilotSetpoint) -> str | None:
        values = (*meas.pos_ned_m, *meas.q_wxyz, *meas.omega_frd_rad_s, *setpoint.body_rates_frd_rad_s,
                  setpoint.thrust_01)
        if not all(math.isfinite(v) for v in values):
            return "non-finite telemetry or setpoint"
        w, x, y, z = meas.q_wxyz
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))
        if tilt > self.limits.max_tilt_deg:
            return f"tilt {tilt:.1f} deg > {self.limits.max_tilt_deg:g} deg"
        rate = max(abs(r) for r in setpoint.body_rates_frd_rad_s)
        if rate > self.limits.max_rate_rad_s:
            return f"body rate setpoint {rate:.2f} rad/s > {self.limits.max_rate_rad_s:g} rad/s"
        for axis, p, c, half in zip("NED", meas.pos_ned_m, self.centre, self.limits.box_half_m):
            if abs(p - c) > half:
                return f"geofence: {axis} {p - c:+.1f} m from the takeoff point (box +-{half:g} m)"
        return None


@dataclass(frozen=True)
class Target:
    """Stand-in for offboard_ctrl.targets: what a link needs from the target's config file."""
    vehicle: VehicleParams
    hover_thrust_01: float
    horizon_s: float = 0.02
    envelope: EnvelopeLimits = EnvelopeLimits()
    telemetry_source: str = "local_position"
    telemetry_rate_hz: float = 250.0
    link_loss_s: float = 2.0

    def setpoint_path(self) -> SetpointPath:
        return SetpointPath(self.vehicle, self.hover_thrust_01, self.horizon_s)

    def make_envelope(self, centre_ned_m) -> SafetyEnvelope:
        return SafetyEnvelope(self.envelope, centre_ned_m)


def load_target(path, vehicle: VehicleParams) -> Target:
    """Stand-in: the controller's vehicle, hover thrust m g / max thrust (a linear thrust curve)."""
    return Target(vehicle, vehicle.mass_kg * vehicle.gravity_m_s2 / vehicle.max_thrust_n)
