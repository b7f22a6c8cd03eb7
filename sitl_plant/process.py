"""The vehicle process loop: receive, decode, step, encode, send. One PlantSim behind one UDP socket.

Start: PlantSim at the start pose (NED position, yaw), at rest, ARMED and at hover thrust (m g), so a mission can
start in the air as in the paper. COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (400) changes that (disarmed = zero
thrust and torques, PlantSim.apply_setpoint's rule), answered with COMMAND_ACK.

Clocks (config clock.mode, or --clock):

- lockstep (default; PX4's lockstep): frame k = plant.sensors() (once per frame: it draws the IMU noise) ->
  HIGHRES_IMU + ODOMETRY stamped t_k -> wait for the SET_ACTUATOR_CONTROL_TARGET from the controller's system
  id stamped exactly t_k (setpoints for other times are counted and ignored) -> apply_setpoint(controls[3],
  controls[0:3]) -> ground-truth row -> step_frame(). This is mission.inprocess.fly()'s order, so the two-process
  ground truth equals the in-process one bit for bit (the row is taken before the step and written to the file
  after the next frame is sent, while the controller computes). With clock.spin_wait_wall_s > 0 the wait
  polls the socket that long before it sleeps in select() (for a controller on a CPU of its own; counted as
  answers_while_polling in the summary). No answer within clock.resend_after_wall_s: the same bytes are sent again (a lost datagram costs one resend, not the run); "waiting for controller ..." on stderr at most
  once per wall second, the first after min(1 s, give-up / 2), each with a HEARTBEAT (so a GCS keeps the link);
  after clock.give_up_after_wall_s: a message, logs flushed, exit code 3. An answer with a NaN/inf control
  answers the frame but is rejected: the previous setpoint is held (counted). A controller must answer a
  resent frame (same time_usec) again, without stepping twice: the plant uses the first answer it gets.
  With a duration T: N = round(T * frame_rate_hz) frames are answered and stepped, then the final frame at t_N
  is sent (so the controller sees the end), its ground-truth row written, exit 0.
- realtime: frames paced by the wall clock (time.monotonic deadlines; the socket is served with select()
  until each deadline). Simulated time starts when the controller has answered frame 0 (sent, resent and
  waited for as in lockstep, with the same give-up), so start-up is not a lost link. Each frame: sensors,
  send, apply the latest valid setpoint received so far (held), step.
  Per frame the wall latency from sending frame t_k to receiving the setpoint stamped t_k is recorded, and a
  frame whose setpoint had not arrived when the next frame was due counts as missed (summary.json).
  Failsafe (sitl_plant.failsafe): when no valid setpoint has arrived for clock.setpoint_timeout_sim_s of
  SIMULATED time, the plant flies a built-in level-and-descend hold (PD to level, yaw rate damped, 0.5 m/s
  down), printed once per entry on stderr; on touching the ground it disarms. The first valid setpoint after
  that hands control back to the controller (if still armed; a vehicle that landed and disarmed in failsafe stays
  disarmed until an ARM command). HEARTBEAT system_status is CRITICAL while the hold flies.

Logs (<log-dir>): groundtruth.csv (sitl_plant.groundtruth.COLUMNS, numbers as %.17g: they reload exactly; one
row per stepped frame plus the final state), telemetry.tlog (every MAVLink message sent and received, each as an
8-byte big-endian wall-clock microsecond timestamp followed by the raw message: the tlog format of MAVProxy and
QGroundControl, readable by mavlogdump.py), summary.json (counters, timings, exit reason). All are flushed on a
normal end, on SIGINT/SIGTERM (exit 0) and on the give-up exit (3).

Streams go to the controller and the GCS address at their configured rates in simulated time; the 500 Hz
telemetry frames go to the controller only. What is due at a frame travels in one datagram per destination: the
controller's holds the frame's two messages followed by the streams due then, the GCS's the streams only (MAVLink
over UDP allows several messages per datagram; ArduPilot's UDP links send several whole packets per datagram
too), so a frame wakes the controller once. Replies (COMMAND_ACK, AUTOPILOT_VERSION, PARAM_VALUE, MISSION_COUNT)
go to whoever asked.
"""
from __future__ import annotations

import json
import math
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from . import codec as mc
from .config import PlantConfig
from .dynamics import VehicleParams, hover_state
from .failsafe import FailsafeGains, failsafe_inputs, on_ground
from .groundtruth import COLUMNS, groundtruth_row
from .plant import PlantSim
from .telemetry import fields_from_sensors
from vehicle_interface.transport import Transport, parse_address

EXIT_OK = 0
EXIT_GAVE_UP = 3

_HELD = object()          # lockstep: the frame's answer was rejected, keep the previous setpoint
_RING = 256               # realtime: frames remembered for latency matching


@dataclass
class RunOptions:
    duration_s: float | None = None          # None: until SIGINT / SIGTERM
    start_ned_m: tuple = (0.0, 0.0, -2.0)
    start_yaw_deg: float = 0.0
    log_dir: Path = Path("runs/plant")
    config_path: str | None = None           # for the summary only


def lockstep_spin_wait_s(clock) -> float:
    """How long the transport polls before it sleeps: clock.spin_wait_wall_s in lockstep, never in realtime."""
    return clock.spin_wait_wall_s if clock.mode == "lockstep" else 0.0


def start_state(start_ned_m, start_yaw_deg: float):
    """The NED start pose as the plant's z-up hover state: pos_zup = (N, -E, -D), psi_zup = -yaw."""
    n, e, d = start_ned_m
    return hover_state((n, -e, -d), -math.radians(start_yaw_deg))


# ---------------------------------------------------------------------------------------------------------------
# Log files
# ---------------------------------------------------------------------------------------------------------------

class GroundTruthLog:
    """CSV with sitl_plant.groundtruth.COLUMNS; %.17g round-trips every float64 exactly."""

    def __init__(self, path: Path):
        self.path = path
        self._f = open(path, "w", buffering=1 << 20, newline="\n")
        self._f.write(",".join(COLUMNS) + "\n")
        self._fmt = ",".join(["%.17g"] * len(COLUMNS)) + "\n"
        self.rows = 0

    def write(self, row):
        self._f.write(self._fmt % row)
        self.rows += 1

    def close(self):
        if not self._f.closed:
            self._f.close()


class TlogWriter:
    """MAVLink telemetry log: per message, uint64 big-endian microseconds (wall clock) + the raw bytes."""

    _ts = struct.Struct(">Q").pack

    def __init__(self, path: Path):
        self.path = path
        self._f = open(path, "wb", buffering=1 << 20)
        self.messages = 0

    def write(self, data: bytes, t_us: int):
        self._f.write(self._ts(t_us) + data)
        self.messages += 1

    def write_pair(self, first: bytes, second: bytes, t_us: int):
        """Two messages with one timestamp (a telemetry frame), in one buffered write."""
        ts = self._ts(t_us)
        self._f.write(ts + first + ts + second)
        self.messages += 2

    def close(self):
        if not self._f.closed:
            self._f.close()


def _wall_us() -> int:
    return time.time_ns() // 1000


# ---------------------------------------------------------------------------------------------------------------
# The process
# ---------------------------------------------------------------------------------------------------------------

class PlantProcess:
    """One run of the vehicle process. `run()` returns the exit code."""

    def __init__(self, cfg: PlantConfig, vehicle: VehicleParams, opts: RunOptions, transport: Transport,
                 err=None, out=None):
        self.cfg, self.vehicle, self.opts = cfg, vehicle, opts
        self.transport = transport
        self.err = err if err is not None else sys.stderr
        self.plant = PlantSim(cfg, vehicle, start_state(opts.start_ned_m, opts.start_yaw_deg), cfg.seed)
        mcfg = cfg.mavlink
        self.sysid = mcfg.system_id
        self.ctrl_sysid = mcfg.controller_system_id
        self.codec = mc.PlantCodec(mcfg, {"SIM_FRAME_HZ": cfg.frame_rate_hz, "SIM_PHYS_HZ": cfg.physics_rate_hz,
                                          "SIM_CTRL_SYSID": float(mcfg.controller_system_id)})
        self.ctrl_addr = transport.resolve(parse_address(mcfg.controller_address))
        gcs = parse_address(mcfg.gcs_address)
        self.gcs_addr = transport.resolve(gcs) if gcs is not None else None
        self.stream_dests = tuple(a for a in (self.ctrl_addr, self.gcs_addr) if a is not None)
        self.frame_us = int(round(1e6 / cfg.physics_rate_hz)) * cfg.physics_steps_per_frame   # PlantSim's step
        self.n_frames = None if opts.duration_s is None else int(round(opts.duration_s * cfg.frame_rate_hz))
        self.log_dir = Path(opts.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.gt = GroundTruthLog(self.log_dir / "groundtruth.csv")
        self.tlog = TlogWriter(self.log_dir / "telemetry.tlog")
        self.summary_path = self.log_dir / "summary.json"
        self._streams = self._stream_table()
        self._next_stream_us = 0
        self._last_fields = None
        self._stop_signal = None
        # counters
        self.frames = 0
        self.accepted = 0
        self.ignored = {"wrong_system": 0, "wrong_group": 0, "wrong_target": 0, "stale_time": 0}
        self.rejected_nonfinite = 0
        self.malformed = 0
        self.resends = 0
        self.commands = {}
        self.latencies = []
        self.missed_frames = 0
        self.clock_slips = 0
        self.wait_wall_s = 0.0
        self.step_wall_s = 0.0
        self.exit_reason = "running"
        # realtime state
        self._latest = None                    # latest valid controls
        self._latest_dirty = False
        self._last_valid_sim_us = 0
        self.failsafe_active = False
        self.failsafe = {"entries": 0, "first_entry_t_s": None, "frames": 0, "touchdown_disarm_t_s": None}
        self._fs_gains = FailsafeGains()
        self._spin_s = getattr(transport, "spin_wait_s", 0.0)     # the transport polls that long, then sleeps

    # -- main ------------------------------------------------------------------------------------------------------

    def request_stop(self, signum=None, _frame=None):
        self._stop_signal = signum if signum is not None else -1

    def run(self) -> int:
        old = {}
        if threading.current_thread() is threading.main_thread():     # signals can only be caught there
            old = {s: signal.signal(s, self.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        t0 = time.monotonic()
        code = EXIT_OK
        try:
            if self.cfg.clock.mode == "lockstep":
                code = self._run_lockstep()
            else:
                code = self._run_realtime()
        except BaseException as exc:
            self.exit_reason = f"error: {type(exc).__name__}: {exc}"
            raise
        finally:
            self.wall_s = time.monotonic() - t0
            self._close(code)
            for s, h in old.items():
                signal.signal(s, h)
        return code

    def _run_lockstep(self) -> int:
        plant, codec, n = self.plant, self.codec, self.n_frames
        perf = time.perf_counter
        gt_write = self.gt.write
        row = None
        k = 0
        try:
            while self._stop_signal is None and (n is None or k < n):
                fields = fields_from_sensors(plant.sensors())        # sense (once per frame)
                frame = codec.encode_frame(fields)                   # encode
                self._send_frame(frame, fields)                      # send (with the streams due)
                if row is not None:                                  # the previous frame's row, written while
                    gt_write(row)                                    # the controller computes this answer
                    row = None
                controls = self._await_answer(fields.time_usec, frame)   # receive, decode
                if controls is None:
                    break
                t = perf()
                if controls is not _HELD:                            # step
                    plant.apply_setpoint(controls[3], controls[0:3])
                row = groundtruth_row(plant)
                plant.step_frame()
                self.step_wall_s += perf() - t
                k += 1
        finally:                                                     # an exception loses no row either
            if row is not None:
                gt_write(row)
            self.frames = k
        code = EXIT_OK
        if self.exit_reason == "gave_up":
            code = EXIT_GAVE_UP
        elif self._stop_signal is not None:
            self.exit_reason = "signal"
        else:
            self.exit_reason = "duration"
            self._final_frame()
        self.gt.write(groundtruth_row(plant))
        return code

    def _run_realtime(self) -> int:
        plant, codec, n = self.plant, self.codec, self.n_frames
        period = 1.0 / self.cfg.frame_rate_hz
        mono, perf = time.monotonic, time.perf_counter
        self._ring_t = [-1] * _RING
        self._ring_sent = [0.0] * _RING
        self._ring_ok = [True] * _RING
        timeout_us = int(round(self.cfg.clock.setpoint_timeout_sim_s * 1e6))
        # handshake: simulated time starts when the controller has answered frame 0 (as PX4 SITL waits for
        # its peer), so process start-up does not count as lost setpoints
        first = fields_from_sensors(plant.sensors())
        first_frame = codec.encode_frame(first)
        self._send_frame(first_frame, first)
        controls = self._await_answer(first.time_usec, first_frame)
        if controls is None:
            self.frames = 0
            self.exit_reason = self.exit_reason if self.exit_reason == "gave_up" else "signal"
            self.gt.write(groundtruth_row(plant))
            return EXIT_GAVE_UP if self.exit_reason == "gave_up" else EXIT_OK
        if controls is not _HELD:
            self._latest, self._latest_dirty = controls, True
        self._last_valid_sim_us = plant.time_us
        pending = (first, first_frame)
        t0 = mono()
        k = 0
        while self._stop_signal is None and (n is None or k < n):
            deadline = t0 + k * period
            self._serve_until(deadline)                          # receive, decode (until the frame is due)
            if self._stop_signal is not None:
                break
            now = mono()
            if now - deadline > 10 * period:                     # suspended or far behind: re-anchor, no burst
                self.clock_slips += 1
                t0 = now - k * period
            if k > 0 and not self._ring_ok[(k - 1) % _RING]:
                self.missed_frames += 1
            if pending is not None:                              # frame 0: sensed and answered in the handshake
                fields, frame = pending
                pending = None
                i = 0
                self._ring_t[i], self._ring_ok[i], self._ring_sent[i] = fields.time_usec, True, mono()
            else:
                fields = fields_from_sensors(plant.sensors())    # sense
                frame = codec.encode_frame(fields)               # encode
                i = k % _RING
                self._ring_t[i], self._ring_ok[i] = fields.time_usec, False
                self._ring_sent[i] = mono()
                self._send_frame(frame, fields)                  # send (with the streams due)
            t = perf()
            self._realtime_inputs(timeout_us)                    # step
            self.gt.write(groundtruth_row(plant))
            plant.step_frame()
            self.step_wall_s += perf() - t
            k += 1
        self.frames = k
        if self._stop_signal is not None:
            self.exit_reason = "signal"
        else:
            self.exit_reason = "duration"
            self._serve_until(t0 + k * period)
            if k > 0 and not self._ring_ok[(k - 1) % _RING]:
                self.missed_frames += 1
            self._final_frame()
        self.gt.write(groundtruth_row(plant))
        return EXIT_OK

    def _final_frame(self):
        fields = fields_from_sensors(self.plant.sensors())
        self._send_frame(self.codec.encode_frame(fields), fields)

    # -- lockstep: wait for the answer to one frame ----------------------------------------------------------------

    def _await_answer(self, time_usec: int, frame):
        """Controls of the setpoint stamped `time_usec` (or _HELD), None on stop or give-up."""
        tr = self.transport
        mono = time.monotonic
        clock = self.cfg.clock
        resend, give_up = clock.resend_after_wall_s, clock.give_up_after_wall_s
        t_sent = last_send = mono()
        next_notice = t_sent + min(1.0, 0.5 * give_up)     # first notice early enough to precede a give-up
        # First look without select() and without draining: usually the answer is already waiting (on one CPU
        # the controller ran while this process was preempted in sendto). Whatever else came along is read,
        # logged and acted on at the next look.
        batch = tr.recv(0.0)
        while True:
            if batch:
                t_rx = mono()
                answer = None
                for data, addr in batch:
                    for sp in self._handle_datagram(data, addr):
                        if answer is None and sp.time_usec == time_usec:
                            answer = sp
                        else:
                            self.ignored["stale_time"] += 1
                if answer is not None:
                    self.wait_wall_s += t_rx - t_sent
                    self.latencies.append(t_rx - t_sent)
                    if mc.controls_finite(answer.controls):
                        self.accepted += 1
                        return answer.controls
                    self.rejected_nonfinite += 1
                    return _HELD
                batch = ()
            else:
                now = mono()
                timeout = min(last_send + resend, t_sent + give_up) - now
                batch = tr.recv(timeout if timeout > 0.0 else 0.0)
                if batch:
                    continue
            if self._stop_signal is not None:
                self.wait_wall_s += mono() - t_sent
                return None
            now = mono()
            waited = now - t_sent
            if waited >= give_up:
                self.wait_wall_s += waited
                self._give_up(time_usec, waited)
                return None
            if now - last_send >= resend:
                self._send_frame(frame)
                self.resends += 1
                last_send = now
            if now >= next_notice:
                self._say(f"waiting for controller at t={time_usec * 1e-6:.3f} s (no setpoint for {waited:.1f} s)")
                self._send_all(self.codec.heartbeat(self.plant.armed), self.stream_dests)
                next_notice = now + 1.0

    def _give_up(self, time_usec: int, waited: float):
        self.exit_reason = "gave_up"
        host, port = self.ctrl_addr
        self._say(f"giving up: no setpoint from the controller (system {self.ctrl_sysid}, frames sent to "
                  f"{host}:{port}) for the frame at t={time_usec * 1e-6:.3f} s after {waited:.1f} s of wall "
                  f"time; logs flushed to {self.log_dir}; exit code {EXIT_GAVE_UP}")

    # -- realtime: serve the socket, choose the inputs -------------------------------------------------------------

    def _serve_until(self, deadline: float):
        tr = self.transport
        mono = time.monotonic
        while True:
            now = mono()
            if now >= deadline or self._stop_signal is not None:
                return
            batch = tr.recv(deadline - now)
            t_rx = mono()
            self.wait_wall_s += t_rx - now
            for data, addr in batch:
                for sp in self._handle_datagram(data, addr):
                    self._realtime_setpoint(sp, t_rx)

    def _realtime_setpoint(self, sp, t_rx: float):
        i = (sp.time_usec // self.frame_us) % _RING if self.frame_us else 0
        if self._ring_t[i] == sp.time_usec and not self._ring_ok[i]:
            self._ring_ok[i] = True
            self.latencies.append(t_rx - self._ring_sent[i])
        if not mc.controls_finite(sp.controls):
            self.rejected_nonfinite += 1
            return
        self.accepted += 1
        self._latest = sp.controls
        self._latest_dirty = True
        self._last_valid_sim_us = self.plant.time_us

    def _realtime_inputs(self, timeout_us: int):
        plant = self.plant
        silent_us = plant.time_us - self._last_valid_sim_us
        if silent_us > timeout_us:
            if not self.failsafe_active:
                self.failsafe_active = True
                self.failsafe["entries"] += 1
                if self.failsafe["first_entry_t_s"] is None:
                    self.failsafe["first_entry_t_s"] = plant.time_s
                self._say(f"failsafe at t={plant.time_s:.3f} s: no setpoint for {silent_us * 1e-6:.2f} s of "
                          f"simulated time: level-and-descend hold ({self._fs_gains.descend_m_s} m/s down), "
                          f"disarm on touchdown")
            self.failsafe["frames"] += 1
            if plant.armed:
                if on_ground(plant.state, self._fs_gains):
                    self._set_armed(False)
                    self.failsafe["touchdown_disarm_t_s"] = plant.time_s
                    self._say(f"failsafe: touched down at t={plant.time_s:.3f} s: disarmed")
                else:
                    plant.apply_physical(failsafe_inputs(plant.state, self.vehicle, self._fs_gains))
            self._latest_dirty = True                  # the controller's setpoint must be re-applied on return
            return
        if self.failsafe_active:
            self.failsafe_active = False
            self._say(f"setpoints resumed at t={plant.time_s:.3f} s: leaving failsafe")
        if self._latest_dirty and self._latest is not None:
            plant.apply_setpoint(self._latest[3], self._latest[0:3])
            self._latest_dirty = False

    # -- datagrams in ----------------------------------------------------------------------------------------------

    def _handle_datagram(self, data: bytes, addr) -> list:
        """Decode one datagram, log it, act on commands and requests; return its setpoints that pass the
        sender/group/target checks (time and finiteness are the clock's business)."""
        events = self.codec.decode(data)
        if events is None:
            self.malformed += 1
            return ()
        t_us = _wall_us()
        out = ()
        for ev in events:
            self.tlog.write(ev.raw, t_us)
            if type(ev) is mc.Setpoint:
                if ev.sysid != self.ctrl_sysid:
                    self.ignored["wrong_system"] += 1
                elif ev.group_mlx != 0:
                    self.ignored["wrong_group"] += 1
                elif ev.target_system not in (0, self.sysid):
                    self.ignored["wrong_target"] += 1
                else:
                    out = out + (ev,)
            elif type(ev) is mc.Command:
                self._on_command(ev, addr)
            elif type(ev) is mc.ParamRequest:
                self._on_param(ev, addr)
            elif type(ev) is mc.MissionRequest:
                if ev.target_system in (0, self.sysid):
                    self._reply(self.codec.mission_count(ev.sysid, ev.compid, ev.mission_type), addr)
        return out

    def _on_command(self, ev, addr):
        if ev.target_system not in (0, self.sysid):
            return
        self.commands[str(ev.command)] = self.commands.get(str(ev.command), 0) + 1
        codec = self.codec
        result = mavlink.MAV_RESULT_ACCEPTED
        extra = None
        if ev.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._set_armed(ev.params[0] >= 0.5)
        elif ev.command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra = codec.autopilot_version()
        elif ev.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            extra = self._requested_message(int(ev.params[0]) if math.isfinite(ev.params[0]) else -1)
            if extra is None:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._reply(codec.command_ack(ev.command, result, ev.sysid, ev.compid), addr)
        if extra is not None:
            self._reply(extra, addr)

    def _requested_message(self, msg_id: int):
        codec, f = self.codec, self._last_fields
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return codec.autopilot_version()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return codec.heartbeat(self.plant.armed, self._mav_state())
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            return codec.sys_status()
        if f is None:
            return None
        return {mavlink.MAVLINK_MSG_ID_ATTITUDE: codec.attitude,
                mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: codec.attitude_quaternion,
                mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: codec.local_position_ned,
                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: codec.global_position_int,
                mavlink.MAVLINK_MSG_ID_ODOMETRY: lambda fl: codec.encode_frame(fl)[1],
                mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: lambda fl: codec.encode_frame(fl)[0],
                }.get(msg_id, lambda fl: None)(f)

    def _on_param(self, ev, addr):
        if ev.target_system not in (0, self.sysid):
            return
        codec = self.codec
        if ev.kind == "list":
            for i in range(len(mc.PARAM_NAMES)):
                self._reply(codec.param_value(i), addr)
            return
        idx = ev.param_index if ev.kind == "read" and 0 <= ev.param_index < len(mc.PARAM_NAMES) \
            else codec.param_index(ev.param_id)
        if idx is not None:           # PARAM_SET on a read-only parameter: answer with its unchanged value
            self._reply(codec.param_value(idx), addr)

    def _set_armed(self, armed: bool):
        plant = self.plant
        plant.armed = armed
        if not armed:
            plant.apply_setpoint(0.0, (0.0, 0.0, 0.0))     # disarmed: zero thrust and torques now
        self._latest_dirty = True

    # -- datagrams out ---------------------------------------------------------------------------------------------

    def _send_frame(self, frame, fields=None):
        """A frame's two messages in ONE datagram to the controller (MAVLink allows several per datagram), and
        with `fields`, the stream messages due at its time appended to it: one syscall and one wake-up of the
        controller per frame. The GCS gets the same stream messages, also in one datagram. A re-send (no
        `fields`) repeats the frame only."""
        t_us = _wall_us()
        data = frame[0] + frame[1]
        streams = self._due_streams(fields) if fields is not None and fields.time_usec >= self._next_stream_us \
            else ()
        tlog = self.tlog
        if streams:
            joined = b"".join(streams)
            self.transport.send(data + joined, self.ctrl_addr)
            if self.gcs_addr is not None and self.gcs_addr != self.ctrl_addr:
                self.transport.send(joined, self.gcs_addr)
            tlog.write_pair(frame[0], frame[1], t_us)
            for m in streams:
                tlog.write(m, t_us)
        else:
            self.transport.send(data, self.ctrl_addr)
            tlog.write_pair(frame[0], frame[1], t_us)

    def _send_all(self, data: bytes, dests):
        for addr in dests:
            self.transport.send(data, addr)
        self.tlog.write(data, _wall_us())

    def _reply(self, data: bytes, addr):
        self.transport.send(data, addr)
        self.tlog.write(data, _wall_us())

    def _mav_state(self) -> int:
        if self.failsafe_active and self.plant.armed:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.plant.armed else mavlink.MAV_STATE_STANDBY

    def _stream_table(self):
        """[period_us, next_due_us, encoder(fields) -> bytes]; rate 0 disables a stream."""
        m, codec = self.cfg.mavlink, self.codec
        table = []
        for rate, enc in ((m.heartbeat_rate_hz, lambda f: codec.heartbeat(self.plant.armed, self._mav_state())),
                          (m.attitude_rate_hz, codec.attitude),
                          (m.attitude_rate_hz, codec.attitude_quaternion),
                          (m.position_rate_hz, codec.local_position_ned),
                          (m.position_rate_hz, codec.global_position_int),
                          (m.sys_status_rate_hz, lambda f: codec.sys_status())):
            if rate > 0:
                table.append([max(1, int(round(1e6 / rate))), 0, enc])
        return table

    def _due_streams(self, fields) -> list:
        """The encoded stream messages due at this simulated time (each stream's next due time advanced)."""
        self._last_fields = fields
        t = fields.time_usec
        nxt = None
        out = []
        for s in self._streams:
            if t >= s[1]:
                out.append(s[2](fields))
                s[1] += s[0]
                if s[1] <= t:                     # far behind (should not happen): no burst
                    s[1] = t + s[0]
            nxt = s[1] if nxt is None or s[1] < nxt else nxt
        self._next_stream_us = nxt if nxt is not None else 2**63
        return out

    # -- end -------------------------------------------------------------------------------------------------------

    def _say(self, text: str):
        print(f"sitl-plant: {text}", file=self.err, flush=True)

    def summary(self, code: int) -> dict:
        lat = sorted(self.latencies)
        lat_ms = {"count": len(lat)}
        if lat:
            lat_ms.update(median=1e3 * _percentile(lat, 50.0), p99=1e3 * _percentile(lat, 99.0),
                          max=1e3 * lat[-1], mean=1e3 * sum(lat) / len(lat))
        wall = getattr(self, "wall_s", 0.0)
        sim = self.plant.time_s
        cfg = self.cfg
        io_s = max(wall - self.wait_wall_s - self.step_wall_s, 0.0)
        return {
            "exit_reason": self.exit_reason,
            "exit_code": code,
            "signal": self._stop_signal if self._stop_signal not in (None, -1) else None,
            "clock": cfg.clock.mode,
            "frames": self.frames,
            "sim_time_s": sim,
            "wall_time_s": wall,
            "real_time_factor": sim / wall if wall > 0 else None,
            "wall_per_frame_ms": 1e3 * wall / self.frames if self.frames else None,
            "step_wall_s": self.step_wall_s,
            "wait_wall_s": self.wait_wall_s,
            "io_wall_s": io_s,
            "io_per_frame_ms": 1e3 * io_s / self.frames if self.frames else None,
            "groundtruth_rows": self.gt.rows,
            "setpoints": {"accepted": self.accepted, "ignored": sum(self.ignored.values()),
                          "ignored_by_reason": dict(self.ignored), "rejected_nonfinite": self.rejected_nonfinite},
            "malformed_datagrams": self.malformed,
            "resends": self.resends,
            "lockstep_wait": {"spin_wait_wall_s": self._spin_s, "answers_while_polling": getattr(self.transport, "spin_hits", 0),
                              "cpus": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None},
            "latency_ms": lat_ms,
            "missed_frames": self.missed_frames if cfg.clock.mode == "realtime" else None,
            "clock_slips": self.clock_slips,
            "failsafe": dict(self.failsafe, active_at_exit=self.failsafe_active),
            "armed_at_exit": self.plant.armed,
            "commands": self.commands,
            "tlog_messages": self.tlog.messages,
            "send_errors": self.transport.send_errors,
            "run": {"seed": cfg.seed, "wind": cfg.wind.turbulence, "coupling": cfg.coupling,
                    "frame_rate_hz": cfg.frame_rate_hz, "physics_rate_hz": cfg.physics_rate_hz,
                    "duration_s": self.opts.duration_s, "start_ned_m": list(self.opts.start_ned_m),
                    "start_yaw_deg": self.opts.start_yaw_deg, "config": self.opts.config_path,
                    "listen_port": _port(self.transport.address), "controller_address": cfg.mavlink.controller_address,
                    "gcs_address": cfg.mavlink.gcs_address, "system_id": cfg.mavlink.system_id,
                    "controller_system_id": cfg.mavlink.controller_system_id,
                    "resend_after_wall_s": cfg.clock.resend_after_wall_s,
                    "give_up_after_wall_s": cfg.clock.give_up_after_wall_s,
                    "setpoint_timeout_sim_s": cfg.clock.setpoint_timeout_sim_s},
        }

    def _close(self, code: int):
        self.gt.close()
        self.tlog.close()
        with open(self.summary_path, "w") as f:
            json.dump(self.summary(code), f, indent=2)
            f.write("\n")

    @property
    def log_paths(self) -> dict:
        return {"groundtruth": self.gt.path, "telemetry": self.tlog.path, "summary": self.summary_path}


def _port(address):
    """The listening port of a UDP address (host, port); an in-memory endpoint's name as it is."""
    return address[1] if isinstance(address, tuple) else address


def _percentile(sorted_values, q: float) -> float:
    """Linear-interpolation percentile (numpy's default) of an already sorted list."""
    n = len(sorted_values)
    if n == 1:
        return sorted_values[0]
    pos = (n - 1) * q / 100.0
    lo = int(math.floor(pos))
    hi = min(lo + 1, n - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)
