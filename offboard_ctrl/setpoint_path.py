"""The controller's thrust and body torques -> a setpoint a real autopilot accepts (SET_ATTITUDE_TARGET). Pure.

Neither PX4 nor ArduCopter takes thrust and torque over MAVLink (../shared/autopilots/README.md); both take body
rates + normalised thrust and attitude + normalised thrust. Two conversions, each with a horizon T per body axis:
- rates: omega_sp = omega + T J^-1 (tau - omega x J omega) (Euler's equation, FRD): the rate the demanded
  angular acceleration reaches after T. The autopilot's rate PID turns the error omega_sp - omega back into a
  torque of about K_P tau_unit (omega_sp - omega) (K_P its normalised P gain, tau_unit the N m of a unit
  normalised torque), so T = J / (K_P tau_unit) (`matched_horizon_s`) hands the demanded torque through.
- attitude: q_sp = q (x) exp(omega T + alpha T^2 / 2): the attitude the same constant angular acceleration
  reaches after T (body rotation vector), or the controller's own attitude demand when it has one; the attitude
  loop's P gain K_att then asks for about K_att (omega T + alpha T^2 / 2), so T = 1 / K_att keeps the rate.
Thrust: newtons -> t in [0, 1] through the target's thrust curve and hover calibration (ThrustCurve), clipped
with a flag. Frames: the controller's torque is FLU (the paper's z-up body), the wire's FRD. The measured choice
of kind and T per target: docs/real_autopilot.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from vehicle_interface.frames import euler_from_quaternion, frd_from_flu, quaternion_from_euler

from .measurement import Measurement
from .targets import SetpointConfig, Target, ThrustCurveConfig

# SET_ATTITUDE_TARGET type_mask bits (MAVLink common: ATTITUDE_TARGET_TYPEMASK)
IGNORE_BODY_RATES = 1 | 2 | 4
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128
TYPE_MASK_RATES = IGNORE_ATTITUDE
TYPE_MASK_ATTITUDE = IGNORE_BODY_RATES
Q_IDENTITY = (1.0, 0.0, 0.0, 0.0)


class AutopilotSetpoint(NamedTuple):
    """What SET_ATTITUDE_TARGET carries: type_mask (TYPE_MASK_RATES or TYPE_MASK_ATTITUDE), q_wxyz body FRD ->
    NED (identity, ignored, in rate mode), body rates FRD rad/s (zero, ignored, in attitude mode), normalised
    thrust 0..1; thrust_clipped: the thrust demanded lay outside [0, 1] and was clipped."""
    type_mask: int
    q_wxyz: tuple
    body_rates_frd_rad_s: tuple
    thrust_01: float
    thrust_clipped: bool


# -- rotation ----------------------------------------------------------------------------------------------------

def angular_acceleration(omega_frd_rad_s, torque_frd_nm, inertia_diag_kg_m2) -> tuple:
    """alpha = J^-1 (tau - omega x J omega) (rad/s^2, body frame), J = diag(inertia_diag_kg_m2)."""
    p, q, r = omega_frd_rad_s
    jx, jy, jz = inertia_diag_kg_m2
    tx, ty, tz = torque_frd_nm
    # omega x J omega for diagonal J
    return ((tx - (jz - jy) * q * r) / jx, (ty - (jx - jz) * r * p) / jy, (tz - (jy - jx) * p * q) / jz)


def _per_axis(horizon_s) -> tuple:
    """T as (roll, pitch, yaw) seconds: one number for all three axes, or three."""
    return (float(horizon_s),) * 3 if isinstance(horizon_s, (int, float)) else tuple(float(t) for t in horizon_s)


def matched_horizon_s(inertia_kg_m2: float, rate_p: float, torque_per_unit_nm: float) -> float:
    """T = J / (K_P tau_unit) (s): the horizon at which a rate PID of normalised P gain K_P, whose unit output is
    tau_unit N m, answers omega_sp - omega with the demanded torque."""
    return inertia_kg_m2 / (rate_p * torque_per_unit_nm)


def rates_from_torque(omega_frd_rad_s, torque_frd_nm, inertia_diag_kg_m2, horizon_s) -> tuple:
    """omega_sp = omega + T J^-1 (tau - omega x J omega) (FRD in, FRD out, rad/s; T = horizon_s, one number or
    one per body axis)."""
    alpha = angular_acceleration(omega_frd_rad_s, torque_frd_nm, inertia_diag_kg_m2)
    return tuple(w + t * a for w, a, t in zip(omega_frd_rad_s, alpha, _per_axis(horizon_s)))


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def quaternion_exp(rotation_vector) -> tuple:
    """q_wxyz of a rotation by |v| rad about v / |v|."""
    angle = math.sqrt(sum(x * x for x in rotation_vector))
    if angle < 1e-12:
        return (1.0, 0.5 * rotation_vector[0], 0.5 * rotation_vector[1], 0.5 * rotation_vector[2])
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), s * rotation_vector[0], s * rotation_vector[1], s * rotation_vector[2])


def attitude_from_torque(q_wxyz, omega_frd_rad_s, torque_frd_nm, inertia_diag_kg_m2, horizon_s) -> tuple:
    """q_sp = q (x) exp(omega T + alpha T^2 / 2), alpha as in rates_from_torque: the attitude (body FRD -> NED,
    unit) reached after T = horizon_s (one number or one per body axis) at a constant angular acceleration
    (body rotation vector, first order)."""
    alpha = angular_acceleration(omega_frd_rad_s, torque_frd_nm, inertia_diag_kg_m2)
    dq = quaternion_exp(tuple(w * t + 0.5 * a * t * t for w, a, t in zip(omega_frd_rad_s, alpha,
                                                                           _per_axis(horizon_s))))
    out = _qmul(q_wxyz, dq)
    n = math.sqrt(sum(x * x for x in out))
    out = tuple(x / n for x in out)
    return out if out[0] >= 0.0 else tuple(-x for x in out)


def cos_tilt(q_wxyz) -> float:
    """cos of the angle between body z and NED down: R[2][2] of the unit q_wxyz / |q|."""
    w, x, y, z = q_wxyz
    return (w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z)


# -- thrust ------------------------------------------------------------------------------------------------------

def _shape(x: float, e: float) -> float:
    return (1.0 - e) * x + e * x * x


def _shape_inverse(y: float, e: float) -> float:
    """x >= 0 with (1 - e) x + e x^2 = y (y >= 0)."""
    if e <= 0.0:
        return y
    return ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * y)) / (2.0 * e)


@dataclass(frozen=True)
class ThrustCurve:
    """Normalised thrust t <-> collective thrust (N) of a target (targets.ThrustCurveConfig gives the chain);
    max_thrust_n = m g / F_rel(hover_thrust_01), so newtons(hover) = m g exactly."""
    config: ThrustCurveConfig
    max_thrust_n: float

    @classmethod
    def calibrated(cls, config: ThrustCurveConfig, weight_n: float) -> "ThrustCurve":
        """The curve whose hover thrust lifts weight_n (m g, N)."""
        rel = _relative_thrust(config, config.hover_thrust_01)
        if rel <= 0.0:
            raise ValueError(f"thrust_curve.hover_thrust_01: {config.hover_thrust_01:g} gives no thrust (below the "
                             "motor's actuator range motor_actuator_range_01)")
        return cls(config, weight_n / rel)

    def newtons(self, thrust_01: float) -> float:
        """Collective thrust (N) for t (clipped to [0, 1])."""
        return self.max_thrust_n * _relative_thrust(self.config, min(max(thrust_01, 0.0), 1.0))

    def thrust_01(self, thrust_n: float) -> tuple:
        """(t in [0, 1], clipped) with newtons(t) = thrust_n; clipped True when thrust_n needs t outside [0, 1]
        (or is below what the motors give at t = 0)."""
        c = self.config
        rel = thrust_n / self.max_thrust_n
        v = _shape_inverse(max(rel, 0.0), c.motor_expo)
        a0, a1 = c.motor_actuator_range_01
        u = (a0 + (a1 - a0) * v - c.spin_min_01) / (c.spin_max_01 - c.spin_min_01)
        t = _shape(max(u, 0.0), c.firmware_expo) if u >= 0.0 else u
        clipped = rel < 0.0 or not 0.0 <= t <= 1.0
        return min(max(t, 0.0), 1.0), clipped


def _relative_thrust(c: ThrustCurveConfig, t: float) -> float:
    """F / F_max for t in [0, 1]: firmware linearisation, spin range, motor actuator range, motor shape."""
    u = _shape_inverse(t, c.firmware_expo)
    a = c.spin_min_01 + (c.spin_max_01 - c.spin_min_01) * u
    a0, a1 = c.motor_actuator_range_01
    v = min(max((a - a0) / (a1 - a0), 0.0), 1.0)
    return _shape(v, c.motor_expo)


def normalised_thrust(thrust_n: float, curve: ThrustCurve) -> tuple:
    """(t in [0, 1], clipped): thrust_n (N) through the target's thrust curve and hover calibration."""
    return curve.thrust_01(thrust_n)


# -- the path ----------------------------------------------------------------------------------------------------

class SetpointPath:
    """A target's conversion (thrust_n, torque_flu_nm) -> AutopilotSetpoint. Pure and stateless."""

    def __init__(self, setpoint: SetpointConfig, inertia_diag_kg_m2, weight_n: float):
        self.kind = setpoint.kind
        self.horizon_s = _per_axis(setpoint.horizon_s)
        self.inertia = tuple(float(x) for x in inertia_diag_kg_m2)
        self.curve = ThrustCurve.calibrated(setpoint.thrust_curve, weight_n)
        self.angle_boost = setpoint.thrust_curve.angle_boost

    @classmethod
    def for_target(cls, target: Target, kind: str | None = None, horizon_s=None) -> "SetpointPath":
        """The path of a loaded target (kind / horizon_s, one number or three, replace the config's when given)."""
        v = target.vehicle
        sp = target.config.setpoint
        if kind is not None or horizon_s is not None:
            sp = replace(sp, kind=kind or sp.kind, horizon_s=sp.horizon_s if horizon_s is None else horizon_s)
        j = v.inertia_kg_m2
        return cls(sp, (j.x, j.y, j.z), v.mass_kg * v.gravity_m_s2)

    def convert(self, meas: Measurement, thrust_n: float, torque_flu_nm,
                q_demand_wxyz: tuple | None = None) -> AutopilotSetpoint:
        """The setpoint for the controller's thrust (N, along body up) and torque (N m, FLU) at measurement
        `meas` (NED / FRD); q_demand_wxyz (body FRD -> NED): the controller's own attitude demand, used as is
        by the attitude kind instead of the attitude reached within T."""
        torque_frd = frd_from_flu(torque_flu_nm)
        thrust_01, clipped = self._thrust_01(meas, thrust_n)
        if self.kind == "rates":
            rates = rates_from_torque(meas.omega_frd_rad_s, torque_frd, self.inertia, self.horizon_s)
            return AutopilotSetpoint(TYPE_MASK_RATES, Q_IDENTITY, rates, thrust_01, clipped)
        q_sp = q_demand_wxyz if q_demand_wxyz is not None else attitude_from_torque(
            meas.q_wxyz, meas.omega_frd_rad_s, torque_frd, self.inertia, self.horizon_s)
        return AutopilotSetpoint(TYPE_MASK_ATTITUDE, tuple(q_sp), (0.0, 0.0, 0.0), thrust_01, clipped)

    def hold(self, meas: Measurement, thrust_n: float) -> AutopilotSetpoint:
        """A setpoint that holds the vehicle still (before the switch: what the autopilot flies first): zero body
        rates (rates kind), or level at the measured yaw (attitude kind), with thrust_n (N)."""
        thrust_01, clipped = self._thrust_01(meas, thrust_n)
        if self.kind == "rates":
            return AutopilotSetpoint(TYPE_MASK_RATES, Q_IDENTITY, (0.0, 0.0, 0.0), thrust_01, clipped)
        yaw = euler_from_quaternion(meas.q_wxyz)[2]
        return AutopilotSetpoint(TYPE_MASK_ATTITUDE, quaternion_from_euler(0.0, 0.0, yaw), (0.0, 0.0, 0.0),
                                 thrust_01, clipped)

    def _thrust_01(self, meas: Measurement, thrust_n: float) -> tuple:
        if self.angle_boost:            # the firmware divides by cos(tilt) (clipped at 0.1, as ArduCopter does)
            thrust_n = thrust_n * min(max(cos_tilt(meas.q_wxyz), 0.1), 1.0)
        return self.curve.thrust_01(thrust_n)


__all__ = ["AutopilotSetpoint", "SetpointPath", "ThrustCurve", "TYPE_MASK_ATTITUDE", "TYPE_MASK_RATES",
           "angular_acceleration", "attitude_from_torque", "cos_tilt", "matched_horizon_s", "normalised_thrust",
           "quaternion_exp",
           "rates_from_torque"]
