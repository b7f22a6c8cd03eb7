"""`sitl-plant --physics-for ardupilot-json`: the plant (rigid_body fidelity, Dryden wind, IMU noise) as the
physics of a real ArduCopter SITL (`arducopter --model JSON:127.0.0.1`), in lockstep. A thin loop around
sitl_plant.ardupilot_json (the codec and the PWM map) and PlantSim.

Per servo packet: a new frame_count -> rotor thrusts from the PWMs, the ground-truth row of t_k (inputs over
[t_k, t_k+1)), one frame of 1 / frame_rate, sense, reply one JSON line to the sender, write the row; the same
frame_count again (ArduPilot resends every second while it waits) -> the same reply again, no step; a datagram
that is not a servo packet -> counted, reported (the first few, one line each), ignored. No packet within
give_up_after_wall_s after the first -> exit 3. The physics rate is the first packet's frame_rate times the
smallest whole number of steps that reaches the config's physics_rate_hz. Logs: groundtruth.csv.gz (the
plant's own format, scored as every flight), summary.json (frames, rates, counts), status. Spec:
docs/protocol.md, "ArduPilot JSON physics".
"""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

from vehicle_interface.logformat import JsonFile, flush_every_frames

from . import ardupilot_json as apj
from .crash import crash_reason
from .groundtruth import groundtruth_row
from .logs import GROUNDTRUTH_FILE, STATUS_FILE, GroundTruthLog, StatusFile
from .plant import PlantSim
from .process import EXIT_CRASHED, EXIT_GAVE_UP, EXIT_OK, RunOptions, start_state
from .telemetry import fields_from_sensors

EXIT_USAGE = 2
POLL_S = 0.2            # the longest wait in recv: how late a stop signal or a duration end is seen


def physics_config(cfg, frame_rate_hz: int):
    """The PlantConfig the JSON physics runs: rigid_body, frames at ArduPilot's frame_rate, physics at
    ceil(physics_rate_hz / frame_rate) steps per frame."""
    steps = max(1, math.ceil(cfg.physics_rate_hz / frame_rate_hz - 1e-9))
    return replace(cfg, fidelity="rigid_body", frame_rate_hz=float(frame_rate_hz),
                   physics_rate_hz=float(frame_rate_hz * steps))


class StartError(ValueError):
    """The first packet's frame rate does not fit the config (the rigid body's step limit): exit 2."""


class JsonPhysicsProcess:
    """One run. `run()` returns the exit code (0 signal or duration, 3 gave up, 4 crashed)."""

    def __init__(self, cfg, vehicle, opts: RunOptions, transport, err=None):
        self.cfg, self.vehicle, self.opts, self.transport = cfg, vehicle, opts, transport
        self.jcfg: apj.ArduPilotJsonConfig = cfg.ardupilot_json
        self.err = err if err is not None else sys.stderr
        self.t_max_n = vehicle.rotors.max_rotor_thrust_n if vehicle.rotors is not None else None
        if self.t_max_n is None:
            raise ValueError(f"--physics-for ardupilot-json needs the rigid_body fidelity: a 'rotors:' section in "
                             f"the vehicle file (vehicle {vehicle.name!r} has none)")
        replace(cfg, fidelity="rigid_body").validate()
        self.log_dir = Path(opts.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.gt = GroundTruthLog(self.log_dir / GROUNDTRUTH_FILE)
        self.status = StatusFile(self.log_dir / STATUS_FILE)
        self.summary_file = JsonFile(self.log_dir / "summary.json", indent=2)
        self.plant = None                 # made at the first packet (its frame_rate sets the step)
        self.frame_rate_hz = None
        self.counts = apj.FrameCounts()
        self.malformed = 0
        self.messages = 0
        self.last_count = None
        self.last_reply = None
        self.sender = None
        self.crash = None
        self.exit_reason = "running"
        self._stop = None
        self.first_wall = self.last_wall = None
        self.wall_s = 0.0
        self.frame_rate_changes = 0

    # -- per packet -----------------------------------------------------------------------------------------------

    def handle(self, data: bytes, source) -> bytes | None:
        """One datagram: the reply to send back (None: nothing, a malformed datagram)."""
        try:
            pkt = apj.decode_servo_packet(data)
        except apj.PacketError as exc:
            self.malformed += 1
            self._note(f"ignored a datagram from {_host_port(source)}: {exc} (malformed: {self.malformed})")
            return None
        if self.plant is None:
            self._start(pkt)
        elif pkt.frame_rate_hz != self.frame_rate_hz:
            self.frame_rate_changes += 1
            self._note(f"frame {pkt.frame_count}: frame_rate {pkt.frame_rate_hz} Hz, the physics keeps its "
                       f"{self.frame_rate_hz} Hz step (ArduPilot follows the reply's timestamps)")
        kind = apj.classify_frame(self.last_count, pkt.frame_count)
        if kind == "repeat":
            self.counts.repeated += 1
            return self.last_reply
        if kind == "restart":
            self.counts.restarts += 1
            self._note(f"frame_count went back from {self.last_count} to {pkt.frame_count}: ArduPilot restarted; "
                       f"the physics carries on from its state at t={self.plant.time_s:.3f} s")
        elif self.last_count is not None:
            self.counts.skipped += pkt.frame_count - self.last_count - 1
        self.last_count = pkt.frame_count
        self.last_reply = self._step(pkt.pwm_us)
        return self.last_reply

    def _start(self, pkt: apj.ServoPacket):
        self.frame_rate_hz = pkt.frame_rate_hz
        cfg = physics_config(self.cfg, pkt.frame_rate_hz)
        start = start_state(self.opts.start_ned_m, self.opts.start_yaw_deg)
        try:
            self.plant = PlantSim(cfg, self.vehicle, start, cfg.seed)
        except ValueError as exc:
            raise StartError(f"ArduPilot's frame_rate {pkt.frame_rate_hz} Hz: {exc}") from None
        self.n_frames = None if self.opts.duration_s is None else int(round(self.opts.duration_s * pkt.frame_rate_hz))
        self.flush_every = flush_every_frames(pkt.frame_rate_hz)
        self._say(f"ArduPilot's first servo packet from {_host_port(self.sender)}: frame_rate {pkt.frame_rate_hz} "
                  f"Hz, physics {cfg.physics_rate_hz:g} Hz ({cfg.physics_steps_per_frame} step(s) per frame)")

    def _step(self, pwm_us) -> bytes:
        plant = self.plant
        plant.apply_rotor_thrusts(apj.rotor_thrusts_n(pwm_us, self.jcfg, self.t_max_n))
        row = groundtruth_row(plant)
        plant.step_frame()
        self.counts.stepped += 1
        reply = apj.sensor_line(plant.time_s, fields_from_sensors(plant.sensors()))
        self._row = row
        return reply

    def _note(self, text: str):
        """A one-line report, the first max_messages of them (the counts are in summary.json)."""
        self.messages += 1
        if self.messages <= self.jcfg.max_messages:
            self._say(text + ("" if self.messages < self.jcfg.max_messages else "; further reports only counted"))

    # -- loop -----------------------------------------------------------------------------------------------------

    def request_stop(self, signum=None, _frame=None):
        self._stop = signum if signum is not None else -1

    def run(self) -> int:
        old = {}
        if threading.current_thread() is threading.main_thread():
            old = {s: signal.signal(s, self.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        t0 = time.monotonic()
        code = EXIT_OK
        try:
            self._say(f"waiting for ArduPilot's servo packets on UDP {_host_port(self.transport.address)} "
                      f"(arducopter --model JSON:127.0.0.1)")
            code = self._loop()
        except StartError as exc:
            self.exit_reason = f"error: {exc}"
            self._say(f"{exc}; exit code {EXIT_USAGE}")
            code = EXIT_USAGE
        except BaseException as exc:
            self.exit_reason = f"error: {type(exc).__name__}: {exc}"
            raise
        finally:
            self.wall_s = time.monotonic() - t0
            self._close(code)
            for s, h in old.items():
                signal.signal(s, h)
        return code

    def _loop(self) -> int:
        recv, send, mono = self.transport.recv, self.transport.send, time.monotonic
        self._row = None
        next_flush = None
        while self._stop is None:
            got = recv(POLL_S)
            now = mono()
            if not got:
                if self.last_wall is not None and now - self.last_wall > self.jcfg.give_up_after_wall_s:
                    self.exit_reason = "gave_up"
                    self._say(f"no servo packet for {self.jcfg.give_up_after_wall_s:g} s: ArduPilot stopped; "
                              f"exit code {EXIT_GAVE_UP}")
                    return EXIT_GAVE_UP
                continue
            data, source = got[0]
            self.sender = source
            reply = self.handle(data, source)
            if reply is None:
                continue
            send(reply, source)
            self.last_wall = now
            if self.first_wall is None:
                self.first_wall, next_flush = now, self.flush_every
            if self._row is not None:
                self.gt.write(self._row)
                self._row = None
            k = self.counts.stepped
            if k >= next_flush:
                next_flush += self.flush_every
                self.gt.flush()
                self.status.write(self.plant.time_s, now - self.first_wall)
            if self._crashed():
                self.exit_reason = "crashed"
                self._say(f"CRASHED at t={self.crash[0]:.3f} s: {self.crash[1]}; exit code {EXIT_CRASHED}")
                return EXIT_CRASHED
            if self.n_frames is not None and k >= self.n_frames:
                self.exit_reason = "duration"
                return EXIT_OK
        self.exit_reason = "signal"
        return EXIT_OK

    def _crashed(self) -> bool:
        plant, c = self.plant, self.cfg.crash
        reason = crash_reason(plant.state, plant.touchdowns, c.box, c.max_tilt_deg)
        if reason is not None:
            self.crash = (plant.time_s, reason)
        return reason is not None

    # -- end ------------------------------------------------------------------------------------------------------

    def summary(self, code) -> dict:
        plant = self.plant
        active = (self.last_wall - self.first_wall) if self.first_wall is not None else 0.0
        n = self.counts.stepped
        return {
            "complete": code is not None,
            "exit_reason": self.exit_reason,
            "exit_code": code,
            "physics_for": "ardupilot-json",
            "crash": {"t_s": self.crash[0], "reason": self.crash[1]} if self.crash else None,
            "frame_rate_hz": self.frame_rate_hz,
            "physics_rate_hz": plant.cfg.physics_rate_hz if plant else None,
            "frames": {"stepped": n, "repeated": self.counts.repeated, "skipped": self.counts.skipped,
                       "restarts": self.counts.restarts, "frame_rate_changes": self.frame_rate_changes},
            "malformed_datagrams": self.malformed,
            "sim_time_s": plant.time_s if plant else 0.0,
            "wall_time_s": self.wall_s,
            "lockstep_wall_s": active,
            "frames_per_wall_s": (n - 1) / active if active > 0 else None,
            "real_time_factor": (plant.time_s / active) if plant and active > 0 else None,
            "groundtruth_rows": self.gt.rows,
            "touchdowns": [td.as_dict() for td in plant.touchdowns] if plant else [],
            "landed_at_exit": plant.landed if plant else True,
            "listen": _host_port(self.transport.address),
            "ardupilot_json": {k: getattr(self.jcfg, k) for k in ("pwm_min_us", "pwm_max_us", "spin_min",
                                                                   "spin_max", "thrust_expo")},
            "run": {"seed": self.cfg.seed, "wind": self.cfg.wind.turbulence, "vehicle": self.vehicle.name,
                    "start_ned_m": list(self.opts.start_ned_m), "start_yaw_deg": self.opts.start_yaw_deg,
                    "duration_s": self.opts.duration_s, "config": self.opts.config_path},
        }

    def _close(self, code):
        if self._row is not None:
            self.gt.write(self._row)
        if self.plant is not None:
            self.gt.write(groundtruth_row(self.plant))
            self.status.write(self.plant.time_s, self.wall_s)
        self.gt.close()
        self.status.close()
        self.summary_file.write(self.summary(code))

    def _say(self, text: str):
        print(f"sitl-plant: {text}", file=self.err, flush=True)

    @property
    def log_paths(self) -> dict:
        return {"groundtruth": self.gt.path, "summary": Path(self.summary_file.path)}


def _host_port(addr) -> str:
    return f"{addr[0]}:{addr[1]}" if isinstance(addr, tuple) else str(addr)
