"""The simulated vehicle: a model (sitl_plant.models) + wind + IMU + actuator scaling + the clock. Pure (no IO).

PlantSim.apply_setpoint takes the normalised ActuatorSetpoint and is the one place it is clipped (flagged in
`saturated`); the model of PlantConfig.fidelity (`paper`: Eqs. 1-7 with the force or matched coupling;
`rigid_body`: quaternion rigid body, four rotors) integrates it. The wind (WindModel) gives the disturbance
force F = drag * (mean wind + Dryden gust) + constant + sine in world z-up, N (the paper model has no drag on
its own motion, so with no wind F = 0 exactly); the rigid body instead drags on the air-relative velocity
and `wind.state.force_zup_n` is then its aerodynamic + test force. `sensors` samples the IMU (z-up/FLU),
`true_frame` gives the true state in the same form.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.frames import flu_from_frd, zup_from_ned
from vehicle_interface.vehicle import VehicleParams

from . import wind as dryden
from .config import PlantConfig, WindConfig
from .models import make_model


def dryden_params_for(cfg: WindConfig, altitude_m: float) -> dryden.DrydenParams | None:
    """Turbulence parameters of a wind config at `altitude_m` (None for turbulence: none)."""
    if cfg.turbulence == "none":
        return None
    if cfg.turbulence == "custom":
        su, sv, sw = cfg.sigma_uvw_m_s
        lu, lv, lw = cfg.length_uvw_m
        return dryden.DrydenParams(su, sv, sw, lu, lv, lw)
    w20_kt = cfg.w20_kt if cfg.w20_kt is not None else dryden.W20_PRESETS_KT[cfg.turbulence]
    return dryden.mil_f_8785c_low_altitude(altitude_m, w20_kt * dryden.KNOT_M_S)


@dataclass
class WindState:
    """Dryden filter state plus what it produced at the current time."""
    filter_state: list | None
    gust_uvw_m_s: tuple
    force_zup_n: tuple


class WindModel:
    """Wind velocity and the force it makes, stepped in distance (frozen field) by the air-relative speed."""

    def __init__(self, cfg: WindConfig, altitude_m: float, rng: np.random.Generator):
        self.cfg = cfg
        self.params = dryden_params_for(cfg, cfg.altitude_m if cfg.altitude_m is not None else altitude_m)
        self._rng = rng
        self._set_mean(cfg)
        self._const_zup = zup_from_ned(cfg.constant_force_ned_n)
        self._sine_zup = zup_from_ned(cfg.sine_force_amplitude_ned_n)
        self._omega = 2.0 * math.pi * cfg.sine_force_frequency_hz
        if self.params is not None:
            self._noise = dryden.DrydenNoiseStream(rng)
            fstate = dryden.dryden_initial_state(self.params, rng)
            gust = dryden.dryden_gust(fstate, self.params)
        else:
            self._noise, fstate, gust = None, None, (0.0, 0.0, 0.0)
        self._mean_advection = cfg.advection == "mean_wind"
        self.state = WindState(fstate, gust, (0.0, 0.0, 0.0))
        self.state.force_zup_n = self.force(gust, 0.0)

    def _set_mean(self, cfg: WindConfig):
        """Mean wind of cfg (speed, direction it blows FROM), kept as a NED unit vector and a z-up velocity."""
        to_rad = math.radians(cfg.mean_from_deg + 180.0)
        self._u_dir_ned = (math.cos(to_rad), math.sin(to_rad))
        mean_ned = (cfg.mean_speed_m_s * self._u_dir_ned[0], cfg.mean_speed_m_s * self._u_dir_ned[1], 0.0)
        self.mean_zup_m_s = zup_from_ned(mean_ned)
        self._mean_airspeed = max(cfg.mean_speed_m_s, cfg.airspeed_floor_m_s)

    def set_mean(self, speed_m_s: float, from_deg: float):
        """A new mean wind at run time; the gust state carries on (the force updates at the next advance)."""
        self.cfg = replace(self.cfg, mean_speed_m_s=float(speed_m_s), mean_from_deg=float(from_deg))
        self._set_mean(self.cfg)

    def set_turbulence(self, level: str, altitude_m: float):
        """A new turbulence preset (none | light | moderate | severe) at run time: the Dryden parameters at
        `altitude_m` (the config's altitude_m if set) and a fresh filter state drawn from the same stream."""
        cfg = self.cfg = replace(self.cfg, turbulence=level, w20_kt=None)
        self.params = dryden_params_for(cfg, cfg.altitude_m if cfg.altitude_m is not None else altitude_m)
        st = self.state
        if self.params is None:
            self._noise, st.filter_state, st.gust_uvw_m_s = None, None, (0.0, 0.0, 0.0)
            return
        if self._noise is None:
            self._noise = dryden.DrydenNoiseStream(self._rng)
        st.filter_state = dryden.dryden_initial_state(self.params, self._rng)
        st.gust_uvw_m_s = dryden.dryden_gust(st.filter_state, self.params)

    def wind_zup_m_s(self, gust_uvw):
        """Mean wind + gust, world z-up (gust u along the mean wind, v to its right, w down)."""
        cu, su = self._u_dir_ned
        gu, gv, gw = gust_uvw
        gust_ned = (gu * cu - gv * su, gu * su + gv * cu, gw)
        g = zup_from_ned(gust_ned)
        return (self.mean_zup_m_s[0] + g[0], self.mean_zup_m_s[1] + g[1], self.mean_zup_m_s[2] + g[2])

    def force(self, gust_uvw, time_s: float):
        """F = drag * (mean wind + gust) + constant + sine, world z-up (N)."""
        wx, wy, wz = self.wind_zup_m_s(gust_uvw)
        kx, ky, kz = self.cfg.drag_n_s_m
        cx, cy, cz = self._const_zup
        if self._omega:
            s = math.sin(self._omega * time_s)
            cx, cy, cz = cx + self._sine_zup[0] * s, cy + self._sine_zup[1] * s, cz + self._sine_zup[2] * s
        return (kx * wx + cx, ky * wy + cy, kz * wz + cz)

    def test_force_zup(self, time_s: float):
        """The constant + sine test force alone (world z-up, N): the rigid_body fidelity adds it to its drag."""
        cx, cy, cz = self._const_zup
        if self._omega:
            s = math.sin(self._omega * time_s)
            cx, cy, cz = cx + self._sine_zup[0] * s, cy + self._sine_zup[1] * s, cz + self._sine_zup[2] * s
        return (cx, cy, cz)

    def advance(self, vel_zup_m_s, dt_s: float, time_s: float):
        """Advect the frozen field past the vehicle by V dt; update gust and force at time_s.

        advection mean_wind (default): V = max(|mean wind|, floor), Taylor's frozen-turbulence view for a
        vehicle that is slow next to the wind: the gust time series depends on the seed only, so every
        controller meets the same gusts (paired comparisons). air_relative: V = max(|v - v_mean|, floor),
        the aircraft reading of MIL-F-8785C (V = airspeed): the gusts then depend on how the vehicle flies.
        """
        st = self.state
        if self.params is not None:
            if self._mean_advection:
                airspeed = self._mean_airspeed
            else:
                rx = vel_zup_m_s[0] - self.mean_zup_m_s[0]
                ry = vel_zup_m_s[1] - self.mean_zup_m_s[1]
                rz = vel_zup_m_s[2] - self.mean_zup_m_s[2]
                airspeed = max(math.sqrt(rx * rx + ry * ry + rz * rz), self.cfg.airspeed_floor_m_s)
            st.filter_state, st.gust_uvw_m_s = dryden.dryden_step(
                st.filter_state, self.params, airspeed * dt_s, self._noise.next())
        st.force_zup_n = self.force(st.gust_uvw_m_s, time_s)


@dataclass
class SensorFrame:
    """What the vehicle measures at one instant, in the paper's z-up frame (body forward, left, up)."""
    time_us: int
    pos_zup_m: tuple
    vel_zup_m_s: tuple
    q_wxyz: tuple                 # attitude (body FLU -> world z-up), the model's own (rigid_body: its state)
    euler_rad: tuple              # roll, pitch, yaw (Z-Y-X) of the paper-state view (yaw not wrapped)
    omega_flu_rad_s: tuple        # body rates
    specific_force_flu_m_s2: tuple


class PlantSim:
    """One simulated vehicle: the model of cfg.fidelity (sitl_plant.models) + wind + IMU noise + the clock.
    `apply_setpoint` takes the normalized actuator setpoint (the one place it is clipped); `step_frame`
    integrates one frame (physics_steps_per_frame RK4 steps); `sensors` samples the IMU."""

    def __init__(self, cfg: PlantConfig, vehicle: VehicleParams, start_state, seed: int):
        """Wind and IMU noise draw from two independent Generators spawned from `seed` (no global RNG), so
        sampling the IMU more or less often never changes the wind realisation."""
        self.cfg, self.p = cfg, vehicle
        self.time_us = 0
        self.dt_s = 1.0 / cfg.physics_rate_hz
        self._dt_us = int(round(1e6 / cfg.physics_rate_hz))
        self.model = make_model(cfg, vehicle, start_state)
        self.saturated = self.model.mixer_saturated
        wind_ss, imu_ss = np.random.SeedSequence(seed).spawn(2)
        self.wind = WindModel(cfg.wind, self.model.state[2], np.random.Generator(np.random.PCG64(wind_ss)))
        self._imu_rng = np.random.Generator(np.random.PCG64(imu_ss))
        self.wind.state.force_zup_n = self.model.hold_air(self.wind, 0.0)

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    @property
    def state(self) -> list:
        """The paper-model 12-state [x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi] (z-up)."""
        return self.model.state

    @property
    def u_applied(self) -> tuple:
        """Thrust (N) and torques (N m, body FLU) acting now."""
        return self.model.u_applied

    @property
    def armed(self) -> bool:
        return self.model.armed

    @property
    def ground(self):
        """The model's sitl_plant.ground.GroundContact (landed flag, touchdowns, last_touchdown)."""
        return self.model.ground

    @property
    def landed(self) -> bool:
        """On the ground (pinned: sitl_plant.ground), from a touchdown or from a start at height <= 0."""
        return self.model.ground.landed

    @property
    def touchdowns(self) -> list:
        """Every sitl_plant.ground.Touchdown so far, oldest first."""
        return self.model.ground.touchdowns

    @armed.setter
    def armed(self, value: bool):
        self.model.armed = value

    def apply_setpoint(self, sp: ActuatorSetpoint):
        """Thrust 0..1 and roll/pitch/yaw torques -1..1 about body FRD (SET_ACTUATOR_CONTROL_TARGET group 0),
        clipped here (and only here: `saturated` flags it, or the rigid body's rotor clipping) and scaled by
        the vehicle file's limits; FRD -> the model's forward-left-up. Disarmed: zero thrust and torques."""
        thrust_01 = sp.thrust_01
        torque_norm = flu_from_frd(sp.torque_frd_norm)
        p = self.p
        t = min(max(thrust_01, 0.0), 1.0)
        tq = (min(max(torque_norm[0], -1.0), 1.0), min(max(torque_norm[1], -1.0), 1.0),
              min(max(torque_norm[2], -1.0), 1.0))
        clipped = t != thrust_01 or tq[0] != torque_norm[0] or tq[1] != torque_norm[1] \
            or tq[2] != torque_norm[2]
        if not self.model.armed:
            t, tq = 0.0, (0.0, 0.0, 0.0)
        lim = p.max_torque_nm
        self.model.command((t * p.max_thrust_n, tq[0] * lim.roll, tq[1] * lim.pitch, tq[2] * lim.yaw))
        self.saturated = clipped or self.model.mixer_saturated

    def apply_physical(self, u):
        """Thrust (N) and torques (N m, body FLU) directly, without normalisation or clipping (failsafe, tests);
        `saturated` then flags only the rigid body's rotor clipping."""
        self.model.command(tuple(float(x) for x in u))
        self.saturated = self.model.mixer_saturated

    def apply_rotor_thrusts(self, thrusts_n):
        """Rotor thrust commands (N) straight to the rigid_body fidelity's rotors (ArduPilot's motors through
        sitl_plant.ardupilot_json), each clipped to [0, T_max]; `saturated` flags the clipping."""
        self.model.command_rotors(thrusts_n)
        self.saturated = self.model.mixer_saturated

    def step_physics(self):
        """One RK4 step of dt = 1/physics_rate with inputs and air held; then time and wind advance."""
        dt = self.dt_s
        m, w = self.model, self.wind
        self.time_us += self._dt_us
        t = self.time_us * 1e-6
        m.step(dt, t)
        w.advance(m.vel_zup_m_s, dt, t)
        w.state.force_zup_n = m.hold_air(w, t)

    def set_wind(self, speed_m_s: float, from_deg: float, turbulence: str | None = None):
        """Mean wind (m/s, direction it blows FROM, deg) and optionally the turbulence preset, at run time
        (SIM_WIND_*); a changed preset re-creates the Dryden parameters at the current height. The force on the
        vehicle is updated now."""
        w = self.wind
        w.set_mean(speed_m_s, from_deg)
        if turbulence is not None and turbulence != w.cfg.turbulence:
            w.set_turbulence(turbulence, self.model.state[2])
        w.state.force_zup_n = w.force(w.state.gust_uvw_m_s, self.time_s)
        w.state.force_zup_n = self.model.hold_air(w, self.time_s)

    def set_imu_noise(self, accel_std_m_s2: float, gyro_std_rad_s: float):
        """IMU white-noise standard deviations at run time (SIM_ACC_NOISE, SIM_GYR_NOISE)."""
        self.cfg = replace(self.cfg, imu=replace(self.cfg.imu, accel_noise_std_m_s2=float(accel_std_m_s2),
                                                 gyro_noise_std_rad_s=float(gyro_std_rad_s)))

    def step_frame(self):
        for _ in range(self.cfg.physics_steps_per_frame):
            self.step_physics()

    def accel_nongrav_zup(self):
        """a + g e_z: the non-gravitational acceleration in world z-up at the current instant."""
        return self.model.accel_nongrav_zup()

    def true_frame(self) -> SensorFrame:
        """The true state as a SensorFrame (no IMU noise or bias; draws nothing from the noise stream)."""
        m = self.model
        s = m.state
        return SensorFrame(self.time_us, m.pos_zup_m, m.vel_zup_m_s, m.q_wxyz, tuple(s[6:9]), m.omega_flu_rad_s(),
                           m.specific_force_flu())

    def sensors(self) -> SensorFrame:
        """The IMU's frame: true_frame with the IMU's bias and white noise on the body rates and specific force."""
        f = self.true_frame()
        imu = self.cfg.imu
        if imu.accel_noise_std_m_s2 > 0 or imu.gyro_noise_std_rad_s > 0 or any(imu.accel_bias_frd_m_s2) \
                or any(imu.gyro_bias_frd_rad_s):
            om, sf = f.omega_flu_rad_s, f.specific_force_flu_m_s2
            na = self._imu_rng.standard_normal(3) * imu.accel_noise_std_m_s2
            ng = self._imu_rng.standard_normal(3) * imu.gyro_noise_std_rad_s
            ab = flu_from_frd(imu.accel_bias_frd_m_s2)
            gb = flu_from_frd(imu.gyro_bias_frd_rad_s)
            sf = tuple(sf[i] + ab[i] + float(na[i]) for i in range(3))
            om = tuple(om[i] + gb[i] + float(ng[i]) for i in range(3))
            f = replace(f, omega_flu_rad_s=om, specific_force_flu_m_s2=sf)
        return f
