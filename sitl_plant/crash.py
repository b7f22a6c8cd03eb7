"""Crash detection: ONE rule for the plant process and the in-process flights (mission.inprocess). Pure.

A flight has crashed when, at the end of a frame, its state
- is not finite (a NaN or an infinity in the 12-state: the model diverged), or
- has a crash touchdown (sitl_plant.ground: impact speed or tilt above the ground: limits), or
- is tilted more than `max_tilt_deg` (body up from world up, acos(cos phi cos theta); PX4's failure detector
  FD_FAIL_R / FD_FAIL_P, 60 deg, terminates a flight there), or
- is outside the flight `box` around home (vehicle_interface.waypoints.FlightBox: horizontal distance, height).
State: the paper 12-state [x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi] (z-up, m, rad).

`crash_mask` is the state part of the same rule on B states at once (the batched engine, sitl_plant.batch); the
batch confirms each flagged member with `crash_reason`, which alone decides and says why.
"""
from __future__ import annotations

import math

import numpy as np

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


# A second form of crash_reason's state tests, for the batched engine. Measured per frame (timeit, best of 5 x 300,
# on the shared 2-core machine under load), crash_reason on every member's column (as a list) vs this mask:
# B = 50: 112 us vs 33 us; B = 100: 225 us vs 36 us; B = 150: 174-516 us vs 51 us (about 1.1-3.4 us per member
# against a near-constant 35-50 us). A whole batched frame (B = 150, SF-DOBC, 2 physics steps + controller)
# took 1.3 ms then, so the scalar rule per member would add 13-40 % to it, the mask 3-4 %.
# tests/sitl_plant/test_crash.py checks that the two agree on a table of states.
# Those mask figures are of a first form with arccos and hypot; this one compares cos products and squared
# distances: 12 vs 18 us at B = 31, and fly_batch (B = 31, square) took 800-809 us per frame with the check
# against 780-863 us with it stubbed out (within the machine's noise).
def crash_mask(states, box: FlightBox, max_tilt_deg: float) -> np.ndarray:
    """(B,) bool: True where column b of `states` (12, B) may crash by crash_reason's state tests (non-finite,
    tilt > max_tilt_deg, outside `box`), and always where it does: the tilt and distance limits are widened by
    1e-9 relative so that rounding (cos/hypot/acos in numpy vs math) never hides a crash; crash_reason decides.
    Touchdowns are the caller's (the batch records its own)."""
    s = np.asarray(states, float)
    up_z = np.cos(s[6]) * np.cos(s[7])            # R[2][2]; tilt > limit <=> up_z < cos(limit)
    z = s[2]
    ok = ((up_z >= math.cos(math.radians(max_tilt_deg)) + _MARGIN) & (z >= 0.0) & (z <= box.up_m * (1.0 - _MARGIN))
          & (s[0] * s[0] + s[1] * s[1] <= (box.horizontal_m * (1.0 - _MARGIN)) ** 2))   # NaN compares False
    ok &= np.isfinite(s).all(axis=0)
    return ~ok


_MARGIN = 1e-9
