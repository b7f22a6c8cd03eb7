"""The plant's MAVLink link: datagrams in -> setpoints for the clock; telemetry frames, streams, replies out.

`PlantLink(cfg, transport, codec, tlog, vehicle, tlog_frames)` decodes a datagram, logs its messages in the tlog
(what a GCS link carries: the telemetry frames and setpoints only with tlog_frames), filters
setpoints by sender system, group and target (time and finiteness are the clock's business), answers COMMAND_LONG,
PARAM_* and MISSION_REQUEST_LIST, and sends a frame to the controller in ONE datagram with the streams due at its
simulated time (the GCS gets the streams). `vehicle` gives the link what it reports and acts on: `armed`,
`mav_state()`, `set_armed(bool)`. Protocol: docs/protocol.md.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from vehicle_interface.transport import Transport, parse_address

from . import codec as mc
from .config import PlantConfig
from .logs import TlogWriter


class PlantLink:
    def __init__(self, cfg: PlantConfig, transport: Transport, codec: mc.PlantCodec, tlog: TlogWriter, vehicle,
                 tlog_frames: bool = False):
        self.cfg, self.transport, self.codec, self.tlog, self.vehicle = cfg, transport, codec, tlog, vehicle
        self.tlog_frames = tlog_frames      # False: no HIGHRES_IMU/ODOMETRY frame, no setpoint in the tlog
        mcfg = cfg.mavlink
        self.sysid = mcfg.system_id
        self.ctrl_sysid = mcfg.controller_system_id
        self.ctrl_addr = transport.resolve(parse_address(mcfg.controller_address))
        gcs = parse_address(mcfg.gcs_address)
        self.gcs_addr = transport.resolve(gcs) if gcs is not None else None
        self.stream_dests = tuple(a for a in (self.ctrl_addr, self.gcs_addr) if a is not None)
        self._streams = self._stream_table()
        self._next_stream_us = 0
        self._last_fields = None
        self.ignored = {"wrong_system": 0, "wrong_group": 0, "wrong_target": 0, "stale_time": 0}
        self.malformed = 0
        self.commands = {}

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
        for ev in events:
            if type(ev) is mc.Setpoint:
                if frames:
                    self.tlog.write(ev.raw, t_us)
                if self._from_controller(ev):
                    out = out + (ev,)
                continue
            self.tlog.write(ev.raw, t_us)
            if type(ev) is mc.Command:
                self._on_command(ev, addr)
            elif type(ev) is mc.ParamRequest:
                self._on_param(ev, addr)
            elif type(ev) is mc.MissionRequest:
                if ev.target_system in (0, self.sysid):
                    self.reply(self.codec.mission_count(ev.sysid, ev.compid, ev.mission_type), addr)
        return out

    def _from_controller(self, sp) -> bool:
        """The setpoint is the controller's, group 0, for this vehicle (else counted by reason)."""
        if sp.sysid != self.ctrl_sysid:
            self.ignored["wrong_system"] += 1
        elif sp.group_mlx != 0:
            self.ignored["wrong_group"] += 1
        elif sp.target_system not in (0, self.sysid):
            self.ignored["wrong_target"] += 1
        else:
            return True
        return False

    def _on_command(self, ev, addr):
        if ev.target_system not in (0, self.sysid):
            return
        self.commands[str(ev.command)] = self.commands.get(str(ev.command), 0) + 1
        codec = self.codec
        result = mavlink.MAV_RESULT_ACCEPTED
        extra = None
        if ev.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.vehicle.set_armed(ev.params[0] >= 0.5)
        elif ev.command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra = codec.autopilot_version()
        elif ev.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            extra = self._requested_message(int(ev.params[0]) if math.isfinite(ev.params[0]) else -1)
            if extra is None:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self.reply(codec.command_ack(ev.command, result, ev.sysid, ev.compid), addr)
        if extra is not None:
            self.reply(extra, addr)

    def _requested_message(self, msg_id: int):
        codec, f = self.codec, self._last_fields
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return codec.autopilot_version()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return codec.heartbeat(self.vehicle.armed, self.vehicle.mav_state())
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

    def _stream_table(self):
        """[period_us, next_due_us, encoder(fields) -> bytes]; rate 0 disables a stream."""
        m, codec, vehicle = self.cfg.mavlink, self.codec, self.vehicle
        table = []
        for rate, enc in ((m.heartbeat_rate_hz, lambda f: codec.heartbeat(vehicle.armed, vehicle.mav_state())),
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
