"""`sitl-mission fly MISSION --autopilot ardupilot|px4`: the controller flies a real autopilot's SITL.

ardupilot: three processes. `sitl-plant --physics-for ardupilot-json` (this project's rigid-body physics under
Dryden gusts, ArduPilot's JSON interface in lockstep) is started first and binds the JSON port; then ArduCopter
SITL (`--model JSON`, copter.parm + json_quadx.parm, in <run>/ardupilot); then `offboard-ctrl --link ardupilot
--connect tcp:127.0.0.1:5760` (SITL runs once SERIAL0 is connected). Scored from the plant's ground truth.
px4: two processes. PX4 SITL with its SIH physics in a fresh temporary run folder (its ulog copied into
<run>/px4 afterwards); `offboard-ctrl --link px4 --connect udpin:127.0.0.1:14540`. Scored from the autopilot's
LOCAL_POSITION_NED as the controller logged it (there is no ground truth outside the firmware: said in the
output). Free loopback ports (ArduPilot: on its command line; PX4: a free instance, its ports being fixed per
instance), so flights can run side by side. The controller runs the operator's handshake (offboard_ctrl.handshake) and exits when the vehicle has
landed and disarmed; then everything is stopped (process groups, on every exit path).

The mission is flown relative to where the controller switched to offboard (offboard_ctrl.autopilot_links: mission
time 0 at the mode switch, the autopilot's local NED shifted so the switch point is the mission's start); the
controller's summary.json "mission_frame" says both (start_time_s on the autopilot's clock, shift_ned_m), the score
applies them to the scored log (metrics.mission_frame_log) and integrates over the mission's duration.
"""
from __future__ import annotations

import math
import shutil
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import yaml

from offboard_ctrl.config import load_controller_config, with_rbf_law
from offboard_ctrl.kinds import ControllerKind
from offboard_ctrl.selection import check_controller
from sitl_plant.config import load_plant_config
from vehicle_interface.mission_files import resolve_mission_path
from vehicle_interface.vehicle import load_vehicle
from vehicle_interface.waypoints import load_mission

from . import firmware as fw
from .inprocess import train_centres, with_turbulence
from vehicle_interface.logformat import write_json_atomic

from .launcher import (RESULTS, TAIL_LINES, Child, LaunchError, LaunchUsageError, _make_run_dir, _read_json,
                       _signal_note, _start, child_env, git_commit, package_version, process_age_s, start_exec,
                       udp_port_bound)
from .logs import CONTROLLER, GROUNDTRUTH, read_controller, read_groundtruth
from .metrics import iae_per_axis, mission_frame_log

HANDSHAKE_ALLOWANCE_S = 240.0      # wall time for boot, takeoff, hand-back and landing around the mission
PLANT_CLOSE_S = 120.0              # the plant's gzip of its ground truth at close (1,200 rows/s of flight)


def tcp_port_listening(port: int) -> bool | None:
    """True if a socket on this host listens on TCP `port` (Linux /proc/net/tcp, tcp6); None if it cannot tell.
    (Connecting to find out would take ArduPilot SITL's one SERIAL0 connection.)"""
    suffix, readable = f":{port:04X}", False
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table) as f:
                readable = True
                next(f, None)
                for line in f:
                    fields = line.split()
                    if len(fields) > 3 and fields[1].endswith(suffix) and fields[3] == "0A":    # LISTEN
                        return True
        except OSError:
            continue
    return False if readable else None


def _wait_for(child: Child, ready, what: str, timeout_s: float) -> None:
    """Until ready() is True (or None: cannot tell); LaunchError if `child` exits or timeout_s passes first."""
    deadline = time.monotonic() + timeout_s
    while True:
        state = ready()
        if state is None or state:
            return
        code = child.proc.poll()
        if code is not None:
            raise LaunchError(f"{child.name} exited with code {code}{_signal_note(code)} before {what}; its last "
                              f"output:\n{child.last_output()}")
        if time.monotonic() > deadline:
            raise LaunchError(f"{child.name}: no {what} within {timeout_s:.0f} s; its last output:\n"
                              f"{child.last_output()}")
        time.sleep(0.02)


def _supervise(controller: Child, others: list, timeout_s: float) -> None:
    """Until the controller exits (it ends the flight: landed and disarmed, or a hand-back); LaunchError if a
    firmware or the plant dies first or the wall-time limit passes."""
    deadline = time.monotonic() + timeout_s
    while controller.proc.poll() is None:
        for c in others:
            code = c.proc.poll()
            if code is not None:
                raise LaunchError(f"flight failed: {c.name} exited with code {code}{_signal_note(code)} during the "
                                  f"flight; its last output:\n{c.last_output()}\ncontroller:\n"
                                  f"{controller.last_output()}")
        if time.monotonic() > deadline:
            raise LaunchError(f"flight did not finish within {timeout_s:.0f} s of wall time; controller:\n"
                              f"{controller.last_output()}")
        time.sleep(0.05)


def _tail(path: Path) -> str:
    """The last TAIL_LINES lines of a child's output file, or '(no output)'."""
    try:
        lines = path.read_text(errors="replace").splitlines()[-TAIL_LINES:]
    except OSError:
        lines = []
    return "\n".join(lines) or "(no output)"


def _copy_px4_log(px4_dir: Path, run: Path) -> None:
    """PX4's ulog (and its parameters) from its temporary run folder into <run>/px4."""
    dest = run / "px4"
    dest.mkdir(exist_ok=True)
    for name in ("log", "parameters.bson"):
        src = px4_dir / name
        try:
            if src.is_dir():
                shutil.copytree(src, dest / name, dirs_exist_ok=True)
            elif src.is_file():
                shutil.copy2(src, dest / name)
        except OSError:
            pass


def _plant_args(plant_cfg, seed: int, port: int, run: Path, plant_config: str | None) -> list:
    args = ["sitl_plant.cli", "--physics-for", "ardupilot-json", "--listen-port", str(port), "--seed", str(seed),
            "--wind", plant_cfg.wind.turbulence, "--coupling", plant_cfg.coupling, "--log-dir", str(run / "plant")]
    return args + (["--config", plant_config] if plant_config else [])


def _controller_args(kind: str, connect: str, mission_path, controller: str, run: Path, centres: list,
                     adaptation, activation, controller_config, target) -> list:
    args = ["offboard_ctrl.cli", "--link", kind, "--connect", connect, "--mission", str(mission_path),
            "--controller", controller, "--log-dir", str(run / "controller"), *centres]
    args += [a for flag, v in (("--adaptation", adaptation), ("--activation", activation),
                               ("--config", controller_config), ("--target", target)) if v for a in (flag, str(v))]
    return args


def _centres_args(controller, plant_cfg, ctrl_cfg, plan, seed, run, progress) -> list:
    """SF-iDOBC: its k-means centres trained in-process on the mission (as `fly` does), ['--centres', file]."""
    if controller != ControllerKind.SF_IDOBC:
        return []
    if progress:
        progress("training RBF centres (k-means on a nominal-controller flight) ...")
    centres = train_centres(plant_cfg, load_vehicle(plant_cfg.vehicle), ctrl_cfg, load_vehicle(ctrl_cfg.vehicle),
                            plan, seed)
    path = run / "centres.yaml"
    path.write_text(yaml.safe_dump(centres.to_dict()))
    return ["--centres", str(path)]


def fly_autopilot(mission: str, autopilot: str, binary: str | None = None, controller: str = "SF-iDOBC",
                  wind: str | None = None, coupling: str | None = None, seed: int = 1, run_dir: str | None = None,
                  plant_config: str | None = None, controller_config: str | None = None,
                  timeout_s: float | None = None, progress=None, adaptation: str | None = None,
                  activation: str | None = None, target: str | None = None) -> dict:
    """Fly `mission` through the real `autopilot` firmware (module docstring); returns fly_two_process's keys
    that apply ('experiment', 'controller', 'iae', 'status', 'status_text', 'logs', 'wall_time_s', ...) plus
    'autopilot', 'scored_from' and 'handshake' (the controller's step report)."""
    t0 = time.monotonic() - process_age_s()
    try:
        firmware = fw.find_firmware(autopilot, binary)
        check_controller(controller)
    except (fw.FirmwareError, ValueError) as exc:
        raise LaunchUsageError(str(exc)) from None
    mission_path = resolve_mission_path(mission)
    plan = load_mission(mission_path)
    plant_cfg = with_turbulence(load_plant_config(plant_config), wind, coupling)
    ctrl_cfg = with_rbf_law(load_controller_config(controller_config), adaptation, activation,
                            controller_config or "the packaged controller.yaml")
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    run = Path(run_dir) if run_dir else Path("runs") / f"fly-{stamp}-{plan.name}-{controller}-{autopilot}-seed{seed}"
    _make_run_dir(run, plan)
    centres = _centres_args(controller, plant_cfg, ctrl_cfg, plan, seed, run, progress)
    try:
        if autopilot == fw.ARDUPILOT:
            ports, instance = fw.ArduPilotPorts.free(), None
            connect = ports.mavlink_url
        else:
            ports, instance = None, fw.free_px4_instance()
            connect = fw.px4_connect(instance)
    except fw.FirmwareError as exc:
        raise LaunchError(str(exc)) from None
    ctrl_args = _controller_args(autopilot, connect, mission_path, controller, run, centres, adaptation,
                                 activation, controller_config, target)
    timeout_s = timeout_s or HANDSHAKE_ALLOWANCE_S + 2.0 * plan.duration_s
    env = child_env(False)                 # a real firmware's link is not signed with our per-flight key
    children, px4_dir = [], None
    try:
        if autopilot == fw.ARDUPILOT:
            plant = _start("plant", _plant_args(plant_cfg, seed, ports.physics, run, plant_config), run, env=env)
            plant.stop_timeout_s = PLANT_CLOSE_S
            children.append(plant)
            _wait_for(plant, lambda: udp_port_bound(ports.physics), f"the JSON physics port (UDP {ports.physics}) "
                      f"bound", 30.0)
            (run / "ardupilot").mkdir(exist_ok=True)
            home = (plant_cfg.mavlink.home_lat_deg, plant_cfg.mavlink.home_lon_deg, plant_cfg.mavlink.home_alt_m)
            ap = start_exec("ardupilot", fw.ardupilot_command(firmware, ports, home), run, env=env,
                            cwd=run / "ardupilot")
            children.append(ap)
            _wait_for(ap, lambda: tcp_port_listening(ports.mavlink), f"MAVLink on TCP {ports.mavlink}", 30.0)
        else:
            px4_dir = Path(tempfile.mkdtemp(prefix="px4-run-"))
            ap = start_exec("px4", fw.px4_command(firmware, instance), run, env={**env, **fw.PX4_ENV}, cwd=px4_dir)
            children.append(ap)
        if progress:
            progress(f"{autopilot} SITL pid {ap.proc.pid}{'' if instance is None else f' (instance {instance})'}; "
                     f"controller --connect {connect}; logs in {run}")
        ctrl = _start("controller", ctrl_args, run, env=env)
        children.append(ctrl)
        _supervise(ctrl, children[:-1], timeout_s)
    finally:
        for c in reversed(children):
            c.stop()
        if px4_dir is not None:
            _copy_px4_log(px4_dir, run)
            shutil.rmtree(px4_dir, ignore_errors=True)
    res = _score(autopilot, plan, controller, ctrl_cfg, plant_cfg, run, ctrl.proc.returncode, t0, instance)
    res["processes"] = {c.name: c.proc.pid for c in children}      # all stopped: their groups are gone
    res["firmware_run_dir"] = str(px4_dir or run / "ardupilot")
    return res


def _score(autopilot, plan, controller, ctrl_cfg, plant_cfg, run: Path, ctrl_code: int, t0: float,
           instance: int) -> dict:
    ctrl_summary = _read_json(run / "controller" / "summary.json")
    if ctrl_code != 0 and not ctrl_summary:            # it never ran its loop: a launch failure, not a flight
        raise LaunchError(f"flight failed: controller exited with code {ctrl_code}{_signal_note(ctrl_code)}; its "
                          f"last output:\n{_tail(run / 'controller.out')}")
    plant_summary = _read_json(run / "plant" / "summary.json") if autopilot == fw.ARDUPILOT else {}
    window = ctrl_summary.get("mission_frame") or {}
    scored_window = window
    iae = {k: math.nan for k in ("x", "y", "z")}
    if autopilot == fw.ARDUPILOT:
        source, log_path = "the plant's ground truth", run / "plant" / GROUNDTRUTH
        log = read_groundtruth(log_path)
    else:
        source, log_path = "PX4's LOCAL_POSITION_NED as the controller logged it (SIH has no outside ground truth)", \
            run / "controller" / CONTROLLER
        log = read_controller(run / "controller")
        if window:                     # the controller logs the mission frame itself
            scored_window = {"start_time_s": 0.0, "shift_ned_m": [0.0, 0.0, 0.0]}
    if scored_window and log is not None and "pos_n_m" in log:
        framed = mission_frame_log(log, scored_window["start_time_s"], scored_window["shift_ned_m"],
                                   plan.duration_s)
        if len(framed["time_s"]) > 1:
            iae = iae_per_axis(framed, plan, include_psi=False)
    status, text = _status(ctrl_code, ctrl_summary, iae)
    wall_s = time.monotonic() - t0
    write_json_atomic(run / RESULTS, {"iae": iae, "status": status, "status_text": text, "autopilot": autopilot,
                                      "instance": instance, "scored_from": source, "controller": controller,
                                      "handshake": ctrl_summary.get("handshake"),
                                      "mission_frame": window or None, "wall_time_s": wall_s,
                                      "package_version": package_version(), "git_commit": git_commit(),
                                      "command_line": list(sys.argv)},
                      indent=2, sort_keys=True, allow_nan=True)
    return {"experiment": plan.name, "controller": controller, "autopilot": autopilot, "iae": iae,
            "status": status, "status_text": text, "crash": plant_summary.get("crash"), "weights": {},
            "adaptation": ctrl_cfg.rbf.adaptation, "baseline_iae": {}, "wind": plant_cfg.wind.turbulence
            if autopilot == fw.ARDUPILOT else "none (PX4 SIH)", "coupling": plant_cfg.coupling,
            "scored_from": source, "instance": instance, "handshake": ctrl_summary.get("handshake"),
            "logs": {"run": str(run), "scored_log": str(log_path), "controller": str(run / "controller" / CONTROLLER),
                     "controller_output": str(run / "controller.out"),
                     f"{autopilot}_output": str(run / f"{'ardupilot' if autopilot == fw.ARDUPILOT else 'px4'}.out")},
            "wall_time_s": wall_s, "startup_s": None, "flight_wall_s": None,
            "plant_summary": plant_summary, "controller_summary": ctrl_summary, "signing": False}


def _status(ctrl_code: int, ctrl_summary: dict, iae: dict) -> tuple:
    """(status, one line) of an autopilot flight from the controller's exit and summary."""
    reason = ctrl_summary.get("exit_reason") or f"exit code {ctrl_code}"
    if ctrl_code != 0:
        return "failed", f"FAILED: the controller exited with code {ctrl_code}: {reason}"
    if not all(isinstance(v, float) and math.isfinite(v) for v in iae.values()):
        return "failed", f"FAILED: no mission window to score ({reason})"
    return "completed", ""
