"""In-process speed: one 31 s square mission (1 kHz physics, 500 Hz control) per controller.

Prints, for each controller: the mission's wall time, its real-time factor, and the controller's own cost per
step (microseconds, measured by replaying the flight's measurements through a fresh controller), plus the
plant's cost per physics step. Then the same mission batched over seeds (mission.batch.fly_batch: --batch
seeds of one controller per numpy step, one process) and its wall time per mission. Target (README): the
mission in <= 1 s of wall time on a 2-core machine ("scalar math or batching over seeds is the way").
Run: python benchmarks/inprocess.py [--repeat 3] [--batch 100]
"""
from __future__ import annotations

import argparse
import time

from mission.batch import Member, fly_batch
from mission.inprocess import fly, start_state, train_centres, wire_measurement
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.controllers import FeedbackLinearizingController, Reference
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from sitl_plant.config import load_plant_config
from sitl_plant.plant import PlantSim
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.vehicle import load_vehicle


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs")
    ap.add_argument("--wind", default="light")
    ap.add_argument("--batch", type=int, default=100, help="seeds in the batched run (0: skip)")
    args = ap.parse_args()
    plant_cfg = load_plant_config().with_wind(args.wind)
    vehicle = load_vehicle(plant_cfg.vehicle)
    ctrl_cfg = load_controller_config()
    ctrl_vehicle = load_vehicle(ctrl_cfg.vehicle)
    plan = resolve_mission("square")
    centres = train_centres(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, plan, 1)

    sim = PlantSim(plant_cfg, vehicle, start_state(plan), 1)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step_physics()
    plant_us = (time.perf_counter() - t0) / n * 1e6
    meas = []
    sim = PlantSim(plant_cfg, vehicle, start_state(plan), 1)
    for _ in range(5000):
        meas.append(wire_measurement(fields_from_sensors(sim.sensors())))
        sim.step_frame()

    print(f"square mission, {plan.duration_s:g} s, {plant_cfg.physics_rate_hz:g} Hz physics, "
          f"{plant_cfg.frame_rate_hz:g} Hz control, wind {args.wind}")
    print(f"plant: {plant_us:.1f} us per physics step (RK4 + Dryden + coupling)")
    print(f"{'controller':<10} {'wall s':>8} {'RTF':>7} {'ctrl us/step':>13}")
    for kind in ControllerKind:
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fly(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, kind, plan, 1, centres=centres)
            best = min(best, time.perf_counter() - t0)
        ctrl = FeedbackLinearizingController(ctrl_cfg, ctrl_vehicle, kind, centres, plant_cfg.frame_rate_hz)
        ref = Reference((0.0, 0.0, 5.0), 0.0)
        t0 = time.perf_counter()
        for m in meas:
            ctrl.step(m, ref)
        step_us = (time.perf_counter() - t0) / len(meas) * 1e6
        print(f"{kind:<10} {best:>8.3f} {plan.duration_s / best:>7.1f} {step_us:>13.1f}")
    if args.batch > 0:
        print(f"batched: {args.batch} seeds of one controller per numpy step, one process "
              f"(SF-iDOBC with seed 1's centres)")
        print(f"{'controller':<10} {'wall s':>8} {'s/mission':>10} {'RTF/mission':>12}")
        for kind in ControllerKind:
            members = [Member(kind, s, centres if kind == ControllerKind.SF_IDOBC else None) for s in range(1, args.batch + 1)]
            t0 = time.perf_counter()
            fly_batch(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, members, plan)
            wall = time.perf_counter() - t0
            per = wall / args.batch
            print(f"{kind:<10} {wall:>8.2f} {per:>10.3f} {plan.duration_s / per:>12.0f}")


if __name__ == "__main__":
    main()
