"""The plant's vehicle model, one interface over two fidelities (PlantConfig.fidelity).

`PaperModel`: Eqs. (1)-(7) (sitl_plant.dynamics) with the force or matched coupling of the disturbance;
`RigidBodyModel`: the quaternion rigid body with four rotors (sitl_plant.rigid_body). Both (VehicleModel):
`command(u_cmd)` holds thrust N and torques N m about body FLU (sets `mixer_saturated`); `hold_air(wind, t)`
reads the wind at the current instant, holds it over the next step and returns the disturbance force now
acting (world z-up, N); `step(dt_s, time_s)` integrates one RK4 step ending at `time_s` with the ground
(sitl_plant.ground: `ground.landed`, `ground.touchdowns`; a landed vehicle is pinned); views: `state` (the paper
12-state, for the log and the failsafe; writing it moves nothing), pos/vel/`q_wxyz`/body rates/specific force
(sensors, z-up/FLU), `u_applied` (thrust and torques acting now), `rotor_thrust_n` (None: no rotors). Pure.
"""
from __future__ import annotations

import math
from typing import Protocol

from vehicle_interface.frames import quaternion_from_euler, wrap_pi
from vehicle_interface.vehicle import VehicleParams

from .config import GroundConfig
from .dynamics import _rk4_scalar, body_rates_from_euler_rates, ns, specific_force_body, thrust_axis
from .ground import GroundContact, body_up_z, landed_body_state, landed_paper_state, lifts_off
from .rigid_body import RigidBody, paper_state

_ZERO3 = (0.0, 0.0, 0.0)


class VehicleModel(Protocol):
    state: list
    u_applied: tuple
    mixer_saturated: bool
    armed: bool
    rotor_thrust_n: tuple | None
    ground: GroundContact

    def command(self, u_cmd) -> None: ...
    def hold_air(self, wind, time_s: float) -> tuple: ...
    def step(self, dt_s: float, time_s: float = 0.0) -> None: ...
    @property
    def pos_zup_m(self) -> tuple: ...
    @property
    def vel_zup_m_s(self) -> tuple: ...
    @property
    def q_wxyz(self) -> tuple: ...
    def omega_flu_rad_s(self) -> tuple: ...
    def accel_nongrav_zup(self) -> tuple: ...
    def specific_force_flu(self) -> tuple: ...


def make_model(cfg, vehicle: VehicleParams, start_state) -> VehicleModel:
    """The model of cfg.fidelity (a PlantConfig), at rest in `start_state` (paper 12-state) with hover thrust."""
    if cfg.fidelity == "rigid_body":
        cfg.validate()            # a config made with dataclasses.replace was not checked: matched is paper-only
        model = RigidBodyModel(vehicle, start_state, cfg.ground)
        dt_s = 1.0 / cfg.physics_rate_hz
        if dt_s > 0.5 * model.rigid.tau_m:
            raise ValueError(f"fidelity rigid_body: the physics step {dt_s} s must be at most half the "
                             f"motor time constant {model.rigid.tau_m} s (raise physics_rate_hz)")
        return model
    return PaperModel(vehicle, start_state, cfg.coupling, cfg.wind.matched_thrust_leak_rad_s, cfg.ground)


def matched_input_disturbance(state, thrust_n, d, p: VehicleParams):
    """delta_u = Delta(x)^-1 d: returns (second derivative of thrust N/s^2, torque x, y, z N m).

    Delta's translational rows are [r3/m, zeta dr3/dphi/(m Ix), zeta dr3/dtheta/(m Iy), zeta dr3/dpsi/(m Iz)],
    yaw row [0, 0, 0, 1/Iz], r3 = (alpha, beta, gamma) of Eq. (7); d = (d_x, d_y, d_z, d_psi).
    Python floats or numpy arrays of one shape (sitl_plant.batch): the same arithmetic for both.
    """
    phi, theta, psi = state[6], state[7], state[8]
    m = ns(phi)
    cphi, sphi, cth, sth = m.cos(phi), m.sin(phi), m.cos(theta), m.sin(theta)
    cpsi, spsi = m.cos(psi), m.sin(psi)
    mass, ix, iy, iz = p.mass_kg, p.inertia_kg_m2.x, p.inertia_kg_m2.y, p.inertia_kg_m2.z
    alpha, beta, gamma = thrust_axis(phi, theta, psi, m)
    gam_big = cphi * spsi - sphi * sth * cpsi
    lam_big = cphi * cpsi + sphi * sth * spsi
    zeta = thrust_n
    du4 = iz * d[3]
    # right-hand side after removing the yaw column
    rx = d[0] + zeta * beta / (mass * iz) * du4
    ry = d[1] - zeta * alpha / (mass * iz) * du4
    rz = d[2]
    c1 = (alpha / mass, beta / mass, gamma / mass)
    c2 = (zeta * gam_big / (mass * ix), -zeta * lam_big / (mass * ix), -zeta * sphi * cth / (mass * ix))
    c3 = (zeta * gamma * cpsi / (mass * iy), zeta * gamma * spsi / (mass * iy), -zeta * cphi * sth / (mass * iy))
    det = _det3(c1, c2, c3)
    r = (rx, ry, rz)
    return (_det3(r, c2, c3) / det, _det3(c1, r, c3) / det, _det3(c1, c2, r) / det, du4)


def _det3(a, b, c):
    """Determinant of the 3x3 matrix with columns a, b, c."""
    return (a[0] * (b[1] * c[2] - b[2] * c[1]) - b[0] * (a[1] * c[2] - a[2] * c[1])
            + c[0] * (a[1] * b[2] - a[2] * b[1]))


class PaperModel:
    """Eqs. (1)-(7), with the disturbance force F (world z-up, N) coupled as PlantConfig.coupling says:
    - `force`: F enters the accelerations as T in Eqs. (1)-(3). The controller's linearized chain then sees
      q'''' = v + F''/m: the observer meets the second derivative of the force.
    - `matched`: the paper's idealisation, Eq. (14) read literally: q'''' = v + d with d = F/m (the force per
      unit mass, read as m/s^4), d_psi = 0. It is realised as a disturbance matched to the inputs (while
      armed): delta_u = Delta(x)^-1 d is added to the torques, and its thrust component (the second
      derivative of thrust, as in the dynamic extension) is integrated twice into a thrust offset, through a
      leak s^2/(s + w)^2 (w = wind.matched_thrust_leak_rad_s): without it a vertical d with a nonzero mean
      makes the commanded thrust drift as the double integral of d (below zero within seconds in light
      turbulence). So d_x, d_y enter exactly in level flight; d_z, and the thrust part of tilted d_x, d_y,
      enter high-passed below w. README explains.
    """
    mixer_saturated = False
    rotor_thrust_n = None

    def __init__(self, p: VehicleParams, start_state, coupling: str, matched_leak_rad_s: float,
                 ground: GroundConfig = GroundConfig()):
        self.p = p
        self.state = [float(s) for s in start_state]
        self.ground = GroundContact(ground, self.state[2])
        if self.ground.landed:
            self.state = landed_paper_state(self.state)
        self.matched = coupling == "matched"
        self._leak = matched_leak_rad_s
        self.armed = True
        self.u_cmd = (p.mass_kg * p.gravity_m_s2, 0.0, 0.0, 0.0)
        self.u_applied = self.u_cmd
        self.matched_thrust_offset = [0.0, 0.0]   # (offset N, its rate N/s): the matched thrust channel
        self._wind_force = _ZERO3                  # F at the current instant
        self._air = (None, 0.0)                    # the wind model and time of the last hold_air
        self._force = _ZERO3                       # what enters Eqs. (1)-(3): F (force) or 0 (matched)

    def command(self, u_cmd):
        self.u_cmd = u_cmd
        self._update_applied()

    def _update_applied(self):
        u1, u2, u3, u4 = self.u_cmd
        if self.matched and self.armed:
            off = self.matched_thrust_offset[0]
            m = self.p.mass_kg
            f = self._wind_force
            self._du = matched_input_disturbance(self.state, u1 + off, (f[0] / m, f[1] / m, f[2] / m, 0.0), self.p)
            u1, u2, u3, u4 = u1 + off, u2 + self._du[1], u3 + self._du[2], u4 + self._du[3]
        self.u_applied = (u1, u2, u3, u4)

    def hold_air(self, wind, time_s: float) -> tuple:
        f = self._wind_force = wind.state.force_zup_n
        self._air = (wind, time_s)        # for the ground's z force (its test force alone) if landed
        if self.matched:
            self._update_applied()        # the matched disturbance follows F and the state
        else:
            self._force = f
        return f

    def step(self, dt_s: float, time_s: float = 0.0):
        """One RK4 step ending at time_s; the ground: a touchdown lands, a landed state stays or lifts off."""
        if self.ground.landed:
            self._step_landed(dt_s)
        else:
            s = _rk4_scalar(self.state, self.u_applied, self._force, self.p, dt_s)
            if s[2] <= 0.0:
                s = self._contact(s, time_s)
            self.state = s
        if self.matched and self.armed:
            # leaky double integrator: zeta_d'' = du1 - 2 w zeta_d' - w^2 zeta_d (semi-implicit Euler)
            off, rate = self.matched_thrust_offset
            w = self._leak
            rate += (self._du[0] - 2.0 * w * rate - w * w * off) * dt_s
            self.matched_thrust_offset = [off + rate * dt_s, rate]

    def _contact(self, s, time_s: float):
        if s[5] > 0.0:              # below the ground moving up (a start below it): only not below
            s[2] = 0.0
            return s
        self.ground.touch(time_s, s[0:3], s[3:6], math.cos(s[6]) * math.cos(s[7]))
        return landed_paper_state(s)

    def _step_landed(self, dt_s: float):
        """Pinned (the state does not move) unless u1 - m g + F_z > 0 (u1 commanded, F_z the held test force's
        z: sitl_plant.ground): then the step from rest lifts off."""
        p = self.p
        wind, t_held = self._air
        if lifts_off(self.u_cmd[0], p.mass_kg * p.gravity_m_s2, wind.test_force_zup(t_held)[2]):
            s = _rk4_scalar(self.state, self.u_applied, self._force, p, dt_s)
            if s[2] > 0.0:
                self.ground.landed = False
                self.state = s

    @property
    def pos_zup_m(self) -> tuple:
        return tuple(self.state[0:3])

    @property
    def vel_zup_m_s(self) -> tuple:
        return tuple(self.state[3:6])

    @property
    def q_wxyz(self) -> tuple:
        """q of the Euler angles, yaw wrapped to (-pi, pi] (so q does not change sign with each turn). Written
        so that flip_quaternion of it is bit for bit the NED q the telemetry always sent,
        quaternion_from_euler(phi, -theta, wrap_pi(-psi)): sin and atan2 are odd to the last bit."""
        s = self.state
        return quaternion_from_euler(s[6], s[7], wrap_pi(s[8]))

    def omega_flu_rad_s(self) -> tuple:
        s = self.state
        return body_rates_from_euler_rates(s[6], s[7], s[9], s[10], s[11])

    def accel_nongrav_zup(self) -> tuple:
        """a + g e_z = (r3 u1 + F) / m (world z-up), F as it enters Eqs. (1)-(3); landed: g e_z (at rest)."""
        if self.ground.landed:
            return (0.0, 0.0, self.p.gravity_m_s2)
        s = self.state
        u1 = self.u_applied[0]
        f = self._force
        a = thrust_axis(s[6], s[7], s[8])
        m = self.p.mass_kg
        return ((a[0] * u1 + f[0]) / m, (a[1] * u1 + f[1]) / m, (a[2] * u1 + f[2]) / m)

    def specific_force_flu(self) -> tuple:
        return specific_force_body(self.state, self.accel_nongrav_zup())


class RigidBodyModel:
    """sitl_plant.rigid_body: the commanded (u1..u4) go through the X mixer (each rotor clipped to [0, T_max],
    flagged in `mixer_saturated`; `rotor_thrust_cmd_n`) and the motor lag; `u_applied` is the actual total
    thrust and torques of the lagged rotors. The wind acts through body drag on the air-relative velocity, plus
    the config's constant and sine test forces. `state` is the paper 12-vector view (Euler angles from q, yaw
    unwrapped, Euler rates from body rates), refreshed after every step; the rigid-body state is `body_state`."""
    armed = True          # no matched coupling here: the motors' state is the rotor thrusts

    def __init__(self, p: VehicleParams, start_state, ground: GroundConfig = GroundConfig()):
        self.rigid = RigidBody(p)
        self.state = [float(s) for s in start_state]
        self.command((p.mass_kg * p.gravity_m_s2, 0.0, 0.0, 0.0))  # the motors start at the hover thrust
        self.body_state = self.rigid.state_from_paper(self.state, self.rotor_thrust_cmd_n)
        self.ground = GroundContact(ground, self.state[2])
        if self.ground.landed:
            self.body_state = landed_body_state(self.body_state)
        self._wind_zup = self._ext_zup = _ZERO3
        self._refresh()

    def command(self, u_cmd):
        self.u_cmd = u_cmd
        self.rotor_thrust_cmd_n, self.mixer_saturated = self.rigid.mix(u_cmd)

    def command_rotors(self, thrusts_n):
        """Rotor thrust commands (N, sitl_plant.rigid_body's rotor order) without the mixer, each clipped to
        [0, T_max] (flagged in `mixer_saturated`); `u_cmd` their totals."""
        tmax = self.rigid.t_max
        cmd = tuple(0.0 if t < 0.0 else tmax if t > tmax else float(t) for t in thrusts_n)
        self.rotor_thrust_cmd_n, self.mixer_saturated = cmd, cmd != tuple(thrusts_n)
        self.u_cmd = self.rigid.totals(cmd)

    def hold_air(self, wind, time_s: float) -> tuple:
        """Wind velocity and test force held over the next step; returns drag + test force (world z-up)."""
        self._wind_zup = wind.wind_zup_m_s(wind.state.gust_uvw_m_s)
        self._ext_zup = ext = wind.test_force_zup(time_s)
        aero = self.rigid.aero_force_zup(self.body_state, self._wind_zup)
        return (aero[0] + ext[0], aero[1] + ext[1], aero[2] + ext[2])

    def step(self, dt_s: float, time_s: float = 0.0):
        """One RK4 step ending at time_s; the ground as PaperModel.step (the rotors' lag runs also when landed)."""
        s = self.rigid.rk4_step(self.body_state, self.rotor_thrust_cmd_n, self._wind_zup, self._ext_zup, dt_s)
        if self.ground.landed:
            s = self._step_landed(s)
        elif s[2] <= 0.0:
            s = self._contact(s, time_s)
        self.body_state = s
        self._refresh()

    def _contact(self, s, time_s: float):
        if s[5] > 0.0:              # below the ground moving up (a start below it): only not below
            s[2] = 0.0
            return s
        self.ground.touch(time_s, s[0:3], s[3:6], body_up_z(s[6:10]))
        return landed_body_state(s)

    def _step_landed(self, s):
        """`s`, the step from the pinned state, if thrust - m g + F_z > 0 lifts it off; else the pinned state
        with the rotors' new thrusts. Thrust (the rotors' at the step's start) and F_z (the held test force's z:
        sitl_plant.ground) as they were over the step."""
        old = self.body_state
        rb = self.rigid
        if lifts_off(self.u_applied[0], rb.mass_kg * rb.g, self._ext_zup[2]) and s[2] > 0.0:
            self.ground.landed = False
            return s
        return old[0:13] + s[13:17]

    def _refresh(self):
        s = self.body_state
        self.state = paper_state(s, self.state[8])
        self.u_applied = self.rigid.totals(s[13:17])

    @property
    def rotor_thrust_n(self) -> tuple:
        """The four rotors' actual (lagged) thrusts (N)."""
        return tuple(self.body_state[13:17])

    @property
    def pos_zup_m(self) -> tuple:
        return tuple(self.body_state[0:3])

    @property
    def vel_zup_m_s(self) -> tuple:
        return tuple(self.body_state[3:6])

    @property
    def q_wxyz(self) -> tuple:
        return tuple(self.body_state[6:10])

    def omega_flu_rad_s(self) -> tuple:
        return tuple(self.body_state[10:13])

    def accel_nongrav_zup(self) -> tuple:
        if self.ground.landed:
            return (0.0, 0.0, self.rigid.g)       # at rest: the ground's reaction balances the rest
        return self.rigid.accel_nongrav_zup(self.body_state, self._wind_zup, self._ext_zup)

    def specific_force_flu(self) -> tuple:
        if self.ground.landed:
            return (0.0, 0.0, self.rigid.g)       # level at rest
        return self.rigid.specific_force_flu(self.body_state, self._wind_zup, self._ext_zup)
