"""Paper frame (z-up, body forward-left-up) -> MAVLink-native NED / FRD fields. Pure; no pymavlink here.

A rotation of 180 degrees about x maps one frame onto the other (vehicle_interface.frames): vectors keep x
and flip y and z, the attitude quaternion keeps w and x, Euler angles keep roll and flip pitch and yaw (yaw
then wrapped to (-pi, pi] for ATTITUDE). The offboard controller applies the inverse in
offboard_ctrl.measurement.
"""
from __future__ import annotations

from dataclasses import dataclass

from vehicle_interface.frames import flip_euler, flip_quaternion, frd_from_flu, ned_from_zup, wrap_pi
from vehicle_interface.telemetry import TelemetryFrame

from .plant import SensorFrame


@dataclass
class TelemetryFields(TelemetryFrame):
    """A telemetry frame as the plant sends it (float32 on the wire), plus the Euler angles for ATTITUDE."""
    euler_ned_rad: tuple      # roll, pitch, yaw


def fields_from_sensors(frame: SensorFrame) -> TelemetryFields:
    roll, pitch, yaw = flip_euler(*frame.euler_rad)
    return TelemetryFields(frame.time_us, ned_from_zup(frame.pos_zup_m), ned_from_zup(frame.vel_zup_m_s),
                           flip_quaternion(frame.q_wxyz), frd_from_flu(frame.omega_flu_rad_s),
                           frd_from_flu(frame.specific_force_flu_m_s2), (roll, pitch, wrap_pi(yaw)))
