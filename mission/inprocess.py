"""Fly a mission in one process: the plant core and the controller core, joined by the same numbers the
wire would carry (telemetry fields and normalised controls rounded to float32, as MAVLink does), so that a
lockstep two-process flight reproduces this one. Also: the k-means training flight of Section 3.3.2.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import math
import struct

import numpy as np

from offboard_ctrl.actuators import normalized_controls
from offboard_ctrl.config import ControllerConfig
from offboard_ctrl.controllers import CHANNELS, RbfCentres, Reference
from offboard_ctrl.kinds import ControllerKind
from offboard_ctrl.measurement import Measurement
from offboard_ctrl.rbf import kmeans_centres
from offboard_ctrl.selection import make_controller
from vehicle_interface.waypoints import MissionPlan
from sitl_plant.config import PlantConfig
from sitl_plant.crash import crash_reason
from sitl_plant.dynamics import hover_state
from sitl_plant.groundtruth import COLUMNS, groundtruth_row
from sitl_plant.plant import PlantSim
from sitl_plant.telemetry import TelemetryFields, fields_from_sensors
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.vehicle import VehicleParams

def f32(values):
    """Round to float32 and back, as packing into a MAVLink float field does."""
    fmt = f"<{len(values)}f"
    return struct.unpack(fmt, struct.pack(fmt, *values))


_F32_16 = struct.Struct("<16f")
_F32_4 = struct.Struct("<4f")


def wire_measurement(fields: TelemetryFields) -> Measurement:
    """The Measurement a controller decodes from ODOMETRY + HIGHRES_IMU carrying these fields."""
    v = _F32_16.unpack(_F32_16.pack(*fields.pos_ned_m, *fields.vel_ned_m_s, *fields.q_wxyz,
                                    *fields.omega_frd_rad_s, *fields.specific_force_frd_m_s2))
    return Measurement(fields.time_usec, v[0:3], v[3:6], v[6:10], v[10:13], v[13:16])


def training_seed(seed: int) -> int:
    """The k-means training flight flies an independent wind realisation derived from the seed."""
    return seed + 1_000_003


@dataclass
class Flight:
    log: dict                 # ground-truth columns (sitl_plant.groundtruth.COLUMNS) as numpy arrays
    errors: dict              # per channel: e = w - w_m at every control step (SF-iDOBC, and training flights)
    monitor: dict             # per channel: theta norm over time (SF-iDOBC)
    held_steps: int
    guarded_steps: int
    lyapunov: dict = field(default_factory=dict)   # per channel: V of Eq. (38), Theta* = 0 (record_lyapunov)
    crash: tuple | None = None    # (t_s, reason): sitl_plant.crash ended the flight there, as it ends the plant's


def start_state(plan: MissionPlan):
    return hover_state(plan.start_pos_m, plan.start_yaw_rad)


def fly(plant_cfg: PlantConfig, vehicle: VehicleParams, ctrl_cfg: ControllerConfig, ctrl_vehicle: VehicleParams,
        kind: str, plan: MissionPlan, seed: int, centres: RbfCentres | None = None, record_errors: bool = False,
        duration_s: float | None = None, record_lyapunov: bool = False) -> Flight:
    """One flight of `plan` with controller `kind` (a built-in kind or package.module:Class, offboard_ctrl.selection),
    plant wind seeded by `seed`; it ends early, crashed, where sitl_plant.crash ends a plant process's run."""
    plant = PlantSim(plant_cfg, vehicle, start_state(plan), seed)
    ctrl = make_controller(kind, ctrl_cfg, ctrl_vehicle, centres, plant_cfg.frame_rate_hz, track_error=record_errors)
    frames = int(round((duration_s or plan.duration_s) * plant_cfg.frame_rate_hz))
    rows = []
    errors = {ch: [] for ch in CHANNELS}
    theta = {ch: [] for ch in CHANNELS}
    lyap = {ch: [] for ch in CHANNELS} if record_lyapunov else {}
    held = guarded = 0
    ref, next_switch_s = None, -math.inf
    crash, limits = None, plant_cfg.crash
    for _ in range(frames):
        meas = wire_measurement(fields_from_sensors(plant.sensors()))
        t_s = plant.time_s
        if t_s + 1e-9 >= next_switch_s:         # a new waypoint window (time only advances)
            ref, next_switch_s = Reference(*plan.reference_at(t_s)), plan.next_switch_s(t_s)
        sp = ctrl.step(meas, ref)
        held += sp.held
        guarded += sp.guarded
        # the float32 controls 0-3 (roll, pitch, yaw, thrust), all the plant reads of the eight on the wire
        controls = _F32_4.unpack(_F32_4.pack(*normalized_controls(sp.thrust_n, sp.torque_nm, ctrl_vehicle)[:4]))
        plant.apply_setpoint(ActuatorSetpoint.from_controls(controls))
        rows.append(groundtruth_row(plant))
        if record_errors:
            for ch, c in ctrl.channels.items():
                errors[ch].append(c.e)
        if kind == ControllerKind.SF_IDOBC:
            for ch, c in ctrl.channels.items():
                theta[ch].append(math.hypot(*c.theta))
        if record_lyapunov:
            for ch, m in ctrl.monitor().items():
                lyap[ch].append(m["v"])
        crash = step_frame_checked(plant, limits)
        if crash is not None:
            break
    log = groundtruth_log(rows, plant)
    return Flight(log, {ch: np.array(v) for ch, v in errors.items()}, {ch: np.array(v) for ch, v in theta.items()},
                  held, guarded, {ch: np.array(v) for ch, v in lyap.items()}, crash)


def step_frame_checked(plant: PlantSim, limits) -> tuple | None:
    """Step the plant one frame; (t_s, reason) if sitl_plant.crash ends the flight there (limits: plant_cfg.crash)."""
    plant.step_frame()
    reason = crash_reason(plant.state, plant.touchdowns, limits.box, limits.max_tilt_deg)
    return None if reason is None else (plant.time_s, reason)


def groundtruth_log(rows: list, plant: PlantSim) -> dict:
    """The ground-truth columns (sitl_plant.groundtruth.COLUMNS) of the frame rows plus the plant's final row."""
    arr = np.array(rows + [groundtruth_row(plant)])
    return {name: arr[:, i] for i, name in enumerate(COLUMNS)}


def train_centres(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, plan, seed) -> RbfCentres:
    """Section 3.3.2: fly the nominal controller on an independent wind realisation, log e, run k-means."""
    flight = fly(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, "SF", plan, training_seed(seed), record_errors=True)
    return centres_from_errors(flight.errors, seed, ctrl_cfg)


def centres_from_errors(errors: dict, seed: int, ctrl_cfg: ControllerConfig) -> RbfCentres:
    """Steps 2-6 on the logged e of each channel ({channel: (N, n)}), one Generator seeded seed + kmeans_seed_offset."""
    rng = np.random.default_rng(seed + ctrl_cfg.rbf.kmeans_seed_offset)
    centres, widths = {}, {}
    for ch in CHANNELS:
        c, w = kmeans_centres(errors[ch], ctrl_cfg.rbf.neurons, rng, ctrl_cfg.rbf.width_floor)
        centres[ch], widths[ch] = c.tolist(), w.tolist()
    return RbfCentres(centres, widths)


def with_turbulence(plant_cfg: PlantConfig, wind: str | None, coupling: str | None) -> PlantConfig:
    cfg = plant_cfg
    if wind is not None:
        cfg = cfg.with_wind(wind)
    if coupling is not None:
        cfg = replace(cfg, coupling=coupling)
    return cfg
