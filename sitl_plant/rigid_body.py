"""Second plant fidelity `rigid_body`: Newton-Euler with a quaternion, four rotors, motor lag, body drag. Pure.

Frames as everywhere in the pure cores: world x north, y west, z up; body forward, left, up (FLU);
q_wxyz rotates body to world (R(q) = Rz(psi) Ry(theta) Rx(phi) for the Z-Y-X Euler angles of the paper).

State (17): [x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r, T0, T1, T2, T3]: world position (m) and velocity
(m/s), attitude, body rates (rad/s, about forward, left, up) and the four rotors' actual thrusts (N).

Rotors (X frame, arm L, l = L / sqrt(2)), numbered counter-clockwise seen from above:
    0 front-left (+l, +l)   1 rear-left (-l, +l)   2 rear-right (-l, -l)   3 front-right (+l, -l)
Rotors 0 and 2 spin clockwise seen from above, 1 and 3 counter-clockwise: the drag torque of a rotor acts on
the body against the rotor's spin, d_i c_q T_i about body up with d = (+1, -1, +1, -1). The model works on
rotor thrust directly (T_i = k_f w_i^2 is never needed): drag torque Q_i = k_m w_i^2 = c_q T_i with
c_q = k_m / k_f (m). Allocation, u = A T:
    u1 = T0 + T1 + T2 + T3                    (thrust, N, along body up)
    u2 = l (T0 + T1 - T2 - T3)                (roll torque, sum of y_i T_i)
    u3 = l (-T0 + T1 + T2 - T3)               (pitch torque, -sum of x_i T_i: front thrust pitches nose up)
    u4 = c_q (T0 - T1 + T2 - T3)              (yaw torque)
A's rows are orthogonal, so the mixer is T_i = u1/4 + a2_i u2/(4 l) + a3_i u3/(4 l) + d_i u4/(4 c_q), each
clipped to [0, T_max] (no desaturation priority: what does not fit is cut, and flagged).

Dynamics (inputs: the clipped rotor thrust commands Tc_i, held over a step, the wind velocity w (world) and
an external test force F_ext (world; the plant config's constant + sine force), also held):
    p'   = v
    m v' = R (u1 e3) + R F_b + F_ext - m g e3,   F_b = -D R^T (v - w),  D = diag(body_drag_n_s_m)  (body)
    q'   = 1/2 q (x) (0, omega)
    I omega' = tau - omega x (I omega),          tau = (u2, u3, u4) of the ACTUAL rotor thrusts
    T_i' = (Tc_i - T_i) / tau_m                   (first-order lag on each rotor's thrust)
No rotor inertia (gyroscopic precession of the props), no blade flapping, no ground effect. Fixed-step RK4,
the quaternion renormalised after each step. The aerodynamic force R F_b is the whole linear drag on the
air-relative velocity: gusts enter through w, and in still air it still damps the vehicle's own motion.

Every function takes python floats (one vehicle: this runs 62,000 times per simulated mission).
"""
from __future__ import annotations

import math

from vehicle_interface.frames import euler_from_unit_quaternion, quaternion_from_euler
from vehicle_interface.vehicle import RotorParams, VehicleParams

from .dynamics import body_rates_from_euler_rates

STATE_NAMES = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "qw", "qx", "qy", "qz",
               "p_rad_s", "q_rad_s", "r_rad_s", "thrust0_n", "thrust1_n", "thrust2_n", "thrust3_n")

ROLL_SIGN = (1.0, 1.0, -1.0, -1.0)     # y_i / l
PITCH_SIGN = (-1.0, 1.0, 1.0, -1.0)    # -x_i / l
YAW_SIGN = (1.0, -1.0, 1.0, -1.0)      # d_i


class RigidBody:
    """The model's constants for one vehicle file (which must have a `rotors:` section), and its functions."""

    def __init__(self, p: VehicleParams):
        if p.rotors is None:
            raise ValueError(f"fidelity rigid_body needs a 'rotors:' section in the vehicle file "
                             f"(vehicle {p.name!r} has none; see the packaged vehicle.yaml)")
        r: RotorParams = p.rotors
        self.p, self.rotors = p, r
        self.mass_kg, self.g = p.mass_kg, p.gravity_m_s2
        self.ix, self.iy, self.iz = p.inertia_kg_m2.x, p.inertia_kg_m2.y, p.inertia_kg_m2.z
        self.l_m = r.arm_length_m / math.sqrt(2.0)
        self.c_q = r.torque_to_thrust_m
        self.t_max = r.max_rotor_thrust_n
        self.tau_m = r.motor_time_constant_s
        self.drag = tuple(float(d) for d in r.body_drag_n_s_m)

    # -- allocation -------------------------------------------------------------------------------------------

    def totals(self, thrusts):
        """(u1, u2, u3, u4) = A T: total thrust (N) and torques (N m, body FLU) of four rotor thrusts."""
        t0, t1, t2, t3 = thrusts
        return (t0 + t1 + t2 + t3, self.l_m * (t0 + t1 - t2 - t3), self.l_m * (-t0 + t1 + t2 - t3),
                self.c_q * (t0 - t1 + t2 - t3))

    def unclipped_rotor_thrusts(self, u):
        """A^-1 u: the rotor thrusts that give exactly u (may be negative or above T_max)."""
        u1, u2, u3, u4 = u
        a, b, c = 0.25 * u1, 0.25 * u2 / self.l_m, 0.25 * u3 / self.l_m
        d = 0.25 * u4 / self.c_q
        return tuple(a + ROLL_SIGN[i] * b + PITCH_SIGN[i] * c + YAW_SIGN[i] * d for i in range(4))

    def mix(self, u):
        """Rotor thrust commands for u, each clipped to [0, T_max]; and whether any was clipped."""
        raw = self.unclipped_rotor_thrusts(u)
        tmax = self.t_max
        cmd = tuple(0.0 if t < 0.0 else tmax if t > tmax else t for t in raw)
        return cmd, cmd != raw

    # -- state conversions ------------------------------------------------------------------------------------

    def state_from_paper(self, paper_state, rotor_thrusts):
        """The 17-state from a paper-model 12-state (Euler angles and Euler rates) and rotor thrusts."""
        s = [float(v) for v in paper_state]
        q = quaternion_from_euler(s[6], s[7], s[8])
        om = body_rates_from_euler_rates(s[6], s[7], s[9], s[10], s[11])
        return s[0:6] + list(q) + list(om) + [float(t) for t in rotor_thrusts]

    # -- forces -----------------------------------------------------------------------------------------------

    def aero_force_zup(self, s, wind_zup):
        """Linear body drag on the air-relative velocity, world z-up (N): R (-D R^T (v - w))."""
        r = rotation_matrix(s[6:10])
        return _drag_world(r, s[3] - wind_zup[0], s[4] - wind_zup[1], s[5] - wind_zup[2], self.drag)

    def accel_nongrav_zup(self, s, wind_zup, ext_force_zup):
        """a + g e3 (world z-up): (R u1 e3 + aerodynamic force + external force) / m."""
        r = rotation_matrix(s[6:10])
        f = _drag_world(r, s[3] - wind_zup[0], s[4] - wind_zup[1], s[5] - wind_zup[2], self.drag)
        u1 = s[13] + s[14] + s[15] + s[16]
        m = self.mass_kg
        return tuple((r[i][2] * u1 + f[i] + ext_force_zup[i]) / m for i in range(3))

    def specific_force_flu(self, s, wind_zup, ext_force_zup):
        """Accelerometer (body FLU, m/s^2): R^T (a + g e3) = (u1 e3 + F_b + R^T F_ext) / m."""
        r = rotation_matrix(s[6:10])
        a = self.accel_nongrav_zup(s, wind_zup, ext_force_zup)
        return tuple(r[0][j] * a[0] + r[1][j] * a[1] + r[2][j] * a[2] for j in range(3))

    # -- dynamics ---------------------------------------------------------------------------------------------

    def derivative(self, s, rotor_cmd, wind_zup, ext_force_zup):
        """Time derivative of the 17-state, rotor commands, wind and external force held."""
        _, _, _, vx, vy, vz, qw, qx, qy, qz, p, q, r, t0, t1, t2, t3 = s
        m = self.mass_kg
        rot = rotation_matrix((qw, qx, qy, qz))
        fx, fy, fz = _drag_world(rot, vx - wind_zup[0], vy - wind_zup[1], vz - wind_zup[2], self.drag)
        u1 = t0 + t1 + t2 + t3
        l, ix, iy, iz = self.l_m, self.ix, self.iy, self.iz
        u2 = l * (t0 + t1 - t2 - t3)
        u3 = l * (-t0 + t1 + t2 - t3)
        u4 = self.c_q * (t0 - t1 + t2 - t3)
        k = 1.0 / self.tau_m
        return [vx, vy, vz,
                (rot[0][2] * u1 + fx + ext_force_zup[0]) / m,
                (rot[1][2] * u1 + fy + ext_force_zup[1]) / m,
                (rot[2][2] * u1 + fz + ext_force_zup[2]) / m - self.g,
                0.5 * (-qx * p - qy * q - qz * r),
                0.5 * (qw * p + qy * r - qz * q),
                0.5 * (qw * q - qx * r + qz * p),
                0.5 * (qw * r + qx * q - qy * p),
                (u2 + (iy - iz) * q * r) / ix,
                (u3 + (iz - ix) * p * r) / iy,
                (u4 + (ix - iy) * p * q) / iz,
                (rotor_cmd[0] - t0) * k, (rotor_cmd[1] - t1) * k, (rotor_cmd[2] - t2) * k, (rotor_cmd[3] - t3) * k]

    def rk4_step(self, s, rotor_cmd, wind_zup, ext_force_zup, dt_s: float):
        """One classical RK4 step (inputs held), then the quaternion renormalised."""
        f = self.derivative
        h = 0.5 * dt_s
        k1 = f(s, rotor_cmd, wind_zup, ext_force_zup)
        k2 = f([a + h * b for a, b in zip(s, k1)], rotor_cmd, wind_zup, ext_force_zup)
        k3 = f([a + h * b for a, b in zip(s, k2)], rotor_cmd, wind_zup, ext_force_zup)
        k4 = f([a + dt_s * b for a, b in zip(s, k3)], rotor_cmd, wind_zup, ext_force_zup)
        c = dt_s / 6.0
        out = [a + c * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]
        n = 1.0 / math.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
        out[6] *= n
        out[7] *= n
        out[8] *= n
        out[9] *= n
        return out

    # -- invariants (tests) -----------------------------------------------------------------------------------

    def energy_j(self, s):
        """Translational + rotational kinetic energy + potential energy m g z (J)."""
        vx, vy, vz, p, q, r = s[3], s[4], s[5], s[10], s[11], s[12]
        return (0.5 * self.mass_kg * (vx * vx + vy * vy + vz * vz)
                + 0.5 * (self.ix * p * p + self.iy * q * q + self.iz * r * r) + self.mass_kg * self.g * s[2])

    def angular_momentum_world(self, s):
        """R I omega (kg m^2/s, world z-up)."""
        rot = rotation_matrix(s[6:10])
        h = (self.ix * s[10], self.iy * s[11], self.iz * s[12])
        return tuple(rot[i][0] * h[0] + rot[i][1] * h[1] + rot[i][2] * h[2] for i in range(3))


def _drag_world(rot, rx, ry, rz, drag):
    """R (-D R^T v_rel): linear drag diagonal in the body frame, returned in world coordinates."""
    bx = -drag[0] * (rot[0][0] * rx + rot[1][0] * ry + rot[2][0] * rz)
    by = -drag[1] * (rot[0][1] * rx + rot[1][1] * ry + rot[2][1] * rz)
    bz = -drag[2] * (rot[0][2] * rx + rot[1][2] * ry + rot[2][2] * rz)
    return (rot[0][0] * bx + rot[0][1] * by + rot[0][2] * bz,
            rot[1][0] * bx + rot[1][1] * by + rot[1][2] * bz,
            rot[2][0] * bx + rot[2][1] * by + rot[2][2] * bz)


def rotation_matrix(q_wxyz):
    """Body-to-world rotation of a unit quaternion, rows of the matrix as tuples."""
    w, x, y, z = q_wxyz
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
            (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
            (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)))


def euler_rates_from_body_rates(phi, theta, p, q, r):
    """eta' = W(eta)^-1 omega (inverse of dynamics.body_rates_from_euler_rates; singular at theta = +-90 deg)."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    cth = math.cos(theta)
    dpsi = (q * sphi + r * cphi) / cth
    return p + math.sin(theta) * dpsi, q * cphi - r * sphi, dpsi


def paper_state(s, psi_previous: float | None = None):
    """The paper model's 12-state view [x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi] of a
    17-state; psi unwrapped to the branch nearest `psi_previous` (continuous yaw, as the paper model's)."""
    phi, theta, psi = euler_from_unit_quaternion(s[6:10])
    if psi_previous is not None:
        psi = psi_previous + math.remainder(psi - psi_previous, 2.0 * math.pi)
    dphi, dtheta, dpsi = euler_rates_from_body_rates(phi, theta, s[10], s[11], s[12])
    return [s[0], s[1], s[2], s[3], s[4], s[5], phi, theta, psi, dphi, dtheta, dpsi]
