"""Crash detection: ONE rule for the plant process and the in-process flights (mission.inprocess). Pure.

A flight has crashed when, at the end of a frame, its state
- is not finite (a NaN or an infinity in the 12-state: the model diverged), or
- has a crash touchdown (sitl_plant.ground: impact speed or tilt above the ground: limits), or
- is tilted more than `max_tilt_deg` (body up from world up, acos(cos phi cos theta); PX4's failure detector
  FD_FAIL_R / FD_FAIL_P, 60 deg, terminates a flight there), or
- is outside the flight `box` around home (vehicle_interface.waypoints.FlightBox: horizontal distance, height).
State: the paper 12-state [x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi] (z-up, m, rad).
"""
from __future__ import annotations

import math
from vehicle_interface.waypoints import FlightBox

from .ground import tilt_deg


def crash_reason(state, touchdowns, box: FlightBox, max_tilt_deg: float) -> str | None:
    """None if the flight at `state` with `touchdowns` (sitl_plant.ground.Touchdown, oldest first) has not
    crashed, else one line saying why."""
    for v in state:
        if not math.isfinite(v):
            return "non-finite state (NaN or infinity: the simulation diverged)"
    for td in touchdowns:
        if td.crash:
            return f"ground impact: {td.describe()}"
    tilt = tilt_deg(math.cos(state[6]) * math.cos(state[7]))
    if tilt > max_tilt_deg:
        return f"tilt {tilt:.1f} deg > crash.max_tilt_deg {max_tilt_deg:g} deg"
    problem = box.problem((state[0], state[1], state[2]))
    if problem is not None:
        return f"left the flight box: the vehicle {problem}"
    return None
