"""vehicle_interface.transport: one contract, run against every implementation (UDP sleeping, UDP polling,
in memory); a port in use fails loudly; the polling UDP transport really polls."""
from __future__ import annotations

import errno
import threading
import time

import pytest

from vehicle_interface.transport import MemoryTransport, TransportError, UdpTransport


# ---------------------------------------------------------------------------------------------------------
# Transports: one contract, every implementation
# ---------------------------------------------------------------------------------------------------------
def _udp_pair(spin_wait_s=0.0):
    a, b = UdpTransport(0, spin_wait_s=spin_wait_s), UdpTransport(0, spin_wait_s=spin_wait_s)
    b.remote = a.address
    return a, b


@pytest.fixture(params=["udp", "udp-polling", "memory"])
def transport_pair(request):
    if request.param == "memory":
        a, b = MemoryTransport.pair()
    else:
        a, b = _udp_pair(0.002 if request.param == "udp-polling" else 0.0)
    yield a, b
    a.close()
    b.close()


def test_transport_contract(transport_pair):
    a, b = transport_pair
    t0 = time.monotonic()
    assert b.recv(0.05) == []                                    # times out empty ...
    assert 0.03 <= time.monotonic() - t0 < 1.0                    # ... after about the timeout
    assert b.recv(0.0) == []                                     # a zero timeout does not block
    for i in range(5):
        a.send(b"datagram %d" % i, b.address)
    got = b.recv(1.0)
    deadline = time.monotonic() + 1.0
    while len(got) < 5 and time.monotonic() < deadline:
        got += b.recv(0.1)
    assert [d for d, _ in got] == [b"datagram %d" % i for i in range(5)]   # in order, boundaries kept
    src = got[0][1]
    assert src == a.address
    b.send(b"reply", src)                                        # the source address is replyable
    assert a.recv(1.0) == [(b"reply", b.address)]
    b.send(b"default peer")                                      # addr=None: the transport's default peer
    assert [d for d, _ in a.recv(1.0)] == [b"default peer"]


def test_udp_transport_port_in_use_fails_loudly():
    a = UdpTransport(0)
    try:
        with pytest.raises(TransportError) as err:
            UdpTransport(a.address[1])
        assert err.value.errno == errno.EADDRINUSE and isinstance(err.value, OSError)
        assert str(err.value) == f"cannot listen on UDP 127.0.0.1:{a.address[1]}: address already in use"
    finally:
        a.close()


def test_resolve_and_lost_datagrams_are_counted_not_raised():
    a, (m1, m2) = UdpTransport(0), MemoryTransport.pair()
    try:
        assert a.resolve(("localhost", 14550)) == ("127.0.0.1", 14550) and m1.resolve("mem-b") == "mem-b"
        with pytest.raises(TransportError, match="cannot resolve"):
            a.resolve(("no-such-host.invalid", 1))
        m2.close()
        m1.send(b"x")                                            # nobody listening: lost, like UDP
        assert m1.send_errors == 1
    finally:
        a.close()


def test_polling_transport_gets_a_datagram_sent_while_it_polls(monkeypatch):
    import vehicle_interface.transport as tr

    def no_sleeping(*_args):
        raise AssertionError("select() called: the transport slept instead of polling")

    a, b = _udp_pair(spin_wait_s=0.5)
    try:
        monkeypatch.setattr(tr.select, "select", no_sleeping)
        timer = threading.Timer(0.01, lambda: a.send(b"late", b.address))
        timer.start()
        got = b.recv(1.0)                          # arrives 10 ms into the 0.5 s poll: no select() needed
        timer.join()
        assert [d for d, _ in got] == [b"late"]
        monkeypatch.undo()
        t0 = time.monotonic()
        assert b.recv(0.01) == []                  # a timeout shorter than the poll still bounds the wait
        assert time.monotonic() - t0 < 0.25
        with pytest.raises(ValueError, match="spin_wait_s"):
            UdpTransport(0, spin_wait_s=float("nan"))
    finally:
        a.close()
        b.close()

