"""What a vehicle measures, as MAVLink gives it (NED / FRD), and the controller's view of it in the paper's
z-up frame (conversions: vehicle_interface.frames). Pure; no pymavlink here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_interface.frames import euler_from_quaternion, flip_euler, flip_yz
from vehicle_interface.telemetry import TelemetryFrame


Measurement = TelemetryFrame     # what the controller measures is one telemetry frame, as it arrives


@dataclass(slots=True)
class PaperFrameState:
    """The measurement in the paper's frame: what the controller's equations use.

    Built once per control step and read only: a plain dataclass, as a frozen one costs about 4x to build.
    """
    pos_m: tuple
    vel_m_s: tuple
    eta_rad: tuple            # roll, pitch, yaw (Z-Y-X, z-up)
    eta_dot_rad_s: tuple      # Euler angle rates
    accel_nongrav_m_s2: tuple  # R f: acceleration plus g e_z, world z-up


def to_paper_frame(meas: Measurement) -> PaperFrameState:
    phi, theta, psi = flip_euler(*euler_from_quaternion(meas.q_wxyz))
    p, q, r = flip_yz(meas.omega_frd_rad_s)
    sphi, cphi = math.sin(phi), math.cos(phi)
    cth, tth = math.cos(theta), math.tan(theta)
    dphi = p + tth * (sphi * q + cphi * r)
    dtheta = cphi * q - sphi * r
    dpsi = (sphi * q + cphi * r) / cth
    fx, fy, fz = flip_yz(meas.specific_force_frd_m_s2)
    sth = math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    # a = R f, R's columns are the body axes in world coordinates
    ax = cth * cpsi * fx + (sphi * sth * cpsi - cphi * spsi) * fy + (cphi * sth * cpsi + sphi * spsi) * fz
    ay = cth * spsi * fx + (sphi * sth * spsi + cphi * cpsi) * fy + (cphi * sth * spsi - sphi * cpsi) * fz
    az = -sth * fx + sphi * cth * fy + cphi * cth * fz
    return PaperFrameState(flip_yz(meas.pos_ned_m), flip_yz(meas.vel_ned_m_s), (phi, theta, psi),
                           (dphi, dtheta, dpsi), (ax, ay, az))
