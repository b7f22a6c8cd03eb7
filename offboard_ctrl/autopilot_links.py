"""Links to a real autopilot: PX4 in OFFBOARD (`Px4OffboardLink`) and ArduCopter in GUIDED_NOGPS
(`ArduPilotGuidedLink`), both `VehicleLink`s (offboard_ctrl.links) the controller loop flies unchanged.

In: the autopilot's telemetry -> `Measurement`. Sources (whichever the firmware streams; `source`):
"local_position": ATTITUDE_QUATERNION (attitude, body rates; it stamps the measurement) + the newest
LOCAL_POSITION_NED (position, velocity) + the newest IMU (HIGHRES_IMU in m/s^2, or SCALED_IMU / RAW_IMU in mG:
ArduPilot fills both in mG); "odometry": ODOMETRY (stamps it) + the newest IMU (ATTITUDE_QUATERNION and
LOCAL_POSITION_NED are then not used). A measurement is made only when the stamping message is newer than the last
one (never a re-send), every part has arrived, and no part is older than `stale_after_s` before the stamp
(TelemetryPlan.stale_after_s: STALE_PERIODS periods of the slowest part's rate; else it is counted in
`stale_frames` and dropped, so a stream that stops ends in the loop's telemetry-loss exit, never in a position or
an IMU sample flown as new); `poll` hands on only the newest. Time base: the autopilot's time_boot_ms / time_usec. Before `begin_mission` measurements carry
the autopilot's own time and local NED; after it, mission time (0 at the switch) and the mission's frame: the
autopilot's local NED shifted so the point where it switched is the mission's start point (a translation;
heading is the autopilot's).

Out: `send_setpoint(time_usec, thrust_n, torque_flu_nm)` -> SET_ATTITUDE_TARGET through the target's
`SetpointPath` (body rates + thrust, or attitude + thrust), stamped with the measurement's autopilot time_boot_ms,
only while commanding. The safety envelope checks every setpoint: a breach or a non-finite value stops
commanding and sets `exit` (EXIT_ENVELOPE, the reason): the runner hands the vehicle back (hold, then land).
HEARTBEAT: mode and armed tracked; while commanding, a mode other than the offboard one (a pilot, a GCS or the
autopilot's own failsafe) stops commanding AT ONCE (before any further setpoint) and sets `exit`
(EXIT_MODE_TAKEN): never switched back. The mode is known from the HEARTBEAT: the handshake asks for it at 10 Hz
(ArduCopter and the plant's dialects stream it so; PX4 refuses and keeps 1 Hz, so there a take-over is seen up
to 1 s late, while PX4 itself already ignores the setpoints). No HEARTBEAT for max(link_loss_s,
HEARTBEAT_LOSS_S), or a transport whose peer closed or whose device failed, in any phase: `lost`, `exit`
(EXIT_DEAD_PEER); telemetry silence for link_loss_s is the loop's own peer timeout (exit 3 too). COMMAND_ACK,
PARAM_VALUE and STATUSTEXT become handshake events (`take_events`).

The autopilot is pinned as SitlActuatorLink pins its vehicle: its address (given, or learnt from its first
HEARTBEAT) and system + component id (given, or that HEARTBEAT's); anything else is counted in `ignored` and
dropped, and so is a datagram that does not parse (codec.malformed). Messages of the firmware's own dialect
(outside common.xml) are stepped over and counted (`other_dialect_messages`). Encoding and decoding: offboard_ctrl.codec.
"""
from __future__ import annotations

import collections
import math
import time
from typing import NamedTuple

from vehicle_interface.autopilot_modes import arducopter_mode_name, px4_mode_name
from vehicle_interface.signing import signing_stats
from vehicle_interface.transport import Transport

from . import codec as c
from .handshake import ARDUPILOT, PX4, AutopilotProfile, CommandAck, ParamValue, StatusText
from .links import _address_text
from .envelope import non_finite
from .imu_filter import AccelFilterState
from .measurement import Measurement

EXIT_DEAD_PEER = 3               # as the loop's own dead-peer exit (offboard_ctrl.process)
EXIT_MODE_TAKEN = 6              # a pilot / GCS / failsafe took the vehicle: we stopped commanding
EXIT_ENVELOPE = 7                # an envelope breach or NaN: handed back to the autopilot
MG_TO_M_S2 = 9.80665e-3
HEARTBEAT_LOSS_S = 3.5           # three missed 1 Hz HEARTBEATs and a half
STALE_PERIODS = 5                # a part older than this many of its periods before the stamp is stale
DEFAULT_STALE_AFTER_S = 0.1      # a link made without a target's rates: STALE_PERIODS at 50 Hz

_WANTED = (c.MSG_ID_HEARTBEAT, c.MSG_ID_ATTITUDE_QUATERNION, c.MSG_ID_LOCAL_POSITION_NED, c.MSG_ID_ODOMETRY,
           c.MSG_ID_HIGHRES_IMU, c.MSG_ID_SCALED_IMU, c.MSG_ID_RAW_IMU, c.MSG_ID_COMMAND_ACK, c.MSG_ID_PARAM_VALUE,
           c.MSG_ID_EXTENDED_SYS_STATE, c.MSG_ID_STATUSTEXT)
SOURCES = {"local_position": (c.MSG_ID_ATTITUDE_QUATERNION, c.MSG_ID_LOCAL_POSITION_NED),
           "odometry": (c.MSG_ID_ODOMETRY,)}


class AutopilotLink:
    """Common part of the two links (module docstring); `profile` says which firmware."""

    profile: AutopilotProfile = PX4
    DRAIN_LIMIT = 256
    RATE_WINDOW_S = 1.0

    def __init__(self, transport: Transport, setpoint_path, make_envelope, imu_message: int, source="local_position",
                 system_id: int = 2, component_id: int = c.COMP_ID_ONBOARD_COMPUTER, target_system=None,
                 target_component=None, vehicle_address=None, link_loss_s: float = 2.0, clock=time.monotonic,
                 accel_filter=None, stale_after_s: float = DEFAULT_STALE_AFTER_S):
        """`setpoint_path.convert(meas, thrust_n, torque_flu_nm)` -> AutopilotSetpoint; `make_envelope(centre_ned_m)`
        -> an envelope whose `check(meas, setpoint)` gives a breach reason or None (offboard_ctrl.envelope);
        `accel_filter`: an offboard_ctrl.imu_filter.AccelFilter run on every IMU sample (None: f unfiltered);
        `stale_after_s`: the oldest a position or IMU part may be before the stamp (TelemetryPlan.stale_after_s)."""
        if source not in SOURCES:
            raise ValueError(f"telemetry source must be one of {', '.join(SOURCES)}, got {source!r}")
        self.transport, self.path, self.make_envelope = transport, setpoint_path, make_envelope
        self.source, self.imu_message = source, imu_message
        self.codec = c.MavlinkCodec(system_id, component_id, wanted=_WANTED, skip_unknown=True)
        self.target_system, self.target_component = target_system, target_component
        self.vehicle_address = vehicle_address
        self.pinned_address = transport.resolve(vehicle_address) if vehicle_address is not None else None
        self.link_loss_s, self.clock = link_loss_s, clock
        self._stale_after_us = stale_after_s * 1e6
        # PX4 refuses a faster HEARTBEAT (measured: SET_MESSAGE_INTERVAL FAILED): 1 Hz, so three missed ones
        self.heartbeat_loss_s = max(link_loss_s, HEARTBEAT_LOSS_S)
        self.ignored = {"wrong_address": 0, "wrong_system": 0, "wrong_component": 0, "not_an_autopilot": 0,
                        "before_heartbeat": 0}
        self.datagrams = self.telemetry_messages = self.superseded_frames = self.setpoints_sent = 0
        self.stale_frames = 0                       # stamps dropped: a part older than stale_after_s
        self.hold_not_finite = 0                    # hold setpoints not sent: NaN or inf
        self.vehicle_armed = None
        self.vehicle_ended = None
        self.mode = self.custom_mode = self.landed_state = None
        self.heartbeat_seen = False
        self.last_heartbeat_at = None
        self.exit = None                            # (exit code, reason) once the loop must stop
        self.lost = None                            # why the link is lost (any phase): a closed peer, no HEARTBEAT
        self.commanding = False                     # sending the controller's setpoints (the mission)
        self.streaming = False                      # sending hold setpoints (before the switch)
        self.envelope = None
        self._events = []
        self._pos = self._att = self._imu = None
        self.accel_filter = accel_filter
        self._accel_state = AccelFilterState()
        self._thrust_n = None                       # the collective thrust last commanded (N)
        self._last_stamp_us = -1
        self._ready = None                          # the newest complete measurement, raw (autopilot frame)
        self.newest = None                          # the newest measurement handed on, raw
        self._rate_times = collections.deque()
        self._t0_us = None                          # mission frame: autopilot time at the switch
        self._offset_ned = (0.0, 0.0, 0.0)

    # -- in ------------------------------------------------------------------------------------------------
    @property
    def foreign_messages(self) -> int:
        return sum(self.ignored.values())

    def mode_name(self, custom_mode: int) -> str:
        return px4_mode_name(custom_mode) if self.profile.name == "px4" else arducopter_mode_name(custom_mode)

    def _pin(self, src, comp, msg, addr) -> bool:
        """True if the message is the pinned autopilot's; pins it at its first HEARTBEAT if not configured."""
        if self.target_system is None:
            if msg is None:
                self.ignored["before_heartbeat"] += 1
                return False
            if msg.autopilot == c.MAV_AUTOPILOT_INVALID:
                self.ignored["not_an_autopilot"] += 1
                return False
            self.target_system = src
        if src != self.target_system:
            self.ignored["wrong_system"] += 1
            return False
        if self.target_component is None:
            if msg is None or msg.autopilot == c.MAV_AUTOPILOT_INVALID:
                self.ignored["before_heartbeat" if msg is None else "not_an_autopilot"] += 1
                return False
            self.target_component = comp
        if comp != self.target_component:
            self.ignored["wrong_component"] += 1
            return False
        if self.pinned_address is None:
            self.vehicle_address = self.pinned_address = addr
        return True

    def on_datagram(self, data: bytes, addr) -> None:
        self.datagrams += 1
        if self.pinned_address is not None and addr != self.pinned_address:
            self.ignored["wrong_address"] += 1
            return
        for mid, src, comp, msg in self.codec.decode(data):
            if not self._pin(src, comp, msg if mid == c.MSG_ID_HEARTBEAT else None, addr) or msg is None:
                continue
            self.telemetry_messages += 1
            handler = self._HANDLERS.get(mid)
            if handler is not None:
                handler(self, msg)

    def _on_heartbeat(self, m) -> None:
        self.heartbeat_seen = True
        self.last_heartbeat_at = self.clock()
        self.vehicle_armed = bool(m.base_mode & c.MODE_FLAG_ARMED)
        self.custom_mode = m.custom_mode
        self.mode = self.mode_name(m.custom_mode)
        if self.commanding and self.mode != self.profile.offboard_mode:
            self._stop(EXIT_MODE_TAKEN, f"the autopilot is in {self.mode} now (a pilot, a GCS or its failsafe "
                                        f"switched it): stopped commanding, the vehicle is the autopilot's")
        if m.system_status in c.MAV_STATES_ENDED:
            self.vehicle_ended = f"HEARTBEAT system_status {m.system_status}"

    def _on_attitude(self, m) -> None:
        if self.source != "local_position":
            return
        self._att = (m.time_boot_ms * 1000, (m.q1, m.q2, m.q3, m.q4), (m.rollspeed, m.pitchspeed, m.yawspeed))
        self._assemble(self._att[0])

    def _on_local_position(self, m) -> None:
        if self.source != "local_position":
            return
        self._pos = (m.time_boot_ms * 1000, (m.x, m.y, m.z), (m.vx, m.vy, m.vz))

    def _on_odometry(self, m) -> None:
        if self.source != "odometry":
            return
        self._pos = (m.time_usec, (m.x, m.y, m.z), (m.vx, m.vy, m.vz))
        self._att = (m.time_usec, tuple(m.q), (m.rollspeed, m.pitchspeed, m.yawspeed))
        self._assemble(m.time_usec)

    def _on_highres_imu(self, m) -> None:
        self._take_imu(m.time_usec, (m.xacc, m.yacc, m.zacc))

    def _on_scaled_imu(self, m) -> None:
        self._take_imu(m.time_boot_ms * 1000, (m.xacc * MG_TO_M_S2, m.yacc * MG_TO_M_S2, m.zacc * MG_TO_M_S2))

    def _take_imu(self, stamp_us: int, f_frd) -> None:
        """Each IMU sample through the accelerometer filter (at the IMU's own rate and time stamps)."""
        if self.accel_filter is not None:
            self._accel_state, f_frd = self.accel_filter.step(self._accel_state, f_frd, stamp_us, self._thrust_n)
        self._imu = (stamp_us, f_frd)

    def _assemble(self, stamp_us: int) -> None:
        if stamp_us <= self._last_stamp_us or self._pos is None or self._imu is None:
            return
        self._last_stamp_us = stamp_us
        if stamp_us - self._pos[0] > self._stale_after_us or stamp_us - self._imu[0] > self._stale_after_us:
            self.stale_frames += 1
            return
        _, q, w = self._att
        _, pos, vel = self._pos
        if self._ready is not None:
            self.superseded_frames += 1
        self._ready = Measurement(stamp_us, pos, vel, q, w, self._imu[1])

    def _on_ack(self, m) -> None:
        self._events.append(CommandAck(m.command, m.result, c.MAV_RESULT_NAMES.get(m.result, str(m.result))))

    def _on_param(self, m) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        self._events.append(ParamValue(name.rstrip("\0"), c.param_value(m.param_value, m.param_type,
                                                                         self.profile.bytewise_params), m.param_type))

    def _on_sys_state(self, m) -> None:
        self.landed_state = m.landed_state

    def _on_text(self, m) -> None:
        text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
        self._events.append(StatusText(m.severity, text.rstrip("\0")))

    _HANDLERS = {c.MSG_ID_HEARTBEAT: _on_heartbeat, c.MSG_ID_ATTITUDE_QUATERNION: _on_attitude,
                 c.MSG_ID_LOCAL_POSITION_NED: _on_local_position, c.MSG_ID_ODOMETRY: _on_odometry,
                 c.MSG_ID_HIGHRES_IMU: _on_highres_imu, c.MSG_ID_SCALED_IMU: _on_scaled_imu,
                 c.MSG_ID_RAW_IMU: _on_scaled_imu, c.MSG_ID_COMMAND_ACK: _on_ack, c.MSG_ID_PARAM_VALUE: _on_param,
                 c.MSG_ID_EXTENDED_SYS_STATE: _on_sys_state, c.MSG_ID_STATUSTEXT: _on_text}

    def take_events(self) -> list:
        events, self._events = self._events, []
        return events

    def poll(self, timeout_s: float) -> list[Measurement]:
        """The newest complete measurement received (waiting at most timeout_s, then draining what is queued),
        in the mission frame once the mission began; [] if none is new."""
        batch = self.transport.recv(timeout_s)
        if batch:
            batch += self.transport.recv_pending(self.DRAIN_LIMIT)
        for data, addr in batch:
            self.on_datagram(data, addr)
        now = self.clock()
        self._check_alive(now)
        meas, self._ready = self._ready, None
        if meas is None:
            return []
        self.newest = meas
        times = self._rate_times
        times.append(now)
        while times and now - times[0] > self.RATE_WINDOW_S:
            times.popleft()
        return [self.to_mission(meas)] if self._t0_us is not None else [meas]

    def _check_alive(self, now: float) -> None:
        """In every phase (handshake, mission, hand-back): a transport whose peer closed or whose device failed
        (`closed_by_peer`), or no HEARTBEAT for heartbeat_loss_s after the first, is a lost link: `lost` and
        `exit` (EXIT_DEAD_PEER) are set, commanding stops (telemetry silence for link_loss_s is the loop's own
        peer timeout)."""
        if self.lost is not None:
            return
        if getattr(self.transport, "closed_by_peer", False):
            self.lost = f"autopilot link lost: {self.transport.address} closed by the peer or failed"
        elif self.last_heartbeat_at is not None and now - self.last_heartbeat_at > self.heartbeat_loss_s:
            self.lost = f"autopilot link lost: no HEARTBEAT for {self.heartbeat_loss_s:g} s"
        else:
            return
        self._stop(EXIT_DEAD_PEER, self.lost + ("; stopped commanding (its own offboard-loss failsafe takes over)"
                                                if self.commanding else ""))

    def missing_parts(self) -> str:
        """'' when every part of a measurement has arrived, else which have not (for the handshake's report)."""
        parts = (("ATTITUDE_QUATERNION" if self.source == "local_position" else "ODOMETRY", self._att),
                 ("LOCAL_POSITION_NED" if self.source == "local_position" else "ODOMETRY", self._pos),
                 ("an IMU message", self._imu))
        missing = sorted({name for name, got in parts if got is None})
        return f"none yet of {', '.join(missing)}" if missing else ""

    def telemetry_hz(self) -> float | None:
        """Complete measurements per second over the last RATE_WINDOW_S (None before the first)."""
        if not self._rate_times:
            return None
        if self.clock() - self._rate_times[-1] > self.RATE_WINDOW_S:
            return 0.0
        return len(self._rate_times) / self.RATE_WINDOW_S

    # -- the mission frame ---------------------------------------------------------------------------------
    def begin_mission(self, start_ned_m, takeoff_ned_m) -> None:
        """From the newest measurement on: mission time 0 and the mission's start point here; the envelope's
        box around the takeoff point (autopilot NED) shifted likewise; commanding on."""
        m = self.newest
        self._t0_us = m.time_usec
        self._offset_ned = tuple(s - p for s, p in zip(start_ned_m, m.pos_ned_m))
        self.envelope = self.make_envelope(tuple(t + o for t, o in zip(takeoff_ned_m, self._offset_ned)))
        self.streaming = False
        self.commanding = True

    def mission_frame(self) -> dict | None:
        """How the mission frame was made, for scoring another record of the flight (a ground truth) against
        the mission: {'start_time_s': the autopilot's clock at the switch, 'shift_ned_m': added to its local
        NED}; None before the switch."""
        if self._t0_us is None:
            return None
        return {"start_time_s": self._t0_us * 1e-6, "shift_ned_m": list(self._offset_ned)}

    def to_mission(self, m: Measurement) -> Measurement:
        o = self._offset_ned
        p = m.pos_ned_m
        return Measurement(m.time_usec - self._t0_us, (p[0] + o[0], p[1] + o[1], p[2] + o[2]), m.vel_ned_m_s,
                           m.q_wxyz, m.omega_frd_rad_s, m.specific_force_frd_m_s2)

    # -- out -----------------------------------------------------------------------------------------------
    def _send(self, data: bytes) -> bool:
        if self.vehicle_address is None:
            return False
        self.transport.send(data, self.vehicle_address)
        return True

    def _stop(self, code: int, reason: str) -> None:
        self.commanding = self.streaming = False
        if self.exit is None:
            self.exit = (code, reason)

    def _send_attitude_target(self, sp, stamp_us: int) -> None:
        self.setpoints_sent += 1
        self._send(self.codec.set_attitude_target(stamp_us // 1000, self.target_system, self.target_component,
                                                  sp.type_mask, sp.q_wxyz, sp.body_rates_frd_rad_s, sp.thrust_01))

    def send_setpoint(self, time_usec: int, thrust_n: float, torque_flu_nm) -> tuple:
        """The controller's setpoint for the newest measurement, through the setpoint path and the envelope;
        returns (roll, pitch, yaw rate setpoint rad/s FRD, thrust 0..1) for the log (NaN: nothing sent)."""
        raw = self.newest
        if not self.commanding or raw is None:
            return (math.nan,) * 4
        try:
            sp = self.path.convert(raw, thrust_n, torque_flu_nm)
            reason = self.envelope.check(self.to_mission(raw), sp)
        except (ValueError, ArithmeticError) as exc:
            sp, reason = None, f"non-finite setpoint ({exc})"
        if reason is not None:
            self._stop(EXIT_ENVELOPE, f"safety envelope: {reason}; handing the vehicle back to the autopilot")
            return (math.nan,) * 4
        self._send_attitude_target(sp, raw.time_usec)
        self._thrust_n = thrust_n
        return (*sp.body_rates_frd_rad_s, sp.thrust_01)

    def send_hold_setpoint(self, hover_thrust_n: float) -> bool:
        """Before the switch: a hold setpoint (SetpointPath.hold: zero body rates or level at the measured yaw,
        hover thrust) for the newest measurement (PX4 wants setpoints streaming before it accepts OFFBOARD, and
        flies the last one until the controller's first); not sent (False, counted in `hold_not_finite`) if the
        envelope's NaN check fails."""
        raw = self.newest
        if not self.streaming or raw is None:
            return False
        sp = self.path.hold(raw, hover_thrust_n)
        if non_finite(raw, sp) is not None:
            self.hold_not_finite += 1
            return False
        self._send_attitude_target(sp, raw.time_usec)
        self._thrust_n = hover_thrust_n
        return True

    def send_action(self, kind: str, args: tuple) -> None:
        """A handshake.Send: 'command', 'param_read', 'param_set'."""
        ts, tc = self.target_system, self.target_component
        if kind == "command":
            self._send(self.codec.command_long(ts, tc, *args))
        elif kind == "param_read":
            self._send(self.codec.param_request_read(ts, tc, *args))
        elif kind == "param_set":
            self._send(self.codec.param_set(ts, tc, *args, self.profile.bytewise_params))
        else:
            raise ValueError(f"unknown handshake message kind {kind!r}")

    def send_status(self, text: str, severity: int) -> None:
        self._send(self.codec.statustext(text, severity))

    def send_mission_current(self, seq: int, total: int, state: int = c.MISSION_STATE_ACTIVE) -> None:
        """Not sent to an autopilot: MISSION_CURRENT is its own mission's (it would confuse a GCS)."""

    def send_heartbeat(self) -> bool:
        return self._send(self.codec.heartbeat())

    def stats(self) -> dict:
        return {"datagrams": self.datagrams, "malformed_datagrams": self.codec.malformed,
                "rejected_datagrams": dict(self.codec.rejected), "telemetry_messages": self.telemetry_messages,
                "other_dialect_messages": self.codec.unknown,
                "foreign_messages": self.foreign_messages, "ignored_by_reason": dict(self.ignored),
                "superseded_frames": self.superseded_frames, "stale_frames": self.stale_frames,
                "setpoints_sent": self.setpoints_sent,
                "autopilot": self.profile.name, "mode": self.mode, "telemetry_source": self.source,
                "vehicle_address": _address_text(self.pinned_address), "signing": signing_stats(self.transport)}

    def close(self) -> None:
        self.transport.close()


class Px4OffboardLink(AutopilotLink):
    """PX4 in OFFBOARD: SET_ATTITUDE_TARGET (body rates + thrust, or q + thrust); telemetry ATTITUDE_QUATERNION +
    LOCAL_POSITION_NED + HIGHRES_IMU (what its onboard link streams)."""
    profile = PX4

    def __init__(self, transport, setpoint_path, make_envelope, **kw):
        kw.setdefault("imu_message", c.MSG_ID_HIGHRES_IMU)
        super().__init__(transport, setpoint_path, make_envelope, **kw)


class ArduPilotGuidedLink(AutopilotLink):
    """ArduCopter in GUIDED_NOGPS with GUID_OPTIONS = 8 (thrust is thrust); telemetry ATTITUDE_QUATERNION +
    LOCAL_POSITION_NED + SCALED_IMU (HIGHRES_IMU taken too where it streams)."""
    profile = ARDUPILOT

    def __init__(self, transport, setpoint_path, make_envelope, **kw):
        kw.setdefault("imu_message", c.MSG_ID_SCALED_IMU)
        super().__init__(transport, setpoint_path, make_envelope, **kw)


LINKS = {"px4": Px4OffboardLink, "ardupilot": ArduPilotGuidedLink}


class TelemetryPlan(NamedTuple):
    """What a target's telemetry section asks for: the measurement source, the IMU message, the rates to request
    ({message id: Hz}), the message that stamps each measurement (its rate is the control rate), and how old
    (s) a part may be before the stamp: STALE_PERIODS periods of the slowest other part."""
    source: str
    imu_message: int
    rates_hz: dict
    rate_message: int
    stale_after_s: float = DEFAULT_STALE_AFTER_S


TELEMETRY_KEYS = {c.MSG_ID_LOCAL_POSITION_NED: "local_position_ned_hz",      # TelemetryConfig's field of each
                  c.MSG_ID_ATTITUDE_QUATERNION: "attitude_quaternion_hz", c.MSG_ID_HIGHRES_IMU: "highres_imu_hz",
                  c.MSG_ID_SCALED_IMU: "scaled_imu_hz", c.MSG_ID_ODOMETRY: "odometry_hz"}
_NEEDED_FOR = {c.MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION stamps each measurement (or stream ODOMETRY: "
                                             "odometry_hz > 0 with attitude_quaternion_hz 0)",
               c.MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED gives each measurement's position and velocity",
               c.MSG_ID_SCALED_IMU: "an IMU message gives the specific force (scaled_imu_hz or highres_imu_hz)"}


def telemetry_plan(telemetry) -> TelemetryPlan:
    """From offboard_ctrl.targets.TelemetryConfig (0 Hz: not requested): ODOMETRY if it is asked for and
    ATTITUDE_QUATERNION is not, else ATTITUDE_QUATERNION + LOCAL_POSITION_NED; HIGHRES_IMU if asked for, else
    SCALED_IMU. ValueError '<field>: must be > 0: why' if a part of the measurement is not asked for."""
    rates = {m: getattr(telemetry, key) for m, key in TELEMETRY_KEYS.items()}
    source = "odometry" if rates[c.MSG_ID_ODOMETRY] > 0 and rates[c.MSG_ID_ATTITUDE_QUATERNION] <= 0 \
        else "local_position"
    imu = c.MSG_ID_HIGHRES_IMU if rates[c.MSG_ID_HIGHRES_IMU] > 0 else c.MSG_ID_SCALED_IMU
    parts = SOURCES[source] + (imu,)
    for m in parts:
        if not rates[m] > 0:
            raise ValueError(f"{TELEMETRY_KEYS[m]}: must be > 0: {_NEEDED_FOR[m]}")
    stale_after_s = STALE_PERIODS / min(rates[m] for m in parts[1:])
    return TelemetryPlan(source, imu, {m: hz for m, hz in rates.items() if hz > 0}, parts[0], stale_after_s)
