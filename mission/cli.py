"""`sitl-mission`: repro (the paper's experiments in-process), fly (two processes over MAVLink), compare
(paired Monte-Carlo comparison), plot (figures from flight logs) and report (docs/results.md)."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from offboard_ctrl.config import ConfigError as CtrlConfigError
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import MissionError
from sitl_plant.config import ConfigError as PlantConfigError

from . import experiments as ex
from . import launcher
from .inprocess import with_turbulence


def run_repro(plans: dict, seeds, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, jobs: int = 1, progress=None) -> dict:
    """{experiment: mission.compare.analyze(...)}: every controller on every seed of each experiment, scalar engine
    (the code path the two processes reproduce bit for bit), the no-wind floor on seed 0; all jobs in one pool."""
    from . import compare as cmp
    all_jobs = []
    for exp, plan in plans.items():
        all_jobs += cmp.build_jobs(plan, seeds, tuple(ControllerKind), plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle,
                                   ex.axes_of(exp), tag=exp, floor_seed=0)
    results = cmp.run_jobs(all_jobs, "process" if jobs > 1 else None, jobs, progress)
    return {exp: cmp.analyze([r for r in results if r["tag"] == exp], tuple(ControllerKind), None, ex.axes_of(exp),
                             cmp.config_meta(plan, plant_cfg, ctrl_cfg)) for exp, plan in plans.items()}


def cmd_repro(args) -> int:
    from .compare import ProgressBar, json_safe
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = ex.load_configs(args.plant_config, args.controller_config)
    plant_cfg = with_turbulence(plant_cfg, args.wind, args.coupling)
    exps = ex.EXPERIMENTS if args.experiment == "all" else (args.experiment,)
    plans = {e: ex.extended(resolve_mission(e), args.duration_s) for e in exps}
    t0 = time.monotonic()
    analyses = run_repro(plans, args.seeds, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, args.jobs,
                         ProgressBar(0, "flight sets done (seed x controllers, and the no-wind floors)"))
    if args.json:
        print(json.dumps(json_safe(ex.paper_summary(analyses))))
    else:
        header = (f"sitl-mission repro: coupling {plant_cfg.coupling}, wind {plant_cfg.wind.turbulence}, seeds "
                  f"{args.seeds[0]}-{args.seeds[-1]} ({len(args.seeds)}), "
                  f"{plant_cfg.physics_rate_hz:g} Hz physics / {plant_cfg.frame_rate_hz:g} Hz control, "
                  f"RBF activation {ctrl_cfg.rbf.activation}, adaptation {ctrl_cfg.rbf.adaptation}")
        print(ex.format_tables(analyses, header))
    for exp, a in analyses.items():     # divergence warnings always reach the user, also with --json
        for ch, w in a["weights"].items():
            if w["growing_seeds"] and args.json:
                print(f"WARNING: {exp}: SF-iDOBC weights of channel {ch} still growing (||Theta|| max "
                      f"{w['max']:.3g}) on seeds {w['growing_seeds']}", file=sys.stderr)
    print(f"wall time {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0


def cmd_export(args) -> int:
    """Write a mission (packaged name or file) as QGC WPL 110."""
    from vehicle_interface.waypoints import format_qgc_wpl
    home = None
    if args.home is not None:
        try:
            home = tuple(float(v) for v in args.home.split(","))
        except ValueError:
            home = ()
        if len(home) != 3:
            raise MissionError(f"--home {args.home}: expected LAT,LON,ALT (degrees, degrees, metres AMSL)")
    text = format_qgc_wpl(resolve_mission(args.mission), args.frame, home)
    try:
        with open(args.out, "w") as fh:
            fh.write(text)
    except OSError as exc:
        raise MissionError(f"{args.out}: cannot write: {exc.strerror}") from None
    print(f"wrote {os.path.abspath(args.out)}", file=sys.stderr)
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="sitl-mission", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("repro", help="the paper's experiments in-process: SF, SF-DOBC, SF-iDOBC over seeds")
    r.add_argument("--experiment", choices=("hover", "square", "all"), default="all")
    r.add_argument("--coupling", choices=("force", "matched"), default=None,
                   help="default: the plant config's (force)")
    r.add_argument("--wind", choices=("none", "light", "moderate", "severe"), default="light")
    r.add_argument("--seeds", type=ex.seeds_arg, default=list(range(1, 11)), help="e.g. 1-10 (default) or 1,4,9")
    r.add_argument("--duration-s", type=float, default=None, help="hold the last waypoint until this time")
    r.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)")
    r.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    r.add_argument("--plant-config", default=None, help="plant YAML (default: the packaged one)")
    r.add_argument("--controller-config", default=None, help="controller YAML (default: the packaged one)")
    r.set_defaults(func=cmd_repro)
    e = sub.add_parser("export", help="write a mission as QGC WPL 110 (Mission Planner, QGroundControl)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    e.add_argument("mission", metavar="MISSION", help="packaged mission name or file")
    e.add_argument("--out", required=True, help="the .waypoints file to write (relative to the current folder)")
    e.add_argument("--frame", choices=("local", "global"), default="local",
                   help="local: frame 1, row 0 the start; global: row 0 home, waypoints in frame 3")
    e.add_argument("--home", default=None, help="LAT,LON,ALT_AMSL of home for --frame global "
                                                "(default: the mission's own, else the plant's default home)")
    e.set_defaults(func=cmd_export)
    launcher.register(sub)
    from . import compare, plots, report    # compare, plot, report: their options live in those modules
    compare.add_parser(sub)
    plots.add_parser(sub)
    report.add_parser(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (PlantConfigError, CtrlConfigError, MissionError) as exc:
        print(f"sitl-mission: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sitl-mission: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
