"""MAVLink 2 fast path over any pymavlink message class, byte for byte what pymavlink packs and unpacks.

`FastMessage(cls).pack(mav, *values)`: values in cls.ordered_fieldnames order (arrays flattened) -> one unsigned
MAVLink 2 packet (payload struct, trailing zeros cut to one byte, header, CRC-16/MCRF4XX + CRC_EXTRA, mav.seq
advanced). `Mavlink2Decoder.decode(datagram)` -> ([(msg_id, src_system, src_component, msg, raw)], ok): MAVLink 2
messages of its fast set (signed or not: signatures are vehicle_interface.signing's business, before decoding)
come back as records with pymavlink's field names (truncated payloads zero-extended); anything else (MAVLink 1,
junk, unknown ids) goes through pymavlink's parser, reset per datagram, unless `strict` (MAVLink 2 only: junk
rejected at its first byte). ok is False if any part did not parse. Without pymavlink's C CRC (`crc16` None) pymavlink does it all.
"""
from __future__ import annotations

import operator
import struct
from collections import namedtuple

from pymavlink.dialects.v20 import common as mavlink

crc16 = getattr(mavlink, "mcrf4xx", None)   # pymavlink's own fastcrc CRC-16/MCRF4XX; None: not installed

HEADER_LEN = 10
MAX_PACKET_LEN = 280                        # MAVLink 2: 10 header + 255 payload + 2 CRC + 13 signature
MAX_MESSAGES_PER_DATAGRAM = 10              # a plant frame with all its streams is 8
MAX_DATAGRAM_BYTES = MAX_PACKET_LEN * MAX_MESSAGES_PER_DATAGRAM
_CRC = struct.Struct("<H")
_HEAD = struct.Struct("<BBBBBBBHB")
_MARKER = mavlink.PROTOCOL_MARKER_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_BadData = mavlink.MAVLink_bad_data
_MAP = mavlink.mavlink_map
_tuple_new = tuple.__new__                  # what namedtuple._make does, without its bound-method lookup


def fast_packing(mav) -> bool:
    """True if FastMessage.pack applies to this MAVLink object (C CRC present, no signing)."""
    return crc16 is not None and not mav.signing.sign_outgoing


def crc_ok(data, start: int, body_end: int, crc_extra: int) -> bool:
    """The packet data[start:body_end + 2] carries the right CRC (over bytes start+1..body_end, plus CRC_EXTRA)."""
    return crc16(bytes((crc_extra,)), crc16(data[start + 1:body_end], 0xFFFF)) == _CRC.unpack_from(data, body_end)[0]


def reset_parser(mav) -> None:
    """Forget any partial packet in pymavlink's stream parser (datagrams are self-contained)."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


class FastMessage:
    """One message type: pack as MAVLink_message.pack does, unpack a payload into a record (arrays as tuples)."""

    def __init__(self, cls, fieldnames=None):
        if fieldnames is not None and list(cls.ordered_fieldnames) != list(fieldnames):
            raise ValueError(f"{cls.msgname}: wire order is {cls.ordered_fieldnames}, not {list(fieldnames)}")
        self.cls = cls
        self.msg_id = cls.id
        self.crc_extra = cls.crc_extra
        self._extra = bytes((cls.crc_extra,))
        self._pack = cls.unpacker.pack
        self._unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        self._pad = bytes(self.size)
        slots, i = {}, 0
        for name, n in zip(cls.ordered_fieldnames, cls.lengths):
            slots[name] = i if n == 1 else slice(i, i + n)
            i += n
        self.record = record = namedtuple(cls.msgname, cls.fieldnames)
        picks = tuple(slots[name] for name in cls.fieldnames)
        # arrays, or a declaration order unlike the wire's (sorted by size): pick the fields out of the flat tuple
        fields_of = operator.itemgetter(*picks) if picks != tuple(range(len(picks))) else None
        size, pad, unpack = self.size, self._pad, self._unpack

        def unpack_payload(payload):
            """A record of the payload: zero-extended if truncated, cut if longer (extensions newer than the
            dialect)."""
            if len(payload) != size:
                payload = (bytes(payload) + pad)[:size]
            flat = unpack(payload)
            return _tuple_new(record, flat if fields_of is None else fields_of(flat))
        self.unpack = unpack_payload

    def pack(self, mav, *values) -> bytes:
        payload = self._pack(*values)
        payload = payload.rstrip(b"\0") or payload[:1]
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        mid = self.msg_id
        body = _HEAD.pack(_MARKER, len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent, mid & 0xFFFF,
                          mid >> 16) + payload
        return body + _CRC.pack(crc16(self._extra, crc16(body[1:], 0xFFFF)))


class Mavlink2Decoder:
    """Datagrams -> messages for one pymavlink MAVLink object (its parser is used for the slow path)."""

    def __init__(self, mav, fast=(), wanted=None, raw=True, strict=False, skip_unknown=False):
        """`fast`: FastMessage of the per-frame types; `wanted`: None (decode all) or the ids to decode: others
        are CRC-checked and returned with msg None (ids outside the dialect unchecked, also None); `raw` False:
        4-tuples without the message's bytes; `strict`: MAVLink 2 only, no byte-by-byte resynchronisation (a
        datagram over MAX_DATAGRAM_BYTES, or a part that does not start with the MAVLink 2 marker, is rejected
        at once: O(1) for junk); `skip_unknown` (with strict and `wanted`): a message whose id is outside this
        (common) dialect is stepped over by its header's length and counted in `unknown` instead of ending the
        datagram (a real autopilot packs its own dialect's messages, PX4 development.xml or ArduPilot's
        ardupilotmega.xml, into the same datagrams as the telemetry)."""
        self.strict = strict
        self.skip_unknown = skip_unknown
        self.unknown = 0
        self.mav = mav
        mav.robust_parsing = True               # bad bytes come back as MAVLink_bad_data, not exceptions
        self.fast = {f.msg_id: (f._extra, f.unpack) for f in fast}
        self.wanted = None if wanted is None else frozenset(wanted)
        self.raw = raw

    def decode(self, datagram) -> tuple:
        """([(msg_id, src_system, src_component, msg, raw)], ok) of one datagram: the messages before any part
        that did not parse, and ok False if one did not."""
        out = []
        append = out.append
        i, n = 0, len(datagram)
        if self.strict and n > MAX_DATAGRAM_BYTES:
            return out, False
        crc = crc16
        fast = self.fast if crc is not None and self.mav.signing.secret_key is None else {}
        wanted, raw, strict = self.wanted, self.raw, self.strict
        crc_at = _CRC.unpack_from
        while i < n:
            if datagram[i] != _MARKER or n - i < HEADER_LEN + 2:
                return (out, False) if strict else self._slow(datagram[i:], out)
            plen, incompat = datagram[i + 1], datagram[i + 2]
            body_end = i + HEADER_LEN + plen
            end = body_end + 2 + (_SIGNATURE_LEN if incompat & _SIGNED else 0)
            if end > n or strict and incompat & ~_SIGNED:
                return out, False               # truncated; strict: flags this dialect does not know (the spec: drop)
            msg_id = datagram[i + 7] | (datagram[i + 8] << 8) | (datagram[i + 9] << 16)
            spec = fast.get(msg_id) if not incompat & ~_SIGNED else None   # signature checked by the transport
            if spec is not None:
                if crc(spec[0], crc(datagram[i + 1:body_end], 0xFFFF)) != crc_at(datagram, body_end)[0]:
                    return out, False
                msg = spec[1](datagram[i + HEADER_LEN:body_end])
            elif wanted is not None and msg_id not in wanted and not incompat & ~_SIGNED and crc is not None:
                cls = _MAP.get(msg_id)
                if cls is None and strict and self.skip_unknown:
                    self.unknown += 1
                    i = end
                    continue
                if cls is None and strict or cls is not None and not crc_ok(datagram, i, body_end, cls.crc_extra):
                    return out, False           # strict: an id outside the dialect cannot be CRC-checked
                msg = None
            else:
                try:
                    msg = self.mav.decode(bytearray(datagram[i:end]))
                except Exception:               # MAVError, struct.error, ...: never let bytes kill the loop
                    return out, False
                hdr = msg.get_header()
                append((hdr.msgId, hdr.srcSystem, hdr.srcComponent, msg, datagram[i:end]) if raw
                       else (hdr.msgId, hdr.srcSystem, hdr.srcComponent, msg))
                i = end
                continue
            append((msg_id, datagram[i + 5], datagram[i + 6], msg, datagram[i:end]) if raw
                   else (msg_id, datagram[i + 5], datagram[i + 6], msg))
            i = end
        return out, True

    def _slow(self, data, out: list) -> tuple:
        """The rest of a datagram through pymavlink's stream parser (MAVLink 1, junk, anything odd)."""
        mav = self.mav
        reset_parser(mav)
        ok = True
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:
            msgs, ok = [], False
        if mav.buf_len() > 0:                   # a truncated message left in the parser
            ok = False
        for msg in msgs:
            if isinstance(msg, _BadData):
                ok = False
                continue
            hdr = msg.get_header()
            out.append((hdr.msgId, hdr.srcSystem, hdr.srcComponent, msg, bytes(msg.get_msgbuf())) if self.raw
                       else (hdr.msgId, hdr.srcSystem, hdr.srcComponent, msg))
        reset_parser(mav)
        return out, ok and bool(msgs)


class StreamFramer:
    """A byte stream (TCP, serial) -> whole MAVLink packets, for a transport to hand on as datagrams.

    feed(chunk) -> [packet bytes]: frames split across reads are joined, several in one read split; a packet is
    cut at its header's length (MAVLink 2: 10 + len + 2 + 13 if signed; MAVLink 1: 6 + len + 2) and handed on
    only if its CRC checks, which needs an id of this (common) dialect; otherwise (junk, a false marker, an
    unknown flag, a message of another dialect such as ArduPilot's own) one byte is skipped and the search
    resumes at the next marker. `skipped_bytes` counts what was dropped. A false marker whose length runs past
    the bytes read holds the packets behind it until that length has arrived (at most one packet, 280 bytes:
    about 50 ms at 57600 baud), then the CRC fails and the search resumes."""

    def __init__(self):
        self._buf = bytearray()
        self.skipped_bytes = 0

    def feed(self, chunk: bytes) -> list:
        buf = self._buf
        buf += chunk
        out = []
        i = 0
        n = len(buf)
        while i < n:
            b = buf[i]
            if b not in (_MARKER, mavlink.PROTOCOL_MARKER_V1):
                j = _next_marker(buf, i + 1)
                self.skipped_bytes += j - i
                i = j
                continue
            v2 = b == _MARKER
            head = HEADER_LEN if v2 else 6
            if n - i < head:
                break
            if v2 and buf[i + 2] & ~_SIGNED:        # incompat flags this dialect does not know: not a packet
                self.skipped_bytes += 1
                i += 1
                continue
            plen = buf[i + 1]
            end = i + head + plen + 2 + (_SIGNATURE_LEN if v2 and buf[i + 2] & _SIGNED else 0)
            if end > n:
                break
            msg_id = (buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)) if v2 else buf[i + 5]
            cls = _MAP.get(msg_id)
            if cls is None or crc16 is not None and not crc_ok(buf, i, i + head + plen, cls.crc_extra):
                self.skipped_bytes += 1
                i += 1
                continue
            out.append(bytes(buf[i:end]))
            i = end
        del buf[:i]
        return out


def _next_marker(buf, start: int) -> int:
    """Index of the next MAVLink 1 or 2 start marker at or after `start` (len(buf) if none)."""
    j2, j1 = buf.find(_MARKER, start), buf.find(mavlink.PROTOCOL_MARKER_V1, start)
    found = [j for j in (j1, j2) if j >= 0]
    return min(found) if found else len(buf)
