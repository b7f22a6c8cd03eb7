"""A faulty network and hostile peers on loopback, for benchmarks and tests (benchmarks/faults.py uses them).

- `LinkFaults` + `release_delays`: what a faulty link does to one datagram (pure, seeded): dropped with
  probability `loss`, else delivered after `delay_s` + U(0, `jitter_s`) seconds, a second copy with probability
  `duplicate` (its own jitter), held back a further `reorder_hold_s` with probability `reorder` (later datagrams
  overtake it).
- `Relay`: a UDP relay between two peers, side A and side B. A datagram arriving on A's socket goes out of B's
  socket to `peer_b`, and vice versa, each through its direction's LinkFaults. Point peer A at A's port and
  peer B at B's port: each then sees the other at a fixed address (the relay's other socket).
- `flood`: hostile datagrams (random bytes of random length, bytes behind a MAVLink 2 magic, and oversized
  random datagrams) at a fixed rate.
- `forge_setpoints` / `forge_telemetry`: well-formed SET_ACTUATOR_CONTROL_TARGET claiming the controller's
  system id, and ODOMETRY + HIGHRES_IMU frames claiming the vehicle's, from a port of their own. Their
  time_usec follows the vehicle's simulated time, read from the vehicle's GCS stream (`SimTimeEstimate`), so a
  receiver cannot tell them from genuine ones by time alone. Each carries a marker so a log shows whether it
  was applied: forged setpoints a roll torque of FORGED_ROLL_NORM (per component id, see forged_roll_norm), forged
  frames a time_usec half a frame off the vehicle's frame grid.

Each runs in-process (`stop`: a threading.Event) or as a process: `python benchmarks/faultnet.py relay|flood|
forge-setpoints|forge-telemetry ...` (SIGTERM ends it, so does its parent's end; `--stats FILE` writes its
counters as JSON then).
"""
from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import random
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

if __package__ in (None, ""):              # run as a script: the project root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vehicle_interface.cli import HelpFormatter                    # noqa: E402
from vehicle_interface.transport import parse_address              # noqa: E402

MAX_DATAGRAM = 65507                       # the largest UDP payload over IPv4
OVERSIZED_BYTES = 65000                    # "64 kB": an oversized datagram of the flood
FORGED_COMPONENTS = (42, 191)              # a foreign component id; the controller's own (from another port)
FORGED_ROLL_NORM = {42: 0.3125, 191: 0.28125}   # exact in float32 and after the plant's 0.5 N m scaling
FORGED_THRUST_01 = 0.4                     # hover thrust of the default vehicle (0.6 kg * 9.81 / 14.715 N)
FORGED_OFFSET_M = (0.5, 0.0, 0.0)          # forged frames: the vehicle shown this far (NED) from where it hovers


@dataclass(frozen=True)
class LinkFaults:
    """One direction of a faulty link: probabilities 0..1, times in seconds."""
    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_hold_s: float = 0.005

    def __post_init__(self):
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {v!r}")
        for name in ("delay_s", "jitter_s", "reorder_hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")

    @property
    def clean(self) -> bool:
        return self == LinkFaults(reorder_hold_s=self.reorder_hold_s)


def release_delays(f: LinkFaults, rng: random.Random) -> tuple:
    """Seconds after arrival at which to send each copy of one datagram: () dropped, one or two copies."""
    if f.loss and rng.random() < f.loss:
        return ()
    n = 2 if f.duplicate and rng.random() < f.duplicate else 1
    out = []
    for _ in range(n):
        d = f.delay_s + (rng.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0)
        if f.reorder and rng.random() < f.reorder:
            d += f.reorder_hold_s
        out.append(d)
    return tuple(out)


def _udp(port: int = 0, host: str = "127.0.0.1", rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.bind((host, port))
    s.setblocking(False)
    return s


def _sendto(sock, data, addr) -> bool:
    try:
        sock.sendto(data, addr)
        return True
    except OSError:                  # a peer not (yet, or no longer) listening; a full buffer
        return False


class Relay:
    """UDP relay A <-> B with LinkFaults per direction (a_to_b: what arrives on A goes to peer_b)."""

    def __init__(self, peer_a, peer_b, a_to_b: LinkFaults = LinkFaults(), b_to_a: LinkFaults = LinkFaults(),
                 seed: int = 1, port_a: int = 0, port_b: int = 0):
        self.peer_a, self.peer_b = tuple(peer_a), tuple(peer_b)
        self.sock_a, self.sock_b = _udp(port_a, rcvbuf=1 << 20), _udp(port_b, rcvbuf=1 << 20)
        self.port_a, self.port_b = self.sock_a.getsockname()[1], self.sock_b.getsockname()[1]
        self.faults = {"a_to_b": a_to_b, "b_to_a": b_to_a}
        rng = random.Random(seed)
        self._rng = {"a_to_b": random.Random(rng.getrandbits(64)), "b_to_a": random.Random(rng.getrandbits(64))}
        self.stats = {d: {"received": 0, "sent": 0, "dropped": 0, "duplicated": 0, "send_errors": 0}
                      for d in self.faults}
        self._queue = []             # (due monotonic s, seq, direction, data)
        self._seq = 0

    def _arrive(self, direction: str, data: bytes, now: float) -> None:
        st = self.stats[direction]
        st["received"] += 1
        delays = release_delays(self.faults[direction], self._rng[direction])
        if not delays:
            st["dropped"] += 1
        st["duplicated"] += len(delays) > 1
        for d in delays:
            if d <= 0.0:
                self._send(direction, data)
            else:
                self._seq += 1
                heapq.heappush(self._queue, (now + d, self._seq, direction, data))

    def _send(self, direction: str, data: bytes) -> None:
        sock, peer = (self.sock_b, self.peer_b) if direction == "a_to_b" else (self.sock_a, self.peer_a)
        ok = _sendto(sock, data, peer)
        self.stats[direction]["sent" if ok else "send_errors"] += 1

    def run(self, stop: threading.Event, max_wait_s: float = 0.05) -> None:
        socks = {self.sock_a: "a_to_b", self.sock_b: "b_to_a"}
        q = self._queue
        while not stop.is_set():
            now = time.monotonic()
            while q and q[0][0] <= now:
                _, _, direction, data = heapq.heappop(q)
                self._send(direction, data)
            wait = max_wait_s if not q else min(max_wait_s, max(q[0][0] - time.monotonic(), 0.0))
            readable, _, _ = select.select(list(socks), [], [], wait)
            now = time.monotonic()
            for s in readable:
                while True:
                    try:
                        data, _ = s.recvfrom(MAX_DATAGRAM)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:          # ICMP from an earlier send: not this datagram's business
                        break
                    self._arrive(socks[s], data, now)

    def close(self) -> None:
        self.sock_a.close()
        self.sock_b.close()


# -- hostile peers ----------------------------------------------------------------------------------------------

def flood_payloads(rng: random.Random, oversized_share: float, pool: int = 32) -> list:
    """A cycle of hostile datagrams: oversized random (OVERSIZED_BYTES) in `oversized_share` of them, the rest
    random bytes of 1..300 bytes, half of those behind a MAVLink 2 magic (0xFD) so a parser looks further."""
    out = []
    for i in range(pool):
        if rng.random() < oversized_share:
            out.append(rng.randbytes(OVERSIZED_BYTES))
        else:
            body = rng.randbytes(rng.randint(1, 300))
            out.append(b"\xfd" + body if i % 2 else body)
    return out


def flood(target, stop: threading.Event, rate_hz: float = 2000.0, oversized_share: float = 0.5,
          seed: int = 1, burst_s: float = 0.005) -> dict:
    """Send hostile datagrams to `target` at `rate_hz` (in bursts every `burst_s`) until `stop`."""
    rng = random.Random(seed)
    payloads = flood_payloads(rng, oversized_share)
    sock = _udp()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
    stats = {"sent": 0, "send_errors": 0, "oversized": 0}
    t0, i = time.monotonic(), 0
    while not stop.is_set():
        due = int((time.monotonic() - t0) * rate_hz)
        while i < due:
            data = payloads[i % len(payloads)]
            ok = _sendto(sock, data, target)
            stats["sent" if ok else "send_errors"] += 1
            stats["oversized"] += ok and len(data) > 1500
            i += 1
        stop.wait(burst_s)
    sock.close()
    return stats


class SimTimeEstimate:
    """The vehicle's simulated time now (us), from the time stamps of its GCS stream (realtime: it runs at the
    wall clock's pace): the freshest stamp seen minus its age, kept over a 1 s window."""

    def __init__(self, sock: socket.socket):
        from offboard_ctrl.codec import MavlinkCodec
        self.sock, self.codec = sock, MavlinkCodec(250, 1)
        self.offset_s = None                 # sim time - monotonic time
        self._window_best, self._window_end = None, 0.0
        self.messages = 0

    def poll(self) -> None:
        while True:
            try:
                data, _ = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError, OSError):
                break
            now = time.monotonic()
            for _mid, _src, _comp, msg in self.codec.decode(data):
                stamp_s = _stamp_s(msg)
                if stamp_s is None:
                    continue
                self.messages += 1
                off = stamp_s - now
                if self._window_best is None or off > self._window_best:
                    self._window_best = off
                if now >= self._window_end:
                    self.offset_s, self._window_best, self._window_end = self._window_best, None, now + 1.0
                elif self.offset_s is None or off > self.offset_s:
                    self.offset_s = off

    def now_us(self) -> int | None:
        self.poll()
        return None if self.offset_s is None else int((time.monotonic() + self.offset_s) * 1e6)


def _stamp_s(msg):
    if msg is None:
        return None
    usec = getattr(msg, "time_usec", None)
    if usec:
        return usec * 1e-6
    ms = getattr(msg, "time_boot_ms", None)
    return ms * 1e-3 if ms else None


def forged_roll_norm(component_id: int) -> float:
    return FORGED_ROLL_NORM.get(component_id, FORGED_ROLL_NORM[FORGED_COMPONENTS[0]])


def forge_setpoints(target, clock_port: int, stop: threading.Event, rate_hz: float = 200.0,
                    controller_system_id: int = 2, vehicle_system_id: int = 1, frame_us: int = 2000) -> dict:
    """SET_ACTUATOR_CONTROL_TARGET group 0 claiming `controller_system_id`, alternately from each of
    FORGED_COMPONENTS, stamped with the vehicle's current frame time; thrust FORGED_THRUST_01, roll torque
    forged_roll_norm(component)."""
    from offboard_ctrl.codec import COMP_ID_AUTOPILOT, MavlinkCodec
    codecs = [(c, MavlinkCodec(controller_system_id, c)) for c in FORGED_COMPONENTS]
    clock = SimTimeEstimate(_udp(clock_port))
    sock = _udp()
    stats = {"sent": 0, "send_errors": 0, "untimed": 0}
    period, t_next, i = 1.0 / rate_hz, time.monotonic(), 0
    while not stop.is_set():
        now_us = clock.now_us()
        if now_us is None:
            stats["untimed"] += 1
        else:
            comp, codec = codecs[i % len(codecs)]
            t = (now_us // frame_us) * frame_us
            controls = (forged_roll_norm(comp), 0.0, 0.0, FORGED_THRUST_01, 0.0, 0.0, 0.0, 0.0)
            data = codec.actuator_control_target(t, 0, vehicle_system_id, COMP_ID_AUTOPILOT, controls)
            stats["sent" if _sendto(sock, data, target) else "send_errors"] += 1
            i += 1
        t_next += period
        stop.wait(max(t_next - time.monotonic(), 0.0))
    return stats


def forge_telemetry(target, clock_port: int, stop: threading.Event, hover_ned_m, rate_hz: float = 100.0,
                    frame_us: int = 2000, lead_frames: int = 1) -> dict:
    """ODOMETRY + HIGHRES_IMU frames as the vehicle (the packaged plant config's ids) at rest, level, at
    `hover_ned_m` + FORGED_OFFSET_M, stamped `lead_frames` and a half frame ahead of the vehicle's time."""
    from sitl_plant.codec import PlantCodec
    from sitl_plant.config import load_plant_config
    from sitl_plant.telemetry import TelemetryFields
    codec = PlantCodec(load_plant_config().mavlink)
    clock = SimTimeEstimate(_udp(clock_port))
    sock = _udp()
    pos = tuple(p + o for p, o in zip(hover_ned_m, FORGED_OFFSET_M))
    stats = {"sent": 0, "send_errors": 0, "untimed": 0}
    period, t_next = 1.0 / rate_hz, time.monotonic()
    while not stop.is_set():
        now_us = clock.now_us()
        if now_us is None:
            stats["untimed"] += 1
        else:
            t = (now_us // frame_us + lead_frames) * frame_us + frame_us // 2
            f = TelemetryFields(t, pos, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
            ok = _sendto(sock, b"".join(codec.encode_frame(f)), target)    # one datagram, as the vehicle sends
            stats["sent" if ok else "send_errors"] += 1
        t_next += period
        stop.wait(max(t_next - time.monotonic(), 0.0))
    return stats


# -- as a process -----------------------------------------------------------------------------------------------

def _address(text: str):
    try:
        addr = parse_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if addr is None:
        raise argparse.ArgumentTypeError("an address HOST:PORT is needed")
    return addr


def _faults(args) -> LinkFaults:
    return LinkFaults(args.loss, args.delay_s, args.jitter_s, args.duplicate, args.reorder, args.reorder_hold_s)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="faultnet.py", description=__doc__.split("\n\n")[0],
                                formatter_class=HelpFormatter)
    sub = p.add_subparsers(dest="role", required=True)
    r = sub.add_parser("relay", help="UDP relay between two peers through a faulty link (both directions)",
                       formatter_class=HelpFormatter)
    r.add_argument("--port-a", type=int, default=0, help="side A's port (0: a free one, see --ports-file)")
    r.add_argument("--port-b", type=int, default=0, help="side B's port (0: a free one)")
    r.add_argument("--peer-a", type=_address, required=True, help="where side A's traffic goes (HOST:PORT)")
    r.add_argument("--peer-b", type=_address, required=True, help="where side B's traffic goes (HOST:PORT)")
    r.add_argument("--loss", type=float, default=0.0, help="drop probability per datagram, each direction")
    r.add_argument("--delay-s", type=float, default=0.0, help="fixed delay each way, s")
    r.add_argument("--jitter-s", type=float, default=0.0, help="uniform extra delay 0..this, s")
    r.add_argument("--duplicate", type=float, default=0.0, help="probability of a second copy")
    r.add_argument("--reorder", type=float, default=0.0, help="probability a datagram is held back")
    r.add_argument("--reorder-hold-s", type=float, default=0.005, help="how long a held-back datagram waits, s")
    r.add_argument("--seed", type=int, default=1)
    r.add_argument("--ports-file", default=None, help="write 'PORT_A PORT_B' here once bound")
    f = sub.add_parser("flood", help="hostile datagrams at a port", formatter_class=HelpFormatter)
    f.add_argument("--target", type=_address, required=True)
    f.add_argument("--rate-hz", type=float, default=2000.0)
    f.add_argument("--oversized-share", type=float, default=0.5, help=f"share of {OVERSIZED_BYTES}-byte datagrams")
    f.add_argument("--seed", type=int, default=1)
    s = sub.add_parser("forge-setpoints", help="forged SET_ACTUATOR_CONTROL_TARGET at the vehicle's port",
                       formatter_class=HelpFormatter)
    t = sub.add_parser("forge-telemetry", help="forged ODOMETRY + HIGHRES_IMU frames at the controller's port",
                       formatter_class=HelpFormatter)
    for q in (s, t):
        q.add_argument("--target", type=_address, required=True)
        q.add_argument("--clock-port", type=int, required=True,
                       help="a UDP port the vehicle streams to (its GCS address): the forger's clock")
        q.add_argument("--frame-us", type=int, default=2000, help="the vehicle's frame period, us")
    s.add_argument("--rate-hz", type=float, default=200.0)
    s.add_argument("--controller-system-id", type=int, default=2)
    t.add_argument("--rate-hz", type=float, default=100.0)
    t.add_argument("--hover-ned", default="0,0,-2", help="where the vehicle hovers, N,E,D m")
    for q in (r, f, s, t):
        q.add_argument("--stats", default=None, help="write the counters here as JSON on exit")
    return p


def _stop_when_orphaned(stop: threading.Event, parent: int) -> None:
    """A flood must not outlive the benchmark that started it (killed, it cannot send SIGTERM)."""
    while not stop.wait(0.5):
        if os.getppid() != parent:
            stop.set()


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    threading.Thread(target=_stop_when_orphaned, args=(stop, os.getppid()), daemon=True).start()
    try:
        if args.role == "relay":
            relay = Relay(args.peer_a, args.peer_b, _faults(args), _faults(args), args.seed, args.port_a, args.port_b)
            if args.ports_file:
                tmp = Path(args.ports_file + ".tmp")
                tmp.write_text(f"{relay.port_a} {relay.port_b}\n")
                os.replace(tmp, args.ports_file)
            relay.run(stop)
            stats = {"faults": {k: asdict(v) for k, v in relay.faults.items()}, **relay.stats}
            relay.close()
        elif args.role == "flood":
            stats = flood(args.target, stop, args.rate_hz, args.oversized_share, args.seed)
        elif args.role == "forge-setpoints":
            stats = forge_setpoints(args.target, args.clock_port, stop, args.rate_hz, args.controller_system_id,
                                    frame_us=args.frame_us)
        else:
            hover = tuple(float(v) for v in args.hover_ned.split(","))
            stats = forge_telemetry(args.target, args.clock_port, stop, hover, args.rate_hz, args.frame_us)
    except (ValueError, OSError) as exc:
        print(f"faultnet.py {args.role}: {exc}", file=sys.stderr)
        return 2
    if args.stats:
        Path(args.stats).write_text(json.dumps(stats, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
