"""Paper frame (z-up, body forward-left-up) -> MAVLink-native NED / FRD fields. Pure; no pymavlink here.

A rotation of 180 degrees about x maps one frame onto the other: y and z change sign, roll stays, pitch and
yaw change sign. The offboard controller applies the inverse in offboard_ctrl.measurement.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_interface.frames import quaternion_from_euler

from .plant import SensorFrame


@dataclass
class TelemetryFields:
    """The numbers of one telemetry frame as they go on the wire (float32 there), NED / FRD."""
    time_usec: int
    pos_ned_m: tuple
    vel_ned_m_s: tuple
    q_wxyz: tuple
    omega_frd_rad_s: tuple
    specific_force_frd_m_s2: tuple
    euler_ned_rad: tuple      # roll, pitch, yaw for ATTITUDE


def fields_from_sensors(frame: SensorFrame) -> TelemetryFields:
    x, y, z = frame.pos_zup_m
    vx, vy, vz = frame.vel_zup_m_s
    phi, theta, psi = frame.euler_rad
    p, q, r = frame.omega_flu_rad_s
    fx, fy, fz = frame.specific_force_flu_m_s2
    roll, pitch, yaw = phi, -theta, -psi
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    return TelemetryFields(frame.time_us, (x, -y, -z), (vx, -vy, -vz), quaternion_from_euler(roll, pitch, yaw),
                           (p, -q, -r), (fx, -fy, -fz), (roll, pitch, yaw))
