"""Many paper-fidelity vehicles stepped together (Monte Carlo): the arithmetic of PlantSim, vectorised. Pure.

`WindBatch` produces, per wind source (a seed and a wind config), the force PlantSim's WindModel would produce at
every physics step; `PlantBatch` integrates B vehicles of the paper's model, Eqs. (1)-(7), each reading one
source. The operations are PlantSim's, in the same order, on arrays of shape (B,) instead of Python floats, and
the random draws are the same (per seed: SeedSequence(seed).spawn(2) -> wind, IMU Generators; the Dryden
initial state, then its normals in C order): the wind forces are the scalar ones bit for bit, and a member's
state differs from the scalar one by the last-bit differences of numpy's sin/cos against the math module's
(tests/test_batch.py measures the agreement).

Ground: the batch keeps the z clamp (no landed state: its flights are not meant to reach the ground) but records
a touchdown per member where a step crosses z = 0 from above moving down, classified by sitl_plant.ground as the
scalar model does (`touchdowns`, `touchdown_crash`), so a crash touchdown is reported as one (docs/ground.md).

Supported: fidelity paper, couplings force and matched, IMU noise and bias, advection mean_wind (the gusts
depend on the seed only). `unsupported_reason` says why a configuration needs the scalar PlantSim instead
(fidelity rigid_body; advection air_relative, where the gusts depend on each vehicle's own motion).
"""
from __future__ import annotations

import math

import numpy as np

from . import wind as dryden
from .config import PlantConfig
from vehicle_interface.vehicle import VehicleParams
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.frames import zup_from_ned

from .ground import touchdown
from .models import matched_input_disturbance
from .plant import dryden_params_for


def unsupported_reason(cfg: PlantConfig) -> str | None:
    """None if the batch reproduces PlantSim for this config, else why not."""
    if cfg.fidelity != "paper":
        return f"fidelity {cfg.fidelity} (the batch integrates the paper model only)"
    if cfg.wind.advection != "mean_wind" and cfg.wind.turbulence != "none":
        return f"wind.advection {cfg.wind.advection} (the gusts depend on each vehicle's motion)"
    return None


class WindBatch:
    """The wind force (world z-up, N) of S sources at the current physics step; `advance()` moves one step on.

    Source j is PlantSim(cfgs[j], ..., seeds[j])'s WindModel with the start altitude `altitude_m`: the same
    Generator, draw order and per-step arithmetic. Turbulent sources must share the Dryden parameters and the
    step distance ds = max(mean speed, floor) dt (one config with different seeds, plus turbulence-free sources).
    """

    def __init__(self, cfgs, seeds, altitude_m: float, dt_s: float, dt_us: int, block: int = 4096):
        s = len(cfgs)
        self.n_sources = s
        self._dt_us = dt_us
        self.time_us = 0
        col = lambda f: np.array([f(c) for c in cfgs], float).T            # noqa: E731  (3, S)
        mean = []
        dirs = []
        for c in cfgs:
            to_rad = math.radians(c.mean_from_deg + 180.0)
            u_dir = (math.cos(to_rad), math.sin(to_rad))
            dirs.append(u_dir)
            mean.append(zup_from_ned((c.mean_speed_m_s * u_dir[0], c.mean_speed_m_s * u_dir[1], 0.0)))
        self._cu, self._su = np.array([d[0] for d in dirs]), np.array([d[1] for d in dirs])
        self._mean = np.array(mean, float).T
        self._drag = col(lambda c: c.drag_n_s_m)
        self._const = col(lambda c: zup_from_ned(c.constant_force_ned_n))
        self._sine = col(lambda c: zup_from_ned(c.sine_force_amplitude_ned_n))
        self._omega = np.array([2.0 * math.pi * c.sine_force_frequency_hz for c in cfgs])
        self._has_sine = bool(np.any(self._omega))
        params = [dryden_params_for(c, c.altitude_m if c.altitude_m is not None else altitude_m) for c in cfgs]
        turb = [j for j, p in enumerate(params) if p is not None]
        self._rngs = []
        self._state = np.zeros((5, s))
        self._coeffs = None
        if turb:
            p0 = params[turb[0]]
            ds = [max(cfgs[j].mean_speed_m_s, cfgs[j].airspeed_floor_m_s) * dt_s for j in turb]
            if any(params[j] != p0 for j in turb) or any(d != ds[0] for d in ds):
                raise ValueError("WindBatch: turbulent sources must share the Dryden parameters and step distance")
            self._params = p0
            self._coeffs = dryden._coeffs_scalar(p0, float(ds[0]))
            for j in turb:
                wind_ss, _ = np.random.SeedSequence(int(seeds[j])).spawn(2)
                rng = np.random.Generator(np.random.PCG64(wind_ss))
                self._state[:, j] = dryden.dryden_initial_state(p0, rng)
                self._rngs.append(rng)
            sv, sw = p0.sigma_v_m_s, p0.sigma_w_m_s
            st = self._state
            gust0 = np.array([st[0], sv * st[1] + sv * dryden._SQRT3 * st[2], sw * st[3] + sw * dryden._SQRT3 * st[4]])
        else:
            gust0 = np.zeros((3, s))
        self._turb_idx = np.array(turb, int)
        self._block = int(block)
        self._k0 = 0                     # physics step index of the first row of the current block
        self._i = 0
        self._forces = np.array([self._force(gust0, 0.0)])      # (rows, 3, S): this block's forces
        self.force_zup_n = self._forces[0]

    def _force(self, gust, time_s):
        """F = drag * (mean + gust rotated from the turbulence frame) + constant + sine: WindModel.force.
        gust (3, ...) with the sources last; time_s a float or an array broadcasting against it."""
        gu, gv, gw = gust
        cu, su = self._cu, self._su
        g0, g1, g2 = gu * cu - gv * su, -(gu * su + gv * cu), -gw
        cx, cy, cz = self._const
        if self._has_sine:
            t = np.asarray(time_s, float)
            sn = np.where(self._omega != 0.0, np.sin(self._omega * (t[..., None] if t.ndim else t)), 0.0)
            cx, cy, cz = cx + self._sine[0] * sn, cy + self._sine[1] * sn, cz + self._sine[2] * sn
        m, k = self._mean, self._drag
        return np.stack([k[0] * (m[0] + g0) + cx, k[1] * (m[1] + g1) + cy, k[2] * (m[2] + g2) + cz], axis=-2)

    def _next_block(self):
        """The forces of the next `block` physics steps: the Dryden recursion (dryden_step's arithmetic) step by
        step across sources, then the force of every step at once."""
        rows, s = self._block, self.n_sources
        start = self._k0 + len(self._forces)
        steps = np.arange(start, start + rows)
        if self._coeffs is not None:
            noise = np.zeros((rows, 5, s))
            for j, rng in zip(self._turb_idx, self._rngs):
                noise[:, :, j] = rng.standard_normal((rows, 5))
            (au, bu, fv11, fv12, fv22, cv11, cv21, cv22,
             fw11, fw12, fw22, cw11, cw21, cw22, gv1, gv2, gw1, gw2) = self._coeffs
            u, v1, v2, w1, w2 = self._state
            gust = np.empty((rows, 3, s))
            for i in range(rows):
                n0, n1, n2, n3, n4 = noise[i]
                u = au * u + bu * n0
                v1, v2 = fv11 * v1 + fv12 * v2 + cv11 * n1, fv22 * v2 - fv12 * v1 + cv21 * n1 + cv22 * n2
                w1, w2 = fw11 * w1 + fw12 * w2 + cw11 * n3, fw22 * w2 - fw12 * w1 + cw21 * n3 + cw22 * n4
                g = gust[i]
                g[0] = u
                g[1] = gv1 * v1 + gv2 * v2
                g[2] = gw1 * w1 + gw2 * w2
            self._state = np.array([u, v1, v2, w1, w2])
            gust = gust.transpose(1, 0, 2)                                  # (3, rows, S)
        else:
            gust = np.zeros((3, rows, s))
        self._k0 = start
        self._forces = self._force(gust, (steps * self._dt_us) * 1e-6)    # (rows, 3, S)

    def advance(self):
        """One physics step on: the force at the new time."""
        self.time_us += self._dt_us
        self._i += 1
        if self._i >= len(self._forces):
            self._next_block()
            self._i = 0
        self.force_zup_n = self._forces[self._i]


class PlantBatch:
    """B vehicles of the paper model: state (12, B), inputs held over a frame, member b reads wind source src[b].

    `apply_setpoint(ActuatorSetpoint)` takes arrays (B,) and (3, B) as PlantSim.apply_setpoint takes
    floats; `step_frame()` integrates physics_steps_per_frame RK4 steps; `sensors()` returns the IMU frame as
    arrays (time_us, pos, vel, euler, omega_flu, specific_force_flu), as PlantSim.sensors does.
    """

    def __init__(self, cfg: PlantConfig, vehicle: VehicleParams, start_state, wind: WindBatch, src, imu_seeds=None):
        reason = unsupported_reason(cfg)
        if reason:
            raise ValueError(f"PlantBatch: {reason}")
        self.cfg, self.p, self.wind = cfg, vehicle, wind
        self.src = np.asarray(src, int)
        b = self.src.size
        self.n = b
        self._identity_src = wind.n_sources == b and np.array_equal(self.src, np.arange(b))
        self.state = np.repeat(np.asarray(start_state, float).reshape(12, 1), b, axis=1)
        self.time_us = 0
        self.touchdowns = [[] for _ in range(b)]     # per member, sitl_plant.ground.Touchdown, oldest first
        self.touchdown_crash = np.zeros(b, bool)      # a crash touchdown so far
        self.touchdowns_seen = False                  # any member's
        self.dt_s = 1.0 / cfg.physics_rate_hz
        self._dt_us = int(round(1e6 / cfg.physics_rate_hz))
        p = vehicle
        self.u_cmd = np.array([np.full(b, p.mass_kg * p.gravity_m_s2), np.zeros(b), np.zeros(b), np.zeros(b)])
        self.matched = cfg.coupling == "matched"
        self.offset = np.zeros((2, b))          # matched: thrust offset (N) and its rate (N/s)
        imu = cfg.imu
        self._noisy = imu.accel_noise_std_m_s2 > 0 or imu.gyro_noise_std_rad_s > 0
        self._biased = any(imu.accel_bias_frd_m_s2) or any(imu.gyro_bias_frd_rad_s)
        if self._noisy or self._biased:
            if imu_seeds is None:
                raise ValueError("PlantBatch: IMU noise or bias needs imu_seeds (one per member)")
            self._imu_rngs = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(s)).spawn(2)[1]))
                              for s in imu_seeds]
        inertia = p.inertia_kg_m2
        ix, iy, iz = inertia.x, inertia.y, inertia.z
        self._cvec = np.array([(iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz]).reshape(3, 1)
        self._rot_a, self._rot_b = np.array([1, 0, 0]), np.array([2, 2, 1])   # theta' psi', phi' psi', phi' theta'

    @property
    def force_zup_n(self) -> np.ndarray:
        f = self.wind.force_zup_n
        return f if self._identity_src else f[:, self.src]

    def apply_setpoint(self, sp: ActuatorSetpoint):
        """PlantSim.apply_setpoint for every member (always armed)."""
        thrust_01, torque_norm_frd = sp
        p = self.p
        t = np.minimum(np.maximum(thrust_01, 0.0), 1.0)
        tq0 = np.minimum(np.maximum(torque_norm_frd[0], -1.0), 1.0)
        tq1 = np.minimum(np.maximum(-torque_norm_frd[1], -1.0), 1.0)
        tq2 = np.minimum(np.maximum(-torque_norm_frd[2], -1.0), 1.0)
        lim = p.max_torque_nm
        self.u_cmd = np.array([t * p.max_thrust_n, tq0 * lim.roll, tq1 * lim.pitch, tq2 * lim.yaw])

    def _matched_inputs(self, force):
        """PlantSim._update_applied for coupling matched: u_cmd + (offset, Delta(x)^-1 d) with d = F/m."""
        m = self.p.mass_kg
        zeta = self.u_cmd[0] + self.offset[0]
        du = matched_input_disturbance(self.state, zeta, (force[0] / m, force[1] / m, force[2] / m, 0.0), self.p)
        self._du0 = du[0]
        return np.array([zeta, self.u_cmd[1] + du[1], self.u_cmd[2] + du[2], self.u_cmd[3] + du[3]])

    def step_physics(self):
        """PlantSim.step_physics: RK4 with inputs and force held, ground clamp, matched leak, wind advance."""
        force = self.force_zup_n
        u = self._matched_inputs(force) if self.matched else self.u_cmd
        if self.matched:
            force = None
        before = self.state
        self.state = self._rk4(before, u, force, self.dt_s)
        s = self.state
        below = s[2] < 0.0
        if below.any():
            self._touch(np.flatnonzero(below & (s[5] <= 0.0) & (before[2] > 0.0)))
            s[2] = np.where(below, 0.0, s[2])
            s[5] = np.where(below, np.maximum(s[5], 0.0), s[5])
        if self.matched:
            off, rate = self.offset
            w = self.cfg.wind.matched_thrust_leak_rad_s
            dt = self.dt_s
            rate = rate + (self._du0 - 2.0 * w * rate - w * w * off) * dt
            self.offset = np.array([off + rate * dt, rate])
        self.time_us += self._dt_us
        self.wind.advance()

    def _touch(self, members):
        """Record a sitl_plant.ground.Touchdown for each member that reached the ground in this step (from above,
        moving down), as the scalar ground model does; the clamp then keeps it at z >= 0 (no landed state)."""
        s, t_s = self.state, (self.time_us + self._dt_us) * 1e-6
        for j in members:
            td = touchdown(t_s, s[0:3, j].tolist(), s[3:6, j].tolist(),
                           math.cos(s[6, j]) * math.cos(s[7, j]), self.cfg.ground)
            self.touchdowns[j].append(td)
            self.touchdowns_seen = True
            self.touchdown_crash[j] |= td.crash

    def step_frame(self):
        for _ in range(self.cfg.physics_steps_per_frame):
            self.step_physics()

    def _rk4(self, x, u, force, dt):
        """dynamics._rk4_scalar on arrays: the same stages and the same order of operations, each stage's
        derivative K = [velocity; acceleration; Euler rates; their rates] built as one (12, B) array."""
        p = self.p
        inertia = p.inertia_kg_m2
        u1, u2, u3, u4 = u
        tvec = np.array([u2 / inertia.x, u3 / inertia.y, u4 / inertia.z])
        um = u1 / p.mass_kg
        if force is None:
            fx = fy = 0.0 / p.mass_kg
            fz = 0.0 / p.mass_kg - p.gravity_m_s2
        else:
            fx, fy, fz = force[0] / p.mass_kg, force[1] / p.mass_kg, force[2] / p.mass_kg - p.gravity_m_s2
        cvec, ia, ib = self._cvec, self._rot_a, self._rot_b
        sin, cos, concat = np.sin, np.cos, np.concatenate

        def deriv(y):
            ang, rate = y[6:9], y[9:12]
            c, s = cos(ang), sin(ang)
            cphi, sphi, cth, sth, cpsi, spsi = c[0], s[0], c[1], s[1], c[2], s[2]
            cs = cphi * sth
            acc = ((cs * cpsi + sphi * spsi) * um + fx, (cs * spsi - sphi * cpsi) * um + fy, cphi * cth * um + fz)
            rot = rate[ia] * rate[ib] * cvec + tvec
            return concat((y[3:6], acc, rate, rot))

        h = 0.5 * dt
        k1 = deriv(x)
        k2 = deriv(x + h * k1)
        k3 = deriv(x + h * k2)
        k4 = deriv(x + dt * k3)
        return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)

    def sensors(self):
        """(time_us, pos (3,B), vel (3,B), euler (3,B), omega_flu (3,B), specific_force_flu (3,B)), z-up."""
        s, p = self.state, self.p
        u1 = self.u_cmd[0] + self.offset[0] if self.matched else self.u_cmd[0]
        force = (0.0, 0.0, 0.0) if self.matched else self.force_zup_n
        phi, theta, psi = s[6], s[7], s[8]
        cphi, sphi = np.cos(phi), np.sin(phi)
        cth, sth = np.cos(theta), np.sin(theta)
        cpsi, spsi = np.cos(psi), np.sin(psi)
        m = p.mass_kg
        a0 = cphi * sth * cpsi + sphi * spsi
        a1 = cphi * sth * spsi - sphi * cpsi
        a2 = cphi * cth
        ax, ay, az = (a0 * u1 + force[0]) / m, (a1 * u1 + force[1]) / m, (a2 * u1 + force[2]) / m
        dphi, dtheta, dpsi = s[9], s[10], s[11]
        om = np.array([dphi - sth * dpsi, cphi * dtheta + sphi * cth * dpsi, -sphi * dtheta + cphi * cth * dpsi])
        bx = (cth * cpsi, cth * spsi, -sth)
        by = (sphi * sth * cpsi - cphi * spsi, sphi * sth * spsi + cphi * cpsi, sphi * cth)
        bz = (a0, a1, a2)
        sf = np.array([b[0] * ax + b[1] * ay + b[2] * az for b in (bx, by, bz)])
        if self._noisy or self._biased:
            imu = self.cfg.imu
            ab = np.array(zup_from_ned(imu.accel_bias_frd_m_s2), float).reshape(3, 1)
            gb = np.array(zup_from_ned(imu.gyro_bias_frd_rad_s), float).reshape(3, 1)
            if self._noisy:
                draws = np.array([r.standard_normal(6) for r in self._imu_rngs]).T     # (6, B): accel, gyro
                na, ng = draws[:3] * imu.accel_noise_std_m_s2, draws[3:] * imu.gyro_noise_std_rad_s
            else:
                na = ng = 0.0
            sf = sf + ab + na
            om = om + gb + ng
        return self.time_us, s[0:3], s[3:6], s[6:9], om, sf


def telemetry_fields(sensors) -> np.ndarray:
    """sitl_plant.telemetry.fields_from_sensors on arrays: (16, B) = pos NED, vel NED, q_wxyz, omega FRD,
    specific force FRD (the numbers ODOMETRY + HIGHRES_IMU carry); yaw wrapped to (-pi, pi] for q."""
    _, pos, vel, euler, om, sf = sensors
    roll, pitch, yaw = euler[0], -euler[1], -euler[2]
    yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    out = np.empty((16, pos.shape[1]))
    out[0], out[1], out[2] = pos[0], -pos[1], -pos[2]
    out[3], out[4], out[5] = vel[0], -vel[1], -vel[2]
    out[6] = cr * cp * cy + sr * sp * sy
    out[7] = sr * cp * cy - cr * sp * sy
    out[8] = cr * sp * cy + sr * cp * sy
    out[9] = cr * cp * sy - sr * sp * cy
    out[10], out[11], out[12] = om[0], -om[1], -om[2]
    out[13], out[14], out[15] = sf[0], -sf[1], -sf[2]
    return out
