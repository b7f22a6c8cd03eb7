"""Setpoint (thrust N, torques N m about body forward-left-up) -> SET_ACTUATOR_CONTROL_TARGET group 0 controls.

The normalised vehicle_interface.actuators.ActuatorSetpoint: torques about body FRD / the vehicle file's
limits (nominal -1..1), thrust / max_thrust_n (nominal 0..1), sent UNCLIPPED: the plant is the one place that
clips and flags saturation. Non-finite values are refused (a NaN must never reach the wire). Pure.
"""
from __future__ import annotations

import math

from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.frames import frd_from_flu
from vehicle_interface.vehicle import VehicleParams



def normalized_controls(thrust_n: float, torque_flu_nm, vehicle: VehicleParams):
    """The 8 group-0 controls (ActuatorSetpoint.controls layout); non-finite inputs raise ValueError."""
    lim = vehicle.max_torque_nm
    t = frd_from_flu(torque_flu_nm)
    sp = ActuatorSetpoint(thrust_n / vehicle.max_thrust_n, (t[0] / lim.roll, t[1] / lim.pitch, t[2] / lim.yaw))
    roll, pitch, yaw = sp.torque_frd_norm
    isfinite = math.isfinite
    if not (isfinite(roll) and isfinite(pitch) and isfinite(yaw) and isfinite(sp.thrust_01)):
        raise ValueError(f"non-finite setpoint {sp}")
    return sp.controls()
