"""The connection strings users know (udpin/udp/tcp/serial) and the stream transports: a byte stream cut into
whole MAVLink packets, whatever the reads split (TCP through a loopback server, serial through a pty)."""
from __future__ import annotations

import os
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from vehicle_interface.mavlink2 import StreamFramer
from vehicle_interface.transport import (Connection, TcpTransport, TransportError, UdpTransport, open_connection,
                                         parse_connection)


def _packets(n=3):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(n):
        out.append(mavlink.MAVLink_attitude_quaternion_message(i, 1.0, 0.0, 0.0, 0.0, 0.1 * i, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) & 0xFF
    return out


@pytest.mark.parametrize("text, parsed", [
    ("udpin:0.0.0.0:14540", Connection("udpin", "0.0.0.0", 14540)),
    ("udp:127.0.0.1:14550", Connection("udpout", "127.0.0.1", 14550)),
    ("udpout:localhost:14550", Connection("udpout", "localhost", 14550)),
    ("tcp:127.0.0.1:5760", Connection("tcp", "127.0.0.1", 5760)),
    ("/dev/ttyUSB0,57600", Connection("serial", "/dev/ttyUSB0", 57600)),
    ("serial:/dev/ttyACM0:115200", Connection("serial", "/dev/ttyACM0", 115200)),
])
def test_connection_strings(text, parsed):
    assert parse_connection(text) == parsed


@pytest.mark.parametrize("text, words", [("14540", "expected udpin:HOST:PORT"), ("ftp:host:1", "expected"),
                                         ("tcp:host:http", "port must be an integer"),
                                         ("udp:host:70000", "port out of range"),
                                         ("/dev/ttyUSB0,fast", "baud rate must be an integer"),
                                         ("udp:host:0", "port out of range")])
def test_bad_connection_strings_are_one_line_errors(text, words):
    with pytest.raises(ValueError) as err:
        parse_connection(text)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_framer_joins_split_frames_splits_joined_ones_and_skips_junk():
    pkts = _packets(3)
    stream = b"\x00\x01junk" + pkts[0] + b"\xfd\xff" + pkts[1] + pkts[2]      # junk and a false marker between
    for chunk in (1, 3, 7, len(stream)):
        f = StreamFramer()
        got = []
        for i in range(0, len(stream), chunk):
            got += f.feed(stream[i:i + chunk])
        assert got == pkts, chunk
        assert f.skipped_bytes == 8
    bad = bytearray(pkts[0])
    bad[-1] ^= 0xFF                                                            # bad CRC: skipped, then resynced
    f = StreamFramer()
    assert f.feed(bytes(bad) + pkts[1]) == [pkts[1]] and f.skipped_bytes == len(bad)


def test_tcp_transport_hands_on_whole_packets_and_sends_back():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    t, peer = open_connection(f"tcp:127.0.0.1:{port}")
    conn, _ = server.accept()
    try:
        assert isinstance(t, TcpTransport) and peer == f"tcp:127.0.0.1:{port}"
        pkts = _packets(3)
        data = b"".join(pkts)
        conn.sendall(data[:15])
        assert t.recv(0.05) == []                             # half a packet: nothing yet
        conn.sendall(data[15:])
        got = t.recv(1.0)
        got += t.recv_pending(10)
        assert [p for p, _ in got] == pkts and all(src == peer for _, src in got)
        t.send(b"reply", peer)
        assert conn.recv(100) == b"reply"
        conn.close()
        assert t.recv(0.1) == [] and t.closed_by_peer        # the peer went away: silence, not a traceback
    finally:
        t.close()
        server.close()


def test_tcp_connection_refused_is_a_transport_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(TransportError) as err:
        open_connection(f"tcp:127.0.0.1:{port}")
    assert f"cannot connect to TCP 127.0.0.1:{port}" in str(err.value)


def test_udpout_sends_to_the_named_peer_and_udpin_listens():
    listener, learnt = open_connection("udpin:127.0.0.1:0")
    assert isinstance(listener, UdpTransport) and learnt is None
    port = listener.address[1]
    sender, peer = open_connection(f"udp:127.0.0.1:{port}")
    try:
        assert peer == ("127.0.0.1", port)
        sender.send(b"hello", peer)
        (data, src), = listener.recv(1.0)
        assert data == b"hello"
        listener.send(b"back", src)
        assert [d for d, _ in sender.recv(1.0)] == [b"back"]
    finally:
        sender.close()
        listener.close()


def test_serial_transport_through_a_pty():
    import serial  # noqa: F401  (the test extra installs pyserial: never a silent skip)
    master, slave = os.openpty()
    t, peer = open_connection(f"{os.ttyname(slave)},57600")
    try:
        pkts = _packets(2)
        os.write(master, pkts[0][:5])
        os.write(master, pkts[0][5:] + pkts[1])
        got = t.recv(1.0)
        got += t.recv(0.2) if len(got) < 2 else []
        assert [p for p, _ in got] == pkts and peer.startswith("serial:")
        t.send(b"out")
        assert os.read(master, 10) == b"out"
    finally:
        t.close()
        os.close(master)
        os.close(slave)


def test_a_missing_serial_device_is_a_transport_error():
    import serial  # noqa: F401  (the test extra installs pyserial: never a silent skip)
    with pytest.raises(TransportError) as err:
        open_connection("/dev/does-not-exist,57600")
    assert "cannot open serial /dev/does-not-exist at 57600 baud" in str(err.value)
