"""vehicle_interface.signing: byte for byte pymavlink's MAVLink 2 signing; what the verifier rejects (wrong key,
unsigned, replayed, old, junk), counted by reason; the key from a file or the environment; the transport layer."""
from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import common as mavlink

from vehicle_interface import signing as sg
from vehicle_interface.transport import MemoryTransport

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def _pymavlink(key=None, link_id=0, timestamp=None, sysid=1, compid=1):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, link_id
        mav.signing.timestamp = sg.now_units() if timestamp is None else timestamp
    return mav


def _pack(mav, msg) -> bytes:
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) & 0xFF
    return data


def _messages():
    return [mavlink.MAVLink_heartbeat_message(2, 3, 128, 0, 4, 3),
            mavlink.MAVLink_set_actuator_control_target_message(123456, 0, 1, 1, [0.1, -0.2, 0.3, 0.55, 0, 0, 0, 0]),
            mavlink.MAVLink_odometry_message(7, 1, 1, 1.5, -2.0, -3.0, [1, 0, 0, 0], 0.1, 0.2, 0.3, 0, 0, 0,
                                             [float("nan")] * 21, [float("nan")] * 21, 0, 0, 0),
            mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)]


@pytest.mark.parametrize("link_id", [0, 7])
def test_signatures_are_byte_for_byte_pymavlinks(link_id):
    ts = sg.now_units()
    for i, msg in enumerate(_messages()):
        ref = _pack(_pymavlink(KEY, link_id, ts + i), msg)
        unsigned = _pack(_pymavlink(), msg)
        assert ref[2] & 0x01 and len(ref) == len(unsigned) + 13
        assert sg.Signer(KEY, link_id).sign_packet(unsigned, ts + i) == ref


def test_pymavlink_verifies_ours_and_we_verify_pymavlinks():
    signer = sg.Signer(KEY, link_id=3)
    datagram = signer.sign(b"".join(_pack(_pymavlink(), m) for m in _messages()))
    rx = _pymavlink()
    rx.signing.secret_key = KEY
    got = rx.parse_buffer(datagram)
    assert [m.get_type() for m in got] == [m.get_type() for m in _messages()]
    assert rx.signing.goodsig_count == 4 and rx.signing.badsig_count == 0
    assert signer.signed == 4 and signer.timestamp >= sg.now_units() - 100_000
    v = sg.Verifier(KEY)
    assert v.check(datagram) == datagram and v.accepted == 4             # ours
    tx = _pymavlink(KEY, link_id=1)
    theirs = b"".join(_pack(tx, m) for m in _messages())
    assert v.check(theirs) == theirs and v.accepted == 8                 # pymavlink's
    assert sum(v.rejected.values()) == 0


def test_rejects_are_counted_by_reason():
    v = sg.Verifier(KEY, accept_unsigned={mavlink.MAVLINK_MSG_ID_HEARTBEAT})
    hb, sp = _messages()[:2]
    good = _pymavlink(KEY, link_id=2)
    first = _pack(good, sp)
    assert v.check(first) == first
    assert v.check(first) is None and v.rejected["replayed"] == 1                          # the same again
    assert v.check(_pack(_pymavlink(OTHER_KEY), sp)) is None and v.rejected["bad_signature"] == 1
    assert v.check(_pack(_pymavlink(), sp)) is None and v.rejected["unsigned"] == 1        # a setpoint unsigned
    unsigned_hb = _pack(_pymavlink(), hb)
    assert v.check(unsigned_hb) == unsigned_hb and v.unsigned_accepted == 1                # a read-only id
    old = _pymavlink(KEY, link_id=9, timestamp=sg.now_units() - 2 * 60 * sg.UNITS_PER_S)   # a new stream, 2 min old
    assert v.check(_pack(old, sp)) is None and v.rejected["old_timestamp"] == 1
    v1 = _pack(_pymavlink(), hb)
    v1 = bytes([0xFE]) + v1[1:]
    assert v.check(v1) is None and v.rejected["malformed"] == 1                            # MAVLink 1 / junk
    tampered = bytearray(_pack(good, sp))
    tampered[12] ^= 1                                                                      # a payload byte
    assert v.check(bytes(tampered)) is None and v.rejected["bad_signature"] == 2
    # a good packet followed by a forged one: the good one is kept, the rest rejected
    a, b = _pack(good, sp), _pack(_pymavlink(OTHER_KEY), sp)
    assert v.check(a + b) == a and v.rejected["bad_signature"] == 3
    assert v.stats()["rejected"] == sum(v.rejected.values()) == 7


def test_junk_costs_one_look(monkeypatch):
    """An oversized datagram is rejected by its length, random junk at its first failing packet: hashes counted."""
    calls = []
    real = sg._sha256
    monkeypatch.setattr(sg, "_sha256", lambda data: calls.append(len(data)) or real(data))
    v = sg.Verifier(KEY, max_datagram_bytes=2800)
    rng = random.Random(5)
    assert v.check(bytes([0xFD]) + rng.randbytes(65534)) is None and v.rejected["oversized"] == 1
    assert calls == []
    for _ in range(500):
        junk = bytes([0xFD, rng.randrange(256), rng.choice((0, 1))]) + rng.randbytes(rng.randrange(20, 2790))
        assert v.check(junk) is None
    assert len(calls) <= 500                                   # at most one hash per junk datagram
    assert v.accepted == 0


def test_key_from_file_or_environment(tmp_path):
    hexfile, rawfile, bad = tmp_path / "k.hex", tmp_path / "k.bin", tmp_path / "bad"
    hexfile.write_text(KEY.hex() + "\n")
    rawfile.write_bytes(KEY)
    bad.write_text("abc")
    assert sg.signing_key(str(hexfile), {}) == KEY
    assert sg.signing_key(str(rawfile), {sg.KEY_ENV: OTHER_KEY.hex()}) == KEY     # the file wins
    assert sg.signing_key(None, {sg.KEY_ENV: OTHER_KEY.hex()}) == OTHER_KEY
    assert sg.signing_key(None, {}) is None
    with pytest.raises(sg.SigningError, match="bad: a signing key is 32 raw bytes or 64 hex digits, got 3 bytes"):
        sg.signing_key(str(bad), {})
    with pytest.raises(sg.SigningError, match=r"\$SITL_SIGNING_KEY: a signing key"):
        sg.signing_key(None, {sg.KEY_ENV: "zz" * 32})
    with pytest.raises(sg.SigningError, match="cannot read the signing key file"):
        sg.signing_key(str(tmp_path / "missing"), {})
    assert len(sg.new_key()) == 32 and sg.new_key() != sg.new_key()


def test_signed_transport_signs_sends_and_filters():
    a, b = MemoryTransport.pair()
    sa, sb = sg.signed(a, KEY), sg.signed(b, KEY)
    assert sg.signed(a, None) is a and sg.signing_stats(a) == {"enabled": False}
    data = _pack(_pymavlink(), _messages()[1])
    sa.send(data)
    (got, src), = sb.recv(0.1)
    assert src == a.address and got[2] & 1 and len(got) == len(data) + 13
    assert _pymavlink().decode(bytearray(got)).time_usec == 123456
    a.send(data)                                               # unsigned, behind the wrapper's back
    a.send(got)                                                # a replay
    assert sb.recv(0.05) == []                                 # both rejected: the wait went on to its end
    st = sb.signing_stats()
    assert st["rejected_by_reason"]["unsigned"] == 1 and st["rejected_by_reason"]["replayed"] == 1
    assert st["accepted_signed"] == 1 and sa.signing_stats()["signed_sent"] == 1
    sa.send(data)
    sa.send(data)
    assert [d[2] & 1 for d, _ in sb.recv_pending(10)] == [1, 1]   # fresh timestamps: no replay
    assert sb.address == b.address                             # the wrapped transport's attributes


def test_signing_clock_epoch():
    assert sg.now_units(lambda: sg.EPOCH_2015_S + 1.5) == 150_000
