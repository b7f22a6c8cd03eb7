"""sitl-plant: the simulated vehicle as a MAVLink 2 UDP endpoint, and a Dryden wind sampler.

    sitl-plant [--config plant.yaml] [--dialect generic|px4|ardupilot] [--seed N] [--wind none|light|moderate|severe] [--coupling force|matched]
               [--clock lockstep|realtime] [--mission NAME|FILE | --start-ned N,E,D [--start-yaw-deg Y]]
               [--duration-s T] [--listen-port P] [--listen-host HOST] [--controller-address HOST:PORT] [--gcs-address HOST:PORT|none]
               [--log-dir DIR] [--tlog-wall-clock] [--tlog-frames] [--give-up-after-wall-s S|never]
               [--signing-key-file PATH]
    sitl-plant wind --altitude-m H --w20-kt W --airspeed-m-s V --dt S --seconds T --seed N --out FILE.csv

Without --config the packaged default (sitl_plant/data/plant.yaml) is used; flags override its values. A relative
`vehicle:` path in a config file is read relative to that file's folder (vehicle_interface.yamlconfig).
`--mission` (a packaged name or a file, the controller's resolver) starts the vehicle where the mission starts,
runs for the mission's duration unless --duration-s, and takes a global QGC file's home as the GPS home.
Realtime waits for the controller's first answer indefinitely (Ctrl-C ends it) unless --give-up-after-wall-s;
lockstep gives up after the config's clock.give_up_after_wall_s ('never' waits). At the end the plant sends a
STATUSTEXT and a HEARTBEAT with MAV_STATE_POWEROFF (the controller exits on it).
Exit codes: 0 done (duration reached, or stopped by SIGINT/SIGTERM), 2 bad config / arguments / port in use,
3 gave up waiting for the controller, 4 crashed (sitl_plant.crash: tilt, crash touchdown, flight box, NaN). The log paths are printed on stdout at exit. With a signing key
(--signing-key-file or $SITL_SIGNING_KEY) everything sent is signed and only signed setpoints and commands are
accepted (unsigned: the GCS reads HEARTBEAT, PARAM_REQUEST_*, MISSION_REQUEST_LIST only).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime as _dt
import gc
import math
import sys
from dataclasses import replace
from pathlib import Path

from vehicle_interface.cli import RELATIVE_PATHS, HelpFormatter, Parser, flag_type
from vehicle_interface.yamlconfig import ListenPort, NonNegative, Positive, Seed
from vehicle_interface.signing import GCS_READ_ONLY_MSG_IDS, SigningError, add_signing_argument, signed, signing_key
from vehicle_interface.vehicle import load_vehicle

from .config import ConfigError, WindConfig, load_plant_config

EXIT_USAGE = 2


class UsageError(Exception):
    pass


def _triple(text: str) -> tuple:
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected three numbers N,E,D (metres), got {text!r}")
    return vals


_finite = flag_type(float, "number")
_positive = flag_type(Positive, "number")
_port = flag_type(ListenPort, "port")
_seed = flag_type(Seed, "seed")


def _give_up(text: str) -> float:
    return math.inf if text == "never" else _positive(text)


def run_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="sitl-plant", formatter_class=HelpFormatter, epilog=RELATIVE_PATHS,
        description="Simulated quadrotor (the paper's model under Dryden wind) speaking MAVLink 2 over UDP. "
                    "Subcommand: 'sitl-plant wind --help' samples the Dryden model to CSV.")
    p.add_argument("--config", help="plant YAML (default: the packaged plant.yaml)")
    p.add_argument("--seed", type=_seed, help="RNG seed (wind and IMU noise; default: the config's seed)")
    p.add_argument("--wind", choices=("none", "light", "moderate", "severe"),
                   help="turbulence preset (default: the config's wind)")
    p.add_argument("--coupling", choices=("force", "matched"),
                   help="how the wind enters the model (default: the config's)")
    p.add_argument("--dialect", choices=("generic", "px4", "ardupilot"),
                   help="the autopilot the plant behaves as: generic (native thrust/torque, lockstep or realtime) or "
                        "a PX4 / ArduCopter vehicle (realtime from boot, on the ground, disarmed; docs/vehicle.md) "
                        "(default: the config's mavlink.dialect, generic)")
    p.add_argument("--clock", choices=("lockstep", "realtime"),
                   help="lockstep or wall-clock paced (default: the config's clock.mode, lockstep)")
    p.add_argument("--mission", metavar="NAME|FILE",
                   help="start where this mission starts (packaged name or file) and run for its duration "
                        "(default: none, the start pose of --start-ned)")
    p.add_argument("--start-ned", type=_triple, default=None, metavar="N,E,D",
                   help="start position, local NED metres (default 0,0,-2: 2 m above home; 0,0,0 on the ground "
                        "for --dialect px4|ardupilot)")
    p.add_argument("--start-yaw-deg", type=_finite, default=None, metavar="Y", help="start heading (deg, NED; "
                                                                                   "default 0)")
    p.add_argument("--duration-s", type=_positive, metavar="T",
                   help="stop after T simulated seconds (default: the mission's duration with --mission, else "
                        "run until SIGINT/SIGTERM)")
    p.add_argument("--listen-port", type=_port, metavar="P",
                   help="the plant's UDP port (default: the config's mavlink.listen_port, 14560)")
    p.add_argument("--listen-host", metavar="HOST",
                   help="the interface to bind (0.0.0.0: every interface, reachable from other hosts; default: the "
                        "config's mavlink.listen_host, 127.0.0.1)")
    p.add_argument("--controller-address", metavar="HOST:PORT",
                   help="where telemetry frames go (default: the config's mavlink.controller_address)")
    p.add_argument("--gcs-address", metavar="HOST:PORT|none",
                   help="where the GCS streams go ('none': nowhere; default: the config's mavlink.gcs_address)")
    p.add_argument("--log-dir", metavar="DIR", help="log folder (default ./runs/plant-<UTC timestamp>)")
    p.add_argument("--tlog-wall-clock", action="store_true",
                   help="stamp telemetry.tlog in wall-clock time (default: start time + simulated time, so log "
                        "tools show the flight's simulated duration)")
    p.add_argument("--tlog-frames", action="store_true",
                   help="also record the per-frame control traffic (HIGHRES_IMU, ODOMETRY, "
                        "SET_ACTUATOR_CONTROL_TARGET: ~6 MB per 30 s) in telemetry.tlog (default: what a GCS "
                        "link carries: streams, commands, replies)")
    p.add_argument("--give-up-after-wall-s", type=_give_up, metavar="S|never",
                   help="exit 3 after S wall seconds without the controller's answer (default: the config's "
                        "clock.give_up_after_wall_s in lockstep, never in realtime)")
    p.add_argument("--spin-wait-wall-s", type=flag_type(NonNegative, "number"), metavar="S",
                   help="lockstep: poll for the controller's answer S wall seconds before sleeping (0: sleep at "
                        "once; only worth it when the controller has a CPU of its own; default: the config's "
                        "clock.spin_wait_wall_s)")
    p.add_argument("--physics-for", choices=("ardupilot-json",),
                   help="be the physics of a real autopilot instead of a MAVLink vehicle: ardupilot-json answers "
                        "ArduCopter SITL's servo packets (arducopter --model JSON:127.0.0.1) in lockstep with the "
                        "rigid_body fidelity, on UDP --listen-host:--listen-port (default there: the config's "
                        "ardupilot_json section, 127.0.0.1:9002; docs/protocol.md) (default: none, a MAVLink "
                        "vehicle)")
    add_signing_argument(p)
    return p


def wind_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="sitl-plant wind", formatter_class=HelpFormatter, epilog=RELATIVE_PATHS,
        description="Sample the MIL-F-8785C low-altitude Dryden gust (frozen field, distance V*dt per step) and "
                    "the linear-drag force F = drag * gust (WindConfig's default drag) to CSV, in the gust "
                    "axes u, v, w. Columns: time_s,gust_u_m_s,gust_v_m_s,gust_w_m_s,force_x_n,force_y_n,force_z_n.")
    p.add_argument("--altitude-m", type=flag_type(NonNegative, "number"), required=True)
    p.add_argument("--w20-kt", type=flag_type(NonNegative, "number"), required=True, help="wind speed at 20 ft (light 15, moderate 30, "
                                                                  "severe 45)")
    p.add_argument("--airspeed-m-s", type=flag_type(NonNegative, "number"), required=True)
    p.add_argument("--dt", type=_positive, required=True, help="time step (s)")
    p.add_argument("--seconds", type=flag_type(NonNegative, "number"), required=True)
    p.add_argument("--seed", type=_seed, required=True)
    p.add_argument("--out", required=True, help="output CSV")
    return p


def _join_negative_values(argv):
    """'--start-ned -1,0,-2' -> '--start-ned=-1,0,-2' (argparse would take '-1,0,-2' for an option)."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a in ("--start-ned", "--start-yaw-deg") and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "wind":
        code = wind_main(argv[1:])
    else:
        code = run_main(argv)
    return code


# ---------------------------------------------------------------------------------------------------------------
# The vehicle process
# ---------------------------------------------------------------------------------------------------------------

def physics_flags_applied(args):
    """The PlantConfig of --config (or the packaged one) with --seed, --wind and --coupling applied."""
    cfg = load_plant_config(args.config) if args.config else load_plant_config()
    if args.seed is not None:
        cfg = replace(cfg, seed=args.seed)
    if args.wind is not None:
        cfg = cfg.with_wind(args.wind)
    if args.coupling is not None:
        cfg = replace(cfg, coupling=args.coupling)
    return cfg


def build_config(args) -> tuple:
    """(PlantConfig with the flags applied, VehicleParams); ConfigError / UsageError on bad input."""
    cfg = physics_flags_applied(args)
    clock = cfg.clock
    if args.clock is not None:
        clock = replace(clock, mode=args.clock)
    if args.give_up_after_wall_s is not None:
        clock = replace(clock, give_up_after_wall_s=args.give_up_after_wall_s)
    elif clock.mode == "realtime":          # two shells: wait for the controller as long as it takes
        clock = replace(clock, give_up_after_wall_s=math.inf)
    if args.spin_wait_wall_s is not None:
        clock = replace(clock, spin_wait_wall_s=args.spin_wait_wall_s)
    mav = cfg.mavlink
    mav, clock = _apply_dialect(args, mav, clock)
    if args.listen_port is not None:
        mav = replace(mav, listen_port=args.listen_port)
    if args.listen_host is not None:
        mav = replace(mav, listen_host=args.listen_host)
    if args.controller_address is not None:
        mav = replace(mav, controller_address=args.controller_address)
    if args.gcs_address is not None:
        mav = replace(mav, gcs_address=args.gcs_address)
    start = mission_start(args, on_ground=mav.dialect != "generic")
    if start.home is not None:
        mav = replace(mav, home_lat_deg=start.home[0], home_lon_deg=start.home[1], home_alt_m=start.home[2])
    cfg = replace(cfg, clock=clock, mavlink=mav)
    try:
        clock.validate()            # the file's values were checked on load: only a flag can fail here
    except ValueError as exc:
        source = args.config or "the packaged plant.yaml"
        raise UsageError(f"--spin-wait-wall-s {args.spin_wait_wall_s!r}: {exc} (clock.resend_after_wall_s is "
                         f"{clock.resend_after_wall_s!r} in {source})") from None
    _check_addresses(cfg.mavlink, args)
    return cfg, load_vehicle(cfg.vehicle), start


def _apply_dialect(args, mav, clock) -> tuple:
    """(mavlink, clock) with --dialect applied: px4 / ardupilot run in realtime (UsageError for --clock lockstep)."""
    if args.dialect is not None:
        mav = replace(mav, dialect=args.dialect)
    if mav.dialect != "generic":
        if args.clock == "lockstep":
            raise UsageError(f"--clock lockstep: the {mav.dialect} dialect runs in realtime from boot (a vehicle "
                             f"waits for no controller); use --clock realtime or --dialect generic")
        clock = replace(clock, mode="realtime")
    return mav, clock


def _check_addresses(mav, args) -> None:
    """UsageError naming the flag, or the file and the key, of an unusable controller or GCS address."""
    from vehicle_interface.transport import parse_address
    source = args.config or "the packaged plant.yaml"
    for key, flag in (("controller_address", "--controller-address"), ("gcs_address", "--gcs-address"),
                      ("controller_source_address", None)):
        where = flag if flag is not None and getattr(args, key) is not None else f"{source}: mavlink.{key}"
        try:
            if parse_address(getattr(mav, key)) is None and key == "controller_address":
                raise ValueError("the controller address cannot be 'none'")
        except ValueError as exc:
            raise UsageError(f"{where}: {exc}") from None


@dataclasses.dataclass(frozen=True)
class Start:
    ned_m: tuple = (0.0, 0.0, -2.0)
    yaw_deg: float = 0.0
    duration_s: float | None = None
    home: tuple | None = None            # (lat, lon, alt AMSL) of a global mission file


def mission_start(args, on_ground: bool = False) -> Start:
    """The start pose, duration and home from --mission or --start-ned/--start-yaw-deg (default: 2 m above
    home, or `on_ground` at home); UsageError if both."""
    if args.mission is None:
        from vehicle_interface.frames import zup_from_ned
        from vehicle_interface.waypoints import FlightBox
        ned = args.start_ned or ((0.0, 0.0, 0.0) if on_ground else Start.ned_m)
        problem = FlightBox().problem(zup_from_ned(ned))
        if problem is not None:
            raise UsageError(f"--start-ned {','.join(f'{v:g}' for v in ned)}: the start {problem}")
        return Start(ned, args.start_yaw_deg or 0.0, args.duration_s)
    if args.start_ned is not None or args.start_yaw_deg is not None:
        raise UsageError("give --mission or --start-ned/--start-yaw-deg, not both")
    from vehicle_interface.frames import ned_from_zup
    from vehicle_interface.mission_files import resolve_mission
    from vehicle_interface.waypoints import MissionError
    try:
        plan = resolve_mission(args.mission)
    except MissionError as exc:
        raise UsageError(str(exc)) from None
    ned = tuple(float(v) + 0.0 for v in ned_from_zup(plan.start_pos_m))
    duration = args.duration_s if args.duration_s is not None else plan.duration_s
    return Start(ned, -math.degrees(plan.start_yaw_rad) + 0.0, duration, plan.home_global)


def default_log_dir() -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    base = Path("runs") / f"plant-{stamp}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = base.with_name(f"{base.name}-{i}")
    return path


# flags of the MAVLink vehicle that mean nothing to --physics-for (it speaks no MAVLink and has ArduPilot's clock)
NOT_FOR_PHYSICS = ("dialect", "clock", "controller_address", "gcs_address", "mission", "tlog_wall_clock",
                   "tlog_frames", "spin_wait_wall_s", "signing_key_file")


def build_physics_config(args) -> tuple:
    """(PlantConfig, VehicleParams, Start) for --physics-for: the flags that apply, the ardupilot_json section's
    listen address replaced by --listen-host/--listen-port; UsageError for a MAVLink-only flag."""
    given = [f"--{name.replace('_', '-')}" for name in NOT_FOR_PHYSICS if getattr(args, name, None) not in (None, False)]
    if given:
        raise UsageError(f"--physics-for {args.physics_for}: {', '.join(given)} apply to the MAVLink vehicle only "
                         f"(ArduPilot speaks MAVLink and sets the clock)")
    cfg = physics_flags_applied(args)
    given = {key: getattr(args, key) for key in ("listen_port", "listen_host", "give_up_after_wall_s")}
    cfg = replace(cfg, ardupilot_json=replace(cfg.ardupilot_json,
                                              **{k: v for k, v in given.items() if v is not None}))
    try:
        replace(cfg, fidelity="rigid_body").validate()
    except ValueError as exc:
        raise UsageError(f"--physics-for {args.physics_for} (fidelity rigid_body): {exc}") from None
    return cfg, load_vehicle(cfg.vehicle), mission_start(args, on_ground=True)


def physics_main(args) -> int:
    """sitl-plant --physics-for ardupilot-json: sitl_plant.json_physics on its UDP port."""
    try:
        cfg, vehicle, start = build_physics_config(args)
    except (ConfigError, UsageError) as exc:
        print(f"sitl-plant: {exc}", file=sys.stderr)
        return EXIT_USAGE
    from .json_physics import JsonPhysicsProcess
    from .process import RunOptions
    from vehicle_interface.transport import TransportError, UdpTransport
    jcfg = cfg.ardupilot_json
    try:
        transport = UdpTransport(jcfg.listen_port, jcfg.listen_host)
    except TransportError as exc:
        print(f"sitl-plant: --physics-for {args.physics_for}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        opts = RunOptions(duration_s=start.duration_s, start_ned_m=start.ned_m, start_yaw_deg=start.yaw_deg,
                          log_dir=Path(args.log_dir) if args.log_dir else default_log_dir(), config_path=args.config)
        try:
            proc = JsonPhysicsProcess(cfg, vehicle, opts, transport)
        except (ValueError, OSError) as exc:
            print(f"sitl-plant: {exc}", file=sys.stderr)
            return EXIT_USAGE
        code = proc.run()
        for name, path in proc.log_paths.items():
            print(f"{name}: {path}")
        sys.stdout.flush()
        return code
    finally:
        transport.close()


def run_main(argv) -> int:
    args = run_parser().parse_args(_join_negative_values(argv))
    if args.physics_for is not None:
        return physics_main(args)
    try:
        cfg, vehicle, start = build_config(args)
        key = signing_key(args.signing_key_file)
    except (ConfigError, UsageError, SigningError) as exc:
        print(f"sitl-plant: {exc}", file=sys.stderr)
        return EXIT_USAGE
    from .process import PlantProcess, RunOptions, lockstep_spin_wait_s
    from vehicle_interface.transport import TransportError, UdpTransport
    from vehicle_interface.logformat import LogWriteError
    try:
        transport = UdpTransport(cfg.mavlink.listen_port, cfg.mavlink.listen_host,
                                 spin_wait_s=lockstep_spin_wait_s(cfg.clock))
        # with a key: setpoints and commands only signed with it; a GCS without the key may read (docs/protocol.md)
        transport = signed(transport, key, accept_unsigned=GCS_READ_ONLY_MSG_IDS)
    except TransportError as exc:
        print(f"sitl-plant: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        opts = RunOptions(duration_s=start.duration_s, start_ned_m=start.ned_m, start_yaw_deg=start.yaw_deg,
                          log_dir=Path(args.log_dir) if args.log_dir else default_log_dir(),
                          config_path=args.config, tlog_wall_clock=args.tlog_wall_clock, mission=args.mission,
                          tlog_frames=args.tlog_frames)
        try:
            proc = PlantProcess(cfg, vehicle, opts, transport)
        except (TransportError, OSError, LogWriteError) as exc:
            print(f"sitl-plant: {exc}", file=sys.stderr)
            return EXIT_USAGE
        gc.collect()
        gc.freeze()     # start-up objects out of the collector: no full collection lands inside a frame
        code = proc.run()
        for name, path in proc.log_paths.items() if not proc.log_errors else ():
            print(f"{name}: {path}")
        sys.stdout.flush()
        return code
    finally:
        transport.close()


# ---------------------------------------------------------------------------------------------------------------
# sitl-plant wind
# ---------------------------------------------------------------------------------------------------------------

WIND_COLUMNS = ("time_s", "gust_u_m_s", "gust_v_m_s", "gust_w_m_s", "force_x_n", "force_y_n", "force_z_n")


def default_drag_n_s_m() -> tuple:
    return next(f.default for f in dataclasses.fields(WindConfig) if f.name == "drag_n_s_m")


def sample_wind(altitude_m, w20_kt, airspeed_m_s, dt_s, seconds, seed):
    """Rows (time, gust u v w, force x y z) of one Dryden realisation: the stationary initial state at t = 0,
    then one exact distance step of airspeed * dt per row."""
    import numpy as np
    from . import wind as dryden
    params = dryden.mil_f_8785c_low_altitude(altitude_m, w20_kt * dryden.KNOT_M_S)
    rng = np.random.Generator(np.random.PCG64(seed))
    state = dryden.dryden_initial_state(params, rng)
    noise = dryden.DrydenNoiseStream(rng)
    gust = dryden.dryden_gust(state, params)
    drag = default_drag_n_s_m()
    ds = float(airspeed_m_s) * float(dt_s)
    steps = int(round(seconds / dt_s))
    rows = []
    for k in range(steps + 1):
        if k:
            state, gust = dryden.dryden_step(state, params, ds, noise.next())
        rows.append((k * dt_s, gust[0], gust[1], gust[2], drag[0] * gust[0], drag[1] * gust[1], drag[2] * gust[2]))
    return rows


def wind_main(argv) -> int:
    args = wind_parser().parse_args(argv)
    rows = sample_wind(args.altitude_m, args.w20_kt, args.airspeed_m_s, args.dt, args.seconds, args.seed)
    out = Path(args.out)
    try:
        if out.parent != Path(""):
            out.parent.mkdir(parents=True, exist_ok=True)
        with open(out, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(WIND_COLUMNS)
            fmt = "%.17g"
            for r in rows:
                w.writerow([fmt % v for v in r])
    except OSError as exc:
        print(f"sitl-plant wind: --out {out}: cannot write: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wind: {out} ({len(rows)} rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
