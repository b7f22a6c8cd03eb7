"""The paper's 6-DOF quadrotor model, Eqs. (1)-(7), in the paper's z-up frame. Pure: state in, new state out.

Frame (the paper's, used by every pure core of this project): world x north, y west, z up; body forward,
left, up; Euler angles roll phi, pitch theta, yaw psi in Z-Y-X order, R = Rz(psi) Ry(theta) Rx(phi).
The MAVLink encoder converts to NED/FRD (see sitl_plant.telemetry).

State (12): [x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi] (m, m/s, rad, rad/s).
Inputs: thrust u1 (N) along body up, torques u2, u3, u4 (N m) about body x, y, z. Force (N, world z-up).

    x''     = alpha u1/m + Tx/m,  y'' = beta u1/m + Ty/m,  z'' = -g + gamma u1/m + Tz/m        (1)-(3)
    phi''   = theta' psi' (Iy - Iz)/Ix + u2/Ix                                                  (4)
    theta'' = phi' psi' (Iz - Ix)/Iy + u3/Iy                                                    (5)
    psi''   = phi' theta' (Ix - Iy)/Iz + u4/Iz                                                  (6)
    alpha = c(phi)s(theta)c(psi) + s(phi)s(psi), beta = c(phi)s(theta)s(psi) - s(phi)c(psi),
    gamma = c(phi)c(theta)                                                                      (7)

The printed (4) has (Iy - Ix) and (6) psi' theta'; the rigid-body gyroscopic terms used here are the standard
ones (DESIGN.md section 5). Every function takes python floats (one vehicle, fast scalar math) or numpy
arrays of one shape (a batch of vehicles): the code uses only arithmetic and the `_ns` math namespace.
"""
from __future__ import annotations

import math

import numpy as np

from vehicle_interface.vehicle import VehicleParams

STATE_NAMES = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "phi_rad", "theta_rad", "psi_rad",
               "dphi_rad_s", "dtheta_rad_s", "dpsi_rad_s")


def ns(sample):
    """math for python floats, numpy for arrays: the functions below are written once for both."""
    return math if isinstance(sample, float) else np


def thrust_axis(phi, theta, psi, m=math):
    """(alpha, beta, gamma) of Eq. (7): the body z axis (thrust direction) in world coordinates."""
    cphi, sphi = m.cos(phi), m.sin(phi)
    cth, sth = m.cos(theta), m.sin(theta)
    cpsi, spsi = m.cos(psi), m.sin(psi)
    return (cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth)


def derivative(state, u, force_n, p: VehicleParams):
    """Time derivative of the 12-state paper model for inputs u = (u1, u2, u3, u4) held constant."""
    _, _, _, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi = state
    u1, u2, u3, u4 = u
    m = math if isinstance(phi, float) else np
    cphi, sphi = m.cos(phi), m.sin(phi)
    sth = m.sin(theta)
    cpsi, spsi = m.cos(psi), m.sin(psi)
    mass = p.mass_kg
    inertia = p.inertia_kg_m2
    ix, iy, iz = inertia.x, inertia.y, inertia.z
    return [vx, vy, vz,
            ((cphi * sth * cpsi + sphi * spsi) * u1 + force_n[0]) / mass,
            ((cphi * sth * spsi - sphi * cpsi) * u1 + force_n[1]) / mass,
            -p.gravity_m_s2 + (cphi * m.cos(theta) * u1 + force_n[2]) / mass,
            dphi, dtheta, dpsi,
            dtheta * dpsi * (iy - iz) / ix + u2 / ix,
            dphi * dpsi * (iz - ix) / iy + u3 / iy,
            dphi * dtheta * (ix - iy) / iz + u4 / iz]


def rk4_step(state, u, force_n, p: VehicleParams, dt_s: float):
    """One classical Runge-Kutta step of `derivative`, inputs and force held (zero-order hold).

    Python floats take `_rk4_scalar` (the same arithmetic, unrolled: it runs 31,000 times per simulated
    mission); arrays take the generic path.
    """
    if isinstance(state[6], float):
        return _rk4_scalar(state, u, force_n, p, dt_s)
    h = 0.5 * dt_s
    k1 = derivative(state, u, force_n, p)
    k2 = derivative([s + h * k for s, k in zip(state, k1)], u, force_n, p)
    k3 = derivative([s + h * k for s, k in zip(state, k2)], u, force_n, p)
    k4 = derivative([s + dt_s * k for s, k in zip(state, k3)], u, force_n, p)
    c = dt_s / 6.0
    return [s + c * (a + 2.0 * (b + cc) + d) for s, a, b, cc, d in zip(state, k1, k2, k3, k4)]


def _rk4_scalar(state, u, force_n, p: VehicleParams, dt):
    """rk4_step for python floats, unrolled (the acceleration of each stage written out, no inner calls)."""
    x, y, z, vx, vy, vz, phi, th, psi, dphi, dth, dpsi = state
    u1, u2, u3, u4 = u
    inertia = p.inertia_kg_m2
    ix, iy, iz = inertia.x, inertia.y, inertia.z
    cx, cy, cz = (iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz
    tx, ty, tz = u2 / ix, u3 / iy, u4 / iz
    um = u1 / p.mass_kg
    fx, fy, fz = force_n[0] / p.mass_kg, force_n[1] / p.mass_kg, force_n[2] / p.mass_kg - p.gravity_m_s2
    sin, cos = math.sin, math.cos
    h = 0.5 * dt
    # stage 1; each stage's translational acceleration is
    # ((c phi s th c psi + s phi s psi) um + fx, (c phi s th s psi - s phi c psi) um + fy, c phi c th um + fz)
    cphi, sphi, sth, cpsi, spsi = cos(phi), sin(phi), sin(th), cos(psi), sin(psi)
    a1x = (cphi * sth * cpsi + sphi * spsi) * um + fx
    a1y = (cphi * sth * spsi - sphi * cpsi) * um + fy
    a1z = cphi * cos(th) * um + fz
    r1x, r1y, r1z = dth * dpsi * cx + tx, dphi * dpsi * cy + ty, dphi * dth * cz + tz
    # stage 2 (state + h k1)
    p2, t2, s2 = phi + h * dphi, th + h * dth, psi + h * dpsi
    dp2, dt2, ds2 = dphi + h * r1x, dth + h * r1y, dpsi + h * r1z
    v2x, v2y, v2z = vx + h * a1x, vy + h * a1y, vz + h * a1z
    cphi, sphi, sth, cpsi, spsi = cos(p2), sin(p2), sin(t2), cos(s2), sin(s2)
    a2x = (cphi * sth * cpsi + sphi * spsi) * um + fx
    a2y = (cphi * sth * spsi - sphi * cpsi) * um + fy
    a2z = cphi * cos(t2) * um + fz
    r2x, r2y, r2z = dt2 * ds2 * cx + tx, dp2 * ds2 * cy + ty, dp2 * dt2 * cz + tz
    # stage 3 (state + h k2)
    p3, t3, s3 = phi + h * dp2, th + h * dt2, psi + h * ds2
    dp3, dt3, ds3 = dphi + h * r2x, dth + h * r2y, dpsi + h * r2z
    v3x, v3y, v3z = vx + h * a2x, vy + h * a2y, vz + h * a2z
    cphi, sphi, sth, cpsi, spsi = cos(p3), sin(p3), sin(t3), cos(s3), sin(s3)
    a3x = (cphi * sth * cpsi + sphi * spsi) * um + fx
    a3y = (cphi * sth * spsi - sphi * cpsi) * um + fy
    a3z = cphi * cos(t3) * um + fz
    r3x, r3y, r3z = dt3 * ds3 * cx + tx, dp3 * ds3 * cy + ty, dp3 * dt3 * cz + tz
    # stage 4 (state + dt k3)
    p4, t4, s4 = phi + dt * dp3, th + dt * dt3, psi + dt * ds3
    dp4, dt4, ds4 = dphi + dt * r3x, dth + dt * r3y, dpsi + dt * r3z
    v4x, v4y, v4z = vx + dt * a3x, vy + dt * a3y, vz + dt * a3z
    cphi, sphi, sth, cpsi, spsi = cos(p4), sin(p4), sin(t4), cos(s4), sin(s4)
    a4x = (cphi * sth * cpsi + sphi * spsi) * um + fx
    a4y = (cphi * sth * spsi - sphi * cpsi) * um + fy
    a4z = cphi * cos(t4) * um + fz
    r4x, r4y, r4z = dt4 * ds4 * cx + tx, dp4 * ds4 * cy + ty, dp4 * dt4 * cz + tz
    c = dt / 6.0
    return [x + c * (vx + 2.0 * (v2x + v3x) + v4x),
            y + c * (vy + 2.0 * (v2y + v3y) + v4y),
            z + c * (vz + 2.0 * (v2z + v3z) + v4z),
            vx + c * (a1x + 2.0 * (a2x + a3x) + a4x),
            vy + c * (a1y + 2.0 * (a2y + a3y) + a4y),
            vz + c * (a1z + 2.0 * (a2z + a3z) + a4z),
            phi + c * (dphi + 2.0 * (dp2 + dp3) + dp4),
            th + c * (dth + 2.0 * (dt2 + dt3) + dt4),
            psi + c * (dpsi + 2.0 * (ds2 + ds3) + ds4),
            dphi + c * (r1x + 2.0 * (r2x + r3x) + r4x),
            dth + c * (r1y + 2.0 * (r2y + r3y) + r4y),
            dpsi + c * (r1z + 2.0 * (r2z + r3z) + r4z)]


def body_rates_from_euler_rates(phi, theta, dphi, dtheta, dpsi, m=math):
    """omega = W(eta) eta' for Z-Y-X Euler angles: body rates (p, q, r) about body forward, left, up."""
    sphi, cphi = m.sin(phi), m.cos(phi)
    sth, cth = m.sin(theta), m.cos(theta)
    return (dphi - sth * dpsi,
            cphi * dtheta + sphi * cth * dpsi,
            -sphi * dtheta + cphi * cth * dpsi)


def specific_force_body(state, accel_world, m=math):
    """Accelerometer reading f = R^T (a - g_vec), g_vec = (0, 0, -g) already removed from `accel_world`.

    `accel_world` must be a + (0, 0, g), i.e. the non-gravitational acceleration in world z-up.
    """
    phi, theta, psi = state[6], state[7], state[8]
    cphi, sphi = m.cos(phi), m.sin(phi)
    cth, sth = m.cos(theta), m.sin(theta)
    cpsi, spsi = m.cos(psi), m.sin(psi)
    ax, ay, az = accel_world
    # columns of R are the body axes in world coordinates; f_i = (body axis i) . a
    bx = (cth * cpsi, cth * spsi, -sth)
    by = (sphi * sth * cpsi - cphi * spsi, sphi * sth * spsi + cphi * cpsi, sphi * cth)
    bz = (cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth)
    return (bx[0] * ax + bx[1] * ay + bx[2] * az, by[0] * ax + by[1] * ay + by[2] * az,
            bz[0] * ax + bz[1] * ay + bz[2] * az)


def hover_state(pos_m, psi_rad=0.0):
    """A state at rest at `pos_m` (z-up) with heading psi."""
    return [float(pos_m[0]), float(pos_m[1]), float(pos_m[2]), 0.0, 0.0, 0.0, 0.0, 0.0, float(psi_rad), 0.0, 0.0, 0.0]
