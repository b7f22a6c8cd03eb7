"""The controller's safety envelope on a real vehicle. Pure (no IO).

`SafetyEnvelope(limits, home_ned_m).check(meas, setpoint)` returns None inside the envelope, else one line
saying which limit broke and by how much, checked in this order: a NaN or inf anywhere in the measurement or the
setpoint; measured tilt; commanded tilt (attitude setpoints); measured body rate; commanded body rate (rate
setpoints); commanded thrust; the geofence box around the takeoff point `home_ned_m` (NED). The link hands the
vehicle back to the autopilot (hold, then land) on a breach and reports the reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .measurement import Measurement
from .setpoint_path import IGNORE_ATTITUDE, IGNORE_BODY_RATES, AutopilotSetpoint, cos_tilt
from .targets import EnvelopeLimits


def _finite(values) -> bool:
    return all(math.isfinite(x) for x in values)


def _tilt_deg(q_wxyz) -> float:
    return math.degrees(math.acos(min(max(cos_tilt(q_wxyz), -1.0), 1.0)))


def non_finite(meas: Measurement, setpoint: AutopilotSetpoint | None = None) -> str | None:
    """The envelope's first check: None if the measurement and the setpoint are finite, else the reason."""
    if not meas.is_finite():
        return "measurement not finite (NaN or inf)"
    if setpoint is not None and not (_finite(setpoint.q_wxyz) and _finite(setpoint.body_rates_frd_rad_s)
                                     and math.isfinite(setpoint.thrust_01)):
        return "setpoint not finite (NaN or inf)"
    return None


@dataclass(frozen=True)
class SafetyEnvelope:
    """Limits (targets.EnvelopeLimits) around the takeoff point home_ned_m (NED, m)."""
    limits: EnvelopeLimits
    home_ned_m: tuple = (0.0, 0.0, 0.0)

    def with_home(self, home_ned_m) -> "SafetyEnvelope":
        """The same limits around another takeoff point."""
        return replace(self, home_ned_m=tuple(float(x) for x in home_ned_m))

    def check(self, meas: Measurement, setpoint: AutopilotSetpoint | None = None) -> str | None:
        """None inside the envelope, else the breach reason (one line)."""
        reason = self._non_finite(meas, setpoint)
        if reason is None:
            reason = self._attitude_and_rates(meas, setpoint)
        if reason is None and setpoint is not None and setpoint.thrust_01 > self.limits.max_thrust_01:
            reason = f"thrust {setpoint.thrust_01:.3f} above the limit {self.limits.max_thrust_01:.3f}"
        return reason if reason is not None else self._geofence(meas.pos_ned_m)

    @staticmethod
    def _non_finite(meas: Measurement, setpoint: AutopilotSetpoint | None) -> str | None:
        return non_finite(meas, setpoint)

    def _attitude_and_rates(self, meas: Measurement, setpoint: AutopilotSetpoint | None) -> str | None:
        lim = self.limits
        tilt = _tilt_deg(meas.q_wxyz)
        if tilt > lim.max_tilt_deg:
            return f"tilt {tilt:.1f} deg above the limit {lim.max_tilt_deg:g} deg"
        rate = math.degrees(max(abs(x) for x in meas.omega_frd_rad_s))
        if rate > lim.max_body_rate_deg_s:
            return f"body rate {rate:.0f} deg/s above the limit {lim.max_body_rate_deg_s:g} deg/s"
        if setpoint is None:
            return None
        if not setpoint.type_mask & IGNORE_ATTITUDE:
            tilt_sp = _tilt_deg(setpoint.q_wxyz)
            if tilt_sp > lim.max_tilt_deg:
                return f"commanded tilt {tilt_sp:.1f} deg above the limit {lim.max_tilt_deg:g} deg"
        if setpoint.type_mask & IGNORE_BODY_RATES != IGNORE_BODY_RATES:
            rate_sp = math.degrees(max(abs(x) for x in setpoint.body_rates_frd_rad_s))
            if rate_sp > lim.max_body_rate_deg_s:
                return f"commanded body rate {rate_sp:.0f} deg/s above the limit {lim.max_body_rate_deg_s:g} deg/s"
        return None

    def _geofence(self, pos_ned_m) -> str | None:
        lim = self.limits
        n, e, d = (p - h for p, h in zip(pos_ned_m, self.home_ned_m))
        w = lim.geofence_half_width_m
        if abs(n) > w or abs(e) > w:
            return f"geofence: {n:+.1f} m north, {e:+.1f} m east of the takeoff point (box +-{w:g} m)"
        if -d > lim.geofence_max_up_m:
            return f"geofence: {-d:.1f} m above the takeoff point (limit {lim.geofence_max_up_m:g} m)"
        if d > lim.geofence_max_down_m:
            return f"geofence: {d:.1f} m below the takeoff point (limit {lim.geofence_max_down_m:g} m)"
        return None


__all__ = ["SafetyEnvelope"]
