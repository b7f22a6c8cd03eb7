"""The autopilot's inner loops behind its offboard setpoints (PX4 / ArduCopter style cascade). Pure (no IO).

position P -> velocity PID -> acceleration -> thrust vector (tilt limit) -> attitude + collective thrust;
attitude (quaternion error, P to body rates, rate limit) -> body-rate PID (derivative on the measurement,
clamped integrator with conditional anti-windup) -> normalised torque -1..1 -> N m by the vehicle's limits.
Everything is NED / body FRD like the firmware; `step` returns (thrust_n along body -z_FRD, torque_frd_nm).
Gains are the firmware's default parameters by their names (`default_params`, `gains_for`); values, meaning
and sources are in docs/autopilot.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from vehicle_interface.frames import euler_from_quaternion
from vehicle_interface.vehicle import VehicleParams

G_M_S2 = 9.80665     # CONSTANTS_ONE_G (PX4) / GRAVITY_MSS (ArduPilot): the firmware's g in its equations


# -- targets ----------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RateTarget:
    """Body rates (FRD, rad/s) and normalised collective thrust 0..1 (SET_ATTITUDE_TARGET rate mode)."""
    omega_frd_rad_s: tuple
    thrust_01: float


@dataclass(frozen=True)
class AttitudeTarget:
    """Attitude q_wxyz (body FRD -> NED), thrust 0..1; yaw_rate_rad_s replaces the yaw angle when given."""
    q_wxyz: tuple
    thrust_01: float
    yaw_rate_rad_s: float | None = None


@dataclass(frozen=True)
class VelocityTarget:
    """Velocity NED (m/s); yaw_rad None holds the heading."""
    vel_ned_m_s: tuple
    yaw_rad: float | None = None


@dataclass(frozen=True)
class PositionTarget:
    """Position NED (m) with a velocity feed-forward; yaw_rad None holds the heading."""
    pos_ned_m: tuple
    yaw_rad: float | None = None
    vel_ff_ned_m_s: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ClimbRateAttitudeTarget:
    """Roll/pitch/yaw from q_wxyz with the altitude held by a climb rate (m/s, up positive): ArduCopter's
    GUIDED_NOGPS thrust-as-climb-rate (see climb_rate_from_thrust)."""
    q_wxyz: tuple
    climb_rate_m_s: float


# -- gains ------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RatePidGains:
    """One body axis: u = K (P e + I_int - D d(omega)/dt) + FF omega_sp, normalised torque per rad/s."""
    p: float
    i: float
    d: float
    ff: float = 0.0
    k: float = 1.0
    i_lim: float = 0.3          # |I_int| <= i_lim (normalised torque)


@dataclass(frozen=True)
class LoopGains:
    """All gains and limits of the cascade in SI units (rad, m, s), NED / FRD."""
    dialect: str
    rate: tuple                 # RatePidGains roll, pitch, yaw
    rate_dterm_cutoff_hz: tuple  # low-pass on the D term's measured angular acceleration, roll, pitch, yaw
    att_p: tuple                # rad/s per rad, roll, pitch, yaw
    att_accel_max_rad_s2: tuple  # > 0: square-root controller (ArduCopter); 0: linear P (PX4)
    rate_max_rad_s: tuple       # roll, pitch, yaw (inf = unlimited)
    yaw_weight: float           # PX4 MC_YAW_WEIGHT: yaw error weight after the reduced (tilt) attitude
    pos_p_xy: float
    pos_p_z: float
    vel_pid_xy: tuple           # P, I, D: m/s^2 per m/s, per m, per m/s^2
    vel_pid_z: tuple
    vel_i_lim_xy_m_s2: float
    vel_i_lim_z_m_s2: float
    vel_max_xy_m_s: float
    vel_max_up_m_s: float
    vel_max_down_m_s: float
    acc_max_xy_m_s2: float      # PX4: none (its PositionControl limits only the tilt); ArduCopter g tan(ANGLE_MAX)
    tilt_max_rad: float
    thr_min_01: float
    thr_max_01: float
    hover_thrust_param_01: float  # the parameter's value (MPC_THR_HOVER / MOT_THST_HOVER)
    hover_learn: bool           # the firmware learns the hover thrust (MPC_USE_HTE / MOT_HOVER_LEARN)
    thrust_expo: float          # THR_MDL_FAC / MOT_THST_EXPO: motor command -> thrust shape
    acc_pid_z: tuple            # ArduCopter's vertical acceleration PI (thrust 0..1 per m/s^2, per m/s,
                                # I limit) after hover thrust; (0, 0, 0): PX4 maps acceleration directly
    acc_z_filt_hz: float        # low-pass on the measured vertical acceleration (PSC_ACCZ_FLTE)
    vel_d_filt_hz: float        # low-pass on the velocity PID's measured acceleration (MPC_VELD_LP, PSC_VELXY_FLTD)
    yaw_rate_auto_max_rad_s: float  # yaw rate limit of position / velocity targets (MPC_YAWRAUTO_MAX,
                                    # ATC_SLEW_YAW)
    speed_up_m_s: float         # thrust-as-climb-rate scale up (ArduCopter WPNAV_SPEED_UP)
    speed_down_m_s: float       # ... down (WPNAV_SPEED_DN)


def _px4_defaults() -> dict:
    return {
        "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_FF": 0.0,
        "MC_ROLLRATE_K": 1.0, "MC_RR_INT_LIM": 0.3,
        "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003, "MC_PITCHRATE_FF": 0.0,
        "MC_PITCHRATE_K": 1.0, "MC_PR_INT_LIM": 0.3,
        "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_YAWRATE_FF": 0.0,
        "MC_YAWRATE_K": 1.0, "MC_YR_INT_LIM": 0.3,
        "IMU_DGYRO_CUTOFF": 30.0,
        "MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8, "MC_YAW_WEIGHT": 0.4,
        "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0,
        "MPC_XY_P": 0.95, "MPC_Z_P": 1.0,
        "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4, "MPC_XY_VEL_D_ACC": 0.2,
        "MPC_VELD_LP": 5.0, "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0, "MPC_Z_VEL_D_ACC": 0.0,
        "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5,
        "MPC_TILTMAX_AIR": 45.0,
        "MPC_THR_MIN": 0.12, "MPC_THR_MAX": 1.0, "MPC_THR_HOVER": 0.5, "MPC_USE_HTE": 1.0,
        "THR_MDL_FAC": 0.0, "MPC_YAWRAUTO_MAX": 45.0,
    }


def _ardupilot_defaults() -> dict:
    d = {}
    for ax in ("RLL", "PIT"):
        d.update({f"ATC_RAT_{ax}_P": 0.135, f"ATC_RAT_{ax}_I": 0.135, f"ATC_RAT_{ax}_D": 0.0036,
                  f"ATC_RAT_{ax}_FF": 0.0, f"ATC_RAT_{ax}_IMAX": 0.5, f"ATC_RAT_{ax}_FLTD": 20.0})
    d.update({"ATC_RAT_YAW_P": 0.18, "ATC_RAT_YAW_I": 0.018, "ATC_RAT_YAW_D": 0.0, "ATC_RAT_YAW_FF": 0.0,
              "ATC_RAT_YAW_IMAX": 0.5, "ATC_RAT_YAW_FLTD": 20.0,
              "ATC_ANG_RLL_P": 4.5, "ATC_ANG_PIT_P": 4.5, "ATC_ANG_YAW_P": 4.5,
              "ATC_ACCEL_R_MAX": 110000.0, "ATC_ACCEL_P_MAX": 110000.0, "ATC_ACCEL_Y_MAX": 27000.0,
              "ATC_RATE_R_MAX": 0.0, "ATC_RATE_P_MAX": 0.0, "ATC_RATE_Y_MAX": 0.0, "ATC_SLEW_YAW": 6000.0,
              "PSC_POSXY_P": 1.0, "PSC_POSZ_P": 1.0,
              "PSC_VELXY_P": 2.0, "PSC_VELXY_I": 1.0, "PSC_VELXY_D": 0.25, "PSC_VELXY_IMAX": 1000.0, "PSC_VELXY_FLTD": 5.0,
              "PSC_ACCZ_P": 0.5, "PSC_ACCZ_I": 1.0, "PSC_ACCZ_IMAX": 800.0, "PSC_ACCZ_FLTE": 20.0,
              "PSC_VELZ_P": 5.0, "PSC_VELZ_I": 0.0, "PSC_VELZ_D": 0.0, "PSC_VELZ_IMAX": 1000.0,
              "WPNAV_SPEED": 1000.0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0,
              "ANGLE_MAX": 3000.0,
              "MOT_THST_HOVER": 0.35, "MOT_HOVER_LEARN": 2.0, "MOT_THST_EXPO": 0.65,
              "MOT_SPIN_MIN": 0.15, "MOT_SPIN_MAX": 0.95})
    return d


_DEFAULTS = {"px4": _px4_defaults, "ardupilot": _ardupilot_defaults}


def default_params(dialect: str) -> dict:
    """The firmware's default values of the parameters the inner loops read, by their firmware names."""
    if dialect not in _DEFAULTS:
        raise ValueError(f"inner loops: unknown dialect {dialect!r} (px4 or ardupilot)")
    return _DEFAULTS[dialect]()


def _merged(dialect: str, params: Mapping[str, float]) -> dict:
    p = default_params(dialect)
    unknown = sorted(set(params) - set(p))
    if unknown:
        raise ValueError(f"inner loops: unknown {dialect} parameter(s) {', '.join(unknown)}")
    p.update({k: float(v) for k, v in params.items()})
    return p


def _px4_gains(p: dict) -> LoopGains:
    def rate(ax, lim):
        return RatePidGains(p[f"MC_{ax}RATE_P"], p[f"MC_{ax}RATE_I"], p[f"MC_{ax}RATE_D"],
                            p[f"MC_{ax}RATE_FF"], p[f"MC_{ax}RATE_K"], p[lim])
    deg = math.radians
    return LoopGains(
        "px4", (rate("ROLL", "MC_RR_INT_LIM"), rate("PITCH", "MC_PR_INT_LIM"), rate("YAW", "MC_YR_INT_LIM")),
        (p["IMU_DGYRO_CUTOFF"],) * 3, (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]), (0.0, 0.0, 0.0),
        (deg(p["MC_ROLLRATE_MAX"]), deg(p["MC_PITCHRATE_MAX"]), deg(p["MC_YAWRATE_MAX"])), p["MC_YAW_WEIGHT"],
        p["MPC_XY_P"], p["MPC_Z_P"],
        (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"]),
        (p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_I_ACC"], p["MPC_Z_VEL_D_ACC"]),
        math.inf, math.inf,
        p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"], math.inf,   # only the tilt limits it
        deg(p["MPC_TILTMAX_AIR"]), p["MPC_THR_MIN"], p["MPC_THR_MAX"], p["MPC_THR_HOVER"],
        p["MPC_USE_HTE"] != 0, p["THR_MDL_FAC"], (0.0, 0.0, 0.0), 20.0, p["MPC_VELD_LP"],
        deg(p["MPC_YAWRAUTO_MAX"]),
        p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"])


def _ardupilot_gains(p: dict) -> LoopGains:
    def rate(ax):
        return RatePidGains(p[f"ATC_RAT_{ax}_P"], p[f"ATC_RAT_{ax}_I"], p[f"ATC_RAT_{ax}_D"],
                            p[f"ATC_RAT_{ax}_FF"], 1.0, p[f"ATC_RAT_{ax}_IMAX"])

    def rate_max(name):
        return math.radians(p[name]) if p[name] > 0 else math.inf
    cdeg = math.radians(0.01)
    cm = 0.01
    if p["MOT_SPIN_MAX"] <= p["MOT_SPIN_MIN"]:
        raise ValueError("inner loops: MOT_SPIN_MAX must exceed MOT_SPIN_MIN")
    return LoopGains(
        "ardupilot", (rate("RLL"), rate("PIT"), rate("YAW")),
        (p["ATC_RAT_RLL_FLTD"], p["ATC_RAT_PIT_FLTD"], p["ATC_RAT_YAW_FLTD"]),
        (p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], p["ATC_ANG_YAW_P"]),
        (p["ATC_ACCEL_R_MAX"] * cdeg, p["ATC_ACCEL_P_MAX"] * cdeg, p["ATC_ACCEL_Y_MAX"] * cdeg),
        (rate_max("ATC_RATE_R_MAX"), rate_max("ATC_RATE_P_MAX"), rate_max("ATC_RATE_Y_MAX")), 1.0,
        p["PSC_POSXY_P"], p["PSC_POSZ_P"],
        (p["PSC_VELXY_P"], p["PSC_VELXY_I"], p["PSC_VELXY_D"]),
        (p["PSC_VELZ_P"], p["PSC_VELZ_I"], p["PSC_VELZ_D"]),
        p["PSC_VELXY_IMAX"] * cm, p["PSC_VELZ_IMAX"] * cm,
        p["WPNAV_SPEED"] * cm, p["WPNAV_SPEED_UP"] * cm, p["WPNAV_SPEED_DN"] * cm,
        G_M_S2 * math.tan(p["ANGLE_MAX"] * cdeg),
        p["ANGLE_MAX"] * cdeg, 0.0, 1.0,
        p["MOT_THST_HOVER"], p["MOT_HOVER_LEARN"] != 0, p["MOT_THST_EXPO"],
        # AC_PosControl: throttle = hover + 0.001 PID(cm/s^2): per m/s^2 that is 0.1 P, 0.1 I, 0.001 IMAX
        (0.1 * p["PSC_ACCZ_P"], 0.1 * p["PSC_ACCZ_I"], 0.001 * p["PSC_ACCZ_IMAX"]), p["PSC_ACCZ_FLTE"],
        p["PSC_VELXY_FLTD"],
        p["ATC_SLEW_YAW"] * cdeg,
        p["WPNAV_SPEED_UP"] * cm, p["WPNAV_SPEED_DN"] * cm)


def gains_for(dialect: str, params: Mapping[str, float] | None = None) -> LoopGains:
    """LoopGains from the firmware parameters (defaults for any not given; an unknown name is an error)."""
    p = _merged(dialect, params or {})
    return _px4_gains(p) if dialect == "px4" else _ardupilot_gains(p)


def climb_rate_from_thrust(thrust_01: float, gains: LoopGains) -> float:
    """ArduCopter GUIDED_NOGPS without GUID_OPTIONS bit 3: thrust 0.5 holds the altitude, 1 climbs at
    WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN (m/s, up positive; GCS_MAVLink_Copter.cpp)."""
    t = min(max(thrust_01, 0.0), 1.0)
    if t >= 0.5:
        return (t - 0.5) * 2.0 * gains.speed_up_m_s
    return -(0.5 - t) * 2.0 * abs(gains.speed_down_m_s)


# -- thrust curve -----------------------------------------------------------------------------------------------

def _thrust_from_command(u: float, expo: float) -> float:
    return (1.0 - expo) * u + expo * u * u


@dataclass(frozen=True)
class ThrustCurve:
    """Normalised collective thrust 0..1 <-> newtons: F = t max_thrust_n (both firmwares' controllers work in
    thrust that is linear in force). The motor command u below it follows t = (1 - e) u + e u^2 with
    e = THR_MDL_FAC / MOT_THST_EXPO (the firmware's motor model; the plant takes thrust, so u is reported only)."""
    max_thrust_n: float
    expo: float = 0.0

    def newtons(self, thrust_01: float) -> float:
        return min(max(thrust_01, 0.0), 1.0) * self.max_thrust_n

    def thrust_01(self, thrust_n: float) -> float:
        return min(max(thrust_n / self.max_thrust_n, 0.0), 1.0)

    def motor_command(self, thrust_01: float) -> float:
        """u with (1 - e) u + e u^2 = t (the firmware's linearisation)."""
        t, e = min(max(thrust_01, 0.0), 1.0), self.expo
        if e <= 0.0:
            return t
        return ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * t)) / (2.0 * e)

    def thrust_from_motor_command(self, u: float) -> float:
        return _thrust_from_command(min(max(u, 0.0), 1.0), self.expo)


def hover_thrust_01(gains: LoopGains, vehicle: VehicleParams) -> float:
    """The hover thrust the loops use: the learned value m g / max_thrust (the estimate is ideal, so the
    firmware's hover-thrust estimator converges to it) when the firmware learns it, else the parameter."""
    if gains.hover_learn:
        return vehicle.mass_kg * vehicle.gravity_m_s2 / vehicle.max_thrust_n
    return gains.hover_thrust_param_01


# -- quaternion helpers (q_wxyz body FRD -> NED) ----------------------------------------------------------------

def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qconj(q):
    return (q[0], -q[1], -q[2], -q[3])


def _qneg(q):
    return (-q[0], -q[1], -q[2], -q[3])


def _qrot(q, v):
    """R(q) v."""
    return _qmul(_qmul(q, (0.0, v[0], v[1], v[2])), _qconj(q))[1:]


def _unit(v):
    n = math.sqrt(sum(x * x for x in v))
    return tuple(x / n for x in v)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _q_between(a, b):
    """The shortest rotation taking unit vector a to unit vector b."""
    w = 1.0 + a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if w < 1e-9:                                 # opposite: any axis perpendicular to a
        axis = _unit(_cross(a, (1.0, 0.0, 0.0) if abs(a[0]) < 0.9 else (0.0, 1.0, 0.0)))
        return (0.0, *axis)
    return _unit((w, *_cross(a, b)))


def _q_from_body_z_and_yaw(body_z_ned, yaw_rad):
    """Attitude whose body z is body_z_ned (unit) and whose heading is yaw_rad (PX4 bodyzToAttitude)."""
    z = tuple(body_z_ned)
    x = _cross((-math.sin(yaw_rad), math.cos(yaw_rad), 0.0), z)
    if z[2] < 0.0:
        x = (-x[0], -x[1], -x[2])
    if x[0] * x[0] + x[1] * x[1] + x[2] * x[2] < 1e-12:
        x = (1.0, 0.0, 0.0)
    x = _unit(x)
    y = _cross(z, x)
    return _q_from_matrix(((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2])))


def _q_from_matrix(r):
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    else:
        diag = (r[0][0], r[1][1], r[2][2])
        i = diag.index(max(diag))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i][i] - r[j][j] - r[k][k])
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (r[j][i] + r[i][j]) / s
        v[k] = (r[k][i] + r[i][k]) / s
        q = ((r[k][j] - r[j][k]) / s, *v)
    return _unit(q)


def _sqrt_controller(error: float, p: float, accel_max: float) -> float:
    """ArduPilot's square-root controller: P e near zero, sqrt(2 a (|e| - a / (2 p^2))) beyond a / p^2."""
    if accel_max <= 0.0 or p <= 0.0:
        return p * error
    linear = accel_max / (p * p)
    if abs(error) <= linear:
        return p * error
    return math.copysign(math.sqrt(2.0 * accel_max * (abs(error) - 0.5 * linear)), error)


# -- the loops --------------------------------------------------------------------------------------------------

@dataclass
class _LoopState:
    rate_int: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega_prev: np.ndarray | None = None
    domega_filt: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque_norm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_int: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_prev: np.ndarray | None = None
    accel_filt: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_z_filt: float = 0.0
    acc_z_int: float = 0.0
    yaw_hold_rad: float | None = None
    thrust_saturated: bool = False
    tilt_saturated: bool = False


class InnerLoops:
    """The cascade of one dialect. `step(target, est, dt_s) -> (thrust_n, torque_frd_nm)`; `est` has
    pos_ned_m, vel_ned_m_s, q_wxyz (body FRD -> NED), omega_frd_rad_s (a TelemetryFields record)."""

    def __init__(self, gains: LoopGains, vehicle: VehicleParams, hover_thrust: float | None = None):
        self.g, self.p = gains, vehicle
        self.hover_thrust_01 = hover_thrust_01(gains, vehicle) if hover_thrust is None else hover_thrust
        self.curve = ThrustCurve(vehicle.max_thrust_n, gains.thrust_expo)
        lim = vehicle.max_torque_nm
        self._torque_max = np.array((lim.roll, lim.pitch, lim.yaw))
        self.s = _LoopState()

    def reset(self):
        """Forget integrators, filters and the held heading (on mode change or arming)."""
        self.s = _LoopState()

    # rate loop
    def rate_control(self, omega_sp, omega, dt_s: float) -> np.ndarray:
        """Normalised torque -1..1 (FRD) from the body-rate PID; the integrator holds while the output is
        saturated in the direction of the error (anti-windup) and stays within +-i_lim."""
        s, g = self.s, self.g
        omega = np.asarray(omega, dtype=float)
        err = np.asarray(omega_sp, dtype=float) - omega
        if s.omega_prev is None:
            s.omega_prev = omega.copy()
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * np.asarray(g.rate_dterm_cutoff_hz)))
        s.domega_filt = s.domega_filt + alpha * ((omega - s.omega_prev) / dt_s - s.domega_filt)
        s.omega_prev = omega.copy()
        u = np.zeros(3)
        for i, ax in enumerate(g.rate):
            sat = abs(s.torque_norm[i]) >= 1.0 and s.torque_norm[i] * err[i] > 0.0
            if not sat:
                s.rate_int[i] = min(max(s.rate_int[i] + ax.i * err[i] * dt_s, -ax.i_lim), ax.i_lim)
            u[i] = ax.k * (ax.p * err[i] + s.rate_int[i] - ax.d * s.domega_filt[i]) + ax.ff * omega_sp[i]
        s.torque_norm = np.clip(u, -1.0, 1.0)
        return s.torque_norm

    # attitude loop
    def attitude_control(self, q_sp, q, yaw_rate_ff: float | None = None,
                         yaw_rate_max: float = math.inf) -> np.ndarray:
        """Body-rate setpoint (FRD, rad/s): tilt first (reduced attitude), yaw weighted by yaw_weight
        (PX4 AttitudeControl); per axis P (or the square-root controller), then the rate limits (yaw also
        within yaw_rate_max)."""
        g = self.g
        q = _unit(q)
        q_sp = _unit(q_sp)
        e_z = _qrot(q, (0.0, 0.0, 1.0))
        e_z_d = _qrot(q_sp, (0.0, 0.0, 1.0))
        q_red = _qmul(_q_between(e_z, e_z_d), q)
        q_mix = _qmul(_qconj(q_red), q_sp)
        if q_mix[0] < 0.0:
            q_mix = _qneg(q_mix)
        w = g.yaw_weight
        qm0 = math.cos(w * math.acos(min(max(q_mix[0], -1.0), 1.0)))
        qm3 = math.sin(w * math.asin(min(max(q_mix[3], -1.0), 1.0)))
        q_target = _qmul(q_red, (qm0, 0.0, 0.0, qm3))
        q_err = _qmul(_qconj(q), q_target)
        if q_err[0] < 0.0:
            q_err = _qneg(q_err)
        e = (2.0 * q_err[1], 2.0 * q_err[2], 2.0 * q_err[3])
        rates = np.array([_sqrt_controller(e[i], g.att_p[i] / (w if i == 2 and w > 0 else 1.0),
                                           g.att_accel_max_rad_s2[i]) for i in range(3)])
        if yaw_rate_ff is not None:
            rates[2] = yaw_rate_ff
        lim = np.array((g.rate_max_rad_s[0], g.rate_max_rad_s[1], min(g.rate_max_rad_s[2], yaw_rate_max)))
        return np.clip(rates, -lim, lim)

    # velocity / position loop
    def velocity_control(self, vel_sp, est, dt_s: float) -> np.ndarray:
        """Acceleration setpoint NED (m/s^2) from the velocity PID (D on the measured acceleration); the
        integrator stays within the I limits and holds, vertically while the collective thrust is clipped,
        horizontally while the horizontal acceleration or the tilt is limited (anti-windup)."""
        g, s = self.g, self.s
        vel = np.asarray(est.vel_ned_m_s, dtype=float)
        if s.vel_prev is None:
            s.vel_prev = vel.copy()
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * g.vel_d_filt_hz))
        s.accel_filt = s.accel_filt + alpha * ((vel - s.vel_prev) / dt_s - s.accel_filt)
        alpha_z = dt_s / (dt_s + 1.0 / (2.0 * math.pi * g.acc_z_filt_hz))
        s.accel_z_filt += alpha_z * ((vel[2] - s.vel_prev[2]) / dt_s - s.accel_z_filt)
        s.vel_prev = vel.copy()
        err = np.asarray(vel_sp, dtype=float) - vel
        kp = np.array((g.vel_pid_xy[0], g.vel_pid_xy[0], g.vel_pid_z[0]))
        ki = np.array((g.vel_pid_xy[1], g.vel_pid_xy[1], g.vel_pid_z[1]))
        kd = np.array((g.vel_pid_xy[2], g.vel_pid_xy[2], g.vel_pid_z[2]))
        hold = np.array((s.tilt_saturated, s.tilt_saturated, s.thrust_saturated))
        s.vel_int = np.where(hold, s.vel_int, s.vel_int + ki * err * dt_s)
        lim = np.array((g.vel_i_lim_xy_m_s2, g.vel_i_lim_xy_m_s2, g.vel_i_lim_z_m_s2))
        s.vel_int = np.clip(s.vel_int, -lim, lim)
        acc = kp * err + s.vel_int - kd * s.accel_filt
        a_xy = math.hypot(acc[0], acc[1])
        s.tilt_saturated = a_xy > g.acc_max_xy_m_s2
        if s.tilt_saturated:
            acc[:2] *= g.acc_max_xy_m_s2 / a_xy
        return acc

    def thrust_vector(self, acc_sp_ned, dt_s: float) -> tuple:
        """(body z NED unit, collective thrust 0..1) for an acceleration setpoint: body z along
        (-a_x, -a_y, g) tilted at most tilt_max, thrust = hover (g - a_z) / g / cos(tilt), within
        [thr_min, thr_max] (PX4 PositionControl::_accelerationControl)."""
        g = self.g
        body_z = np.array((-acc_sp_ned[0], -acc_sp_ned[1], G_M_S2))
        body_z /= np.linalg.norm(body_z)
        tilt = math.acos(min(max(body_z[2], -1.0), 1.0))
        if tilt > g.tilt_max_rad:
            self.s.tilt_saturated = True
            h = math.hypot(body_z[0], body_z[1])
            body_z = np.array((body_z[0] / h * math.sin(g.tilt_max_rad), body_z[1] / h * math.sin(g.tilt_max_rad),
                               math.cos(g.tilt_max_rad)))
        return -body_z, self._collective_01(acc_sp_ned[2], body_z[2], dt_s)   # body z_FRD is down

    def _collective_01(self, acc_z_sp_ned: float, tilt_cos: float, dt_s: float) -> float:
        """Collective thrust 0..1 for a vertical acceleration setpoint (NED) at a tilt: PX4 hover (g - a_z) / g;
        ArduCopter hover + the acceleration PI on the measured acceleration; both / cos(tilt) (angle boost);
        within [thr_min, thr_max], the saturation flag holding the integrators."""
        g, s = self.g, self.s
        kp, ki, imax = g.acc_pid_z
        if kp or ki:
            err_up = s.accel_z_filt - acc_z_sp_ned
            if not s.thrust_saturated:
                s.acc_z_int = min(max(s.acc_z_int + ki * err_up * dt_s, -imax), imax)
            thrust = self.hover_thrust_01 + kp * err_up + s.acc_z_int
        else:
            thrust = self.hover_thrust_01 * (G_M_S2 - acc_z_sp_ned) / G_M_S2
        thrust /= max(tilt_cos, math.cos(g.tilt_max_rad))
        clipped = min(max(thrust, g.thr_min_01), g.thr_max_01)
        s.thrust_saturated = clipped != thrust
        return clipped

    def _yaw_sp(self, yaw_rad, q):
        if yaw_rad is not None:
            return yaw_rad
        if self.s.yaw_hold_rad is None:
            self.s.yaw_hold_rad = euler_from_quaternion(q)[2]
        return self.s.yaw_hold_rad

    def _vel_sp_from_position(self, target: PositionTarget, est) -> np.ndarray:
        g = self.g
        pos = np.asarray(est.pos_ned_m, dtype=float)
        e = np.asarray(target.pos_ned_m, dtype=float) - pos
        return np.array((g.pos_p_xy * e[0], g.pos_p_xy * e[1], g.pos_p_z * e[2])) \
            + np.asarray(target.vel_ff_ned_m_s, dtype=float)

    def _limit_velocity(self, v) -> np.ndarray:
        g = self.g
        v = np.array(v, dtype=float)
        h = math.hypot(v[0], v[1])
        if h > g.vel_max_xy_m_s:
            v[:2] *= g.vel_max_xy_m_s / h
        v[2] = min(max(v[2], -g.vel_max_up_m_s), g.vel_max_down_m_s)
        return v

    def _attitude_and_thrust(self, target, est, dt_s):
        """(q_sp, thrust_01, yaw_rate_ff) for the outer-loop targets."""
        q = est.q_wxyz
        if isinstance(target, AttitudeTarget):
            return target.q_wxyz, target.thrust_01, target.yaw_rate_rad_s
        if isinstance(target, ClimbRateAttitudeTarget):
            vel_z = min(max(-target.climb_rate_m_s, -self.g.vel_max_up_m_s), self.g.vel_max_down_m_s)
            acc = self.velocity_control((est.vel_ned_m_s[0], est.vel_ned_m_s[1], vel_z), est, dt_s)
            q_sp = _unit(target.q_wxyz)
            tilt_cos = _qrot(q_sp, (0.0, 0.0, 1.0))[2]
            return q_sp, self._collective_01(acc[2], tilt_cos, dt_s), None
        if isinstance(target, PositionTarget):
            vel_sp = self._limit_velocity(self._vel_sp_from_position(target, est))
        elif isinstance(target, VelocityTarget):
            vel_sp = self._limit_velocity(target.vel_ned_m_s)
        else:
            raise TypeError(f"inner loops: unknown target {type(target).__name__}")
        acc = self.velocity_control(vel_sp, est, dt_s)
        body_minus_z, thrust = self.thrust_vector(acc, dt_s)
        q_sp = _q_from_body_z_and_yaw(-body_minus_z, self._yaw_sp(target.yaw_rad, q))
        return q_sp, thrust, None

    def step(self, target, est, dt_s: float):
        """One control step: (thrust_n, torque_frd_nm) for the target on the estimate."""
        auto = isinstance(target, (PositionTarget, VelocityTarget))
        if not auto:
            self.s.yaw_hold_rad = None                 # a later position / velocity target holds its own heading
        if isinstance(target, RateTarget):
            omega_sp, thrust_01 = np.asarray(target.omega_frd_rad_s, dtype=float), target.thrust_01
        else:
            q_sp, thrust_01, yaw_rate = self._attitude_and_thrust(target, est, dt_s)
            omega_sp = self.attitude_control(q_sp, est.q_wxyz, yaw_rate,
                                             self.g.yaw_rate_auto_max_rad_s if auto else math.inf)
        torque = self.rate_control(omega_sp, est.omega_frd_rad_s, dt_s) * self._torque_max
        return self.curve.newtons(thrust_01), tuple(float(x) for x in torque)
