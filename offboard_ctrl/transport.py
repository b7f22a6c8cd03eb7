"""Datagram transports: the only module on the controller side that owns a socket.

A transport moves opaque datagrams; it knows nothing of MAVLink. `recv(timeout_s)` waits at most
`timeout_s` for the first datagram and returns at least that one (UDP: exactly one; the rest of a burst
at the next calls, without waiting). Addresses are opaque to callers: whatever `recv`
returns as the source address can be passed back to `send` to reply.

- `UdpTransport(listen_port, host, spin_wait_s=0)`: a UDP socket bound to host:listen_port (port 0: an
  ephemeral port, see `.address`). No SO_REUSEADDR, so a port that is in use fails loudly (OSError EADDRINUSE).
  With spin_wait_s > 0, `recv` polls the socket that long before it sleeps in select(): for a lockstep peer on
  another CPU (a sleeping CPU takes ~0.1 ms to wake on a VM); never worth it on a shared CPU.
- `MemoryTransport.pair()`: two connected in-memory endpoints for tests (thread-safe).

One contract test (tests/test_ctrl_process.py) runs against both.
"""
from __future__ import annotations

import collections
import errno
import math
import select
import socket
import threading
import time
from typing import Protocol


class Transport(Protocol):
    address: object

    def send(self, data: bytes, addr=None) -> None:
        """Send one datagram to `addr` (None: the transport's default peer; ValueError if it has none)."""

    def recv(self, timeout_s: float) -> list[tuple[bytes, object]]:
        """Datagrams received within `timeout_s` (at least one unless the wait timed out), with their sources."""

    def close(self) -> None:
        """Release the endpoint; further calls are errors."""


class UdpTransport:
    """UDP on one bound socket (a MAVLink 'udp server': replies go to whatever address the caller names)."""

    RCVBUF_BYTES = 1 << 20

    def __init__(self, listen_port: int, host: str = "127.0.0.1", remote: tuple | None = None,
                 spin_wait_s: float = 0.0):
        if not (spin_wait_s >= 0.0 and math.isfinite(spin_wait_s)):
            raise ValueError(f"spin_wait_s must be a finite number >= 0, got {spin_wait_s!r}")
        self.spin_wait_s = spin_wait_s
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.RCVBUF_BYTES)
            except OSError:
                pass
            self._sock.bind((host, listen_port))
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self.address = self._sock.getsockname()
        self.remote = remote
        self._recvfrom = self._sock.recvfrom
        self._sendto = self._sock.sendto
        self._fd = [self._sock]

    def send(self, data: bytes, addr=None) -> None:
        addr = addr if addr is not None else self.remote
        if addr is None:
            raise ValueError("UdpTransport.send: no address and no default remote")
        try:
            self._sendto(data, addr)
        except BlockingIOError:
            pass            # the kernel's send buffer is full: a datagram may be lost, like on the wire
        except OSError as exc:
            if exc.errno not in (errno.ECONNREFUSED, errno.ENOBUFS):
                raise       # ECONNREFUSED: an ICMP for an earlier datagram; the peer may come back

    def recv(self, timeout_s: float) -> list[tuple[bytes, object]]:
        """The first datagram, waiting at most timeout_s for it (polling for up to spin_wait_s of that, then
        sleeping in select()); the rest of a burst comes with the next calls (without waiting). Not draining the
        socket saves a failing recvfrom (and its exception) per frame, and a frame is answered before any
        datagram queued behind it is read."""
        recvfrom = self._recvfrom
        while True:
            try:
                return [recvfrom(65535)]
            except BlockingIOError:
                if timeout_s <= 0.0:
                    return []
                if self.spin_wait_s > 0.0:
                    t0 = time.monotonic()
                    got = self._spin(min(self.spin_wait_s, timeout_s))
                    if got is not None:
                        return [got]
                    timeout_s -= time.monotonic() - t0          # the time really spent (preemption included)
                    if timeout_s <= 0.0:
                        return []
                if not select.select(self._fd, (), (), timeout_s)[0]:
                    return []
                timeout_s = 0.0
            except ConnectionRefusedError:
                continue    # ICMP port unreachable for something we sent: not a datagram

    def _spin(self, spin_s: float):
        """The first datagram that arrives within spin_s, polling without sleeping; None if none did."""
        recvfrom = self._recvfrom
        perf = time.perf_counter
        end = perf() + spin_s
        while perf() < end:
            try:
                return recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError):
                pass
        return None

    def close(self) -> None:
        self._sock.close()


class MemoryTransport:
    """An in-memory endpoint; `MemoryTransport.pair()` gives two connected ones (default peer: each other)."""

    def __init__(self, name: str):
        self.address = name
        self._queue = collections.deque()
        self._cond = threading.Condition()
        self._network: dict = {name: self}
        self.remote = None
        self.closed = False

    @classmethod
    def pair(cls, a: str = "mem-a", b: str = "mem-b"):
        ta, tb = cls(a), cls(b)
        ta._network = tb._network = {a: ta, b: tb}
        ta.remote, tb.remote = b, a
        return ta, tb

    def send(self, data: bytes, addr=None) -> None:
        if self.closed:
            raise OSError("MemoryTransport is closed")
        addr = addr if addr is not None else self.remote
        if addr is None:
            raise ValueError("MemoryTransport.send: no address and no default remote")
        peer = self._network.get(addr)
        if peer is None or peer.closed:
            return          # like UDP: nobody listening, the datagram is lost
        with peer._cond:
            peer._queue.append((bytes(data), self.address))
            peer._cond.notify()

    def recv(self, timeout_s: float) -> list[tuple[bytes, object]]:
        if self.closed:
            raise OSError("MemoryTransport is closed")
        with self._cond:
            if not self._queue and timeout_s > 0.0:
                self._cond.wait(timeout_s)
            out = list(self._queue)
            self._queue.clear()
        return out

    def close(self) -> None:
        self.closed = True
