"""Per-autopilot target configs (`offboard_ctrl/data/targets/*.yaml`), read once by the strict loader.

A target says what the controller flies through a real autopilot: the vehicle model it uses (a vehicle file in
the shared schema, vehicle_interface.vehicle), how its thrust and torques become a setpoint the autopilot
accepts (offboard_ctrl.setpoint_path), the safety envelope (offboard_ctrl.envelope), the operator's handshake and
the telemetry it requests. Every key is required; an unknown or missing one is an error naming key and file.
Sources of the shipped numbers: the comments of each file and docs/real_autopilot.md.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from vehicle_interface.vehicle import VehicleParams, load_vehicle, packaged_vehicle_path
from vehicle_interface.yamlconfig import (ConfigError, Length, NonNegative, Positive, PositiveVec3, Range, RateOrOffHz,
                                         build, load_yaml, resolve_named_file)

Fraction = Annotated[float, Range(ge=0, le=1)]
Expo = Annotated[float, Range(ge=0, le=1, why="0 linear, 1 quadratic")]
TiltDeg = Annotated[float, Range(gt=0, lt=90)]

TARGET_NAMES = ("px4_sih", "ardupilot_json")     # the packaged targets, by file stem


@dataclass(frozen=True)
class ThrustCurveConfig:
    """The chain normalised thrust t (what SET_ATTITUDE_TARGET carries) -> newtons, inverted by
    setpoint_path.ThrustCurve. The firmware linearises: motor command u with (1 - e_fw) u + e_fw u^2 = t
    (e_fw = THR_MDL_FAC / MOT_THST_EXPO), actuator a = spin_min + (spin_max - spin_min) u (MOT_SPIN_MIN / MAX;
    PX4: 0, 1). The motor gives rotor thrust F/F_max = (1 - e_m) v + e_m v^2 with v = (a - a0) / (a1 - a0)
    clipped to [0, 1] (motor_expo = e_m, motor_actuator_range_01 = [a0, a1]: where the real motor gives zero
    and full thrust). F_max is calibrated by the hover thrust: F(hover_thrust_01) = m g.
    angle_boost: the firmware divides the thrust by cos(tilt) (ArduCopter ATC_ANGLE_BOOST in GUIDED with
    GUID_OPTIONS bit 3), so the path multiplies by it first."""
    hover_thrust_01: Annotated[float, Range(gt=0, lt=1)]
    firmware_expo: Expo
    spin_min_01: Fraction
    spin_max_01: Fraction
    motor_expo: Expo
    motor_actuator_range_01: Annotated[tuple[Fraction, ...], Length(2)]
    angle_boost: bool

    def validate(self):
        if self.spin_max_01 <= self.spin_min_01:
            raise ValueError(f"spin_max_01: {self.spin_max_01:g} must exceed spin_min_01 ({self.spin_min_01:g})")
        a0, a1 = self.motor_actuator_range_01
        if a1 <= a0:
            raise ValueError(f"motor_actuator_range_01: [{a0:g}, {a1:g}] must increase")


@dataclass(frozen=True)
class SetpointConfig:
    """kind: rates (body rates + thrust, SET_ATTITUDE_TARGET type_mask 128) or attitude (q + thrust, type_mask 7).
    horizon_s: T per body axis (roll, pitch, yaw) of omega_sp = omega + T J^-1 (tau - omega x J omega) (rates)
    and of the attitude reached in T (attitude); see setpoint_path."""
    kind: Literal["rates", "attitude"]
    horizon_s: PositiveVec3
    thrust_curve: ThrustCurveConfig


@dataclass(frozen=True)
class EnvelopeLimits:
    """The controller's own limits on a real vehicle (offboard_ctrl.envelope): measured and commanded tilt,
    measured and commanded body rate (the largest axis), commanded normalised thrust, and a box around the
    takeoff point (north and east within +-geofence_half_width_m, height above it at most geofence_max_up_m,
    below it at most geofence_max_down_m)."""
    max_tilt_deg: TiltDeg
    max_body_rate_deg_s: Positive
    max_thrust_01: Annotated[float, Range(gt=0, le=1)]
    geofence_half_width_m: Positive
    geofence_max_up_m: Positive
    geofence_max_down_m: NonNegative


@dataclass(frozen=True)
class HandshakeConfig:
    """The operator's sequence (offboard_ctrl.handshake): the wait for each step, how long setpoints stream before
    the mode switch, and when the link counts as lost. The takeoff height is the mission's start altitude."""
    heartbeat_timeout_s: Positive
    step_timeout_s: Positive
    stream_before_switch_s: Positive
    link_loss_timeout_s: Positive


@dataclass(frozen=True)
class TelemetryConfig:
    """Message rates requested with MAV_CMD_SET_MESSAGE_INTERVAL (Hz; 0 = not requested)."""
    local_position_ned_hz: RateOrOffHz
    attitude_quaternion_hz: RateOrOffHz
    highres_imu_hz: RateOrOffHz
    scaled_imu_hz: RateOrOffHz
    odometry_hz: RateOrOffHz


@dataclass(frozen=True)
class ImuConfig:
    """The accelerometer's path to the controller (offboard_ctrl.imu_filter.AccelFilter; docs/real_autopilot.md,
    "Noisy IMUs on real autopilots"): accel_filter off | lowpass | complementary, its -3 dB frequency and its
    number of first-order sections."""
    accel_filter: Literal["off", "lowpass", "complementary"]
    accel_cutoff_hz: Positive
    accel_filter_order: Annotated[int, Range(ge=1, le=4)]


@dataclass(frozen=True)
class TargetConfig:
    """One autopilot target. `vehicle` names a vehicle file (shared schema), relative to this file ('default':
    the packaged paper quadrotor, the plant's own vehicle)."""
    name: str
    autopilot: Literal["px4", "ardupilot"]
    vehicle: str
    setpoint: SetpointConfig
    envelope: EnvelopeLimits
    handshake: HandshakeConfig
    telemetry: TelemetryConfig
    imu: ImuConfig


@dataclass(frozen=True)
class Target:
    """A loaded target: its config and the vehicle file it names, read."""
    config: TargetConfig
    vehicle: VehicleParams
    source: str


def packaged_target_path(name: str) -> Path:
    """The packaged target file of `name` (px4_sih, ardupilot_json)."""
    if name not in TARGET_NAMES:
        raise ConfigError(f"unknown target {name!r}: choose from {', '.join(TARGET_NAMES)} or give a file")
    return Path(str(resources.files("offboard_ctrl") / "data" / "targets" / f"{name}.yaml"))


def load_target(path_or_name: str | Path) -> Target:
    """The target of a file, or of a packaged target by name; ConfigError naming the key and the file (also when
    the telemetry section leaves out a part of the measurement: autopilot_links.telemetry_plan)."""
    text = str(path_or_name)
    path = packaged_target_path(text) if text in TARGET_NAMES else Path(path_or_name)
    cfg = build(TargetConfig, load_yaml(path), str(path))
    vehicle_path = resolve_named_file(cfg.vehicle, path, packaged_vehicle_path())
    cfg = replace(cfg, vehicle=str(vehicle_path))
    vehicle = load_vehicle(vehicle_path)
    from .autopilot_links import telemetry_plan
    from .setpoint_path import ThrustCurve      # imported here: setpoint_path imports this module
    try:
        ThrustCurve.calibrated(cfg.setpoint.thrust_curve, vehicle.mass_kg * vehicle.gravity_m_s2)
    except ValueError as exc:
        raise ConfigError(f"{path}: setpoint.{exc}") from None
    try:
        telemetry_plan(cfg.telemetry)
    except ValueError as exc:
        raise ConfigError(f"{path}: telemetry.{exc}") from None
    return Target(cfg, vehicle, str(path))


__all__ = ["EnvelopeLimits", "HandshakeConfig", "ImuConfig", "SetpointConfig", "TARGET_NAMES", "Target", "TargetConfig",
           "TelemetryConfig", "ThrustCurveConfig", "load_target", "packaged_target_path"]
