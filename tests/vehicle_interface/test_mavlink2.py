"""vehicle_interface.mavlink2 against pymavlink itself: FastMessage packs the same bytes for many message types
and values (trailing-zero truncation, NaN, extremes, arrays, the 255 -> 0 sequence wraparound); the decoder gives
pymavlink's fields for the fast set, hands everything else to pymavlink, and flags what does not parse."""
from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from vehicle_interface import mavlink2 as m2


CLASSES = (mavlink.MAVLink_highres_imu_message, mavlink.MAVLink_odometry_message, mavlink.MAVLink_attitude_message,
           mavlink.MAVLink_attitude_quaternion_message, mavlink.MAVLink_local_position_ned_message,
           mavlink.MAVLink_global_position_int_message, mavlink.MAVLink_heartbeat_message,
           mavlink.MAVLink_set_actuator_control_target_message, mavlink.MAVLink_sys_status_message,
           mavlink.MAVLink_command_long_message, mavlink.MAVLink_set_attitude_target_message)
_INT = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-2**15, 2**15 - 1), "uint16_t": (0, 2**16 - 1),
        "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
        "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255)}


def _value(rng, ftype):
    if rng.random() < 0.3:
        return 0                                  # zeros: trailing-zero truncation
    if ftype in ("float", "double"):
        return rng.choice([-0.0, 1.0, math.nan, math.inf, -math.inf, 1e-40, 3.4e38, rng.uniform(-50, 50)])
    lo, hi = _INT[ftype]
    return rng.choice([lo, hi, rng.randint(lo, hi)])


def _random_message(rng, cls):
    """(pymavlink message, the same values flattened in wire order)."""
    by_name = {}
    for name, ftype, n in zip(cls.fieldnames, cls.fieldtypes, (cls.lengths[cls.ordered_fieldnames.index(f)]
                                                                  for f in cls.fieldnames)):
        by_name[name] = [_value(rng, ftype) for _ in range(n)] if n > 1 else _value(rng, ftype)
    flat = []
    for name in cls.ordered_fieldnames:
        v = by_name[name]
        flat.extend(v if isinstance(v, list) else (v,))
    return cls(*(by_name[f] for f in cls.fieldnames)), flat


def test_pack_equals_pymavlink_for_every_type_through_the_wraparound():
    fast_mav, ref = mavlink.MAVLink(None, srcSystem=7, srcComponent=42), mavlink.MAVLink(None, 7, 42)
    specs = [m2.FastMessage(cls) for cls in CLASSES]
    rng = random.Random(5)
    seqs = set()
    for i in range(900):
        spec = rng.choice(specs)
        msg, flat = _random_message(rng, spec.cls)
        got = spec.pack(fast_mav, *flat)
        want = msg.pack(ref)
        ref.seq = (ref.seq + 1) & 0xFF
        assert got == want, (i, spec.cls.msgname, flat)
        seqs.add(got[4])
    assert seqs == set(range(256)) and fast_mav.seq == ref.seq


def test_fieldnames_are_checked_against_the_wire_order():
    with pytest.raises(ValueError, match="wire order"):
        m2.FastMessage(mavlink.MAVLink_attitude_message, ("roll", "time_boot_ms", "pitch", "yaw", "rollspeed",
                                                          "pitchspeed", "yawspeed"))


def _same_fields(record, msg):
    for name in msg.get_fieldnames():
        a, b = getattr(record, name), getattr(msg, name)
        a = list(a) if isinstance(a, tuple) else a
        if isinstance(b, list):
            assert struct.pack(f"<{len(b)}d", *a) == struct.pack(f"<{len(b)}d", *b), name
        elif isinstance(b, float):
            assert struct.pack("<d", a) == struct.pack("<d", b), name
        else:
            assert a == b, name


def test_decoder_fast_records_equal_pymavlink_and_bad_bytes_are_flagged():
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = m2.Mavlink2Decoder(mavlink.MAVLink(None, 255, 0), fast=[m2.FastMessage(c) for c in CLASSES])
    rng = random.Random(9)
    for i in range(300):
        msgs = [_random_message(rng, rng.choice(CLASSES))[0] for _ in range(rng.randint(1, 3))]
        packets = []
        for m in msgs:
            packets.append(m.pack(tx))
            tx.seq = (tx.seq + 1) & 0xFF
        datagram = b"".join(packets)
        got, ok = dec.decode(datagram)
        assert ok and [g[4] for g in got] == packets, i                        # raw bytes per message
        ref = mavlink.MAVLink(None, 255, 0).parse_buffer(datagram)
        for (mid, src, comp, rec, _), m in zip(got, ref):
            assert not isinstance(rec, mavlink.MAVLink_message) and (mid, src, comp) == (m.get_msgId(), 1, 1), i
            _same_fields(rec, m)
        bad = bytearray(datagram)
        k = rng.randrange(len(packets[0]), len(datagram)) if len(packets) > 1 else rng.randrange(1, len(datagram))
        bad[k] ^= 1 << rng.randrange(8)
        got_bad, ok_bad = dec.decode(bytes(bad))
        assert not ok_bad or got_bad != got, (i, k)                              # never silently accepted
        cut, ok_cut = dec.decode(datagram[:-1])                                  # truncated: the rest is kept
        assert not ok_cut and [m[4] for m in cut] == packets[:-1]


def test_decoder_slow_path_signed_mavlink1_junk_unknown():
    dec = m2.Mavlink2Decoder(mavlink.MAVLink(None, 255, 0), fast=[m2.FastMessage(mavlink.MAVLink_odometry_message)])
    signer = mavlink.MAVLink(None, 1, 1)
    signer.signing.secret_key, signer.signing.sign_outgoing, signer.signing.link_id = bytes(32), True, 0
    odo, _ = _random_message(random.Random(1), mavlink.MAVLink_odometry_message)
    signed = bytes(odo.pack(signer))
    (got,), ok = dec.decode(signed)
    assert ok and got[0] == mavlink.MAVLINK_MSG_ID_ODOMETRY and got[4] == signed       # signed: fast path too
    ref = mavlink.MAVLink(None, 255, 0).decode(bytearray(signed))
    assert got[3].time_usec == ref.time_usec and list(got[3].q) == list(ref.q)
    payload = mavlink.MAVLink_heartbeat_message.unpacker.pack(0, 2, 3, 0, 4, 3)
    body = struct.pack("<BBBBBB", 0xFE, len(payload), 0, 1, 1, 0) + payload
    crc = mavlink.x25crc(body[1:])
    crc.accumulate(bytes((mavlink.MAVLink_heartbeat_message.crc_extra,)))
    (got,), ok = dec.decode(body + struct.pack("<H", crc.crc))              # MAVLink 1
    assert ok and got[0] == mavlink.MAVLINK_MSG_ID_HEARTBEAT and got[4][0] == 0xFE
    assert dec.decode(b"\x00\x01\x02junk") == ([], False)
    assert dec.decode(b"") == ([], True)
    good = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mavlink.MAVLink(None, 1, 1))
    assert dec.decode(good[:5]) == ([], False)
    assert len(dec.decode(good)[0]) == 1                                    # the parser was not left confused
    unknown = struct.pack("<BBBBBBBHB", 0xFD, 1, 0, 0, 0, 1, 1, 0xBEEF, 0x7F) + b"\x05" + b"\x00\x00"
    (got,), ok = dec.decode(unknown)
    assert isinstance(got[3], mavlink.MAVLink_unknown)
    wanted = m2.Mavlink2Decoder(mavlink.MAVLink(None, 255, 0), wanted=(mavlink.MAVLINK_MSG_ID_ODOMETRY,))
    assert wanted.decode(good) == ([(0, 1, 1, None, good)], True)          # checked, not unpacked
    assert wanted.decode(good[:-1] + bytes([good[-1] ^ 1])) == ([], False)


def test_pymavlink_does_it_all_without_the_c_crc(monkeypatch):
    mav = mavlink.MAVLink(None, 1, 1)
    assert m2.fast_packing(mav)
    monkeypatch.setattr(m2, "crc16", None)
    assert not m2.fast_packing(mav)
    dec = m2.Mavlink2Decoder(mavlink.MAVLink(None, 255, 0), fast=[m2.FastMessage(mavlink.MAVLink_attitude_message)])
    att = mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav)
    (got,), ok = dec.decode(att)
    assert ok and isinstance(got[3], mavlink.MAVLink_attitude_message)


def test_the_fast_path_is_available():
    """pymavlink requires fastcrc, so the fast path is always there on a supported install; these tests must not
    pass by finding it missing."""
    assert m2.crc16 is not None
