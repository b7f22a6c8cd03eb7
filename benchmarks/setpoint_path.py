"""Rates + thrust or attitude + thrust: which tracks better through an autopilot's inner loops (issue 10).

The controller's thrust and torques go through offboard_ctrl.setpoint_path into the plant's px4 and ardupilot
dialect cascades (sitl_plant.inner_loops, in memory: mission.setpoint_flight), flying the rigid_body plant
(the paper vehicle, Dryden wind); the native thrust/torque path (mission.inprocess.fly) from the same seeds
beside them. Per path: the mean IAE per axis over the seeds and the torque realisation error (RMS of the
loops' torque minus the controller's demand, relative to the demand's RMS) per body axis. The horizons: the
matched rules of setpoint_path (rates T = J / (K_P tau_unit), attitude T = 1 / K_att, per axis, from the
dialect's default gains and the vehicle's torque scale), and half and twice them.
Run: python benchmarks/setpoint_path.py [--seeds 1-2] [--wind light] [--controller SF-DOBC] [--missions hover,square]
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from mission.experiments import parse_seeds
from mission.inprocess import fly
from mission.metrics import iae_per_axis
from mission.setpoint_flight import dialect_path, fly_through_loops, matched_horizons
from offboard_ctrl.config import load_controller_config
from sitl_plant.config import load_plant_config
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.vehicle import load_vehicle

AXES = ("x", "y", "z", "psi")


def _fmt(values, digits=3):
    return " ".join(f"{v:7.{digits}f}" if math.isfinite(v) else "  crash" for v in values)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1-2", help="seeds (default: %(default)s)")
    ap.add_argument("--wind", default="light", help="turbulence (default: %(default)s)")
    ap.add_argument("--controller", default="SF-DOBC", help="controller (default: %(default)s)")
    ap.add_argument("--missions", default="hover,square", help="missions (default: %(default)s)")
    ap.add_argument("--scales", default="0.5,1,2", help="horizon multiples of the matched rule (default: %(default)s)")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    plant_cfg = replace(load_plant_config().with_wind(args.wind), fidelity="rigid_body")
    vehicle = load_vehicle(plant_cfg.vehicle)
    ctrl_cfg = load_controller_config()
    scales = [float(s) for s in args.scales.split(",")]
    t_start = time.perf_counter()
    print(f"{args.controller}, rigid_body plant ({vehicle.name}), wind {args.wind}, seeds {args.seeds}; IAE mean over "
          "the seeds; torque error = RMS(loops' torque - demand) / RMS(demand) per body axis (roll, pitch, yaw)")
    for name in args.missions.split(","):
        plan = resolve_mission(name)
        native = [iae_per_axis(fly(plant_cfg, vehicle, ctrl_cfg, vehicle, args.controller, plan, s).log, plan)
                  for s in seeds]
        print(f"\n{name} ({plan.duration_s:g} s)")
        print(f"{'path':<34} {'IAE x':>7} {'y':>7} {'z':>7} {'psi':>7} | {'torque err r':>12} {'p':>7} {'y':>7}")
        print(f"{'native thrust/torque':<34} {_fmt([np.mean([n[a] for n in native]) for a in AXES])} |")
        for dialect in ("px4", "ardupilot"):
            for kind in matched_horizons(dialect, vehicle):
                for scale in scales:
                    path = dialect_path(dialect, vehicle, kind, scale)
                    horizon = path.horizon_s
                    flights = [fly_through_loops(plant_cfg, vehicle, ctrl_cfg, args.controller, plan, s, path, dialect)
                               for s in seeds]
                    iae = [np.mean([f.iae[a] for f in flights]) for a in AXES]
                    err = [np.mean([f.torque_error_rel[i] for f in flights]) for i in range(3)]
                    label = f"{dialect} {kind} T={scale:g}x [{horizon[0]:.3f} {horizon[2]:.3f}]"
                    crashed = sum(f.crash is not None for f in flights)
                    print(f"{label:<34} {_fmt(iae)} | {_fmt(err, 3)}" + (f"  {crashed} crashed" if crashed else ""),
                          flush=True)
    print(f"\nwall time {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
