"""Typed plant configuration (`plant.yaml`), read once by the shared strict loader.

The default ships as package data (sitl_plant/data/plant.yaml); a user's own file replaces it whole. Its
`vehicle:` key names the shared vehicle file (vehicle_interface.vehicle), resolved by the one path rule.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Literal

from vehicle_interface.geo import DEFAULT_HOME
from vehicle_interface.vehicle import packaged_vehicle_path
from vehicle_interface.waypoints import FlightBox
from vehicle_interface.yamlconfig import (ConfigError, LatitudeDeg, ListenPort, LongitudeDeg, MavId, NonNegative,
                                         NonNegativeVec3, Positive, PositiveVec3, RateHz, RateOrOffHz, Seed, Vec3,
                                         load_config, resolve_named_file)

from .ardupilot_json import ArduPilotJsonConfig
from .battery import BatteryConfig

__all__ = ["ConfigError", "PlantConfig", "WindConfig", "ImuConfig", "MavlinkConfig", "ClockConfig",
           "GroundConfig", "CrashConfig", "FenceConfig", "load_plant_config", "default_path"]


@dataclass(frozen=True)
class WindConfig:
    """Dryden gusts (MIL-F-8785C low altitude) + mean wind + test disturbances, all world-frame forces."""
    turbulence: Literal["none", "light", "moderate", "severe", "custom"]
    w20_kt: NonNegative | None = None           # overrides the preset's W20 when set
    sigma_uvw_m_s: NonNegativeVec3 | None = None     # turbulence: custom
    length_uvw_m: PositiveVec3 | None = None         # turbulence: custom
    altitude_m: NonNegative | None = None             # None: the vehicle's height above home, each step
    airspeed_floor_m_s: Positive = 1.0
    advection: Literal["mean_wind", "air_relative"] = "mean_wind"   # the speed that carries the field past
    mean_speed_m_s: NonNegative = 0.0
    mean_from_deg: float = 0.0                  # meteorological: the direction the wind blows FROM
    drag_n_s_m: NonNegativeVec3 = (0.25, 0.25, 0.25)   # F = drag * wind velocity (N per m/s), x y z
    constant_force_ned_n: Vec3 = (0.0, 0.0, 0.0)
    sine_force_amplitude_ned_n: Vec3 = (0.0, 0.0, 0.0)
    sine_force_frequency_hz: NonNegative = 0.0
    matched_thrust_leak_rad_s: NonNegative = 0.5     # matched coupling only: see sitl_plant.plant

    def validate(self):
        for name in ("drag_n_s_m", "constant_force_ned_n", "sine_force_amplitude_ned_n"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"{name} needs 3 numbers")
        if self.turbulence == "custom":
            if self.sigma_uvw_m_s is None or self.length_uvw_m is None:
                raise ValueError("turbulence: custom needs sigma_uvw_m_s and length_uvw_m")
            if len(self.sigma_uvw_m_s) != 3 or len(self.length_uvw_m) != 3 or min(self.length_uvw_m) <= 0:
                raise ValueError("sigma_uvw_m_s and length_uvw_m need 3 numbers, lengths > 0")
        if self.airspeed_floor_m_s <= 0:
            raise ValueError("airspeed_floor_m_s must be > 0")


@dataclass(frozen=True)
class ImuConfig:
    accel_noise_std_m_s2: NonNegative = 0.0
    gyro_noise_std_rad_s: NonNegative = 0.0
    accel_bias_frd_m_s2: Vec3 = (0.0, 0.0, 0.0)
    gyro_bias_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MavlinkConfig:
    system_id: MavId = 1
    component_id: MavId = 1
    controller_system_id: MavId = 2   # setpoints are accepted from this system id only
    controller_component_id: MavId = 191   # ... and this component id (offboard-ctrl's MAV_COMP_ID_ONBOARD_COMPUTER)
    controller_source_address: str = "none"   # HOST:PORT setpoints must come from; none: the first valid sender's
    listen_host: str = "127.0.0.1"      # the interface the plant binds; 0.0.0.0 (every interface) only on purpose
    listen_port: ListenPort = 14560     # the plant's own UDP port (setpoints and commands arrive here)
    controller_address: str = "127.0.0.1:14540"
    gcs_address: str = "127.0.0.1:14550"
    home_lat_deg: LatitudeDeg = DEFAULT_HOME[0]     # PX4 SITL's default home (vehicle_interface.geo)
    home_lon_deg: LongitudeDeg = DEFAULT_HOME[1]
    home_alt_m: float = DEFAULT_HOME[2]
    heartbeat_rate_hz: RateOrOffHz = 1.0     # GCS streams: 0 disables one
    attitude_rate_hz: RateOrOffHz = 50.0
    position_rate_hz: RateOrOffHz = 50.0
    sys_status_rate_hz: RateOrOffHz = 1.0
    gps_rate_hz: RateOrOffHz = 5.0                  # GPS_RAW_INT
    extended_sys_state_rate_hz: RateOrOffHz = 1.0   # PX4's normal-mode rate
    home_position_rate_hz: RateOrOffHz = 0.5        # PX4 streams it at 0.5 Hz; 0: on request only (ArduPilot)
    battery_status_rate_hz: RateOrOffHz = 1.0       # only when a battery is modelled
    dialect: Literal["generic", "px4", "ardupilot"] = "generic"   # the autopilot the plant behaves as
    gcs_system_ids: tuple[MavId, ...] = (255, 245)  # may command besides the controller (QGC/MAVProxy, MAVSDK)


MAX_SPIN_WAIT_S = 0.05      # longest lockstep poll before sleeping: it also bounds how late a signal is seen


@dataclass(frozen=True)
class ClockConfig:
    mode: Literal["lockstep", "realtime"] = "lockstep"
    resend_after_wall_s: float = 0.05   # lockstep: re-send a frame that got no answer
    give_up_after_wall_s: float = 10.0  # lockstep: exit non-zero after this long without an answer
    setpoint_timeout_sim_s: float = 1.0  # realtime: failsafe after this long without a setpoint (COM_OF_LOSS_T)
    spin_wait_wall_s: float = 0.0       # lockstep: poll for the answer this long before sleeping (0: sleep at once)
    max_setpoint_age_sim_s: float = 0.006   # realtime: an older setpoint (time_usec vs sim time) is stale, not applied
    hold_after_sim_s: float = 0.006     # realtime: position hold after this long without a fresh setpoint

    def validate(self):
        for name in ("resend_after_wall_s", "give_up_after_wall_s", "setpoint_timeout_sim_s",
                     "max_setpoint_age_sim_s", "hold_after_sim_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0")
        if not 0 <= self.spin_wait_wall_s <= min(MAX_SPIN_WAIT_S, self.resend_after_wall_s):
            raise ValueError(f"spin_wait_wall_s must be >= 0 and <= min({MAX_SPIN_WAIT_S} s, resend_after_wall_s)")


@dataclass(frozen=True)
class GroundConfig:
    """Touchdown limits (sitl_plant.ground; the defaults' reasons: docs/ground.md)."""
    crash_speed_m_s: float = 3.0        # impact speed |v| above this is a crash (a 0.46 m free fall)
    crash_tilt_deg: float = 60.0        # tilt above this is a crash (PX4's FD_FAIL_R / FD_FAIL_P default)

    def validate(self):
        if not self.crash_speed_m_s > 0:
            raise ValueError("crash_speed_m_s must be > 0")
        if not 0 < self.crash_tilt_deg <= 180:
            raise ValueError("crash_tilt_deg must be in (0, 180]")


@dataclass(frozen=True)
class FenceConfig:
    """The commander's geofence box around home (sitl_plant.commander.GeofenceBox; the action is the dialect's
    GF_ACTION / FENCE_ACTION parameter)."""
    north_m: tuple[float, ...] = (-100.0, 100.0)
    east_m: tuple[float, ...] = (-100.0, 100.0)
    max_height_m: Positive = 50.0

    def validate(self):
        for name in ("north_m", "east_m"):
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
                raise ValueError(f"{name} needs two numbers [min, max] with min < max")


@dataclass(frozen=True)
class CrashConfig:
    """Crash limits of the end state `crashed` (sitl_plant.crash; the reasons: docs/ground.md)."""
    max_tilt_deg: float = 60.0          # tilt above this ends the run crashed (PX4 FD_FAIL_R / FD_FAIL_P)
    box: FlightBox = FlightBox()        # leaving it ends the run crashed: a slide or a fly-away, never a mission

    def validate(self):
        if not 0 < self.max_tilt_deg <= 180:
            raise ValueError("max_tilt_deg must be in (0, 180]")


@dataclass(frozen=True)
class PlantConfig:
    vehicle: str                        # "default" (the packaged file) or a vehicle YAML, relative to this file
    fidelity: Literal["paper", "rigid_body"]   # paper: Eqs. (1)-(7); rigid_body: sitl_plant.rigid_body
    physics_rate_hz: RateHz
    frame_rate_hz: RateHz               # telemetry frames (ODOMETRY + HIGHRES_IMU) = control rate
    coupling: Literal["force", "matched"]
    seed: Seed
    wind: WindConfig
    imu: ImuConfig
    mavlink: MavlinkConfig = MavlinkConfig()
    clock: ClockConfig = ClockConfig()
    ground: GroundConfig = GroundConfig()
    fence: FenceConfig | None = None        # px4 / ardupilot dialects: null = no geofence
    battery: BatteryConfig | None = None    # px4 / ardupilot dialects: null = no battery modelled
    crash: CrashConfig = CrashConfig()
    ardupilot_json: ArduPilotJsonConfig = ArduPilotJsonConfig()   # sitl-plant --physics-for ardupilot-json only

    def validate(self):
        ratio = self.physics_rate_hz / self.frame_rate_hz
        if self.frame_rate_hz <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError("physics_rate_hz must be a whole multiple of frame_rate_hz")
        if self.fidelity == "rigid_body" and self.coupling == "matched":
            raise ValueError("coupling: matched is defined only for fidelity: paper (it injects Delta(x)^-1 d "
                             "through the paper model's decoupling matrix); with fidelity: rigid_body use "
                             "coupling: force (the wind acts through the body drag)")

    @property
    def physics_steps_per_frame(self) -> int:
        return int(round(self.physics_rate_hz / self.frame_rate_hz))

    def with_wind(self, turbulence: str) -> "PlantConfig":
        """The same config with another turbulence preset (none, light, moderate, severe)."""
        return replace(self, wind=replace(self.wind, turbulence=turbulence))


def default_path(name: str) -> Path:
    """Path of a packaged default file, e.g. default_path('plant.yaml')."""
    return Path(str(resources.files("sitl_plant") / "data" / name))


def load_plant_config(path: str | Path | None = None) -> PlantConfig:
    """The plant config of `path` (None: the packaged default), its `vehicle` resolved to a usable path
    (resolve_named_file), so that every reader of the config loads the same vehicle file."""
    cfg = load_config(PlantConfig, path, default_path("plant.yaml"))
    if cfg.vehicle != "default":
        cfg = replace(cfg, vehicle=str(resolve_named_file(cfg.vehicle, path, packaged_vehicle_path())))
    return cfg
