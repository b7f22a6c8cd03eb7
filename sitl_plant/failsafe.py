"""Built-in level-and-descend and level-and-hold-altitude holds, used by the real-time clock when the controller's
setpoints stop (first the altitude hold, after the timeout the descent: sitl_plant.clock). Pure.

What the vehicle does when it loses its offboard controller (realtime clock only; see sitl_plant.clock):
it levels itself (PD on roll and pitch to zero), stops turning (damps the yaw rate, keeps the heading it has),
and descends at `descend_m_s` (P on vertical speed, thrust tilt-compensated), straight down wherever it is
(no position hold: wind may drift it). Once the ground model has it landed (sitl_plant.ground) it disarms.
The altitude hold is the same with vz_ref = clip(k_z (z_hold - z), +-descend_m_s) instead of -descend_m_s.

Works on the plant's true state in the paper's z-up frame (an autopilot's own estimate, in a real vehicle),
state = [x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]. Returns thrust (N, body up) and torques
(N m, body forward-left-up), clipped to the vehicle's limits, for PlantSim.apply_physical.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_interface.vehicle import VehicleParams


@dataclass(frozen=True)
class FailsafeGains:
    descend_m_s: float = 0.5          # vertical speed down while the hold is active
    k_vz_1_s: float = 2.0             # thrust: m (g + k_vz (vz_ref - vz)) / (cos phi cos theta)
    k_att_1_s2: float = 25.0          # attitude PD: natural frequency 5 rad/s
    k_rate_1_s: float = 10.0          # critically damped
    k_yaw_rate_1_s: float = 5.0
    max_tilt_compensation: float = 2.0   # cap on 1 / (cos phi cos theta)
    k_z_1_s: float = 1.0              # altitude hold: vz_ref = k_z (z_hold - z), clipped to +-descend_m_s


def failsafe_inputs(state, p: VehicleParams, g: FailsafeGains = FailsafeGains()):
    """(thrust N, torque roll, pitch, yaw N m) of the level-and-descend hold at `state`."""
    return _level_inputs(state, p, -g.descend_m_s, g)


def hold_inputs(state, p: VehicleParams, z_hold_m: float, g: FailsafeGains = FailsafeGains()):
    """(thrust N, torque roll, pitch, yaw N m) of the level-and-hold-altitude hold at `state` (z_hold_m: z-up)."""
    return _level_inputs(state, p, _clip(g.k_z_1_s * (z_hold_m - state[2]), g.descend_m_s), g)


def _level_inputs(state, p: VehicleParams, vz_ref_m_s: float, g: FailsafeGains):
    phi, theta = state[6], state[7]
    dphi, dtheta, dpsi = state[9], state[10], state[11]
    vz = state[5]
    tilt = math.cos(phi) * math.cos(theta)
    comp = 1.0 / tilt if tilt > 1.0 / g.max_tilt_compensation else g.max_tilt_compensation
    thrust = p.mass_kg * (p.gravity_m_s2 + g.k_vz_1_s * (vz_ref_m_s - vz)) * comp
    thrust = min(max(thrust, 0.0), p.max_thrust_n)
    lim = p.max_torque_nm
    i = p.inertia_kg_m2
    tx = _clip(i.x * (-g.k_att_1_s2 * phi - g.k_rate_1_s * dphi), lim.roll)
    ty = _clip(i.y * (-g.k_att_1_s2 * theta - g.k_rate_1_s * dtheta), lim.pitch)
    tz = _clip(i.z * (-g.k_yaw_rate_1_s * dpsi), lim.yaw)
    return (thrust, tx, ty, tz)


def _clip(v: float, lim: float) -> float:
    return -lim if v < -lim else lim if v > lim else v
