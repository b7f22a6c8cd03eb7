"""Datagram transports: the only code of either process that owns a socket. They know nothing of MAVLink.

`Transport`: send(data, addr=None) (None: the default peer), recv(timeout_s) -> [(data, source)] (waits at most
timeout_s for the first datagram; UDP returns exactly one, the rest of a burst at the next calls),
recv_pending(limit) -> what is already queued (at most limit, no wait: a receiver drains to the newest), resolve(addr)
(a configured address -> what send takes), address, close(). Sources are replyable. `UdpTransport` (binding a
port in use raises TransportError naming host, port and reason; spin_wait_s > 0 polls that long before
sleeping in select()) and `MemoryTransport.pair()` (in-memory, thread-safe) pass one contract test.

Stream transports (`TcpTransport`, `SerialTransport`: pyserial, imported only for serial, extra `serial`) cut
their byte stream into whole MAVLink packets (vehicle_interface.mavlink2.StreamFramer) and hand each on as one
datagram, so every codec above sees datagrams. `open_connection(text)` opens what a connection string users know
names: `udpin:HOST:PORT` (listen; the peer is learnt from its first datagram), `udp:HOST:PORT` (udpout: send
there from a free port), `tcp:HOST:PORT`, `serial:DEVICE:BAUD` or `DEVICE,BAUD` (`/dev/ttyUSB0,57600`).
"""
from __future__ import annotations

import collections
import errno
import math
import select
import socket
import threading
import time
from typing import NamedTuple, Protocol

from .mavlink2 import StreamFramer

# errors a sendto/recvfrom may report about an earlier datagram (ICMP): not fatal, the peer may come back
_PEER_GONE = (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH, errno.EHOSTDOWN, errno.ECONNRESET,
              errno.ENOBUFS)


class TransportError(OSError):
    """The endpoint could not be set up (the port is in use, a host does not resolve)."""

    def __str__(self):
        return self.strerror or super().__str__()


def parse_address(text: str | None) -> tuple | None:
    """'HOST:PORT' -> (host, port); 'none' or empty -> None. ValueError on anything else."""
    if text is None or text.strip().lower() in ("", "none"):
        return None
    host, sep, port = text.strip().rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected HOST:PORT or 'none', got {text!r}")
    try:
        port_n = int(port)
    except ValueError:
        raise ValueError(f"expected HOST:PORT or 'none', got {text!r}") from None
    if not 0 < port_n < 65536:
        raise ValueError(f"port out of range in {text!r}")
    return (host.strip("[]"), port_n)


class Transport(Protocol):
    address: object

    def send(self, data: bytes, addr=None) -> None:
        """Send one datagram to `addr` (None: the transport's default peer; ValueError if it has none)."""

    def recv(self, timeout_s: float) -> list[tuple[bytes, object]]:
        """Datagrams received within `timeout_s` (at least one unless the wait timed out), with their sources."""

    def recv_pending(self, limit: int) -> list[tuple[bytes, object]]:
        """The datagrams already queued, at most `limit`, without waiting."""

    def resolve(self, addr):
        """A configured address (UDP: (host, port)) as `send` takes it."""

    def close(self) -> None:
        """Release the endpoint; further calls are errors."""


class UdpTransport:
    """UDP on one bound socket (a MAVLink 'udp server': replies go to whatever address the caller names)."""

    BUF_BYTES = 1 << 20

    def __init__(self, listen_port: int, host: str = "127.0.0.1", remote: tuple | None = None,
                 spin_wait_s: float = 0.0):
        if not (spin_wait_s >= 0.0 and math.isfinite(spin_wait_s)):
            raise ValueError(f"spin_wait_s must be a finite number >= 0, got {spin_wait_s!r}")
        self.spin_wait_s = spin_wait_s
        self.send_errors = 0                    # datagrams not sent: peer unreachable, send buffer full
        self.spin_hits = 0                      # datagrams that arrived while polling
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
                try:
                    sock.setsockopt(socket.SOL_SOCKET, opt, self.BUF_BYTES)
                except OSError:
                    pass
            sock.bind((host, listen_port))      # no SO_REUSEADDR: a port in use fails loudly
        except OSError as exc:
            sock.close()
            reason = "address already in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
            raise TransportError(exc.errno, f"cannot listen on UDP {host}:{listen_port}: {reason}") from None
        sock.setblocking(False)
        self._sock = sock
        self.address = sock.getsockname()
        self.remote = remote
        self._recvfrom = sock.recvfrom
        self._sendto = sock.sendto
        self._fd = [sock]
        self._resolved: dict = {}

    def resolve(self, addr):
        """(host, port) resolved once (a hostname lookup per datagram would cost milliseconds)."""
        got = self._resolved.get(addr)
        if got is None:
            try:
                got = socket.getaddrinfo(addr[0], addr[1], socket.AF_INET, socket.SOCK_DGRAM)[0][4]
            except OSError as exc:
                raise TransportError(exc.errno, f"cannot resolve {addr[0]}:{addr[1]}: {exc.strerror or exc}") \
                    from None
            self._resolved[addr] = got
        return got

    def send(self, data: bytes, addr=None) -> None:
        addr = addr if addr is not None else self.remote
        if addr is None:
            raise ValueError("UdpTransport.send: no address and no default remote")
        try:
            self._sendto(data, addr)
        except (BlockingIOError, InterruptedError):
            self.send_errors += 1       # the kernel's send buffer is full: a datagram may be lost, like on the wire
        except OSError as exc:
            if exc.errno not in _PEER_GONE and not isinstance(exc, ConnectionError):
                raise
            self.send_errors += 1

    def recv(self, timeout_s: float) -> list[tuple[bytes, object]]:
        """The first datagram, waiting at most timeout_s for it (polling for up to spin_wait_s of that, then
        sleeping in select()); the rest of a burst comes with the next calls (without waiting). Not draining the
        socket saves a failing recvfrom (and its exception) per frame, and a frame is answered before any
        datagram queued behind it is read."""
        recvfrom = self._recvfrom
        while True:
            try:
                return [recvfrom(65535)]
            except (BlockingIOError, InterruptedError):
                if timeout_s <= 0.0:
                    return []
                if self.spin_wait_s > 0.0:
                    t0 = time.monotonic()
                    got = self._spin(min(self.spin_wait_s, timeout_s))
                    if got is not None:
                        self.spin_hits += 1
                        return [got]
                    timeout_s -= time.monotonic() - t0          # the time really spent (preemption included)
                    if timeout_s <= 0.0:
                        return []
                if not select.select(self._fd, (), (), timeout_s)[0]:
                    return []
                timeout_s = 0.0
            except OSError as exc:
                if exc.errno not in _PEER_GONE and not isinstance(exc, ConnectionError):
                    raise
                # an ICMP error for something we sent: not a datagram

    def recv_pending(self, limit: int) -> list[tuple[bytes, object]]:
        """The datagrams already queued (at most `limit`), without waiting: drains the socket."""
        recvfrom = self._recvfrom
        out = []
        while len(out) < limit:
            try:
                out.append(recvfrom(65535))
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno not in _PEER_GONE and not isinstance(exc, ConnectionError):
                    raise
        return out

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
        self.send_errors = 0

    @classmethod
    def pair(cls, a: str = "mem-a", b: str = "mem-b"):
        ta, tb = cls(a), cls(b)
        ta._network = tb._network = {a: ta, b: tb}
        ta.remote, tb.remote = b, a
        return ta, tb

    def resolve(self, addr):
        return addr

    def send(self, data: bytes, addr=None) -> None:
        if self.closed:
            raise OSError("MemoryTransport is closed")
        addr = addr if addr is not None else self.remote
        if addr is None:
            raise ValueError("MemoryTransport.send: no address and no default remote")
        peer = self._network.get(addr)
        if peer is None or peer.closed:
            self.send_errors += 1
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

    def recv_pending(self, limit: int) -> list[tuple[bytes, object]]:
        """The datagrams already queued (at most `limit`), without waiting."""
        with self._cond:
            out = [self._queue.popleft() for _ in range(min(limit, len(self._queue)))]
        return out

    def close(self) -> None:
        self.closed = True


class _StreamTransport:
    """Common part of the stream transports: a file descriptor read in chunks, framed into MAVLink packets."""

    READ_BYTES = 4096

    def _init_stream(self, name: str):
        self.address = name
        self.remote = name
        self.send_errors = 0
        self.framer = StreamFramer()
        self._packets = collections.deque()
        self._fd = [self._fileno()]

    def resolve(self, addr):
        return addr

    def _fill(self, timeout_s: float) -> None:
        """Read what is there (waiting at most timeout_s for the first bytes) into whole packets."""
        while True:
            if not select.select(self._fd, (), (), max(timeout_s, 0.0))[0]:
                return
            chunk = self._read()
            if not chunk:
                return
            self._packets.extend(self.framer.feed(chunk))
            if self._packets:
                return
            timeout_s = 0.0

    def recv(self, timeout_s: float) -> list[tuple[bytes, object]]:
        """The packets complete within timeout_s (at least one unless the wait timed out)."""
        if not self._packets:
            end = time.monotonic() + timeout_s
            while not self._packets:
                self._fill(end - time.monotonic())
                if time.monotonic() >= end:
                    break
        out = [(p, self.address) for p in self._packets]
        self._packets.clear()
        return out

    def recv_pending(self, limit: int) -> list[tuple[bytes, object]]:
        self._fill(0.0)
        n = min(limit, len(self._packets))
        return [(self._packets.popleft(), self.address) for _ in range(n)]


class TcpTransport(_StreamTransport):
    """A TCP client (ArduPilot SITL's SERIAL0 on 5760, a telemetry-radio bridge): connects once, at start."""

    def __init__(self, host: str, port: int, connect_timeout_s: float = 5.0):
        try:
            sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError as exc:
            raise TransportError(exc.errno, f"cannot connect to TCP {host}:{port}: {exc.strerror or exc}") \
                from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self._sock = sock
        self.closed_by_peer = False
        self._init_stream(f"tcp:{host}:{port}")

    def _fileno(self):
        return self._sock

    def _read(self) -> bytes:
        try:
            chunk = self._sock.recv(self.READ_BYTES)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            chunk = b""
        if not chunk:
            self.closed_by_peer = True      # the loop sees silence and applies its link-loss rule
            self._fd = []
        return chunk

    def send(self, data: bytes, addr=None) -> None:
        try:
            self._sock.sendall(data)
        except OSError:
            self.send_errors += 1

    def close(self) -> None:
        self._sock.close()


class SerialTransport(_StreamTransport):
    """A serial device (USB, telemetry radio) at a baud rate, through pyserial (pip install '.[serial]')."""

    def __init__(self, device: str, baud: int):
        try:
            import serial
        except ImportError:
            raise TransportError(errno.ENOPKG, f"serial device {device}: pyserial is not installed "
                                               "(pip install pyserial, or the package's [serial] extra)") from None
        try:
            self._port = serial.Serial(device, baud, timeout=0, write_timeout=0.1)
        except (OSError, ValueError, serial.SerialException) as exc:
            raise TransportError(errno.EIO, f"cannot open serial {device} at {baud} baud: {exc}") from None
        self.closed_by_peer = False
        self._init_stream(f"serial:{device}:{baud}")

    def _fileno(self):
        return self._port.fileno()

    def _read(self) -> bytes:
        """Called when select says readable: no bytes, or pyserial's SerialException (an unplugged device:
        "readiness to read but returned no data"), is a device gone: `closed_by_peer`, as TcpTransport's, and
        the descriptor is no longer selected (no busy loop)."""
        try:
            chunk = self._port.read(self.READ_BYTES)
        except OSError:
            chunk = b""
        if not chunk:
            self.closed_by_peer = True
            self._fd = []
        return chunk

    def send(self, data: bytes, addr=None) -> None:
        try:
            self._port.write(data)
        except Exception:           # pyserial's SerialTimeoutException, an unplugged device: a lost datagram
            self.send_errors += 1

    def close(self) -> None:
        self._port.close()


class Connection(NamedTuple):
    """A parsed connection string: kind udpin | udpout | tcp | serial, host or device, port or baud."""
    kind: str
    host: str
    port: int


CONNECTION_FORMS = "udpin:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, serial:DEVICE:BAUD or DEVICE,BAUD"


def parse_connection(text: str) -> Connection:
    """The connection strings of MAVProxy/mavutil; ValueError naming the forms otherwise."""
    t = text.strip()
    if "," in t and ":" not in t.partition(",")[0]:
        device, _, baud = t.partition(",")
        kind, host, port = "serial", device, baud
    else:
        kind, sep, rest = t.partition(":")
        host, sep2, port = rest.rpartition(":")
        kind = {"udp": "udpout", "udpout": "udpout", "udpin": "udpin", "tcp": "tcp", "serial": "serial"}.get(kind)
        if kind is None or not sep or not sep2 or not host:
            raise ValueError(f"connection {text!r}: expected {CONNECTION_FORMS}")
    try:
        n = int(port)
    except ValueError:
        raise ValueError(f"connection {text!r}: {'baud rate' if kind == 'serial' else 'port'} must be an "
                         f"integer, got {port!r}") from None
    if kind != "serial" and not (0 <= n < 65536 and (n > 0 or kind == "udpin")):
        raise ValueError(f"connection {text!r}: port out of range")
    if kind == "serial" and n <= 0:
        raise ValueError(f"connection {text!r}: baud rate must be > 0")
    return Connection(kind, host.strip("[]"), n)


def open_connection(text: str, spin_wait_s: float = 0.0):
    """(transport, peer address or None: learn it from the first datagram) for a connection string;
    ValueError for a malformed one, TransportError if it cannot be opened."""
    c = parse_connection(text)
    if c.kind == "udpin":
        return UdpTransport(c.port, c.host, spin_wait_s=spin_wait_s), None
    if c.kind == "udpout":
        t = UdpTransport(0, "0.0.0.0", spin_wait_s=spin_wait_s)
        return t, t.resolve((c.host, c.port))
    if c.kind == "tcp":
        t = TcpTransport(c.host, c.port)
        return t, t.address
    t = SerialTransport(c.host, c.port)
    return t, t.address
