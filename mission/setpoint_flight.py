"""A mission flown in one process through an autopilot's inner loops: the controller's thrust and torques go
through offboard_ctrl.setpoint_path (body rates + thrust, or attitude + thrust) into the plant's px4 or ardupilot
dialect cascade (sitl_plant.inner_loops), whose thrust and torques drive the plant. The in-memory stand-in for a
real autopilot, to measure what the inner loop costs against the native thrust/torque path (mission.inprocess.fly).
No IO.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard_ctrl.config import ControllerConfig
from offboard_ctrl.controllers import Reference
from offboard_ctrl.selection import make_controller
from offboard_ctrl.setpoint_path import TYPE_MASK_RATES, SetpointPath, matched_horizon_s
from offboard_ctrl.targets import SetpointConfig, ThrustCurveConfig
from sitl_plant.config import PlantConfig
from sitl_plant.groundtruth import groundtruth_row
from sitl_plant.inner_loops import AttitudeTarget, InnerLoops, RateTarget, gains_for
from sitl_plant.plant import PlantSim
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.frames import flu_from_frd
from vehicle_interface.vehicle import VehicleParams
from vehicle_interface.waypoints import MissionPlan

from .inprocess import groundtruth_log, start_state, step_frame_checked, wire_measurement
from .metrics import iae_per_axis


@dataclass
class PathFlight:
    iae: dict                     # per axis (mission.metrics)
    crash: tuple | None           # (t_s, reason)
    thrust_clipped_frames: int    # frames whose normalised thrust was clipped to [0, 1]
    max_rate_sp_rad_s: float      # largest body-rate setpoint sent (rates kind; 0 for attitude)
    torque_error_rel: tuple       # per body axis (roll, pitch, yaw): RMS(torque applied by the loops - torque the
                                  # controller demanded) / RMS(demanded): how well the inner loop realises it


def matched_horizons(dialect: str, vehicle: VehicleParams) -> dict:
    """{kind: (T_roll, T_pitch, T_yaw)}: the matched horizons of setpoint_path for the dialect's default gains on
    `vehicle` (its max_torque_nm is the loops' unit torque): rates J / (K_P tau_unit), attitude 1 / K_att."""
    g = gains_for(dialect)
    j, lim = vehicle.inertia_kg_m2, vehicle.max_torque_nm
    rates = tuple(matched_horizon_s(ji, ax.k * ax.p, unit)
                  for ji, ax, unit in zip((j.x, j.y, j.z), g.rate, (lim.roll, lim.pitch, lim.yaw)))
    return {"rates": rates, "attitude": tuple(1.0 / p for p in g.att_p)}


def dialect_path(dialect: str, vehicle: VehicleParams, kind: str, scale: float = 1.0) -> SetpointPath:
    """The path for the dialect's loops: horizon `scale` x matched_horizons, the dialects' linear thrust
    (newtons = t max_thrust_n, inner_loops.ThrustCurve) calibrated at m g / max_thrust_n, no angle boost."""
    hover = vehicle.mass_kg * vehicle.gravity_m_s2 / vehicle.max_thrust_n
    curve = ThrustCurveConfig(hover, 0.0, 0.0, 1.0, 0.0, (0.0, 1.0), False)
    horizon = tuple(scale * t for t in matched_horizons(dialect, vehicle)[kind])
    j = vehicle.inertia_kg_m2
    return SetpointPath(SetpointConfig(kind, horizon, curve), (j.x, j.y, j.z), vehicle.mass_kg * vehicle.gravity_m_s2)


def fly_through_loops(plant_cfg: PlantConfig, vehicle: VehicleParams, ctrl_cfg: ControllerConfig, kind: str,
                      plan: MissionPlan, seed: int, path: SetpointPath, dialect: str,
                      duration_s: float | None = None) -> PathFlight:
    """One flight of `plan` by controller `kind` (its vehicle model = the plant's), through `path` into the
    `dialect` inner loops at the frame rate; wind seeded by `seed`."""
    plant = PlantSim(plant_cfg, vehicle, start_state(plan), seed)
    ctrl = make_controller(kind, ctrl_cfg, vehicle, None, plant_cfg.frame_rate_hz)
    loops = InnerLoops(gains_for(dialect), vehicle)
    dt = 1.0 / plant_cfg.frame_rate_hz
    frames = int(round((duration_s or plan.duration_s) * plant_cfg.frame_rate_hz))
    rows, crash, clipped, rate_max = [], None, 0, 0.0
    err_sq, demand_sq = np.zeros(3), np.zeros(3)
    ref, next_switch_s = None, -math.inf
    for _ in range(frames):
        meas = wire_measurement(fields_from_sensors(plant.sensors()))
        t_s = plant.time_s
        if t_s + 1e-9 >= next_switch_s:
            ref, next_switch_s = Reference(*plan.reference_at(t_s)), plan.next_switch_s(t_s)
        sp = ctrl.step(meas, ref)
        ap = path.convert(meas, sp.thrust_n, sp.torque_nm)
        clipped += ap.thrust_clipped
        if ap.type_mask == TYPE_MASK_RATES:
            target = RateTarget(ap.body_rates_frd_rad_s, ap.thrust_01)
            rate_max = max(rate_max, max(abs(x) for x in ap.body_rates_frd_rad_s))
        else:
            target = AttitudeTarget(ap.q_wxyz, ap.thrust_01)
        thrust_n, torque_frd = loops.step(target, meas, dt)
        applied = flu_from_frd(torque_frd)
        err_sq += np.square(np.subtract(applied, sp.torque_nm))
        demand_sq += np.square(sp.torque_nm)
        plant.apply_physical((thrust_n, *applied))
        rows.append(groundtruth_row(plant))
        crash = step_frame_checked(plant, plant_cfg.crash)
        if crash is not None:
            break
    log = groundtruth_log(rows, plant)
    iae = iae_per_axis(log, plan) if crash is None else {a: math.nan for a in ("x", "y", "z", "psi")}
    rel = tuple(float(x) for x in np.sqrt(err_sq / np.maximum(demand_sq, 1e-30)))
    return PathFlight(iae, crash, clipped, rate_max, rel)


__all__ = ["PathFlight", "dialect_path", "fly_through_loops", "matched_horizons"]
