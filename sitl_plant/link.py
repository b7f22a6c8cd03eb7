"""The plant's MAVLink link: datagrams in -> setpoints for the clock; telemetry frames, streams, replies out.

`PlantLink(cfg, transport, codec, tlog, vehicle, tlog_frames)` decodes a datagram, logs its messages in the tlog
(what a GCS link carries: the telemetry frames and setpoints only with tlog_frames), filters
setpoints by sender system, group and target (time and finiteness are the clock's business), answers COMMAND_LONG
and COMMAND_INT (arm, REQUEST_MESSAGE, SET/GET_MESSAGE_INTERVAL), PARAM_* and MISSION_REQUEST_LIST, relays the
controller's STATUSTEXT / MISSION_CURRENT / HEARTBEAT to the GCS, and sends a frame to the controller in ONE
datagram with the streams due at its simulated time (the GCS gets the streams); before the controller's first
answer `boot_streams` sends the streams of the initial state in wall time. `vehicle` gives the link what it
reports and acts on: `armed`, `mav_state()`, `set_armed(bool)`, `landed_state()` (a MAV_LANDED_STATE),
`battery()` (a codec.BatteryState or None), `heartbeat_fields()` and `sys_status_bits()` (a dialect's, None:
the generic ones), `time_us` and `autopilot` (px4/ardupilot: sitl_plant.autopilot.Autopilot, which answers commands from
the controller and `mavlink.gcs_system_ids`, SET_MODE, setpoints, PARAM_* and MISSION_*; others are DENIED). Protocol:
docs/protocol.md.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from vehicle_interface.transport import Transport, parse_address

from . import codec as mc
from . import mission_protocol as mp
from .autopilot import Ack, Text
from .config import PlantConfig
from .parameters import ParamValue
from .logs import TlogWriter


class PlantLink:
    def __init__(self, cfg: PlantConfig, transport: Transport, codec: mc.PlantCodec, tlog: TlogWriter, vehicle,
                 tlog_frames: bool = False):
        self.cfg, self.transport, self.codec, self.tlog, self.vehicle = cfg, transport, codec, tlog, vehicle
        self.tlog_frames = tlog_frames      # False: no HIGHRES_IMU/ODOMETRY frame, no setpoint in the tlog
        mcfg = cfg.mavlink
        self.sysid = mcfg.system_id
        self.ctrl_sysid = mcfg.controller_system_id
        self.commanders = frozenset((mcfg.controller_system_id, *mcfg.gcs_system_ids))   # who may command
        self.ctrl_compid = mcfg.controller_component_id
        src = parse_address(mcfg.controller_source_address)
        self.ctrl_source = transport.resolve(src) if src is not None else None   # None: pin the first valid sender
        self.ctrl_addr = transport.resolve(parse_address(mcfg.controller_address))
        gcs = parse_address(mcfg.gcs_address)
        self.gcs_addr = transport.resolve(gcs) if gcs is not None else None
        self.stream_dests = tuple(a for a in (self.ctrl_addr, self.gcs_addr) if a is not None)
        self._streams_by_id = self._stream_table()
        self._streams = []
        self._last_fields = None
        self._boot_next = None          # wall time each stream is next due while booting (msg id -> s)
        self._enable_streams(0)
        self.ignored = {"wrong_system": 0, "wrong_component": 0, "wrong_address": 0, "mavlink1": 0,
                        "wrong_group": 0, "wrong_target": 0, "stale_time": 0, "stale": 0}
        self.malformed = 0
        self.commands = {}
        self.denied = {}                # commands from a system that may not command, by sender system id
        self.received = {}              # offboard setpoints (SET_ATTITUDE_TARGET ...) and SET_MODE, by name
        self.relayed = {}               # the controller's messages forwarded to the GCS, by name

    def recv(self, timeout_s: float) -> list:
        return self.transport.recv(timeout_s)

    # -- datagrams in ----------------------------------------------------------------------------------------------

    def handle_datagram(self, data: bytes, addr) -> tuple:
        """Decode one datagram, log it, act on commands and requests; return its setpoints that pass the
        sender/group/target checks (time and finiteness are the clock's business)."""
        events = self.codec.decode(data)
        if events is None:
            self.malformed += 1
            return ()
        t_us = self.tlog.now_us()
        out = ()
        frames = self.tlog_frames
        autopilot = getattr(self.vehicle, "autopilot", None)
        for ev in events:
            if type(ev) is mc.Setpoint:
                if frames:
                    self.tlog.write(ev.raw, t_us)
                if self._from_controller(ev, addr):
                    out = out + (ev,)
                continue
            self.tlog.write(ev.raw, t_us)
            if autopilot is not None and type(ev) in _AUTOPILOT_RECORDS:
                if self._to_autopilot(autopilot, ev, addr):
                    continue
            out = out + self._handle(ev, addr)
        return out

    def _handle(self, ev, addr) -> tuple:
        """The link's own handling of one record (the generic dialect's, and what the autopilot leaves)."""
        kind = type(ev)
        if kind is mc.Command:
            self._on_command(ev, addr)
        elif kind is mc.ParamRequest:
            self._on_param(ev, addr)
        elif kind is mc.MissionRequest:
            if ev.target_system in (0, self.sysid):
                self.reply(self.codec.mission_count(ev.sysid, ev.compid, ev.mission_type), addr)
        elif kind in mc.RELAYED_RECORDS:
            self._relay(ev)
        elif kind in mc.SETPOINT_RECORDS or kind is mc.SetMode:
            if ev.target_system not in (0, self.sysid):
                self.ignored["wrong_target"] += 1
                return ()
            name = _NAMES[kind]
            self.received[name] = self.received.get(name, 0) + 1
            if kind is not mc.SetMode:
                return (ev,)
        return ()

    def _to_autopilot(self, autopilot, ev, addr) -> bool:
        """The px4 / ardupilot dialects: the autopilot answers (True), or leaves the record to the link."""
        if getattr(ev, "target_system", 0) not in (0, self.sysid):
            self.ignored["wrong_target"] += 1
            return True
        if type(ev) in mc.SETPOINT_RECORDS or type(ev) is mc.SetMode:
            name = _NAMES[type(ev)]
            self.received[name] = self.received.get(name, 0) + 1
            if ev.sysid not in self.commanders:
                self.ignored["wrong_system"] += 1
                return True
            if type(ev) in mc.SETPOINT_RECORDS and ev.raw and not mc.is_mavlink2(ev.raw):
                self.ignored["mavlink1"] += 1
                return True
        if type(ev) in _WRITES or (type(ev) is mc.ParamRequest and ev.kind == "set"):
            if ev.sysid not in self.commanders:   # a parameter or the mission changed by a stranger: ignored
                self.denied[str(ev.sysid)] = self.denied.get(str(ev.sysid), 0) + 1
                return True
        if type(ev) is mc.Command:
            self.commands[str(ev.command)] = self.commands.get(str(ev.command), 0) + 1
            if self._deny(ev, addr):
                return True
        out = autopilot.on_event(ev, self.vehicle.time_us)
        if out is None:
            if type(ev) is mc.Command:           # counted above: the link's own answers, not counted again
                self.commands[str(ev.command)] -= 1
            return False
        self.send_out(out, addr)
        return True

    def _deny(self, ev, addr) -> bool:
        """A command from a system that is neither the controller nor a GCS: DENIED, counted (True)."""
        if ev.sysid in self.commanders:
            return False
        self.denied[str(ev.sysid)] = self.denied.get(str(ev.sysid), 0) + 1
        self.reply(self.codec.command_ack(ev.command, mavlink.MAV_RESULT_DENIED, ev.sysid, ev.compid), addr)
        return True

    def send_out(self, out, addr=None):
        """The autopilot's records as bytes: replies to `addr` (None: every destination), STATUSTEXT and mission
        progress to every destination."""
        codec = self.codec
        for rec in out:
            kind = type(rec)
            if kind is Text:
                for m in codec.statustexts(rec.text, rec.severity):
                    self.broadcast(m)
            elif kind is mp.MissionCurrent or kind is mp.MissionItemReached:
                self.broadcast(mc.encode_mission(codec, rec))
            else:
                data = codec.command_ack(*rec) if kind is Ack else mc.encode_param_value(codec, rec) \
                    if kind is ParamValue else mc.encode_mission(codec, rec)
                if addr is None:
                    self.broadcast(data)
                else:
                    self.reply(data, addr)

    def broadcast(self, data: bytes):
        for a in self.stream_dests:
            self.transport.send(data, a)
        self.tlog.write(data, self.tlog.now_us())

    def _relay(self, ev):
        """The controller's STATUSTEXT / MISSION_CURRENT / HEARTBEAT to the GCS, bytes unchanged."""
        gcs = self.gcs_addr
        if ev.sysid != self.ctrl_sysid or gcs is None or gcs == self.ctrl_addr:
            return
        self.transport.send(ev.raw, gcs)
        name = _NAMES[type(ev)]
        self.relayed[name] = self.relayed.get(name, 0) + 1

    def _from_controller(self, sp, addr) -> bool:
        """The setpoint is the pinned controller's (a MAVLink 2 frame from its system AND component id, from
        the configured source address or else the first that sent a valid setpoint), group 0, for this vehicle
        (else counted by reason)."""
        ignored = self.ignored
        if not mc.is_mavlink2(sp.raw):
            ignored["mavlink1"] += 1
        elif sp.sysid != self.ctrl_sysid:
            ignored["wrong_system"] += 1
        elif sp.compid != self.ctrl_compid:
            ignored["wrong_component"] += 1
        elif self.ctrl_source is not None and addr != self.ctrl_source:
            ignored["wrong_address"] += 1
        elif sp.group_mlx != 0:
            ignored["wrong_group"] += 1
        elif sp.target_system not in (0, self.sysid):
            ignored["wrong_target"] += 1
        else:
            if self.ctrl_source is None:
                self.ctrl_source = addr
            return True
        return False

    def _on_command(self, ev, addr):
        if ev.target_system not in (0, self.sysid):
            return
        self.commands[str(ev.command)] = self.commands.get(str(ev.command), 0) + 1
        if self._deny(ev, addr):
            return
        codec = self.codec
        result = mavlink.MAV_RESULT_ACCEPTED
        extra = None
        if ev.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.vehicle.set_armed(ev.params[0] >= 0.5)
        elif ev.command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra = codec.autopilot_version()
        elif ev.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            extra = self._requested_message(_msg_id(ev.params[0]))
            if extra is None:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        elif ev.command == mavlink.MAV_CMD_GET_HOME_POSITION:
            extra = self._requested_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        elif ev.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self.set_message_interval(_msg_id(ev.params[0]), ev.params[1])
        elif ev.command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _msg_id(ev.params[0])
            if 0 <= msg_id <= 0xFFFF:                    # MESSAGE_INTERVAL.message_id is a uint16
                extra = codec.message_interval(msg_id, self.message_interval_us(msg_id))
            else:
                result = mavlink.MAV_RESULT_DENIED
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self.reply(codec.command_ack(ev.command, result, ev.sysid, ev.compid), addr)
        if extra is not None:
            self.reply(extra, addr)

    def _requested_message(self, msg_id: int):
        """The message `msg_id` now (MAV_CMD_REQUEST_MESSAGE), or None if the plant cannot send it."""
        codec, f = self.codec, self._last_fields
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return codec.autopilot_version()
        stream = self._streams_by_id.get(msg_id)
        if f is None and msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return codec.home_position()
        if f is None:
            return None
        if stream is not None:
            return stream[2](f)
        return {mavlink.MAVLINK_MSG_ID_ODOMETRY: lambda fl: codec.encode_frame(fl)[1],
                mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: lambda fl: codec.encode_frame(fl)[0],
                }.get(msg_id, lambda fl: None)(f)

    # -- stream rates (MAV_CMD_SET_MESSAGE_INTERVAL: global, for every destination, as PX4's per-link streams
    #    are set for the link that asked and this plant has one stream set) -------------------------------------

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        """interval_us > 0: that period; 0: the configured default; -1: disabled. A MAV_RESULT."""
        stream = self._streams_by_id.get(msg_id)
        if stream is None:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1) or interval_us > 2**31 - 1:
            return mavlink.MAV_RESULT_DENIED              # MESSAGE_INTERVAL.interval_us is an int32
        stream[0] = stream[4] if interval_us == 0 else 0 if interval_us == -1 else max(1, int(round(interval_us)))
        now = self._last_fields.time_usec if self._last_fields is not None else 0
        self._enable_streams(now)
        return mavlink.MAV_RESULT_ACCEPTED

    def message_interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's interval_us: the period, -1 disabled, 0 not a stream of this plant."""
        stream = self._streams_by_id.get(msg_id)
        if stream is None:
            return 0
        return stream[0] if stream[0] > 0 else -1

    def _enable_streams(self, now_us: int):
        """The enabled streams (period > 0), the changed ones due now; the next due time."""
        self._streams = [s for s in self._streams_by_id.values() if s[0] > 0]
        for s in self._streams:
            if s[1] > now_us + s[0]:
                s[1] = now_us
        self._next_stream_us = min((s[1] for s in self._streams), default=2**63)
        if self._boot_next is not None:
            self._boot_next = {}

    def _on_param(self, ev, addr):
        if ev.target_system not in (0, self.sysid):
            return
        codec = self.codec
        if ev.kind == "list":
            for i in range(len(mc.PARAM_NAMES)):
                self.reply(codec.param_value(i), addr)
            return
        idx = ev.param_index if ev.kind == "read" and 0 <= ev.param_index < len(mc.PARAM_NAMES) \
            else codec.param_index(ev.param_id)
        if idx is not None:           # PARAM_SET on a read-only parameter: answer with its unchanged value
            self.reply(codec.param_value(idx), addr)

    # -- datagrams out ---------------------------------------------------------------------------------------------

    def send_frame(self, frame, fields=None):
        """A frame's two messages in ONE datagram to the controller (MAVLink allows several per datagram), and
        with `fields`, the stream messages due at its time appended to it: one syscall and one wake-up of the
        controller per frame. The GCS gets the same stream messages, also in one datagram. A re-send (no
        `fields`) repeats the frame only. The tlog gets the streams, the frame only with tlog_frames."""
        t_us = self.tlog.now_us()
        data = frame[0] + frame[1]
        streams = self._due_streams(fields) if fields is not None and fields.time_usec >= self._next_stream_us \
            else ()
        tlog = self.tlog
        if streams:
            joined = b"".join(streams)
            self.transport.send(data + joined, self.ctrl_addr)
            if self.gcs_addr is not None and self.gcs_addr != self.ctrl_addr:
                self.transport.send(joined, self.gcs_addr)
            if self.tlog_frames:
                tlog.write_pair(frame[0], frame[1], t_us)
            for m in streams:
                tlog.write(m, t_us)
        else:
            self.transport.send(data, self.ctrl_addr)
            if self.tlog_frames:
                tlog.write_pair(frame[0], frame[1], t_us)

    def send_heartbeat(self):
        """A HEARTBEAT (armed state only) to the controller and the GCS: keeps a GCS's link while waiting."""
        data = self.codec.heartbeat(self.vehicle.armed)
        for addr in self.stream_dests:
            self.transport.send(data, addr)
        self.tlog.write(data, self.tlog.now_us())

    def send_end_of_run(self, text: str):
        """STATUSTEXT `text` + HEARTBEAT MAV_STATE_POWEROFF, one datagram to the controller and the GCS: the
        plant stops now."""
        text_msg, heartbeat = self.codec.end_of_run(text, self.vehicle.armed)
        for addr in self.stream_dests:
            self.transport.send(text_msg + heartbeat, addr)
        self.tlog.write_pair(text_msg, heartbeat, self.tlog.now_us())

    def reply(self, data: bytes, addr):
        self.transport.send(data, addr)
        self.tlog.write(data, self.tlog.now_us())

    def _stream_table(self) -> dict:
        """msg id -> [period_us (0: disabled), next_due_us, encoder(fields) -> bytes | None, msg id,
        configured period_us]; rate 0 disables a stream; an encoder's None (no battery) sends nothing."""
        m, codec, vehicle = self.cfg.mavlink, self.codec, self.vehicle
        ids = mavlink
        table = {}
        for msg_id, rate, enc in (
                (ids.MAVLINK_MSG_ID_HEARTBEAT, m.heartbeat_rate_hz, self._heartbeat),
                (ids.MAVLINK_MSG_ID_ATTITUDE, m.attitude_rate_hz, codec.attitude),
                (ids.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, m.attitude_rate_hz, codec.attitude_quaternion),
                (ids.MAVLINK_MSG_ID_LOCAL_POSITION_NED, m.position_rate_hz, codec.local_position_ned),
                (ids.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, m.position_rate_hz, codec.global_position_int),
                (ids.MAVLINK_MSG_ID_SYS_STATUS, m.sys_status_rate_hz,
                 self._sys_status),
                (ids.MAVLINK_MSG_ID_GPS_RAW_INT, m.gps_rate_hz, codec.gps_raw_int),
                (ids.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, m.extended_sys_state_rate_hz,
                 lambda f: codec.extended_sys_state(vehicle.landed_state())),
                (ids.MAVLINK_MSG_ID_HOME_POSITION, m.home_position_rate_hz,
                 lambda f: codec.home_position(f.time_usec)),
                (ids.MAVLINK_MSG_ID_BATTERY_STATUS, m.battery_status_rate_hz, self._battery_status)):
            period = max(1, int(round(1e6 / rate))) if rate > 0 else 0
            table[msg_id] = [period, 0, enc, msg_id, period]
        return table

    def _heartbeat(self, _fields):
        hb = self.vehicle.heartbeat_fields()          # a dialect's HEARTBEAT, or None: the generic one
        v = self.vehicle
        return self.codec.heartbeat(v.armed, v.mav_state()) if hb is None else self.codec.heartbeat_of(hb)

    def _sys_status(self, _fields):
        bits, b = self.vehicle.sys_status_bits(), self.vehicle.battery()
        return self.codec.sys_status_battery(True, b) if bits is None else self.codec.sys_status_bits(*bits, b)

    def _battery_status(self, _fields):
        b = self.vehicle.battery()
        return self.codec.battery_status(b) if b is not None else None

    def boot_streams(self, now_s: float) -> float:
        """Before the controller's first answer: the streams due at wall time `now_s` (monotonic seconds) of
        the last frame's (initial, frozen) state, one datagram per destination; the wall time the next is
        due. The first of each goes out one period after the call that starts the schedule (the frame-0
        datagram carried them)."""
        f = self._last_fields
        if f is None or not self._streams:
            return math.inf
        nxt = self._boot_next
        if nxt is None:
            nxt = self._boot_next = {}
        due = []
        first = math.inf
        for s in self._streams:
            period_s = s[0] * 1e-6
            t = nxt.get(s[3])
            if t is None:
                t = now_s + period_s
            elif now_s >= t:
                due.append(s)
                t = t + period_s if t + period_s > now_s else now_s + period_s      # no burst after a stall
            nxt[s[3]] = t
            first = t if t < first else first
        out = [m for m in (s[2](f) for s in due) if m is not None]
        if out:
            joined = b"".join(out)
            for addr in self.stream_dests:
                self.transport.send(joined, addr)
            t_us = self.tlog.now_us()
            for m in out:
                self.tlog.write(m, t_us)
        return first

    def _due_streams(self, fields) -> list:
        """The encoded stream messages due at this simulated time (each stream's next due time advanced)."""
        self._last_fields = fields
        t = fields.time_usec
        nxt = None
        out = []
        for s in self._streams:
            if t >= s[1]:
                m = s[2](fields)
                if m is not None:
                    out.append(m)
                s[1] += s[0]
                if s[1] <= t:                     # far behind (should not happen): no burst
                    s[1] = t + s[0]
            nxt = s[1] if nxt is None or s[1] < nxt else nxt
        self._next_stream_us = nxt if nxt is not None else 2**63
        return out


_NAMES = {mc.SetAttitudeTarget: "SET_ATTITUDE_TARGET", mc.SetPositionTargetLocal: "SET_POSITION_TARGET_LOCAL_NED",
          mc.SetMode: "SET_MODE", mc.StatusText: "STATUSTEXT", mc.MissionCurrent: "MISSION_CURRENT",
          mc.Heartbeat: "HEARTBEAT"}


_AUTOPILOT_RECORDS = frozenset((mc.Command, mc.SetMode, mc.ParamRequest, mc.MissionRequest, *mc.SETPOINT_RECORDS,
                                mp.MissionCount, mp.MissionRequestItem, mp.MissionItemMsg, mp.MissionAck,
                                mp.MissionClearAll, mp.MissionSetCurrent))


_WRITES = (mp.MissionCount, mp.MissionItemMsg, mp.MissionClearAll, mp.MissionSetCurrent)   # change the plan


def _msg_id(param: float) -> int:
    """A command's message-id parameter as an int (-1 if not a finite number)."""
    return int(param) if math.isfinite(param) else -1
