"""Monte-Carlo throughput: the paired 3-controller comparison of the 31 s square over seeds, in-process, all cores.

What is timed is `sitl-mission compare square --seeds 1-N` without printing (mission.compare.run_comparison):
per seed the k-means training flight and the SF, SF-DOBC and SF-iDOBC flights (4 flights of 31 s simulated,
1 kHz physics, 500 Hz control), plus one no-wind SF floor flight, on a local process pool.

Engines: `batch` (the default of compare: many seeds per numpy step, one task per worker, each task two batched
passes: SF, SF-DOBC, the training flights and the floor; then SF-iDOBC with the k-means centres) and `scalar`
(one Python object per flight; the code the two processes run). The scalar engine is measured in the same run
on a few seeds (--scalar-seeds) and extrapolated, as the baseline of the speed-up.

Prints the wall time, seeds per second, missions per second (3 compared missions per seed; and all flights
flown, training and floor included), the speed-up over the scalar engine, and the agreement of the two on the
seeds both flew. Target: the 100-seed comparison in <= 30 s on 2 cores.
Run: python benchmarks/montecarlo.py [--seeds 100] [--jobs N] [--scalar-seeds 4]
"""
from __future__ import annotations

import argparse
import os
import time

from mission.compare import run_comparison
from mission.experiments import load_configs
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission


def timed(plan, seeds, cfgs, jobs, engine):
    t0 = time.perf_counter()
    a = run_comparison(plan, seeds, tuple(ControllerKind), *cfgs, executor="process", jobs=jobs, engine=engine)
    return a, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=100, help="seeds 1..N (default 100)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)")
    ap.add_argument("--wind", default="light")
    ap.add_argument("--scalar-seeds", type=int, default=4, help="seeds flown by the scalar engine (0: skip)")
    args = ap.parse_args()
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = load_configs()
    cfgs = (plant_cfg.with_wind(args.wind), vehicle, ctrl_cfg, ctrl_vehicle)
    plan = resolve_mission("square")
    seeds = list(range(1, args.seeds + 1))
    a, wall = timed(plan, seeds, cfgs, args.jobs, "batch")
    missions = len(seeds) * len(ControllerKind)
    flights = len(seeds) * (len(ControllerKind) + 1) + 1
    print(f"square ({plan.duration_s:g} s), {len(seeds)} seeds x {len(ControllerKind)} controllers, "
          f"{cfgs[0].physics_rate_hz:g} Hz physics / {cfgs[0].frame_rate_hz:g} Hz control, wind {args.wind}, "
          f"{args.jobs} worker processes on {os.cpu_count()} cores")
    print(f"engine {a['engine']}: wall time {wall:.1f} s: {len(seeds) / wall:.2f} seeds/s, "
          f"{missions / wall:.2f} missions/s ({flights / wall:.2f} flights/s with the k-means training and no-wind "
          f"floor flights; {flights * plan.duration_s / wall:.0f} simulated s per wall s)  (target <= 30 s for "
          f"100 seeds on 2 cores)")
    if args.scalar_seeds > 0:
        few = seeds[:args.scalar_seeds]
        s, swall = timed(plan, few, cfgs, args.jobs, "scalar")
        per_seed = swall / len(few)
        print(f"engine scalar on {len(few)} seeds: {swall:.1f} s = {len(ControllerKind) * len(few) / swall:.2f} "
              f"missions/s; extrapolated to {len(seeds)} seeds {per_seed * len(seeds):.0f} s; batch speed-up "
              f"{per_seed * len(seeds) / wall:.1f}x")
        worst = 0.0
        for c in ControllerKind:
            for ax in s["axes"]:
                for x, y in zip(a["iae"][c][ax]["per_seed"], s["iae"][c][ax]["per_seed"]):
                    worst = max(worst, abs(x - y) / max(abs(y), 1e-3))
        print(f"largest relative IAE difference batch vs scalar on those seeds: {worst:.1e}")
    print(f"SF-iDOBC mean IAE x {a['iae']['SF-iDOBC']['x']['mean']:.3f}, y {a['iae']['SF-iDOBC']['y']['mean']:.3f}, "
          f"z {a['iae']['SF-iDOBC']['z']['mean']:.3f} (sanity)")


if __name__ == "__main__":
    main()
