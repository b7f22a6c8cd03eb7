"""MAVLink 2 (common dialect) encoding and decoding: the one place on the controller side that touches bytes.

One `MavlinkCodec` per link, built on `pymavlink.dialects.v20.common.MAVLink(file=None, ...)` (never
`mavutil`: no process-wide state, no polling).

Decoding is per datagram and returns `(msg_id, src_system, src_component, message)` tuples (message None
for ids outside the codec's `wanted` set: checked, not unpacked). The per-frame
messages (`FAST_MESSAGES`: HIGHRES_IMU, ODOMETRY) take a fast path: header, CRC (with the message's
CRC_EXTRA, via pymavlink's own C CRC, fastcrc) and payload (zero-extended, as MAVLink 2 truncates trailing
zeros) checked and unpacked with pymavlink's own struct format into a light record with pymavlink's field
names (arrays as tuples); about 3 us instead of pymavlink's 10-17 us per message. Everything else (other
messages, signed packets, MAVLink 1, junk) goes through pymavlink's parser, reset before each datagram so a
truncated or corrupt datagram cannot swallow the next. Anything that does not parse is counted in
`malformed` and dropped.

Encoding reuses one pre-built message object per periodic outgoing type, so the per-frame cost is setting
a few attributes and one `pack`.
"""
from __future__ import annotations

import operator
import struct
from collections import namedtuple

from pymavlink.dialects.v20 import common as mavlink2

try:                                            # pymavlink's optional C CRC; without it: pymavlink only
    from fastcrc.crc16 import mcrf4xx as _crc16
except ImportError:                             # pragma: no cover - depends on the installation
    _crc16 = None

# Names the rest of the package uses, so that nothing else needs to import pymavlink's dialect.
MSG_ID_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_ODOMETRY = mavlink2.MAVLINK_MSG_ID_ODOMETRY
MSG_ID_HIGHRES_IMU = mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU
SEVERITY_WARNING = mavlink2.MAV_SEVERITY_WARNING
SEVERITY_INFO = mavlink2.MAV_SEVERITY_INFO
MISSION_STATE_ACTIVE = mavlink2.MISSION_STATE_ACTIVE
MISSION_STATE_COMPLETE = mavlink2.MISSION_STATE_COMPLETE
COMP_ID_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
COMP_ID_ONBOARD_COMPUTER = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
STATUSTEXT_MAX_CHARS = 50

FAST_MESSAGES = (mavlink2.MAVLink_highres_imu_message, mavlink2.MAVLink_odometry_message)

_MARKER_V2 = mavlink2.PROTOCOL_MARKER_V2
_HEADER_V2 = 10
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
_HEADER_LEN_V1 = mavlink2.HEADER_LEN_V1
_BadData = mavlink2.MAVLink_bad_data
_CRC = struct.Struct("<H")
_HEAD_V2 = struct.Struct("<BBBBBBBHB")
_ACT = mavlink2.MAVLink_set_actuator_control_target_message
assert _ACT.ordered_fieldnames == ["time_usec", "controls", "group_mlx", "target_system", "target_component"]
_ACT_PAYLOAD = _ACT.unpacker
_ACT_ID = _ACT.id
_ACT_CRC_EXTRA = bytes((_ACT.crc_extra,))


class _FastSpec:
    """How to turn one message type's payload into a record: pymavlink's struct, CRC_EXTRA and field order."""

    def __init__(self, cls):
        self.crc_extra = cls.crc_extra
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        self.pad = bytes(self.size)
        slots, i = {}, 0
        for name, n in zip(cls.ordered_fieldnames, cls.lengths):
            slots[name] = i if n == 1 else slice(i, i + n)
            i += n
        self.record = namedtuple(cls.msgname, cls.fieldnames)
        self.slots = tuple(slots[name] for name in cls.fieldnames)
        # arrays, or a declaration order unlike the wire's (sorted by size): pick the fields out of the flat tuple
        self.arrays = self.slots != tuple(range(len(self.slots)))
        self._fields_of = operator.itemgetter(*self.slots)      # flat unpacked tuple -> the record's fields

    def decode(self, payload):
        if len(payload) < self.size:
            payload = bytes(payload) + self.pad[len(payload):]
        elif len(payload) > self.size:          # extension fields newer than our dialect
            payload = payload[:self.size]
        flat = self.unpack(payload)
        return _tuple_new(self.record, self._fields_of(flat) if self.arrays else flat)


_tuple_new = tuple.__new__                      # what namedtuple._make does, without its bound-method lookup
_FAST = {cls.id: _FastSpec(cls) for cls in FAST_MESSAGES} if _crc16 is not None else {}
_MAP = mavlink2.mavlink_map


class MavlinkCodec:
    """Bytes <-> messages for one endpoint identity (srcSystem, srcComponent)."""

    def __init__(self, system_id: int, component_id: int, wanted=None):
        """`wanted`: message ids to decode; others (CRC-checked like every message) come back with message
        None, which saves pymavlink's 10-20 us on each stream message a link ignores. None: decode all."""
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.wanted = None if wanted is None else frozenset(wanted)
        self.mav.robust_parsing = True          # bad bytes come back as MAVLink_bad_data, not exceptions
        self.malformed = 0                      # datagrams with anything that did not parse
        self.decoded = 0                        # messages decoded
        self._heartbeat = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE, 3)
        self._actuators = mavlink2.MAVLink_set_actuator_control_target_message(0, 0, 0, 0, [0.0] * 8)
        self._mission_current = mavlink2.MAVLink_mission_current_message(0, 0, MISSION_STATE_ACTIVE, 0)

    # -- decoding ------------------------------------------------------------------------------------------
    def decode(self, datagram: bytes) -> list:
        """[(msg_id, src_system, src_component, message)] of one datagram. A datagram with any unparseable
        part counts once as malformed; the messages before it are still returned."""
        out = []
        i, n = 0, len(datagram)
        fast = _FAST
        while i < n:
            if datagram[i] != _MARKER_V2 or n - i < _HEADER_V2 + 2:
                return self._slow(datagram[i:], out)
            plen, incompat = datagram[i + 1], datagram[i + 2]
            end = i + _HEADER_V2 + plen + 2 + (_SIGNATURE_LEN if incompat & _SIGNED else 0)
            if end > n:
                self.malformed += 1             # truncated
                return out
            msg_id = datagram[i + 7] | (datagram[i + 8] << 8) | (datagram[i + 9] << 16)
            spec = fast.get(msg_id)
            if spec is None and not incompat and self.wanted is not None and msg_id not in self.wanted \
                    and _crc16 is not None:
                if not self._check_only(datagram, i, plen, msg_id, out):
                    return out
                i = end
                continue
            if spec is None or incompat:
                if not self._slow_one(datagram[i:end], out):
                    return out
                i = end
                continue
            body_end = i + _HEADER_V2 + plen
            crc = _crc16(bytes((spec.crc_extra,)), _crc16(datagram[i + 1:body_end], 0xFFFF))
            if crc != _CRC.unpack_from(datagram, body_end)[0]:
                self.malformed += 1
                return out
            try:
                msg = spec.decode(datagram[i + _HEADER_V2:body_end])
            except struct.error:                # pragma: no cover - lengths are checked above
                self.malformed += 1
                return out
            out.append((msg_id, datagram[i + 5], datagram[i + 6], msg))
            self.decoded += 1
            i = end
        return out

    def _check_only(self, datagram, i: int, plen: int, msg_id: int, out: list) -> bool:
        """An unwanted message: CRC checked (with its CRC_EXTRA), not unpacked."""
        cls = _MAP.get(msg_id)
        body_end = i + _HEADER_V2 + plen
        if cls is None:                         # not in the dialect: cannot be checked, pass it on as unknown
            out.append((msg_id, datagram[i + 5], datagram[i + 6], None))
            self.decoded += 1
            return True
        crc = _crc16(bytes((cls.crc_extra,)), _crc16(datagram[i + 1:body_end], 0xFFFF))
        if crc != _CRC.unpack_from(datagram, body_end)[0]:
            self.malformed += 1
            return False
        out.append((msg_id, datagram[i + 5], datagram[i + 6], None))
        self.decoded += 1
        return True

    def _reset_parser(self):
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = _HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def _slow_one(self, packet: bytes, out: list) -> bool:
        """One complete MAVLink 2 packet through pymavlink; False (counted) if it does not decode."""
        try:
            msg = self.mav.decode(bytearray(packet))
        except Exception:                       # MAVError, struct.error, ...: never let bytes kill the loop
            self.malformed += 1
            return False
        hdr = msg.get_header()
        out.append((hdr.msgId, hdr.srcSystem, hdr.srcComponent, msg))
        self.decoded += 1
        return True

    def _slow(self, data: bytes, out: list) -> list:
        """The rest of a datagram through pymavlink's stream parser (MAVLink 1, junk, anything odd)."""
        self._reset_parser()
        bad = False
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:
            msgs, bad = [], True
        if self.mav.buf_len() > 0:              # a truncated message left in the parser
            bad = True
        for msg in msgs:
            if isinstance(msg, _BadData):
                bad = True
                continue
            hdr = msg.get_header()
            out.append((hdr.msgId, hdr.srcSystem, hdr.srcComponent, msg))
            self.decoded += 1
        if bad or not msgs:
            self.malformed += 1
        self._reset_parser()
        return out

    # -- encoding ------------------------------------------------------------------------------------------
    def _pack(self, msg) -> bytes:
        mav = self.mav
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF          # what MAVLink.send would do; we own the socket, not pymavlink
        return data

    def heartbeat(self) -> bytes:
        return self._pack(self._heartbeat)

    def actuator_control_target(self, time_usec: int, group: int, target_system: int, target_component: int,
                                controls) -> bytes:
        """SET_ACTUATOR_CONTROL_TARGET, byte for byte what pymavlink packs (a test checks), in ~2 us."""
        mav = self.mav
        if _crc16 is None or mav.signing.sign_outgoing:
            m = self._actuators
            m.time_usec, m.group_mlx = time_usec, group
            m.target_system, m.target_component = target_system, target_component
            m.controls = controls
            return self._pack(m)
        payload = _ACT_PAYLOAD.pack(time_usec, *controls, group, target_system, target_component)
        payload = payload.rstrip(b"\0") or payload[:1]      # MAVLink 2 trailing-zero truncation
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        head = _HEAD_V2.pack(_MARKER_V2, len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent,
                             _ACT_ID & 0xFFFF, _ACT_ID >> 16)
        body = head + payload
        return body + _CRC.pack(_crc16(_ACT_CRC_EXTRA, _crc16(body[1:], 0xFFFF)))

    def mission_current(self, seq: int, total: int, state: int = MISSION_STATE_ACTIVE) -> bytes:
        m = self._mission_current
        m.seq, m.total, m.mission_state = seq, total, state
        return self._pack(m)

    def statustext(self, text: str, severity: int) -> bytes:
        # rare: a fresh object (pymavlink packs a private raw copy of char fields)
        raw = text.encode("ascii", "replace")[:STATUSTEXT_MAX_CHARS]
        return self._pack(mavlink2.MAVLink_statustext_message(severity, raw, 0, 0))
