"""`sitl-mission`: repro (the paper's experiments in-process), fly (two processes over MAVLink), compare
(paired Monte-Carlo comparison), plot (figures from flight logs), report (docs/results.md) and train-centres
(the k-means training flight of SF-iDOBC, which `offboard-ctrl` runs when it is given no centres)."""
from __future__ import annotations

import json
import os
import sys
import time

from offboard_ctrl.config import ConfigError as CtrlConfigError
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from offboard_ctrl.selection import add_rbf_arguments, check_controller, controller_arg
from vehicle_interface.waypoints import MissionError
from sitl_plant.config import ConfigError as PlantConfigError
from vehicle_interface.cli import RELATIVE_PATHS, HelpFormatter, Parser, flag_type
from vehicle_interface.yamlconfig import Count, Positive, Seed

from . import experiments as ex
from . import launcher
from .inprocess import with_turbulence


def run_repro(plans: dict, seeds, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, jobs: int = 1, progress=None,
              extra_controllers=()) -> dict:
    """{experiment: mission.compare.analyze(...)}: every controller (the paper's three, then `extra_controllers`,
    e.g. package.module:Class) on every seed of each experiment, scalar engine (the code path the two processes
    reproduce bit for bit), the no-wind floor on seed 0; all jobs in one pool."""
    from . import compare as cmp
    controllers = tuple(ControllerKind) + tuple(c for c in extra_controllers if c not in ControllerKind.names())
    all_jobs = []
    for exp, plan in plans.items():
        all_jobs += cmp.build_jobs(plan, seeds, controllers, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle,
                                   ex.axes_of(exp), tag=exp, floor_seed=0)
    results = cmp.run_jobs(all_jobs, "process" if jobs > 1 else None, jobs, progress)
    return {exp: cmp.analyze([r for r in results if r["tag"] == exp], controllers, None, ex.axes_of(exp),
                             cmp.config_meta(plan, plant_cfg, ctrl_cfg)) for exp, plan in plans.items()}


def cmd_repro(args) -> int:
    from .compare import ProgressBar, json_safe, seeds_text
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = ex.load_configs(args.plant_config, args.controller_config,
                                                                  args.adaptation, args.activation)
    plant_cfg = with_turbulence(plant_cfg, args.wind, args.coupling)
    exps = ex.EXPERIMENTS if args.experiment == "all" else (args.experiment,)
    plans = {e: ex.extended(resolve_mission(e), args.duration_s) for e in exps}
    try:
        for c in args.controller:
            check_controller(c)
    except ValueError as exc:
        print(f"sitl-mission repro: {exc}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    analyses = run_repro(plans, args.seeds, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, args.jobs,
                         ProgressBar(0, "flight sets done (seed x controllers, and the no-wind floors)"),
                         args.controller)
    if args.json:
        print(json.dumps(json_safe(ex.paper_summary(analyses))))
    else:
        header = (f"sitl-mission repro: coupling {plant_cfg.coupling}, wind {plant_cfg.wind.turbulence}, seeds "
                  f"{seeds_text(args.seeds)}, "
                  f"{plant_cfg.physics_rate_hz:g} Hz physics / {plant_cfg.frame_rate_hz:g} Hz control, "
                  f"RBF activation {ctrl_cfg.rbf.activation}, adaptation {ctrl_cfg.rbf.adaptation}")
        print(ex.format_tables(analyses, header))
    for exp, a in analyses.items():     # divergence warnings always reach the user, also with --json
        for ch, w in a["weights"].items():
            if w["growing_seeds"] and args.json:
                print(f"WARNING: {exp}: SF-iDOBC weights of channel {ch} still growing (||Theta|| max "
                      f"{w['max']:.3g}) on seeds {w['growing_seeds']}; {ex.growth_remedy(ctrl_cfg.rbf.adaptation)}",
                      file=sys.stderr)
    print(f"wall time {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0


def cmd_train_centres(args) -> int:
    import yaml
    from .inprocess import train_centres
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = ex.load_configs(args.plant_config, args.controller_config)
    plant_cfg = with_turbulence(plant_cfg, args.wind, args.coupling)
    centres = train_centres(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, resolve_mission(args.mission), args.seed)
    try:
        with open(args.out, "w") as fh:
            yaml.safe_dump(centres.to_dict(), fh)
    except OSError as exc:
        print(f"sitl-mission train-centres: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"centres: {os.path.abspath(args.out)}", file=sys.stderr)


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
    p = Parser(prog="sitl-mission", description=__doc__, formatter_class=HelpFormatter,
                                epilog=RELATIVE_PATHS)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("repro", help="the paper's experiments in-process: SF, SF-DOBC, SF-iDOBC over seeds",
                       formatter_class=HelpFormatter, epilog=RELATIVE_PATHS)
    r.add_argument("--experiment", choices=("hover", "square", "all"), default="all")
    r.add_argument("--coupling", choices=("force", "matched"), default=None,
                   help="default: the plant config's (force)")
    r.add_argument("--wind", choices=("none", "light", "moderate", "severe"), default="light")
    r.add_argument("--seeds", type=ex.seeds_arg, default=list(range(1, 11)), help="e.g. 1-10 (default) or 1,4,9")
    r.add_argument("--duration-s", type=flag_type(Positive, "number"), default=None,
                   help="hold the last waypoint until this time (default: the mission's own length)")
    r.add_argument("--jobs", type=flag_type(Count, "count"), default=os.cpu_count() or 1, help="worker processes (default: all cores)")
    r.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    r.add_argument("--plant-config", default=None, help="plant YAML (default: the packaged one)")
    r.add_argument("--controller-config", default=None, help="controller YAML (default: the packaged one)")
    add_rbf_arguments(r, "the controller config's (packaged: paper, Eq. 36 as printed)")
    r.add_argument("--controller", type=controller_arg, action="append", default=[], metavar="package.module:Class",
                   help="also fly this controller (your own, docs/controllers.md) beside the paper's three; "
                        "repeatable")
    r.set_defaults(func=cmd_repro)
    t = sub.add_parser("train-centres", help="SF-iDOBC's k-means training flight (what fly runs first): an SF "
                                             "flight on an independent wind, k-means on its errors; writes YAML",
                       formatter_class=HelpFormatter, epilog=RELATIVE_PATHS)
    t.add_argument("mission", help="a mission file or a packaged mission: hover, square")
    t.add_argument("--seed", type=flag_type(Seed, "seed"), default=1, help="the flight's seed (the training wind is derived from it)")
    t.add_argument("--wind", choices=("none", "light", "moderate", "severe"), default="light")
    t.add_argument("--coupling", choices=("force", "matched"), default=None, help="default: the plant config's")
    t.add_argument("--plant-config", default=None, help="plant YAML (default: the packaged one)")
    t.add_argument("--controller-config", default=None, help="controller YAML (default: the packaged one)")
    t.add_argument("--out", required=True, help="centres YAML to write (relative to the current folder)")
    t.set_defaults(func=cmd_train_centres)
    e = sub.add_parser("export", help="write a mission as QGC WPL 110 (Mission Planner, QGroundControl)",
                       formatter_class=HelpFormatter, epilog=RELATIVE_PATHS)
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
    except OSError as exc:          # a path the user gave that cannot be read or written
        print(f"sitl-mission: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sitl-mission: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
