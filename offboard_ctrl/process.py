"""The controller process loop: receive, decode, step, encode, send.

`ControllerProcess.run()` answers every telemetry frame the link produces: a new frame steps the controller
once and sends the setpoint stamped with the frame's time_usec; a re-sent frame gets the remembered answer; an
older frame is counted and ignored, and so is a frame whose time jumps forward implausibly (beyond the newest
frame's time + the wall time since it arrived + max_time_jump_s): a forged future stamp can neither end the
mission nor make the genuine frames look old. A vehicle whose HEARTBEAT says disarmed is not flown: exit 4.
Non-finite telemetry or control output holds the hover setpoint (warned);
no new frame for guard.stale_after_s warns; no telemetry for peer_timeout_s exits 3; the mission's end, the
vehicle's end of run (link.vehicle_ended: HEARTBEAT MAV_STATE_POWEROFF) or SIGINT/SIGTERM exit 0 with the logs
flushed; an autopilot link's `exit` (code, reason: it stopped commanding, offboard_ctrl.autopilot_links) ends the
loop with that code; a log that cannot be written exits 74 (one line naming the file). Rows are flushed every
logformat.FLUSH_PERIOD_S of the frames' time, summary.json rewritten at start and each simulated second
("complete": false) and at the end. Wall-clock bookkeeping only, the clock injectable for tests;
the rules are specified in docs/protocol.md.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections import OrderedDict, deque
from dataclasses import dataclass
from pathlib import Path

from vehicle_interface.logformat import FLUSH_PERIOD_S, JsonFile, LogWriteError, open_log, row_format, to_float32

from vehicle_interface.frames import euler_from_quaternion

from .codec import MISSION_STATE_COMPLETE, SEVERITY_INFO, SEVERITY_WARNING
from .controllers import CHANNELS, FeedbackLinearizingController, Reference
from .links import VehicleLink
from .measurement import Measurement
from vehicle_interface.waypoints import MissionPlan

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_DEAD_PEER = 3
EXIT_DISARMED = 4
TIME_JUMP_FRAMES = 10                    # frame periods a frame may lead the newest one beyond the wall time
EXIT_LOG_ERROR = 74          # sysexits.h EX_IOERR: a log could not be written (full disk, I/O error)

MONITOR_KEYS = ("d_hat", "v_nn", "theta_norm")
CONTROLLER_FILE = "controller.csv.gz"


@dataclass(frozen=True)
class LoopOptions:
    listen_port: int                     # for messages only
    stale_after_s: float = 0.2           # wall seconds without a new frame before a stale warning
    peer_timeout_s: float = 10.0         # wall seconds without any telemetry: exit 3
    heartbeat_period_s: float = 1.0
    warn_period_s: float = 1.0           # rate limit of repeated warnings
    progress_period_s: float = 5.0       # simulated seconds between progress lines
    max_wait_s: float = 0.05             # longest single wait (signal responsiveness)
    answers_kept: int = 64               # re-sendable answers
    spin_wait_s: float = 0.0             # the transport's poll before sleeping: for the summary only
    max_time_jump_s: float = TIME_JUMP_FRAMES / 500.0   # simulated time a frame may lead beyond the wall time


ANSWER_SAMPLES = 200_000       # answers whose latency the summary reports (the last ones: 400 s at 500 Hz)


class RunLog:
    """controller.csv.gz (one row per answered frame, buffered, flushed each FLUSH_PERIOD_S of the frames' time,
    gzip at close) and summary.json (atomic), in `log_dir`. Numbers by vehicle_interface.logformat: time %.17g,
    the monitor (d_hat, v_nn, theta_norm) as diagnostics (6 significant digits), the controls sent exactly as the
    float32 the wire carries. Write errors raise LogWriteError; `errors` keeps their messages for the summary."""

    FLUSH_US = int(round(FLUSH_PERIOD_S * 1e6))

    POSITION_COLUMNS = ("pos_n_m", "pos_e_m", "pos_d_m", "yaw_rad")

    def __init__(self, log_dir: Path, positions: bool = False):
        """`positions`: also log the measurement each row answered (POSITION_COLUMNS, NED and the FRD yaw, in the
        link's frame: the mission's for an autopilot link), the only record of the vehicle's path when the
        vehicle is a real autopilot with its own physics (PX4 SIH)."""
        self.positions = positions
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.summary_path = self.dir / "summary.json"
        self._summary = JsonFile(self.summary_path, indent=2, sort_keys=True)
        self.errors = []
        self._next_flush_usec = self.FLUSH_US
        self._csv = open_log(self.dir / CONTROLLER_FILE)
        cols = ["time_s", "time_usec"] + [f"{ch}_{k}" for ch in CHANNELS for k in MONITOR_KEYS] \
            + ["held", "guarded", "u_roll", "u_pitch", "u_yaw", "u_thrust"] + list(self.POSITION_COLUMNS * positions)
        self._csv.write(",".join(cols) + "\n")
        self._n_monitor = len(CHANNELS) * len(MONITOR_KEYS)
        self._nan_monitor = (math.nan,) * self._n_monitor
        self._fmt = row_format("fd" + "p" * self._n_monitor + "dd" + "gggg")
        self._fmt_positions = row_format("ffff")

    def row(self, time_usec: int, monitor, held: bool, guarded: bool, controls, meas=None) -> None:
        """`monitor`: the controller's log_values() (d_hat, v_nn, theta_norm per channel, MONITOR_KEYS order), or
        its monitor() dict; empty before the first step (logged as nan); `meas`: the Measurement answered
        (written with `positions`)."""
        if isinstance(monitor, dict):
            monitor = [monitor[ch][k] for ch in CHANNELS for k in MONITOR_KEYS] if monitor else ()
        if len(monitor) != self._n_monitor:
            monitor = self._nan_monitor
        # one %-format (vehicle_interface.logformat; %g converts numpy scalars too), %d of a bool is 0/1
        line = self._fmt % (time_usec * 1e-6, time_usec, *monitor, held, guarded, *to_float32(controls[:4]))
        if self.positions:
            line = line[:-1] + "," + self._fmt_positions % (*meas.pos_ned_m, euler_from_quaternion(meas.q_wxyz)[2])
        self._csv.write(line)
        if time_usec >= self._next_flush_usec:
            self._next_flush_usec = time_usec + self.FLUSH_US
            self._csv.flush()

    def write_summary(self, summary: dict, complete: bool = False, wait: bool = True) -> None:
        """summary.json (temporary file + rename) with "complete" and "log_errors" added; `wait` False: on the
        JsonFile's writer thread (a failure raises at the next summary)."""
        data = dict(summary, complete=complete and not self.errors, log_errors=list(self.errors))
        (self._summary.write if wait else self._summary.post)(data)

    def check_summary(self) -> None:
        """LogWriteError if the last summary written on the thread failed."""
        self._summary.check()

    def close(self) -> None:
        """Flush and close controller.csv(.gz); LogWriteError if that fails."""
        self._csv.close()


class MissionProgress:
    """Which waypoint is active at a time, which were reached, when to announce (pure bookkeeping)."""

    def __init__(self, plan: MissionPlan):
        self.plan = plan
        self.total = len(plan.waypoints)
        self.reached = [False] * self.total
        self.index = -1

    def position_error_m(self, index: int, pos_ned_m) -> float:
        wp = self.plan.waypoints[index].pos_m                       # z-up
        n, e, d = pos_ned_m
        return math.sqrt((n - wp[0]) ** 2 + (-e - wp[1]) ** 2 + (-d - wp[2]) ** 2)

    def newly_reached(self, index: int, pos_ned_m) -> bool:
        if self.reached[index]:
            return False
        err = self.position_error_m(index, pos_ned_m)
        if err <= self.plan.acceptance_radius_m:                    # False for NaN
            self.reached[index] = True
            return True
        return False


class ControllerProcess:
    """One flight: a link, a controller, a mission plan, logs."""

    def __init__(self, link: VehicleLink, controller: FeedbackLinearizingController, plan: MissionPlan,
                 log: RunLog, options: LoopOptions, clock=time.monotonic, stderr=sys.stderr):
        self.link, self.controller, self.plan, self.log, self.opt = link, controller, plan, log, options
        self.clock, self.stderr = clock, stderr
        self.progress = MissionProgress(plan)
        self.end_usec = plan.duration_s * 1e6
        self.answers: OrderedDict = OrderedDict()      # time_usec -> (thrust_n, torque_flu_nm)
        self.newest_usec = -1
        self.frames = self.resends = self.stale_frames = self.held = self.guarded = self.time_jumps = 0
        self.stop_reason = None                        # set by request_stop (signal handlers)
        self.exit_code, self.exit_reason = None, ""
        self.step_s = 0.0
        self.answer_s = deque(maxlen=ANSWER_SAMPLES)   # per answer: the link handed the frame on -> setpoint sent
        self._handed_at = 0.0
        self._warned_at = {}
        self._next_mission_current_usec = 0
        self._next_progress_usec = 0
        self._ref, self._ref_index = None, None

    # -- the loop ------------------------------------------------------------------------------------------
    def run(self) -> int:
        now = self.clock()
        self.started_at = now
        self._next_heartbeat = now
        self._next_waiting_msg = now
        self._last_telemetry_at = self._last_frame_at = now
        self._seen_messages = self.link.telemetry_messages
        self._stale_warned = False
        self._cpu0 = os.times()
        self._next_summary_usec = 1_000_000
        try:
            self.log.write_summary(self.summary())
            while self.exit_code is None:
                wait_s = self._housekeeping(self.clock())
                if self.exit_code is not None:
                    break
                frames = self.link.poll(wait_s)                        # receive, decode
                self._handed_at = time.perf_counter()
                for meas in frames:
                    self._on_frame(meas)                               # step, encode, send
                    if self.exit_code is not None:
                        break
        except LogWriteError as exc:
            self._log_error(exc)
            self._finish(EXIT_LOG_ERROR, f"log error: {exc}")
            return self.exit_code
        except BaseException as exc:                                   # still write the logs
            self._finish(1, f"error: {type(exc).__name__}: {exc}")
            raise
        self._finish(self.exit_code, self.exit_reason)
        return self.exit_code

    def request_stop(self, reason: str) -> None:
        self.stop_reason = reason

    def _refuse_disarmed(self) -> bool:
        """True (and the exit set) if the vehicle's last HEARTBEAT said disarmed: never fly a disarmed vehicle."""
        if getattr(self.link, "vehicle_armed", None) is not False:
            return False
        self.exit_code = EXIT_DISARMED
        self.exit_reason = f"the vehicle is disarmed (HEARTBEAT base_mode); mission {self._mission_state()}"
        self._say(f"{self.exit_reason}: refusing to fly it, exiting")
        return True

    def _on_frame(self, meas: Measurement) -> None:
        if self._refuse_disarmed():
            return
        t = meas.time_usec
        answer = self.answers.get(t)
        if answer is not None:                                         # re-sent frame: same answer
            self.link.send_setpoint(t, answer[0], answer[1])
            self.resends += 1
            return
        if t < self.newest_usec:                                       # out of order
            self.stale_frames += 1
            self._warn("stale", f"ignored out-of-order frame t={t * 1e-6:.4f}")
            return
        now = self.clock()
        if self.newest_usec >= 0 and \
                t - self.newest_usec > 1e6 * (now - self._last_frame_at + self.opt.max_time_jump_s):
            self.time_jumps += 1
            self._warn("jump", f"ignored frame t={t * 1e-6:.4f}: implausible jump")
            return
        self.newest_usec = t
        self._last_frame_at = now
        if self._stale_warned:
            self._stale_warned = False
            self._say("telemetry resumed")
        t_s = t * 1e-6
        index = self.plan.index_at(t_s)
        if index != self._ref_index:                                   # the reference changes per waypoint
            w = self.plan.waypoints[index]
            self._ref, self._ref_index = Reference(w.pos_m, w.yaw_rad), index
        t0 = time.perf_counter()
        sp = self.controller.step(meas, self._ref)
        self.step_s += time.perf_counter() - t0
        try:
            controls = self.link.send_setpoint(t, sp.thrust_n, sp.torque_nm)
        except ValueError:                                             # a NaN must never reach the wire
            sp = self.controller.hover_setpoint("non-finite setpoint")
            controls = self.link.send_setpoint(t, sp.thrust_n, sp.torque_nm)
        self.answers[t] = (sp.thrust_n, sp.torque_nm)
        if len(self.answers) > self.opt.answers_kept:
            self.answers.popitem(last=False)
        self.answer_s.append(time.perf_counter() - self._handed_at)
        self.frames += 1
        self.held += sp.held
        self.guarded += sp.guarded
        if sp.held:
            self._warn("held", f"holding hover at t={t_s:.3f}: {sp.reason}")
        self.log.row(t, self.controller.log_values(), sp.held, sp.guarded, controls, meas)
        if t >= self._next_summary_usec:                               # sent already: off the critical path
            self._next_summary_usec = t + 1_000_000
            self.log.write_summary(self.summary(), wait=False)
        self._mission(t, meas, index)

    def _mission(self, t: int, meas: Measurement, index: int) -> None:
        prog = self.progress
        if index != prog.index or t >= self._next_mission_current_usec:
            prog.index = index
            self.link.send_mission_current(index, prog.total)
            self._next_mission_current_usec = t + 1_000_000
        if prog.newly_reached(index, meas.pos_ned_m):
            self._status(f"waypoint {index} reached", SEVERITY_INFO)
        if t >= self._next_progress_usec:
            self._next_progress_usec = t + int(self.opt.progress_period_s * 1e6)
            self._say(f"t={t * 1e-6:.2f} s waypoint {index} of 0..{prog.total - 1} "
                      f"position error {prog.position_error_m(index, meas.pos_ned_m):.3f} m")
        if t >= self.end_usec:
            self.link.send_mission_current(index, prog.total, MISSION_STATE_COMPLETE)
            self._status("mission complete", SEVERITY_INFO)
            self.exit_code, self.exit_reason = EXIT_OK, "mission complete"

    def _housekeeping(self, now: float) -> float:
        """Heartbeat, liveness, stale telemetry, signals; returns how long the next receive may wait."""
        if self.stop_reason is not None:
            self.exit_code, self.exit_reason = EXIT_OK, f"stopped by {self.stop_reason}"
            return 0.0
        period = self.opt.heartbeat_period_s
        if now >= self._next_heartbeat and self.link.send_heartbeat():    # False: vehicle address not known yet
            self._next_heartbeat += period
            if self._next_heartbeat <= now:
                self._next_heartbeat = now + period
        if self._refuse_disarmed():
            return 0.0
        ended = getattr(self.link, "vehicle_ended", None)
        if ended is not None:
            self.exit_code, self.exit_reason = EXIT_OK, f"vehicle ended the run: {ended}"
            self._say(f"the vehicle ended the run ({ended}); mission {self._mission_state()}: exiting")
            return 0.0
        stop = getattr(self.link, "exit", None)         # an autopilot link stopped commanding: (code, reason)
        if stop is not None:
            self.exit_code, self.exit_reason = stop
            self._say(f"{stop[1]}; mission {self._mission_state()}: exiting")
            return 0.0
        seen = self.link.telemetry_messages
        if seen != self._seen_messages:
            self._seen_messages, self._last_telemetry_at = seen, now
        elif now - self._last_telemetry_at > self.opt.peer_timeout_s:
            if self.newest_usec < 0:
                reason = (f"no telemetry from the vehicle on udp port {self.opt.listen_port} "
                          f"within {self.opt.peer_timeout_s:g} s (is sitl-plant running and sending here?)")
            else:
                reason = (f"vehicle silent for {self.opt.peer_timeout_s:g} s "
                          f"(last frame t={self.newest_usec * 1e-6:.3f} s)")
            self.exit_code, self.exit_reason = EXIT_DEAD_PEER, "dead peer: " + reason
            return 0.0
        if self.newest_usec < 0:
            if now >= self._next_waiting_msg:
                self._say(f"waiting for vehicle on udp port {self.opt.listen_port}")
                self._next_waiting_msg = now + 1.0
        elif not self._stale_warned and now - self._last_frame_at > self.opt.stale_after_s:
            self._stale_warned = True
            self._status(f"telemetry stale: no new frame for {self.opt.stale_after_s:g} s", SEVERITY_WARNING)
        until_heartbeat = self._next_heartbeat - now
        return min(self.opt.max_wait_s, until_heartbeat) if until_heartbeat > 0.0 else self.opt.max_wait_s

    def _mission_state(self) -> str:
        if self.newest_usec < 0:
            return "not started"
        return f"not complete (last frame t={self.newest_usec * 1e-6:.3f} s of {self.plan.duration_s:g} s)"

    # -- reporting -----------------------------------------------------------------------------------------
    def _say(self, text: str) -> None:
        print(f"offboard-ctrl: {text}", file=self.stderr, flush=True)

    def _status(self, text: str, severity: int) -> None:
        """STATUSTEXT (keep texts within its 50 characters) and the same line on stderr."""
        self.link.send_status(text, severity)
        self._say(text)

    def _warn(self, key: str, text: str) -> None:
        now = self.clock()
        last = self._warned_at.get(key)
        if last is None or now - last >= self.opt.warn_period_s:
            self._warned_at[key] = now
            self._status(text, SEVERITY_WARNING)

    def summary(self) -> dict:
        cpu = os.times()
        cpu_s = (cpu.user - self._cpu0.user) + (cpu.system - self._cpu0.system)
        frames = self.frames + self.resends
        return {
            "controller": self.controller.kind,
            "mission": self.plan.name,
            "frames_answered": self.frames,
            "resends_answered": self.resends,
            "stale_frames_ignored": self.stale_frames,
            "time_jumps_ignored": self.time_jumps,
            "held_steps": self.held,
            "guarded_steps": self.guarded,
            "last_time_usec": self.newest_usec,
            "exit_code": self.exit_code,
            "exit_reason": self.exit_reason,
            "wall_time_s": self.clock() - self.started_at,
            "cpu_time_s": cpu_s,
            "cpu_user_s": cpu.user - self._cpu0.user,
            "cpu_system_s": cpu.system - self._cpu0.system,
            "controller_step_us_mean": 1e6 * self.step_s / max(self.frames, 1),
            # process CPU per answer outside controller.step: receive, decode, encode, send, logs, bookkeeping
            "other_cpu_us_per_frame": 1e6 * (cpu_s - self.step_s) / frames if self.frames else None,
            "link": self.link.stats(),
            "lockstep_wait": {"spin_wait_s": self.opt.spin_wait_s,
                              "cpus": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None},
            "options": dataclasses.asdict(self.opt),
            "mission_duration_s": self.plan.duration_s,
            "answer_latency_ms": self._answer_latency_ms() if self.exit_code is not None else None,
        }

    def _answer_latency_ms(self) -> dict | None:
        """Median and p99 (ms) of the last ANSWER_SAMPLES answers' time from the link handing the newest frame
        on (decoded) to its setpoint sent (step, encode, send): the controller's own share of the
        telemetry-to-setpoint latency. In the final summary only (a sort)."""
        if not self.answer_s:
            return None
        a = sorted(self.answer_s)
        return {"median": 1e3 * a[len(a) // 2], "p99": 1e3 * a[min(len(a) - 1, int(0.99 * len(a)))],
                "samples": len(a)}

    def _log_error(self, exc: LogWriteError) -> None:
        if str(exc) not in self.log.errors:
            self.log.errors.append(str(exc))
            self._say(str(exc))

    def _finish(self, code: int, reason: str) -> None:
        """Close the CSV, then the final summary.json ("complete": true unless a log write failed: then the exit
        code becomes EXIT_LOG_ERROR if it was 0)."""
        self.exit_code, self.exit_reason = code, reason
        for close in (self.log.close, self.log.check_summary):
            try:
                close()
            except LogWriteError as exc:
                self._log_error(exc)
        if self.log.errors and self.exit_code == EXIT_OK:
            self.exit_code, self.exit_reason = EXIT_LOG_ERROR, f"log error: {self.log.errors[0]}"
        try:
            self.log.write_summary(self.summary(), complete=True)
        except LogWriteError as exc:
            self._log_error(exc)
            if self.exit_code == EXIT_OK:
                self.exit_code = EXIT_LOG_ERROR
