"""The plant codec's precompiled packers and its fast setpoint decoder give exactly pymavlink's bytes and results:
every message type, many values (zeros for MAVLink 2 trailing-zero truncation, NaN, inf, -0.0, extremes),
sequence numbers through the 255 -> 0 wraparound, interleaved with messages pymavlink packs itself."""
from __future__ import annotations

import math
import random
import struct

from pymavlink.dialects.v20 import common as mavlink

from sitl_plant import codec as mc
from vehicle_interface import mavlink2 as m2
from sitl_plant.config import load_plant_config
from sitl_plant.telemetry import TelemetryFields

CFG = load_plant_config()
NAN, INF = float("nan"), float("inf")



def _float(rng):
    return rng.choice([0.0, -0.0, 1.0, -9.81, NAN, INF, -INF, 1e-40, 3.4e38, rng.uniform(-50, 50),
                       rng.uniform(-1, 1) * 1e-3])


def _fields(rng, t):
    if rng.random() < 0.15:        # all zero: the longest trailing-zero runs
        return TelemetryFields(t, (0.0,) * 3, (0.0,) * 3, (0.0,) * 4, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    return TelemetryFields(t, tuple(_float(rng) for _ in range(3)), tuple(_float(rng) for _ in range(3)),
                           tuple(_float(rng) for _ in range(4)), tuple(_float(rng) for _ in range(3)),
                           tuple(_float(rng) for _ in range(3)),
                           tuple(rng.uniform(-math.pi, math.pi) for _ in range(3)))


def _reference(codec_slow, name, f, armed=True, state=None):
    """The same message packed by pymavlink (the codec with its fast path switched off)."""
    if name == "frame":
        return codec_slow.encode_frame(f)
    if name == "heartbeat":
        return codec_slow.heartbeat(armed, state)
    return getattr(codec_slow, name)(f)


STREAMS = ("attitude", "attitude_quaternion", "local_position_ned", "global_position_int")


def test_packers_equal_pymavlink_through_the_sequence_wraparound(monkeypatch):
    fast = mc.PlantCodec(CFG.mavlink)
    slow = mc.PlantCodec(CFG.mavlink)
    rng = random.Random(7)
    crc = m2.crc16
    seen_seq = set()
    for i in range(700):
        t = rng.choice([0, 1, 999, 2**32 - 1, 2**32 + 5, 2**63 + 17, rng.randrange(0, 10**9)])
        f = _fields(rng, t)
        name = rng.choice(("frame", "frame", "heartbeat", "sys_status", "command_ack") + STREAMS)
        armed, state = rng.random() < 0.5, rng.choice([None, mavlink.MAV_STATE_CRITICAL])
        if name == "sys_status":          # pymavlink-packed on both: the shared sequence numbers stay in step
            got, want = fast.sys_status(), slow.sys_status()
        elif name == "command_ack":
            got, want = fast.command_ack(400, 0, 255, 190), slow.command_ack(400, 0, 255, 190)
        else:
            got = fast.encode_frame(f) if name == "frame" else (
                fast.heartbeat(armed, state) if name == "heartbeat" else getattr(fast, name)(f))
            monkeypatch.setattr(m2, "crc16", None)
            try:
                want = _reference(slow, name, f, armed, state)
            finally:
                monkeypatch.setattr(m2, "crc16", crc)
        assert got == want, (i, name, f)
        for msg in (got if isinstance(got, tuple) else (got,)):
            seen_seq.add(msg[4])
    assert seen_seq == set(range(256))


def test_frame_bytes_equal_a_fresh_pymavlink_encoder():
    """Independently of the codec's own slow path: fresh pymavlink messages packed by a fresh MAVLink object."""
    codec = mc.PlantCodec(CFG.mavlink)
    ref = mavlink.MAVLink(None, srcSystem=CFG.mavlink.system_id, srcComponent=CFG.mavlink.component_id)
    rng = random.Random(3)
    cov = [NAN] + [0.0] * 20
    for i in range(300):
        f = _fields(rng, 2000 * i)
        imu, odo = codec.encode_frame(f)
        r_imu = mavlink.MAVLink_highres_imu_message(f.time_usec, *f.specific_force_frd_m_s2, *f.omega_frd_rad_s,
                                                    0, 0, 0, 0, 0, 0, 0, 0b111111, 0).pack(ref)
        ref.seq = (ref.seq + 1) & 0xFF
        r_odo = mavlink.MAVLink_odometry_message(f.time_usec, 1, 1, *f.pos_ned_m, list(f.q_wxyz), *f.vel_ned_m_s,
                                                 *f.omega_frd_rad_s, cov, cov, 0,
                                                 mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 0).pack(ref)
        ref.seq = (ref.seq + 1) & 0xFF
        assert (imu, odo) == (r_imu, r_odo), i
        assert len(imu) < 12 + mavlink.MAVLink_highres_imu_message.unpacker.size     # truncated: id = 0


def _setpoint_reference(datagram):
    """What the pymavlink path of PlantCodec.decode gives."""
    crc = m2.crc16
    m2.crc16 = None
    try:
        return mc.PlantCodec(CFG.mavlink).decode(datagram)
    finally:
        m2.crc16 = crc


def _same(a, b):
    if a is None or b is None:
        return a is b
    return [(e.sysid, e.compid, e.time_usec, e.group_mlx, e.target_system, struct.pack("<8f", *e.controls), e.raw)
            for e in a] == [(e.sysid, e.compid, e.time_usec, e.group_mlx, e.target_system,
                             struct.pack("<8f", *e.controls), e.raw) for e in b]


def test_setpoint_fast_decoder_equals_pymavlink():
    codec = mc.PlantCodec(CFG.mavlink)
    ctrl = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)
    rng = random.Random(11)
    for i in range(600):
        controls = [rng.choice([0.0, 0.0, -0.0, NAN, 1.0, rng.uniform(-1, 1)]) for _ in range(8)]
        msg = mavlink.MAVLink_set_actuator_control_target_message(
            rng.choice([0, 4000, 2**64 - 1]), rng.choice([0, 0, 1]), rng.choice([0, 1, 9]), rng.choice([0, 1]),
            controls)
        raw = msg.pack(ctrl)
        ctrl.seq = (ctrl.seq + 1) & 0xFF
        got = codec.decode(raw)
        assert type(got[0]) is mc.Setpoint and _same(got, _setpoint_reference(raw)), i
        assert isinstance(got[0].controls, list)
        bad = bytearray(raw)
        bad[rng.randrange(1, len(raw))] ^= 1 << rng.randrange(8)
        bad = bytes(bad)
        assert _same(codec.decode(bad), _setpoint_reference(bad)), (i, bad.hex())
    # a payload longer than the dialect's (extension fields of a newer one) is cut, as pymavlink does
    payload = mavlink.MAVLink_set_actuator_control_target_message.unpacker.pack(5, *([0.5] * 8), 0, 1, 1) + b"\x07\x08"
    body = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 3, 2, 191, 139, 0) + payload
    long = body + struct.pack("<H", m2.crc16(bytes((168,)), m2.crc16(body[1:], 0xFFFF)))
    assert codec.decode(long)[0].time_usec == 5 and _same(codec.decode(long), _setpoint_reference(long))


def test_the_fast_path_is_available():
    """pymavlink requires fastcrc, so the fast path is always there on a supported install; these tests must not
    pass by finding it missing."""
    assert m2.crc16 is not None
