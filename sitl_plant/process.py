"""The vehicle process: one PlantSim behind one PlantLink, stepped by the PlantClock, logged by sitl_plant.logs.

Lockstep, per frame k: sense (once) -> encode -> send with the streams due -> write frame k-1's ground-truth
row -> await the setpoint stamped t_k -> apply -> row -> step: mission.inprocess.fly()'s order, so the
two-process ground truth equals the in-process one bit for bit. Realtime: the same frames paced by the wall
clock after a handshake on frame 0, the latest valid setpoint held, the failsafe after a silence. The logs are
flushed every logformat.flush_every_frames frames (0.1 s simulated; in lockstep while the controller computes) and
summary.json rewritten with the status each simulated second ("complete": false until the end). `run()` returns
the exit code (0, 3 after giving up, 4 crashed: sitl_plant.crash, checked after every frame's step, 74 when a log cannot be written: one line naming the file on stderr, the
other logs flushed); logs are flushed on every exit. Spec: docs/protocol.md.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.signing import signing_stats
from vehicle_interface.logformat import JsonFile, LogWriteError, flush_every_frames
from vehicle_interface.transport import Transport

from vehicle_interface.frames import flu_from_frd

from . import codec as mc
from .autopilot import Autopilot
from .battery import Battery
from .clock import HELD, PlantClock
from .commander import GeofenceBox
from .config import PlantConfig
from .crash import crash_reason
from .dynamics import VehicleParams, hover_state
from .groundtruth import groundtruth_row
from .link import PlantLink
from .logs import (GROUNDTRUTH_FILE, STATUS_FILE, TLOG_FILE, GroundTruthLog, StatusFile, TlogWriter, latency_ms,
                   sim_stamp_us, wall_us)
from .plant import PlantSim
from .telemetry import fields_from_sensors

EXIT_OK = 0
EXIT_GAVE_UP = 3
EXIT_CRASHED = 4
EXIT_LOG_ERROR = 74          # sysexits.h EX_IOERR: a log could not be written (full disk, I/O error)


@dataclass
class RunOptions:
    duration_s: float | None = None          # None: until SIGINT / SIGTERM
    start_ned_m: tuple = (0.0, 0.0, -2.0)
    start_yaw_deg: float = 0.0
    log_dir: Path = Path("runs/plant")
    config_path: str | None = None           # for the summary only
    tlog_wall_clock: bool = False            # False: tlog stamps = wall time at start + simulated time
    mission: str | None = None               # --mission as given: for the summary only
    tlog_frames: bool = False                # True: the tlog also holds the per-frame control traffic


def lockstep_spin_wait_s(clock) -> float:
    """How long the transport polls before it sleeps: clock.spin_wait_wall_s in lockstep, never in realtime."""
    return clock.spin_wait_wall_s if clock.mode == "lockstep" else 0.0


def start_state(start_ned_m, start_yaw_deg: float):
    """The NED start pose as the plant's z-up hover state: pos_zup = (N, -E, -D), psi_zup = -yaw."""
    n, e, d = start_ned_m
    return hover_state((n, -e, -d), -math.radians(start_yaw_deg))


class PlantProcess:
    """One run of the vehicle process. `run()` returns the exit code."""

    def __init__(self, cfg: PlantConfig, vehicle: VehicleParams, opts: RunOptions, transport: Transport,
                 err=None, out=None):
        self.cfg, self.vehicle, self.opts = cfg, vehicle, opts
        self.transport = transport
        self.err = err if err is not None else sys.stderr
        self.plant = PlantSim(cfg, vehicle, start_state(opts.start_ned_m, opts.start_yaw_deg), cfg.seed)
        mcfg = cfg.mavlink
        self.codec = mc.PlantCodec(mcfg, {"SIM_FRAME_HZ": cfg.frame_rate_hz, "SIM_PHYS_HZ": cfg.physics_rate_hz,
                                          "SIM_CTRL_SYSID": float(mcfg.controller_system_id)})
        self.frame_us = int(round(1e6 / cfg.physics_rate_hz)) * cfg.physics_steps_per_frame   # PlantSim's step
        self.n_frames = None if opts.duration_s is None else int(round(opts.duration_s * cfg.frame_rate_hz))
        self.log_dir = Path(opts.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.gt = GroundTruthLog(self.log_dir / GROUNDTRUTH_FILE)
        self.status = StatusFile(self.log_dir / STATUS_FILE)
        self.status_every_frames = max(1, int(round(cfg.frame_rate_hz)))       # a status line per simulated second
        self.flush_every_frames = flush_every_frames(cfg.frame_rate_hz)          # logs out every 0.1 s simulated
        self._t0 = time.monotonic()
        self.tlog = TlogWriter(self.log_dir / TLOG_FILE,
                               wall_us if opts.tlog_wall_clock else sim_stamp_us(self.plant, wall_us()))
        self.summary_path = self.log_dir / "summary.json"
        self.autopilot = self._make_autopilot()
        self.summary_file = JsonFile(self.summary_path, indent=2)
        self.link = PlantLink(cfg, transport, self.codec, self.tlog, self, tlog_frames=opts.tlog_frames)
        self.clock = PlantClock(cfg.clock, self.link, self.plant, vehicle, self.frame_us, self._say,
                                lambda: self._stop_signal is not None, self.set_armed,
                                f"; logs flushed to {self.log_dir}; exit code {EXIT_GAVE_UP}")
        self._stop_signal = None
        self.frames = 0
        self.step_wall_s = 0.0
        self.exit_reason = "running"
        self.crash = None                   # (t_s, reason) once sitl_plant.crash says the vehicle crashed
        self.log_errors = []                     # the one-line messages of failed log writes, in order

    def _make_autopilot(self):
        """The px4 / ardupilot dialects' Autopilot (None: generic), its SIM_* parameters applied to the plant and
        AUTOPILOT_VERSION's capabilities set."""
        cfg = self.cfg
        if cfg.mavlink.dialect == "generic":
            return None
        fence = None if cfg.fence is None else GeofenceBox(tuple(cfg.fence.north_m), tuple(cfg.fence.east_m),
                                                           cfg.fence.max_height_m)
        battery = None if cfg.battery is None else Battery(cfg.battery)
        ap = Autopilot(cfg.mavlink.dialect, cfg, self.vehicle, fence, battery)
        ap.params.add_listener(self._on_sim_param)
        self.codec.capabilities = (mc.GENERIC_CAPABILITIES | mc.OFFBOARD_CAPABILITIES
                                   | mc.PARAM_ENCODING_CAPABILITY[ap.params.encoding])
        self.plant.armed = False
        return ap

    def _on_sim_param(self, name, _old, _new):
        """SIM_* set over the parameter protocol: the plant's wind and IMU noise change now."""
        get = self.autopilot.params.get
        if name in ("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"):
            from .parameters import TURBULENCE_LEVELS
            self.plant.set_wind(get("SIM_WIND_SPD"), get("SIM_WIND_DIR"),
                                TURBULENCE_LEVELS[int(get("SIM_WIND_TURB"))] if name == "SIM_WIND_TURB" else None)
        elif name in ("SIM_ACC_NOISE", "SIM_GYR_NOISE"):
            self.plant.set_imu_noise(get("SIM_ACC_NOISE"), get("SIM_GYR_NOISE"))

    # -- what the link reports and acts on -------------------------------------------------------------------------

    @property
    def time_us(self) -> int:
        return self.plant.time_us

    @property
    def armed(self) -> bool:
        return self.plant.armed if self.autopilot is None else self.autopilot.commander.armed

    def heartbeat_fields(self):
        """The dialect's HEARTBEAT fields (dialects.HeartbeatFields), None for the generic one."""
        return None if self.autopilot is None else self.autopilot.commander.heartbeat()

    # PX4 SYS_STATUS as measured on PX4 SIH (docs/vehicle.md): present, enabled, health; PREARM_CHECK in health
    # only while the pre-arm checks pass (MAVSDK's health.is_armable)
    PX4_SENSORS_PRESENT, PX4_SENSORS_ENABLED, PX4_SENSORS_HEALTH = 0x200402F, 0x201402F, 0x0320C83F
    PREARM_CHECK = 0x10000000

    def sys_status_bits(self):
        """(present, enabled, health) of SYS_STATUS for the px4 dialect, None otherwise (the generic bits)."""
        ap = self.autopilot
        if ap is None or ap.name != "px4":
            return None
        c = ap.commander
        armable = c.armed or c.arming_failure(self.plant.time_us) is None
        return (self.PX4_SENSORS_PRESENT, self.PX4_SENSORS_ENABLED,
                self.PX4_SENSORS_HEALTH | (self.PREARM_CHECK if armable else 0))

    def mav_state(self) -> int:
        if self.autopilot is not None:
            return self.autopilot.commander.system_status
        if self.clock.failsafe_active and self.plant.armed:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.plant.armed else mavlink.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE's MAV_LANDED_STATE: IN_AIR when armed and off the ground, else ON_GROUND."""
        if self.autopilot is not None:
            return self.autopilot.commander.landed_state
        if self.plant.armed and not self.plant.landed:
            return mavlink.MAV_LANDED_STATE_IN_AIR
        return mavlink.MAV_LANDED_STATE_ON_GROUND

    def battery(self):
        """The modelled battery (codec.BatteryState) or None: not modelled (config `battery: null`)."""
        b = None if self.autopilot is None else self.autopilot.commander.battery
        if b is None:
            return None
        return mc.BatteryState(b.voltage_v, b.current_a, int(round(100 * b.remaining_01)), b.consumed_mah)

    def set_armed(self, armed: bool):
        plant = self.plant
        plant.armed = armed
        if not armed and self.autopilot is not None:          # the vehicle dialects report the commander's state
            self.autopilot.commander.armed = False
        if not armed:
            plant.apply_setpoint(ActuatorSetpoint(0.0, (0.0, 0.0, 0.0)))     # disarmed: zero thrust and torques now
        self.clock.latest_dirty = True

    # -- main ------------------------------------------------------------------------------------------------------

    def request_stop(self, signum=None, _frame=None):
        self._stop_signal = signum if signum is not None else -1

    def run(self) -> int:
        old = {}
        if threading.current_thread() is threading.main_thread():     # signals can only be caught there
            old = {s: signal.signal(s, self.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        t0 = self._t0 = time.monotonic()
        code = EXIT_OK
        try:
            try:
                self.write_status()
                self.summary_file.write(self.summary(None, final=False))
                if self.autopilot is not None:
                    code = self._run_vehicle()
                else:
                    code = self._run_lockstep() if self.cfg.clock.mode == "lockstep" else self._run_realtime()
            except LogWriteError as exc:
                code = self._log_failed(exc)
            except BaseException as exc:
                self.exit_reason = f"error: {type(exc).__name__}: {exc}"
                raise
        finally:
            self.wall_s = time.monotonic() - t0
            code = self._close(code)
            for s, h in old.items():
                signal.signal(s, h)
        return code

    def _log_failed(self, exc: LogWriteError) -> int:
        """A log write failed: say so in one line, tell the controller the run ends, exit EXIT_LOG_ERROR."""
        self._report_log_error(exc)
        self.exit_reason = f"log error: {exc}"
        try:
            self.link.send_end_of_run(f"sim ended t={self.plant.time_s:.2f}s: log error")
        except LogWriteError as again:                   # the tlog records it: it may be the failed log
            self._report_log_error(again)
        except OSError:
            pass
        return EXIT_LOG_ERROR

    def _report_log_error(self, exc) -> None:
        if str(exc) not in self.log_errors:
            self.log_errors.append(str(exc))
            self._say(str(exc))

    def _run_lockstep(self) -> int:
        plant, codec, link, clock, n = self.plant, self.codec, self.link, self.clock, self.n_frames
        perf = time.perf_counter
        gt_write = self.gt.write
        row = None
        k = 0
        next_status = self.status_every_frames
        flush_every = next_flush = self.flush_every_frames
        try:
            while self._stop_signal is None and (n is None or k < n):
                fields = fields_from_sensors(plant.sensors())        # sense (once per frame)
                frame = codec.encode_frame(fields)                   # encode
                link.send_frame(frame, fields)                       # send (with the streams due)
                if row is not None:                                  # the previous frame's row, written while
                    gt_write(row)                                    # the controller computes this answer
                    row = None
                if k >= next_flush:                                  # logs out, also while it computes
                    next_flush += flush_every
                    next_status = self._flush_and_report(k, next_status)
                controls = clock.await_answer(fields.time_usec, frame)   # receive, decode
                if controls is None:
                    break
                t = perf()
                if controls is not HELD:                             # step
                    plant.apply_setpoint(ActuatorSetpoint.from_controls(controls))
                row = groundtruth_row(plant)
                plant.step_frame()
                self.step_wall_s += perf() - t
                k += 1
                if self._crashed():
                    break
        finally:                                                     # an exception loses no row either
            self.frames = k
            if row is not None:
                gt_write(row)
        return self._end(self._stop_signal is not None)

    def _run_realtime(self) -> int:
        plant, codec, link, clock, n = self.plant, self.codec, self.link, self.clock, self.n_frames
        period = 1.0 / self.cfg.frame_rate_hz
        mono, perf = time.monotonic, time.perf_counter
        timeout_us = int(round(self.cfg.clock.setpoint_timeout_sim_s * 1e6))
        # handshake: simulated time starts when the controller has answered frame 0 (as PX4 SITL waits for
        # its peer), so process start-up does not count as lost setpoints
        first = fields_from_sensors(plant.sensors())
        first_frame = codec.encode_frame(first)
        link.send_frame(first_frame, first)
        controls = clock.await_answer(first.time_usec, first_frame)
        if controls is None:
            return self._end(stopped=True)
        if controls is not HELD:
            clock.latest, clock.latest_dirty = controls, True
        clock.last_valid_sim_us = plant.time_us
        t0 = mono()
        k = 0
        next_status = self.status_every_frames
        flush_every = next_flush = self.flush_every_frames
        while self._stop_signal is None and (n is None or k < n):
            t0 = self._serve_until_due(k, t0, period)            # receive, decode (until the frame is due)
            if t0 is None:
                break
            clock.count_missed(k - 1)
            if k == 0:                                           # frame 0: sensed and answered in the handshake
                clock.sent(0, first.time_usec, answered=True)
            else:
                fields = fields_from_sensors(plant.sensors())    # sense
                frame = codec.encode_frame(fields)               # encode
                clock.sent(k, fields.time_usec)
                link.send_frame(frame, fields)                   # send (with the streams due)
            t = perf()
            clock.realtime_inputs(timeout_us)                    # step
            self.gt.write(groundtruth_row(plant))
            plant.step_frame()
            self.step_wall_s += perf() - t
            k += 1
            if self._crashed():
                break
            if k >= next_flush:
                next_flush += flush_every
                next_status = self._flush_and_report(k, next_status)
        self.frames = k
        stopped = self._stop_signal is not None
        if not stopped and self.crash is None:
            clock.serve_until(t0 + k * period)
            clock.count_missed(k - 1)
        return self._end(stopped)

    def _serve_until_due(self, k: int, t0: float, period: float):
        """Serve the link until frame k is due at t0 + k period (wall); None if a stop signal came, else t0,
        re-anchored when the loop is suspended or far behind (no burst of catch-up frames)."""
        deadline = t0 + k * period
        self.clock.serve_until(deadline)
        if self._stop_signal is not None:
            return None
        now = time.monotonic()
        if now - deadline > 10 * period:
            self.clock.clock_slips += 1
            t0 = now - k * period
        return t0

    def _run_vehicle(self) -> int:
        """px4 / ardupilot: realtime from boot, no handshake. Per frame at the frame rate in wall time: serve the
        link (commands, modes, setpoints, parameters, missions -> the autopilot), sense, send the frame and the
        streams due, the autopilot's target through its inner loops -> thrust and torques, row, step."""
        plant, codec, link, clock, ap, n = self.plant, self.codec, self.link, self.clock, self.autopilot, self.n_frames
        period = 1.0 / self.cfg.frame_rate_hz
        dt_s = self.frame_us * 1e-6
        mono, perf = time.monotonic, time.perf_counter
        clock.booting = False
        clock.on_target = lambda sp: None           # the autopilot took the setpoints in the link
        t0 = mono()
        k = 0
        next_status = self.status_every_frames
        flush_every = next_flush = self.flush_every_frames
        while self._stop_signal is None and (n is None or k < n):
            t0 = self._serve_until_due(k, t0, period)
            if t0 is None:
                break
            fields = fields_from_sensors(plant.sensors())
            link.send_frame(codec.encode_frame(fields), fields)
            t = perf()
            (thrust_n, torque_frd_nm), out = ap.actuate(fields, plant.time_us, plant.landed, dt_s)
            plant.armed = ap.commander.armed
            plant.apply_physical((thrust_n, *flu_from_frd(torque_frd_nm)))
            if out:
                link.send_out(out)
            self.gt.write(groundtruth_row(plant))
            plant.step_frame()
            self.step_wall_s += perf() - t
            k += 1
            if self._crashed():
                break
            if k >= next_flush:
                next_flush += flush_every
                next_status = self._flush_and_report(k, next_status)
        self.frames = k
        return self._end(self._stop_signal is not None)

    def _end(self, stopped: bool) -> int:
        """Exit reason and code; the final frame (at t_N, so the controller sees the end) after a full run;
        the final ground-truth row."""
        code = EXIT_OK
        t = self.plant.time_s
        if self.crash is not None:
            self.exit_reason, code = "crashed", EXIT_CRASHED
            self.set_armed(False)
            text = f"sim ended t={t:.2f}s: crashed: {self.crash[1]}"     # STATUSTEXT keeps 50 characters
            self._say(f"CRASHED at t={self.crash[0]:.3f} s: {self.crash[1]}; disarmed, run ended; "
                      f"exit code {EXIT_CRASHED}")
        elif self.clock.gave_up:
            self.exit_reason, code = "gave_up", EXIT_GAVE_UP
            text = f"sim ended t={t:.2f}s: no controller"
        elif stopped:
            self.exit_reason = "signal"
            text = f"sim ended t={t:.2f}s: stopped"
        else:
            self.exit_reason = "duration"
            fields = fields_from_sensors(self.plant.sensors())
            self.link.send_frame(self.codec.encode_frame(fields), fields)
            text = f"sim ended t={t:.2f}s: duration reached"
        self.link.send_end_of_run(text)              # the controller stops on it (docs/protocol.md)
        self.gt.write(groundtruth_row(self.plant))
        self.write_status()
        return code

    def _crashed(self) -> bool:
        """sitl_plant.crash's rule on the state after this frame's step; records the first crash."""
        plant, c = self.plant, self.cfg.crash
        reason = crash_reason(plant.state, plant.touchdowns, c.box, c.max_tilt_deg)
        if reason is None:
            return False
        self.crash = (plant.time_s, reason)
        return True

    # -- end -------------------------------------------------------------------------------------------------------

    def write_status(self):
        """The status file's line: simulated time and wall seconds since run() began."""
        try:
            self.status.write(self.plant.time_s, time.monotonic() - self._t0)
        except OSError as exc:
            raise LogWriteError(self.status.path, exc) from None

    def flush_logs(self):
        """Ground truth and tlog out to their files (one write each); LogWriteError on failure."""
        self.gt.flush()
        self.tlog.flush()

    def _flush_and_report(self, k: int, next_status: int) -> int:
        """Logs out at frame k; from frame next_status on also the status line and the interim summary; returns
        the frame of the next status."""
        self.flush_logs()
        if k >= next_status:
            next_status += self.status_every_frames
            self.frames = k
            self.write_progress()
        return next_status

    def write_progress(self):
        """The status line and the interim summary.json ("complete": false, latencies left for the end), the
        latter written on the JsonFile's thread."""
        self.write_status()
        self.summary_file.post(self.summary(None, final=False))

    def _say(self, text: str):
        print(f"sitl-plant: {text}", file=self.err, flush=True)

    def summary(self, code: int | None, final: bool = True) -> dict:
        """summary.json: `final` False while flying (complete false, no latency statistics: they sort every
        latency); final and no log error: complete true."""
        wall = getattr(self, "wall_s", 0.0) if final else time.monotonic() - self._t0
        sim = self.plant.time_s
        cfg, link, clock = self.cfg, self.link, self.clock
        io_s = max(wall - clock.wait_wall_s - self.step_wall_s, 0.0)
        address = self.transport.address
        return {
            "complete": final and not self.log_errors,
            "log_errors": list(self.log_errors),
            "exit_reason": self.exit_reason,
            "exit_code": code,
            "crash": {"t_s": self.crash[0], "reason": self.crash[1]} if self.crash is not None else None,
            "signal": self._stop_signal if self._stop_signal not in (None, -1) else None,
            "clock": cfg.clock.mode,
            "frames": self.frames,
            "sim_time_s": sim,
            "wall_time_s": wall,
            "real_time_factor": sim / wall if wall > 0 else None,
            "wall_per_frame_ms": 1e3 * wall / self.frames if self.frames else None,
            "step_wall_s": self.step_wall_s,
            "wait_wall_s": clock.wait_wall_s,
            "io_wall_s": io_s,
            "io_per_frame_ms": 1e3 * io_s / self.frames if self.frames else None,
            "groundtruth_rows": self.gt.rows,
            "setpoints": {"accepted": clock.accepted, "ignored": sum(link.ignored.values()),
                          "ignored_by_reason": dict(link.ignored), "rejected_nonfinite": clock.rejected_nonfinite},
            "malformed_datagrams": link.malformed,
            "resends": clock.resends,
            "lockstep_wait": {"spin_wait_wall_s": getattr(self.transport, "spin_wait_s", 0.0),
                              "answers_while_polling": getattr(self.transport, "spin_hits", 0),
                              "cpus": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None},
            "latency_ms": latency_ms(clock.latencies) if final else None,
            "missed_frames": clock.missed_frames if cfg.clock.mode == "realtime" else None,
            "clock_slips": clock.clock_slips,
            "failsafe": dict(clock.failsafe, active_at_exit=clock.failsafe_active),
            "armed_at_exit": self.plant.armed,
            "landed_at_exit": self.plant.landed,
            "touchdowns": [td.as_dict() for td in self.plant.touchdowns],   # sitl_plant.ground.Touchdown
            "dialect": cfg.mavlink.dialect,
            **self._autopilot_summary(),
            "commands_denied_by_system": dict(link.denied),
            "commands": link.commands,
            "received": dict(link.received),
            "relayed_to_gcs": dict(link.relayed),
            "tlog_messages": self.tlog.messages,
            "send_errors": self.transport.send_errors,
            "signing": signing_stats(self.transport),
            "run": {"seed": cfg.seed, "wind": cfg.wind.turbulence, "coupling": cfg.coupling,
                    "frame_rate_hz": cfg.frame_rate_hz, "physics_rate_hz": cfg.physics_rate_hz,
                    "duration_s": self.opts.duration_s, "start_ned_m": list(self.opts.start_ned_m),
                    "start_yaw_deg": self.opts.start_yaw_deg, "config": self.opts.config_path,
                    "listen_port": address[1] if isinstance(address, tuple) else address,
                    "controller_address": cfg.mavlink.controller_address,
                    "gcs_address": cfg.mavlink.gcs_address, "system_id": cfg.mavlink.system_id,
                    "controller_system_id": cfg.mavlink.controller_system_id,
                    "resend_after_wall_s": cfg.clock.resend_after_wall_s,
                    "give_up_after_wall_s": (cfg.clock.give_up_after_wall_s
                                             if math.isfinite(cfg.clock.give_up_after_wall_s) else None),
                    "mission": self.opts.mission,
                    "setpoint_timeout_sim_s": cfg.clock.setpoint_timeout_sim_s},
        }

    def _autopilot_summary(self) -> dict:
        ap = self.autopilot
        if ap is None:
            return {}
        return {"modes": [{"mode": m, "t_s": t} for m, t in ap.modes],
                "arming": [{"armed": a, "t_s": t} for a, t in ap.arming],
                "commands_by_result": dict(ap.command_results)}

    def _close(self, code: int) -> int:
        """Close every log (each tried, whatever the others do), then the final summary.json; returns the exit
        code, EXIT_LOG_ERROR if a log could not be written."""
        for log in (self.gt, self.tlog):
            try:
                log.close()
            except LogWriteError as exc:
                self._report_log_error(exc)
        self.status.close()
        try:
            self.summary_file.check()                    # an interim summary that failed to write
        except LogWriteError as exc:
            self._report_log_error(exc)
        if self.log_errors and code == EXIT_OK:
            code, self.exit_reason = EXIT_LOG_ERROR, f"log error: {self.log_errors[0]}"
        try:
            self.summary_file.write(self.summary(code, final=True))
        except LogWriteError as exc:
            self._report_log_error(exc)
            code = EXIT_LOG_ERROR if code == EXIT_OK else code
        return code

    @property
    def log_paths(self) -> dict:
        return {"groundtruth": self.gt.path, "telemetry": self.tlog.path, "summary": self.summary_path}
