"""`sitl-mission fly`: the plant and the controller as two OS processes on free loopback ports.

Steps: resolve the mission and configs; for SF-iDOBC train the k-means centres in-process (the same training
flight `sitl-mission repro` flies, so the two agree); start `sitl-plant` and `offboard-ctrl` with their logs in
one run folder; wait; stop both (their process groups, on every exit path: no orphans); read the plant's
ground-truth log and score it (IAE per axis, Eq. 42). The plant is started once the controller listens on its
port (so no frame is lost to start-up).
"""
from __future__ import annotations

import collections
import dataclasses
import importlib.metadata
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import yaml

from offboard_ctrl.config import load_controller_config, with_rbf_law
from offboard_ctrl.kinds import ControllerKind
from offboard_ctrl.selection import RECOMMENDED_ADAPTATION, add_rbf_arguments, check_controller, controller_arg
from vehicle_interface.mission_files import resolve_mission_path
from vehicle_interface.waypoints import load_mission
from sitl_plant.config import load_plant_config
from vehicle_interface.cli import RELATIVE_PATHS, HelpFormatter, flag_type
from vehicle_interface.yamlconfig import Positive, Seed
from vehicle_interface.logformat import write_json_atomic
from vehicle_interface.vehicle import load_vehicle
from vehicle_interface.signing import KEY_ENV, new_key

from .experiments import growth_warnings, same_seed_baseline, weight_growth
from .inprocess import train_centres, with_turbulence
from sitl_plant.logs import STATUS_FILE, TLOG_FILE, read_status
from sitl_plant.process import EXIT_CRASHED
from offboard_ctrl.process import EXIT_DISARMED

from .logs import CONTROLLER, GROUNDTRUTH, mission_yaml, read_controller, read_groundtruth
from .metrics import iae_per_axis


class LaunchError(RuntimeError):
    """A child process failed; the message carries its exit code and last output lines."""


class LaunchUsageError(LaunchError):
    """A flag's value cannot be used (e.g. a --log-dir that cannot be written): exit 2."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_port_bound(port: int) -> bool | None:
    """True if a socket on this host is bound to UDP `port` (Linux: /proc/net/udp, udp6); None if it cannot tell."""
    suffix = f":{port:04X}"
    readable = False
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as f:
                readable = True
                next(f, None)                                   # the header line
                for line in f:
                    fields = line.split(None, 2)
                    if len(fields) > 1 and fields[1].endswith(suffix):
                        return True
        except OSError:
            continue
    return False if readable else None


def _wait_until_listening(child: "Child", port: int, timeout_s: float = 20.0) -> None:
    """Until `child` has bound UDP `port` (or exited, or timeout_s passed, or this cannot be told).

    So the plant's first frame is not sent before the controller listens: that frame would be lost and the
    plant would re-send it every 50 ms, the controller's start-up counted in the plant's loop time."""
    deadline = time.monotonic() + timeout_s
    while child.proc.poll() is None and time.monotonic() < deadline:
        bound = udp_port_bound(port)
        if bound is None or bound:
            return
        time.sleep(0.005)


TAIL_LINES = 12        # a failed child's last output lines in the launcher's error


def _tee(pipe, out_path: Path, tail: collections.deque) -> None:
    """Copy a child's output, line by line, into `out_path` (given up on a write error: a full disk) and keep
    its last lines in `tail` (memory), so the launcher can report them whatever the disk does."""
    try:
        out = open(out_path, "wb")
    except OSError:
        out = None
    with pipe:
        for line in iter(pipe.readline, b""):
            tail.append(line.decode(errors="replace").rstrip("\r\n"))
            if out is not None:
                try:
                    out.write(line)
                    out.flush()
                except OSError:
                    out = _close_quietly(out)
    _close_quietly(out)


def _close_quietly(f):
    try:
        if f is not None:
            f.close()
    except OSError:
        pass
    return None


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    out_path: Path
    tail: collections.deque = dataclasses.field(default_factory=lambda: collections.deque(maxlen=TAIL_LINES))
    reader: threading.Thread | None = None
    stop_timeout_s: float = 5.0         # after SIGTERM, before SIGKILL (a plant compressing a long log needs more)

    def last_output(self) -> str:
        """The child's last output lines (read from its pipe, not from the disk); '(no output)' if none."""
        if self.reader is not None and self.proc.poll() is not None:
            self.reader.join(timeout=2.0)                 # the rest of the pipe after the exit
        return "\n".join(self.tail) if self.tail else "(no output)"

    def stop(self):
        """SIGTERM the child's process group, then SIGKILL if it lingers; then the rest of its output."""
        self._stop()
        if self.reader is not None:
            self.reader.join(timeout=2.0)

    def _stop(self):
        if self.proc.poll() is not None:
            try:                    # the leader is gone; what it started in its group (a firmware's helpers) is not
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            return
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=self.stop_timeout_s)
        except (ProcessLookupError, PermissionError):
            pass
        except subprocess.TimeoutExpired:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait()


def _die_with_parent():
    """In the child, before exec: Linux delivers SIGTERM to it when the launcher dies, even by SIGKILL."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _start(name: str, args: list[str], run_dir: Path, cpu: int | None = None, env: dict | None = None) -> Child:
    """Start `python -m args...` (start_exec)."""
    return start_exec(name, [sys.executable, "-m", *args], run_dir, cpu, env)


def start_exec(name: str, argv: list[str], run_dir: Path, cpu: int | None = None, env: dict | None = None,
               cwd: Path | None = None) -> Child:
    """Start `argv` in its own process group (stopped with it, and when the launcher dies), its stdout and
    stderr through a pipe into <run_dir>/<name>.out and the Child's tail (_tee); `cpu`: pin it to that CPU
    (Linux), see fly_two_process; `env`: its environment (None: ours); `cwd`: its folder (None: ours)."""
    out_path = run_dir / f"{name}.out"

    def setup():
        _die_with_parent()
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})

    linux = sys.platform.startswith("linux")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=cwd,
                            stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=setup if linux else None,
                            env=env)
    child = Child(name, proc, out_path)
    child.reader = threading.Thread(target=_tee, args=(proc.stdout, out_path, child.tail), daemon=True,
                                    name=f"{name}-output")
    child.reader.start()
    return child


def child_env(signing: bool) -> dict:
    """Our environment for a child, with a fresh signing key in $SITL_SIGNING_KEY (signing) or none at all."""
    env = {k: v for k, v in os.environ.items() if k != KEY_ENV}
    if signing:
        env[KEY_ENV] = new_key().hex()
    return env


SPIN_WAIT_S = 0.002      # a lockstep hand-over takes ~0.05-0.1 ms; past 2 ms of polling, sleep instead


@dataclass(frozen=True)
class Placement:
    """Where the two processes run and how each waits for the other."""
    wait: str                    # "spin", "block" or "free" (realtime: the scheduler's choice, sleeping waits)
    controller_cpu: int | None
    plant_cpu: int | None
    spin_wait_s: float


SPIN_MIN_IDLE_CPUS = 1.5    # auto spins only with this many CPUs' worth idle (README: "How a lockstep pair waits")


BUSY_WINDOW_S = 0.2         # how long busy_cpus() watches the machine


def _cpu_times():
    """(total, idle + iowait) jiffies of all CPUs, from the first line of /proc/stat."""
    with open("/proc/stat") as fh:
        values = [int(v) for v in fh.readline().split()[1:9]]
    return sum(values), values[3] + values[4]


def busy_cpus(cpus, window_s: float = BUSY_WINDOW_S) -> float:
    """CPUs' worth of other work now, scaled to our share of the machine (`cpus`): the busy fraction of all CPUs
    over `window_s` from /proc/stat (Linux), else the 1-minute load average (which lags a minute), else 0.0."""
    n = os.cpu_count() or 1
    try:
        total0, idle0 = _cpu_times()
        time.sleep(window_s)
        total1, idle1 = _cpu_times()
        load = n * (1.0 - (idle1 - idle0) / max(total1 - total0, 1))
    except (OSError, ValueError, IndexError):
        try:
            load = os.getloadavg()[0]
        except (AttributeError, OSError):
            return 0.0
    return max(0.0, load) * len(cpus) / max(n, len(cpus))


def placement(clock: str, wait: str = "auto", cpus=None, load: float | None = None) -> Placement:
    """Lockstep is a strict alternation: only one of the two processes computes at a time.

    - "spin" (auto with >= 2 CPUs): the controller on the first allowed CPU, the plant on the second, each polling
      its socket for up to SPIN_WAIT_S before it sleeps. No CPU goes idle between hand-overs: waking an idle CPU
      is what costs (a bare UDP round trip between two CPUs: 88-90 us sleeping, 7-9 us polling, here on a VM),
      and each process keeps its caches. Costs two busy CPUs for the flight.
    - "block" (auto with one CPU, or with fewer than SPIN_MIN_IDLE_CPUS idle: `load`, CPUs' worth of other
      work, measured by busy_cpus() unless given): both on one CPU, sleeping in select(); each hand-over a
      context switch. Never spin on a shared CPU: the poller would hold the CPU its peer needs. Two lockstep
      flights at once on the same CPUs share them too: fly them with "block" (or one after the other).
    realtime: no pinning, no polling (frames are paced by the wall clock)."""
    if wait not in ("auto", "spin", "block"):
        raise ValueError(f"wait must be auto, spin or block, got {wait!r}")
    if clock != "lockstep":
        return Placement("free", None, None, 0.0)
    if cpus is None:
        cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    cpus = sorted(cpus)
    if not cpus:                                         # no affinity API (not Linux): leave it to the scheduler
        return Placement("free", None, None, 0.0)
    if wait == "spin" and len(cpus) < 2:
        raise LaunchError("--lockstep-wait spin needs two CPUs; this process may use one "
                          f"({cpus[0]}): a poller on a shared CPU holds the CPU its peer needs")
    if wait == "block" or len(cpus) < 2:
        return Placement("block", cpus[0], cpus[0], 0.0)
    if wait == "auto" and len(cpus) - (busy_cpus(cpus) if load is None else load) < SPIN_MIN_IDLE_CPUS:
        return Placement("block", cpus[0], cpus[0], 0.0)     # a poller on a busy CPU holds what its peer needs
    return Placement("spin", cpus[0], cpus[1], SPIN_WAIT_S)


class FlightProgress:
    """The progress line of `fly` on a stream: simulated time and real-time factor from the plant's status file
    (sitl_plant.logs.StatusFile), at most once per `period_s` of wall time; on a terminal one line rewritten in
    place, elsewhere one line each; `end()` finishes it with a newline."""

    def __init__(self, status_path: Path, duration_s: float, stream, period_s: float = 1.0):
        self.path, self.duration_s, self.stream, self.period_s = status_path, duration_s, stream, period_s
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self._next = time.monotonic() + period_s
        self._open = False

    def tick(self):
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period_s
        status = read_status(self.path)
        if status is None:
            return
        sim_s, wall_s = status
        factor = f"{sim_s / wall_s:.1f}x real time" if wall_s > 0 else "starting"
        line = f"flight: t={sim_s:.1f} s of {self.duration_s:.1f} s simulated, {factor}"
        if self.tty:
            self.stream.write("\r" + line.ljust(60))
            self._open = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def end(self):
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False


def _signal_note(code: int) -> str:
    """' (killed by SIGKILL)' for a negative Popen return code, else ''."""
    if code >= 0:
        return ""
    try:
        return f" (killed by {signal.Signals(-code).name})"
    except ValueError:
        return ""


def _supervise(children, timeout_s: float, tick=None) -> None:
    """Wait for the plant to end the flight (children: controller, plant); LaunchError on a failed child, a
    plant that outlives the controller by 10 s, or the wall-time limit. A controller that stopped because the
    vehicle disarmed (a crash, a failsafe touchdown) is not a failure: the plant's end state says what happened.
    `tick()` is called every 50 ms."""
    deadline = time.monotonic() + timeout_s
    while True:
        if tick is not None:
            tick()
        codes = {c.name: c.proc.poll() for c in children}
        for c in children:
            code = codes[c.name]
            if code not in (None, 0) and not (c.name == "plant" and code == EXIT_CRASHED) \
                    and not (c.name == "controller" and code == EXIT_DISARMED):
                raise LaunchError(f"flight failed: {c.name} exited with code {code}{_signal_note(code)}; its last "
                                  f"output:\n{c.last_output()}")
        if codes["plant"] in (0, EXIT_CRASHED):      # a crash is an end state, reported from summary.json
            return
        if codes["controller"] == 0 and codes["plant"] is None:
            # the controller finished the mission; the plant logs its last row and exits by itself
            try:
                children[1].proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                raise LaunchError(f"plant did not stop after the controller finished; its last output:\n"
                                  f"{children[1].last_output()}") from None
            continue
        if time.monotonic() > deadline:
            raise LaunchError(f"flight did not finish within {timeout_s:.0f} s of wall time;\nplant:\n"
                              f"{children[1].last_output()}\ncontroller:\n{children[0].last_output()}")
        time.sleep(0.05)


def _make_run_dir(run: Path, plan) -> None:
    """The run folder with its mission.yaml (so `sitl-mission plot RUN` draws the reference); LaunchUsageError
    naming --log-dir if it cannot be written."""
    try:
        run.mkdir(parents=True, exist_ok=True)
        (run / "mission.yaml").write_text(mission_yaml(plan))
    except (OSError, ValueError) as exc:       # ValueError: a NUL in the path
        raise LaunchUsageError(f"--log-dir {run}: cannot write the run folder: "
                               f"{getattr(exc, 'strerror', None) or exc}") from None


def _peers(interpose, plant_port: int, ctrl_port: int, run: Path) -> tuple:
    """("HOST:PORT" the plant sends to, the one the controller sends to): each other's, or interpose's."""
    if interpose is None:
        return f"127.0.0.1:{ctrl_port}", f"127.0.0.1:{plant_port}"
    return interpose(plant_port, ctrl_port, run)


def fly_two_process(mission: str, controller: str = "SF-iDOBC", clock: str = "lockstep", wind: str | None = None,
                    coupling: str | None = None, seed: int = 1, run_dir: str | None = None,
                    plant_config: str | None = None, controller_config: str | None = None,
                    timeout_s: float | None = None, progress=None, lockstep_wait: str = "auto",
                    adaptation: str | None = None, activation: str | None = None,
                    tlog_frames: bool = False, flight_progress=None, signing: bool = True,
                    interpose=None) -> dict:
    """Fly `mission` with the two processes; returns {'experiment', 'controller', 'iae', 'logs', 'wall_time_s',
    'placement'} and, when SF-iDOBC's weights keep growing, 'baseline_iae' (SF-DOBC, same seed, in-process).
    `lockstep_wait`: see placement(); `adaptation`, `activation`: replace the controller config's (None: kept);
    `tlog_frames`: sitl-plant --tlog-frames; `flight_progress`: a stream for the progress line (None: none);
    `signing`: a fresh random MAVLink 2 signing key for this flight, given to both children in their environment
    ($SITL_SIGNING_KEY, never on a command line); False: unsigned (an inherited $SITL_SIGNING_KEY is removed);
    `interpose(plant_port, controller_port, run)`: called before the processes start, returns the addresses
    ("HOST:PORT") the plant and the controller send to instead of each other's (a relay between them,
    benchmarks/faultnet.py); None: they talk directly."""
    where = placement(clock, lockstep_wait)
    t0 = time.monotonic() - process_age_s()            # the command's wall time includes its own start-up
    mission_path = resolve_mission_path(mission)
    plan = load_mission(mission_path)
    plant_cfg = with_turbulence(load_plant_config(plant_config), wind, coupling)
    ctrl_cfg = with_rbf_law(load_controller_config(controller_config), adaptation, activation,
                            controller_config or "the packaged controller.yaml")
    try:
        check_controller(controller)
    except ValueError as exc:
        raise LaunchError(str(exc)) from None
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    run = Path(run_dir) if run_dir else Path("runs") / f"fly-{stamp}-{plan.name}-{controller}-seed{seed}"
    _make_run_dir(run, plan)
    ctrl_args = []
    if controller == ControllerKind.SF_IDOBC:
        if progress:
            progress("training RBF centres (k-means on a nominal-controller flight) ...")
        centres = train_centres(plant_cfg, load_vehicle(plant_cfg.vehicle), ctrl_cfg,
                                load_vehicle(ctrl_cfg.vehicle), plan, seed)
        centres_path = run / "centres.yaml"
        centres_path.write_text(yaml.safe_dump(centres.to_dict()))
        ctrl_args = ["--centres", str(centres_path)]
    # the launcher decides how the pair waits (it owns the CPU placement): its value overrides the plant file's,
    # within the file's resend interval (a poll longer than that would delay the resend)
    plant_spin_s = min(where.spin_wait_s, plant_cfg.clock.resend_after_wall_s)
    plant_port, ctrl_port = free_udp_port(), free_udp_port()
    while ctrl_port == plant_port:
        ctrl_port = free_udp_port()
    plant_peer, ctrl_peer = _peers(interpose, plant_port, ctrl_port, run)
    x, y, z = plan.start_pos_m
    plant_args = ["sitl_plant.cli", "--seed", str(seed), "--wind", plant_cfg.wind.turbulence,
                  "--coupling", plant_cfg.coupling, "--clock", clock,
                  "--start-ned", f"{x!r},{-y!r},{-z!r}", "--start-yaw-deg", repr(-math.degrees(plan.start_yaw_rad)),
                  "--duration-s", repr(plan.duration_s), "--listen-port", str(plant_port),
                  "--controller-address", plant_peer, "--log-dir", str(run / "plant"),
                  "--spin-wait-wall-s", repr(plant_spin_s),
                  "--give-up-after-wall-s", repr(plant_cfg.clock.give_up_after_wall_s)]   # fly: both clocks give up
    if tlog_frames:
        plant_args.append("--tlog-frames")
    if plant_config:
        plant_args += ["--config", plant_config]
    ctrl_cli = ["offboard_ctrl.cli", "--mission", str(mission_path), "--controller", controller,
                "--listen-port", str(ctrl_port), "--vehicle-address", ctrl_peer,
                "--log-dir", str(run / "controller"), "--nominal-rate-hz", repr(plant_cfg.frame_rate_hz),
                "--spin-wait-wall-s", repr(where.spin_wait_s), *ctrl_args]
    ctrl_cli += [arg for flag, v in (("--adaptation", adaptation), ("--activation", activation)) if v
                 for arg in (flag, v)]
    if controller_config:
        ctrl_cli += ["--config", controller_config]
    if timeout_s is None:
        timeout_s = 120.0 + (3.0 if clock == "realtime" else 1.0) * plan.duration_s
    (run / "plant" / STATUS_FILE).unlink(missing_ok=True)        # a reused run folder: no stale progress
    env = child_env(signing)
    children = []
    try:
        children.append(_start("controller", ctrl_cli, run, where.controller_cpu, env))
        _wait_until_listening(children[0], ctrl_port)
        children.append(_start("plant", plant_args, run, where.plant_cpu, env))
        if progress:
            progress(f"plant pid {children[1].proc.pid} (udp {plant_port}), controller pid "
                     f"{children[0].proc.pid} (udp {ctrl_port}); logs in {run}")
        ticker = None if flight_progress is None else \
            FlightProgress(run / "plant" / STATUS_FILE, plan.duration_s, flight_progress)
        try:
            _supervise(children, timeout_s, ticker.tick if ticker else None)
        finally:
            if ticker:
                ticker.end()
        # the controller exits after the final frame; give it a moment, then stop it
        try:
            children[0].proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
    finally:
        for c in children:
            c.stop()
    gt_path = run / "plant" / GROUNDTRUTH
    log = read_groundtruth(gt_path)
    iae = iae_per_axis(log, plan, include_psi=plan.name != "square")
    weights = {}
    clog = read_controller(run / "controller") if controller == ControllerKind.SF_IDOBC else None
    if clog is not None:
        weights = {ch: weight_growth(clog[f"{ch}_theta_norm"]) for ch in ("x", "y", "z", "psi")
                   if f"{ch}_theta_norm" in clog}
    wall_s = time.monotonic() - t0
    plant_summary, ctrl_summary = _read_json(run / "plant" / "summary.json"), _read_json(run / "controller" / "summary.json")
    flight_s = plant_summary.get("wall_time_s")
    startup_s = wall_s - flight_s if isinstance(flight_s, (int, float)) else None
    write_results(run / RESULTS, iae, log, plant_summary, ctrl_summary,
                  {"plant": dataclasses.replace(plant_cfg, seed=seed, clock=dataclasses.replace(plant_cfg.clock, mode=clock)),
                   "controller": ctrl_cfg, "vehicle": load_vehicle(plant_cfg.vehicle)},
                  {"wall_time_s": wall_s, "startup_s": startup_s, "flight_wall_s": flight_s})
    status, status_text = flight_status(iae, plant_summary, ctrl_summary)
    baseline = {}
    if any(w["growing"] for w in weights.values()):
        baseline = same_seed_baseline(plant_cfg, ctrl_cfg, plan, seed)
    return {"experiment": plan.name, "controller": controller, "iae": iae, "weights": weights,
            "status": status, "status_text": status_text, "crash": plant_summary.get("crash"),
            "adaptation": ctrl_cfg.rbf.adaptation, "baseline_iae": baseline,
            "wind": plant_cfg.wind.turbulence,
            "coupling": plant_cfg.coupling,
            "logs": {"run": str(run), "groundtruth": str(gt_path), "telemetry": str(run / "plant" / TLOG_FILE),
                     "controller": str(run / "controller" / CONTROLLER),
                     "plant_output": str(run / "plant.out"), "controller_output": str(run / "controller.out")},
            "placement": {"wait": where.wait, "controller_cpu": where.controller_cpu, "plant_cpu": where.plant_cpu,
                          "spin_wait_s": where.spin_wait_s},
            "wall_time_s": wall_s, "startup_s": startup_s, "flight_wall_s": flight_s,
            "plant_summary": plant_summary, "controller_summary": ctrl_summary, "signing": signing}


RESULTS = "results.json"

EXIT_FLIGHT_CRASHED = 4       # sitl-mission fly: the plant ended the run crashed (sitl_plant.crash)
EXIT_FLIGHT_FAILED = 5        # sitl-mission fly: failsafe entered, mission not completed, or an IAE not finite


def flight_status(iae: dict, plant_summary: dict, ctrl_summary: dict) -> tuple:
    """(status, one line) of a two-process flight: 'crashed', 'failsafe' (the plant's hold-position-and-descend after
    a setpoint loss), 'failed' (an IAE not finite), 'incomplete' (the plant or the controller did not finish)
    or 'completed' (the line is then empty)."""
    crash = plant_summary.get("crash")
    if plant_summary.get("exit_reason") == "crashed" and isinstance(crash, dict):
        return "crashed", f"CRASHED at t={crash.get('t_s', math.nan):.2f} s: {crash.get('reason')}"
    fs = plant_summary.get("failsafe") or {}
    if fs.get("entries"):
        return "failsafe", (f"FAILSAFE at t={fs.get('first_entry_t_s') or math.nan:.2f} s: the plant lost the "
                            f"controller's setpoints and flew its hold-position-and-descend failsafe")
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in iae.values()):
        return "failed", "FAILED: the IAE is not finite (the flight diverged)"
    if plant_summary.get("exit_reason") != "duration" or ctrl_summary.get("exit_reason") != "mission complete":
        return "incomplete", (f"INCOMPLETE: plant {plant_summary.get('exit_reason')!r}, controller "
                              f"{ctrl_summary.get('exit_reason')!r}")
    return "completed", ""


def process_age_s() -> float:
    """Seconds since this process started (Linux /proc; 0.0 where that cannot be read)."""
    try:
        start_ticks = float(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime_s = float(Path("/proc/uptime").read_text().split()[0])
        return max(uptime_s - start_ticks / os.sysconf("SC_CLK_TCK"), 0.0)
    except (OSError, ValueError, IndexError):
        return 0.0


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _jsonable(obj):
    """Dataclasses (frozen configs) as dicts, tuples as lists, paths and enums as strings."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return str(obj)


def package_version() -> str | None:
    try:
        return importlib.metadata.version("sfidobc-sitl")
    except importlib.metadata.PackageNotFoundError:
        return None


def git_commit() -> str | None:
    """HEAD of the checkout the running code lives in, or None (an installed package, no git)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


def write_results(path: Path, iae: dict, groundtruth: dict, plant_summary: dict, ctrl_summary: dict,
                  configs: dict, times: dict) -> dict:
    """results.json of a run folder (format: docs/protocol.md, Logs); returns what it wrote."""
    last = {k: float(v[-1]) for k, v in groundtruth.items() if len(v)}
    completed = plant_summary.get("exit_reason") == "duration" and ctrl_summary.get("exit_reason") == "mission complete"
    status, status_text = flight_status(iae, plant_summary, ctrl_summary)
    data = {"iae": iae, "status": status, "status_text": status_text, "crash": plant_summary.get("crash"),
            "end_state": {"time_s": last.get("time_s"),
                          "pos_ned_m": [last.get(k) for k in ("pos_n_m", "pos_e_m", "pos_d_m")],
                          "euler_frd_rad": [last.get(k) for k in ("roll_rad", "pitch_rad", "yaw_rad")],
                          "completed": completed, "plant_exit_reason": plant_summary.get("exit_reason"),
                          "controller_exit_reason": ctrl_summary.get("exit_reason"),
                          "held_steps": ctrl_summary.get("held_steps"),
                          "guarded_steps": ctrl_summary.get("guarded_steps")},
            "configs": _jsonable(configs),
            "package_version": package_version(), "git_commit": git_commit(),
            "command_line": list(sys.argv), **times}
    write_json_atomic(path, data, indent=2, sort_keys=True, allow_nan=True)
    return data


LATENCY_P99_TARGET_MS = 1.0      # README, Performance: telemetry-to-setpoint p99 <= 1 ms in realtime


def realtime_warnings(plant_summary: dict) -> list[str]:
    """What a realtime flight's plant summary.json says went wrong: missed frames, p99 latency over target."""
    if plant_summary.get("clock") != "realtime":
        return []
    out = []
    missed, frames = plant_summary.get("missed_frames") or 0, plant_summary.get("frames") or 0
    if missed:
        out.append(f"realtime flight missed {missed} of {frames} frames (setpoint not back before the next frame)")
    p99 = (plant_summary.get("latency_ms") or {}).get("p99")
    if isinstance(p99, (int, float)) and p99 > LATENCY_P99_TARGET_MS:
        out.append(f"realtime latency p99 {p99:.2f} ms exceeds the {LATENCY_P99_TARGET_MS:g} ms target "
                   f"(a busy machine: try lockstep)")
    return out


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def cmd_fly(args) -> int:
    def progress(msg):
        print(msg, file=sys.stderr, flush=True)

    signal.signal(signal.SIGTERM, _raise_interrupt)     # so the children are stopped on SIGTERM too
    try:
        wind = args.wind or (None if args.plant_config else "light")
        adaptation = args.adaptation or (None if args.controller_config else RECOMMENDED_ADAPTATION)
        if wind is None:            # the rule is documented; say which wind it picked (README: Default wind)
            progress(f"fly: wind from {args.plant_config}: turbulence "
                     f"{load_plant_config(args.plant_config).wind.turbulence} (no --wind given; the packaged "
                     "flight uses --wind light)")
        native_only = [flag for flag, given in (("--clock", args.clock != "lockstep"),
                                                ("--lockstep-wait", args.lockstep_wait != "auto"),
                                                ("--tlog-frames", args.tlog_frames),
                                                ("--no-signing", args.no_signing)) if given]
        if args.autopilot and native_only:
            raise LaunchUsageError(f"{', '.join(native_only)}: for the native plant only (an autopilot's SITL "
                                   f"runs in real time, over its own unsigned link)")
        if not args.autopilot and (args.target or args.autopilot_binary):
            raise LaunchUsageError("--target and --autopilot-binary need --autopilot ardupilot|px4")
        if args.autopilot:
            from .autopilot_flight import fly_autopilot
            res = fly_autopilot(args.mission, args.autopilot, args.autopilot_binary, args.controller, wind,
                                args.coupling, args.seed, args.log_dir, args.plant_config, args.controller_config,
                                args.timeout_s, progress, adaptation, args.activation, args.target)
        else:
            res = fly_two_process(args.mission, args.controller, args.clock, wind, args.coupling, args.seed,
                                  args.log_dir, args.plant_config, args.controller_config, args.timeout_s, progress,
                                  args.lockstep_wait, adaptation, args.activation, args.tlog_frames,
                                  None if args.json else sys.stderr, not args.no_signing)
    except LaunchError as exc:
        print(f"sitl-mission fly: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, LaunchUsageError) else 1
    status, status_text = res["status"], res["status_text"]
    shape = {res["experiment"]: {res["controller"]: {"iae_mean": res["iae"],
                                                     "iae_std": {k: 0.0 for k in res["iae"]},
                                                     "status": status, "status_text": status_text,
                                                     "crash": res["crash"]}}}
    if args.json:
        print(json.dumps(shape))
        out = sys.stderr
    else:
        out = sys.stdout
        law = f" (adaptation {res['adaptation']})" if res["controller"] == ControllerKind.SF_IDOBC else ""
        score = "IAE" if status == "completed" else f"{status_text}; IAE up to the end (not a score)"
        how = f"autopilot {res['autopilot']}" if args.autopilot else f"clock {args.clock}"
        print(f"{res['experiment']} mission, {res['controller']}{law}, {how}, wind {res['wind']}, "
              f"coupling {res['coupling']}, seed {args.seed}: {score} "
              + ", ".join(f"{k} {v:.4f}" for k, v in res["iae"].items()))
        if args.autopilot:
            print(f"  scored from {res['scored_from']}")
    if status != "completed":
        print(f"sitl-mission fly: {status_text}", file=sys.stderr)
    base = res["baseline_iae"]
    for line in growth_warnings(res["weights"], res["adaptation"], base and (
            "SF-DOBC on the same mission and seed (in-process, as lockstep flies it): IAE "
            + ", ".join(f"{k} {v:.4f}" for k, v in base.items()))):
        print(line, file=sys.stderr)
    for line in realtime_warnings(res["plant_summary"]):
        print(f"WARNING: {line}", file=sys.stderr)
    for name, path in res["logs"].items():
        print(f"  {name}: {path}", file=out)
    print(f"  results: {Path(res['logs']['run']) / RESULTS}", file=out)
    startup = res["startup_s"]
    split = f" (start-up {startup:.1f} s, flight {res['flight_wall_s']:.1f} s)" if startup is not None else ""
    print(f"wall time {res['wall_time_s']:.1f} s{split}", file=out)
    return 0 if status == "completed" else EXIT_FLIGHT_CRASHED if status == "crashed" else EXIT_FLIGHT_FAILED


def register(sub):
    f = sub.add_parser("fly", help="fly a mission with sitl-plant and offboard-ctrl as two processes over MAVLink",
                       formatter_class=HelpFormatter, epilog=RELATIVE_PATHS)
    f.add_argument("mission", help="a mission file (YAML or QGC WPL 110) or a packaged mission: hover, square")
    f.add_argument("--controller", type=controller_arg, default=ControllerKind.SF_IDOBC.value,
                   help=f"{' | '.join(ControllerKind.names())} or package.module:Class (docs/controllers.md)")
    f.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    f.add_argument("--wind", choices=("none", "light", "moderate", "severe"), default=None,
                   help="turbulence preset (default: light, as repro; with --plant-config: that file's wind)")
    f.add_argument("--coupling", choices=("force", "matched"), default=None,
                   help="how the wind enters the model (default: the plant config's, force)")
    f.add_argument("--seed", type=flag_type(Seed, "seed"), default=1)
    f.add_argument("--json", action="store_true", help="print the IAE as one JSON object")
    f.add_argument("--log-dir", default=None,
                   help="run folder, relative to the current folder (default ./runs/fly-<time>-<mission>-...)")
    f.add_argument("--plant-config", default=None, help="plant YAML (default: the packaged one)")
    f.add_argument("--controller-config", default=None, help="controller YAML (default: the packaged one)")
    f.add_argument("--timeout-s", type=flag_type(Positive, "number"), default=None,
                   help="wall-time limit for the whole flight (default: 120 s plus the mission's length, 3x it in "
                        "realtime)")
    f.add_argument("--lockstep-wait", choices=("auto", "spin", "block"), default="auto",
                   help="lockstep: spin = plant and controller on two CPUs, polling for each other (auto with >= 2 "
                        "CPUs; two busy CPUs for the flight); block = both on one CPU, sleeping")
    add_rbf_arguments(f, f"{RECOMMENDED_ADAPTATION} (bounded weights, README), or with --controller-config that "
                         f"file's")
    f.add_argument("--tlog-frames", action="store_true",
                   help="record the 500 Hz control traffic in telemetry.tlog too (sitl-plant --tlog-frames)")
    f.add_argument("--no-signing", action="store_true",
                   help="fly unsigned (default: MAVLink 2 signing with a fresh random key per flight, given to both "
                        "processes in their environment)")
    f.add_argument("--autopilot", choices=("ardupilot", "px4"), default=None,
                   help="fly through a real autopilot's SITL instead of the native thrust/torque plant: ardupilot = "
                        "ArduCopter in GUIDED_NOGPS with sitl-plant as its JSON physics (scored from the plant's "
                        "ground truth); px4 = PX4 OFFBOARD with its SIH physics (scored from PX4's "
                        "LOCAL_POSITION_NED); default: neither (docs/real_autopilot.md)")
    f.add_argument("--autopilot-binary", default=None, metavar="PATH",
                   help="the firmware executable (default: arducopter / px4 on PATH); ArduPilot's copter.parm and "
                        "json_quadx.parm must be beside it, PX4's etc/ one folder above it")
    f.add_argument("--target", default=None, metavar="FILE",
                   help="with --autopilot: offboard-ctrl's target config (default: the packaged one of the autopilot)")
    f.set_defaults(func=cmd_fly)
