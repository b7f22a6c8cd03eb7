"""The one frame convention and its conversions (README: Conventions).

On the wire: local NED and body FRD. Inside the pure cores: the paper's z-up frame (x north, y west, z up;
body forward, left, up). One is the other rotated by 180 degrees about x: vectors keep x and flip y and z
(`flip_yz`, its own inverse), Z-Y-X Euler angles keep roll and flip pitch and yaw (`flip_euler`), quaternions
keep w and x and flip y and z (`flip_quaternion`). Written for python floats and for numpy arrays alike.
"""
from __future__ import annotations

import math


def flip_yz(v):
    """(x, -y, -z): NED <-> z-up for world vectors, FRD <-> FLU for body vectors."""
    return (v[0], -v[1], -v[2])


# Named views of the same rotation, so that call sites say which way they convert.
zup_from_ned = ned_from_zup = flu_from_frd = frd_from_flu = flip_yz


def flip_euler(roll, pitch, yaw):
    """Z-Y-X Euler angles NED/FRD <-> z-up/FLU: (roll, -pitch, -yaw)."""
    return (roll, -pitch, -yaw)


def flip_quaternion(q_wxyz):
    """q_wxyz of a body attitude NED/FRD <-> z-up/FLU: (w, x, -y, -z) (conjugation by the x rotation)."""
    return (q_wxyz[0], q_wxyz[1], -q_wxyz[2], -q_wxyz[3])


def quaternion_from_euler(roll, pitch, yaw):
    """q_wxyz of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_from_unit_quaternion(q_wxyz):
    """(roll, pitch, yaw) of R = Rz(yaw) Ry(pitch) Rx(roll) for a unit q_wxyz; yaw in (-pi, pi]."""
    w, x, y, z = q_wxyz
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_from_quaternion(q_wxyz):
    """euler_from_unit_quaternion of q_wxyz / |q_wxyz| (a measured quaternion is unit only to float32)."""
    w, x, y, z = q_wxyz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return euler_from_unit_quaternion((w / n, x / n, y / n, z / n))


def wrap_pi(angle_rad: float) -> float:
    """The angle in (-pi, pi], as atan2 gives it."""
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))
