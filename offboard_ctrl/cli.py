"""`offboard-ctrl`: the controller process (SF, SF-DOBC, SF-iDOBC) for the sitl-plant vehicle over MAVLink/UDP.

    offboard-ctrl --mission FILE [--link sitl|px4|ardupilot] [--connect STRING] [--target FILE] [--config ctrl.yaml] [--controller SF|SF-DOBC|SF-iDOBC|package.module:Class]
                  [--adaptation LAW] [--activation paper|gaussian] [--centres FILE | --seed N --wind W]
                  [--listen-port 14540] [--vehicle-address HOST:PORT] [--system-id 2] [--target-system 1]
                  [--log-dir DIR] [--peer-timeout-s 10] [--nominal-rate-hz 500] [--host 127.0.0.1]
                  [--signing-key-file PATH]

Exit status: 0 mission complete or stopped by SIGINT/SIGTERM; 2 bad arguments, configuration, mission,
centres, signing key or a port in use (one line on stderr); 3 no telemetry for --peer-timeout-s; 4 the vehicle
reports disarmed (never flown); 5 (px4/ardupilot) a handshake step failed or timed out (named); 6 the pilot, a
GCS or the autopilot's failsafe changed the mode (we stopped commanding at once); 7 the safety envelope was
breached (handed back: hold, then land); 1 an internal error. With a signing key (--signing-key-file or $SITL_SIGNING_KEY)
only telemetry signed with it is accepted, and everything sent is signed.
"""
from __future__ import annotations

import argparse
import gc
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from vehicle_interface.cli import RELATIVE_PATHS, HelpFormatter, Parser, flag_type
from vehicle_interface.yamlconfig import (ListenPort, MavId, NonNegative, Positive, RateHz, Seed, parse_yaml,
                                         read_text)
from vehicle_interface.mavlink2 import MAX_DATAGRAM_BYTES
from vehicle_interface.signing import SigningError, add_signing_argument, signed, signing_key
from vehicle_interface.transport import CONNECTION_FORMS, TransportError, UdpTransport, open_connection, parse_address
from vehicle_interface.vehicle import load_vehicle

from .config import ConfigError, load_controller_config, with_rbf_law
from .controllers import RbfCentres
from .kinds import ControllerKind
from .selection import add_rbf_arguments, controller_arg, is_builtin, make_controller
from .links import SitlActuatorLink
from .autopilot_links import LINKS, telemetry_plan
from .envelope import SafetyEnvelope
from .setpoint_path import SetpointPath
from .imu_filter import AccelFilter
from .targets import load_target
from .autopilot_run import fly_autopilot
from .handshake import HandshakeSettings
from .process import EXIT_USAGE, TIME_JUMP_FRAMES, ControllerProcess, LoopOptions, RunLog
from vehicle_interface.logformat import LogWriteError
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import MissionError

PROG = "offboard-ctrl"
DEFAULT_CONNECT = {"px4": "udpin:0.0.0.0:14540", "ardupilot": "tcp:127.0.0.1:5760"}
DEFAULT_TARGET = {"px4": "px4_sih", "ardupilot": "ardupilot_json"}     # packaged targets (offboard_ctrl.targets)


class UsageError(Exception):
    """A problem with what the user gave us: one line on stderr, exit 2."""


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, formatter_class=HelpFormatter, epilog=RELATIVE_PATHS,
                                description="Offboard feedback-linearizing quadrotor controller "
                                "(SF / SF-DOBC / SF-iDOBC) for a MAVLink vehicle over UDP.")
    p.add_argument("--config", help="controller YAML (default: the packaged controller.yaml)")
    p.add_argument("--link", choices=("sitl", "px4", "ardupilot"), default="sitl",
                   help="sitl: sitl-plant's thrust/torque link; px4: PX4 in OFFBOARD; ardupilot: ArduCopter in "
                        "GUIDED_NOGPS (both through the operator's handshake: docs/real_autopilot.md)")
    p.add_argument("--connect", help=f"px4 / ardupilot: the autopilot's connection ({CONNECTION_FORMS}); default: "
                                     f"{DEFAULT_CONNECT['px4']} for px4, {DEFAULT_CONNECT['ardupilot']} for ardupilot")
    p.add_argument("--target", help="px4 / ardupilot: the target's config file or a packaged target "
                                    "(px4_sih, ardupilot_json): vehicle model, setpoint path, envelope, handshake, "
                                    f"telemetry; default: {DEFAULT_TARGET['px4']} for px4, {DEFAULT_TARGET['ardupilot']} "
                                    "for ardupilot")
    p.add_argument("--mission", required=True, help="mission file (YAML or QGC WPL 110) or a packaged mission: "
                   "hover, square, square.waypoints")
    p.add_argument("--controller", type=controller_arg, default=None,
                   help=f"{' | '.join(ControllerKind.names())} or package.module:Class (your own, docs/controllers.md); "
                        "default: the config's controller (SF-iDOBC)")
    add_rbf_arguments(p)
    p.add_argument("--centres", help="RBF centres YAML (keys x, y, z, psi: {centres, widths}) for SF-iDOBC; "
                                     "default: trained here by the k-means training flight `sitl-mission fly` runs")
    p.add_argument("--seed", type=flag_type(Seed, "seed"), default=1, help="without --centres: the wind seed of the training flight "
                                                      "(the plant's --seed, so the centres equal fly's)")
    p.add_argument("--wind", choices=("none", "light", "moderate", "severe"), default="light",
                   help="without --centres: the training flight's turbulence ")
    p.add_argument("--listen-port", type=flag_type(ListenPort, "port"), default=14540,
                   help="UDP port to receive telemetry on (0: a free port the OS picks)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind")
    p.add_argument("--vehicle-address", help="HOST:PORT of the vehicle (default: learnt from its first datagram, "
                                             "then pinned)")
    p.add_argument("--system-id", type=flag_type(MavId, "id"), default=2, help="our MAVLink system id")
    p.add_argument("--target-system", type=flag_type(MavId, "id"), default=None,
                   help="the vehicle's MAVLink system id; default: 1 for sitl, for px4 / ardupilot the system id of "
                        "the autopilot's first HEARTBEAT (PX4 SITL instance i is i + 1)")
    p.add_argument("--log-dir", help="log directory (default ./runs/ctrl-<UTC timestamp>)")
    p.add_argument("--peer-timeout-s", type=flag_type(Positive, "number"), default=10.0,
                   help="exit 3 after this many wall seconds without telemetry")
    p.add_argument("--nominal-rate-hz", type=flag_type(RateHz, "number"), default=500.0,
                   help="the vehicle's frame rate, for the controller's first step (px4 / ardupilot: the target's "
                        "telemetry rate instead)")
    p.add_argument("--spin-wait-wall-s", type=flag_type(NonNegative, "number"), default=0.0, metavar="S",
                   help="poll for the next frame S wall seconds before sleeping (0: sleep at once; for a lockstep "
                        "vehicle on another CPU only)")
    add_signing_argument(p)
    return p


def vehicle_address(text: str | None) -> tuple | None:
    """--vehicle-address HOST:PORT (None: learnt from the vehicle's datagrams); UsageError otherwise."""
    if text is None:
        return None
    try:
        address = parse_address(text)
    except ValueError as exc:
        raise UsageError(f"--vehicle-address must be HOST:PORT: {exc}") from None
    if address is None:
        raise UsageError(f"--vehicle-address must be HOST:PORT, got {text!r}")
    return address


def load_centres(path: str) -> RbfCentres:
    data = parse_yaml(read_text(path, UsageError), f"{path}: centres", UsageError)
    if not isinstance(data, dict):
        raise UsageError(f"{path}: centres: expected a mapping with keys x, y, z, psi")
    try:
        return RbfCentres.from_dict(data, source=str(path))
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{path}: bad centres: {exc}") from None


def train_centres(args, log_dir: Path, stderr=None) -> RbfCentres:
    """No --centres: the k-means training flight of `sitl-mission fly`, run by `sitl-mission train-centres` in a
    child process (offboard_ctrl does not import the simulator), its centres written to log_dir/centres.yaml."""
    stderr = stderr or sys.stderr
    out = log_dir / "centres.yaml"
    cmd = [sys.executable, "-m", "mission.cli", "train-centres", str(args.mission), "--seed", str(args.seed),
           "--wind", args.wind, "--out", str(out)]
    if args.config:
        cmd += ["--controller-config", str(args.config)]
    print(f"{PROG}: no --centres given: training the RBF centres with the k-means training flight sitl-mission fly "
          f"runs (an SF flight of the mission, packaged plant, wind {args.wind}, seed {args.seed}): "
          f"sitl-mission train-centres {args.mission} --seed {args.seed} --wind {args.wind} --out {out}",
          file=stderr, flush=True)
    t0 = time.monotonic()
    try:
        done = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True)
    except OSError as exc:
        raise UsageError(f"cannot run the training flight: {exc}") from None
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise UsageError(f"the training flight failed (pass --centres FILE instead): {last}")
    print(f"{PROG}: centres written to {out} ({time.monotonic() - t0:.1f} s)", file=stderr, flush=True)
    return load_centres(str(out))


def default_log_dir() -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    base = Path("runs") / f"ctrl-{stamp}"
    path, n = base, 1
    while path.exists():
        path, n = Path(f"{base}-{n}"), n + 1
    return path


def setup(args):
    """Everything that can fail because of the user's input, before the loop starts."""
    cfg = with_rbf_law(load_controller_config(args.config), args.adaptation, args.activation,
                       args.config or "the packaged controller.yaml")
    vehicle = load_vehicle(cfg.vehicle)
    name = args.controller or cfg.controller
    centres = load_centres(args.centres) if args.centres else None
    plan = resolve_mission(args.mission)
    target = None
    if args.link != "sitl":                 # the controller flies the target's vehicle model
        target = load_target(args.target or DEFAULT_TARGET[args.link])
        vehicle = target.vehicle
    elif args.connect or args.target:
        raise UsageError("--connect and --target are for --link px4 / ardupilot")
    if args.spin_wait_wall_s > 0.05:
        raise UsageError("--spin-wait-wall-s must be between 0 and 0.05 s")
    address = vehicle_address(args.vehicle_address)
    try:
        key = signing_key(args.signing_key_file)
    except SigningError as exc:
        raise UsageError(str(exc)) from None
    log_dir = Path(args.log_dir) if args.log_dir else default_log_dir()
    if is_builtin(name) and ControllerKind.parse(name).has_rbf and centres is None:
        try:
            log_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create log directory: {exc}") from None
        centres = train_centres(args, log_dir)
    try:
        rate_hz = args.nominal_rate_hz if target is None else _control_rate_hz(target)
        controller = make_controller(name, cfg, vehicle, centres, rate_hz)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if target is not None:
        return setup_autopilot(args, cfg, target, controller, plan, key, log_dir)
    try:
        transport = UdpTransport(args.listen_port, args.host, spin_wait_s=args.spin_wait_wall_s)
    except TransportError as exc:
        raise UsageError(str(exc)) from None
    try:
        link = SitlActuatorLink(signed(transport, key, max_datagram_bytes=MAX_DATAGRAM_BYTES), vehicle,
                                system_id=args.system_id, target_system=args.target_system or 1,
                                vehicle_address=address)
    except TransportError as exc:
        transport.close()
        raise UsageError(str(exc)) from None
    try:
        log = RunLog(log_dir)
    except OSError as exc:
        transport.close()
        raise UsageError(f"cannot create log directory: {exc}") from None
    except LogWriteError as exc:
        transport.close()
        raise UsageError(str(exc)) from None
    options = LoopOptions(listen_port=transport.address[1], stale_after_s=cfg.guard.stale_after_s,
                          peer_timeout_s=args.peer_timeout_s, spin_wait_s=args.spin_wait_wall_s,
                          max_time_jump_s=TIME_JUMP_FRAMES / args.nominal_rate_hz)
    return ControllerProcess(link, controller, plan, log, options)


class AutopilotFlight:
    """--link px4 / ardupilot: the link, the handshake settings and how to build the controller loop."""

    def __init__(self, link, settings, plan, make_process, hover_thrust_n, log_dir):
        self.link, self.settings, self.plan, self.make_process = link, settings, plan, make_process
        self.hover_thrust_n, self.log_dir = hover_thrust_n, log_dir

    def run(self, stops=None) -> tuple:
        return fly_autopilot(self.link, self.settings, self.plan, self.make_process, self.hover_thrust_n,
                             stops=stops)


def _control_rate_hz(target) -> float:
    """The rate of the message that stamps each measurement: the control rate through an autopilot."""
    tel = telemetry_plan(target.config.telemetry)
    return tel.rates_hz[tel.rate_message]


def accel_filter_for(target) -> AccelFilter:
    """The target's imu section as the link's accelerometer filter (with the target vehicle's mass)."""
    imu, v = target.config.imu, target.vehicle
    return AccelFilter(imu.accel_filter, imu.accel_cutoff_hz, imu.accel_filter_order, v.mass_kg, v.gravity_m_s2)


def setup_autopilot(args, cfg, target, controller, plan, key, log_dir) -> AutopilotFlight:
    """The px4 / ardupilot link over --connect with the target's setpoint path, envelope and telemetry; the
    handshake takes off to the mission's start altitude."""
    text = args.connect or DEFAULT_CONNECT[args.link]
    altitude = plan.start_pos_m[2]
    if not altitude > 0.5:
        raise UsageError(f"mission {plan.name}: starts at {altitude:g} m; a real autopilot takes off to the "
                         "mission's start altitude, which must be above 0.5 m")
    if target.config.autopilot != args.link:
        raise UsageError(f"--target {target.source}: a target for {target.config.autopilot}, not --link {args.link}")
    try:
        transport, address = open_connection(text, spin_wait_s=args.spin_wait_wall_s)
    except ValueError as exc:
        raise UsageError(f"--connect: {exc}") from None
    except TransportError as exc:
        raise UsageError(f"--connect {text}: {exc}") from None
    tel = telemetry_plan(target.config.telemetry)
    hand = target.config.handshake
    envelope = SafetyEnvelope(target.config.envelope)
    link = LINKS[args.link](signed(transport, key, max_datagram_bytes=MAX_DATAGRAM_BYTES),
                            SetpointPath.for_target(target), envelope.with_home, source=tel.source,
                            imu_message=tel.imu_message, system_id=args.system_id, target_system=args.target_system,
                            vehicle_address=address, link_loss_s=hand.link_loss_timeout_s,
                            accel_filter=accel_filter_for(target), stale_after_s=tel.stale_after_s)
    settings = HandshakeSettings.from_target(hand, tel.rates_hz, tel.rate_message, altitude)
    try:
        log = RunLog(log_dir, positions=True)
    except (OSError, LogWriteError) as exc:
        transport.close()
        raise UsageError(f"cannot create log directory: {exc}") from None
    rate_hz = _control_rate_hz(target)
    options = LoopOptions(listen_port=0, stale_after_s=cfg.guard.stale_after_s,
                          peer_timeout_s=min(args.peer_timeout_s, hand.link_loss_timeout_s),
                          spin_wait_s=args.spin_wait_wall_s, max_time_jump_s=TIME_JUMP_FRAMES / rate_hz)

    def make_process(lk):
        return ControllerProcess(lk, controller, plan, log, options)
    v = target.vehicle
    return AutopilotFlight(link, settings, plan, make_process, v.mass_kg * v.gravity_m_s2, log_dir)


def rejects_note(link_stats: dict, time_jumps: int) -> str:
    """', ignored: ...' naming every non-zero reject count of the run (signing, pinning, junk), or ''."""
    counts = dict(link_stats.get("signing", {}).get("rejected_by_reason", {}))
    counts.update(link_stats.get("ignored_by_reason", {}), **link_stats.get("rejected_datagrams", {}),
                  malformed_datagrams=link_stats.get("malformed_datagrams", 0), time_jumps=time_jumps)
    shown = [f"{v} {k.replace('_', ' ')}" for k, v in counts.items() if v]
    return f", ignored: {', '.join(shown)}" if shown else ""


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        proc = setup(args)
    except (UsageError, ConfigError, MissionError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE

    def on_signal(signum, _frame):
        proc.request_stop(signal.Signals(signum).name)

    if isinstance(proc, AutopilotFlight):
        return run_autopilot(proc)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Everything built so far (numpy, scipy, pymavlink, ~50k objects) lives for the whole run: keep it out of
    # the cyclic collector's way, so that no multi-millisecond full collection lands inside a lockstep frame.
    gc.collect()
    gc.freeze()
    try:
        code = proc.run()
    finally:
        proc.link.close()
    print(f"{PROG}: {proc.exit_reason}; {proc.frames} frames answered, {proc.resends} re-sends, "
          f"{proc.held} held{rejects_note(proc.link.stats(), proc.time_jumps)}; logs in {proc.log.dir}",
          file=sys.stderr)
    return code


def run_autopilot(flight: AutopilotFlight) -> int:
    """The handshake, the mission, the hand-back. SIGINT/SIGTERM never raise (the vehicle may be in the air): a
    signal is recorded; during the mission it ends the mission and hands back, during the handshake it ends the
    handshake (handing back a vehicle in the air), during the hand-back only a second one aborts it."""
    stops = []

    def on_signal(signum, _frame):
        stops.append(signal.Signals(signum).name)
        if flight.link.commanding:
            flight.link.exit = (0, f"stopped by {stops[-1]}")

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        code, reason, proc = flight.run(stops)
    finally:
        flight.link.close()
    stats = flight.link.stats()
    frames = f"{proc.frames} frames answered, " if proc is not None else ""
    print(f"{PROG}: {reason}; {frames}{stats['setpoints_sent']} setpoints sent{rejects_note(stats, 0)}; "
          f"logs in {flight.log_dir}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
