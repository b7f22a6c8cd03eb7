"""A tiny scripted MAVLink 2 peer for tests: plays the controller (or a GCS) against a real plant process.

Built on pymavlink.dialects.v20.common and one UDP socket bound to 127.0.0.1:0 (a free port). It receives the
plant's datagrams, can answer every telemetry frame (ODOMETRY) with SET_ACTUATOR_CONTROL_TARGET stamped with
that frame's time_usec, and can send commands, garbage, setpoints from a wrong system id and NaN controls.

    peer = MavPeer()
    proc = start_plant(["--duration-s", "0.5"], peer, tmp_path / "logs")
    try:
        peer.serve(proc, lambda frame: peer.hover_controls)
    finally:
        stop_process(proc)

Also: free_udp_port(), plant_command() / start_plant() (the plant as `python -m sitl_plant.cli`), stop_process().
"""
from __future__ import annotations

import os
import socket

from mission.launcher import free_udp_port  # noqa: F401  (re-exported for the tests)
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

REPO = Path(__file__).resolve().parents[1]


def f32(x: float) -> float:
    """x rounded to float32, as the wire carries it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]




def hover_thrust_01(vehicle_path: str = "default") -> float:
    """m g / max_thrust_n of a vehicle file: the normalised hover thrust."""
    from vehicle_interface.vehicle import load_vehicle
    v = load_vehicle(vehicle_path)
    return v.mass_kg * v.gravity_m_s2 / v.max_thrust_n


@dataclass
class Frame:
    """One telemetry frame as the peer received it."""
    time_usec: int
    odometry: object
    imu: object | None
    index: int                      # 0, 1, 2, ... in order of first arrival of each time_usec
    repeat: int                     # 0 the first time this time_usec arrived, 1 for the first resend, ...


@dataclass
class Stats:
    frames: int = 0
    resent_frames_seen: int = 0
    answers: int = 0
    by_type: dict = field(default_factory=dict)


class MavPeer:
    """A scripted MAVLink peer on 127.0.0.1:<free port>."""

    def __init__(self, system_id: int = 2, component_id: int = 191, thrust_01: float | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.address = f"127.0.0.1:{self.port}"
        self.system_id, self.component_id = system_id, component_id
        self._mav = {}                       # sysid -> MAVLink encoder
        self._parser = mavlink.MAVLink(None, 255, 0)
        self.plant_addr = None               # learned from the first datagram, or set by the caller
        self.messages = []                   # every message received, in order
        self.datagrams = []                  # per datagram received: its message types, in order
        self.stats = Stats()
        self._imu = None
        self._seen = {}                      # time_usec -> times seen
        self.hover_controls = [0.0, 0.0, 0.0, hover_thrust_01() if thrust_01 is None else thrust_01,
                               0.0, 0.0, 0.0, 0.0]

    # -- receiving -------------------------------------------------------------------------------------------------

    def recv(self, timeout: float = 1.0) -> list:
        """Messages of the next datagram (empty list on timeout or on an ICMP error)."""
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, addr = self.sock.recvfrom(65535)
        except (socket.timeout, ConnectionRefusedError, ConnectionResetError):
            return []
        if self.plant_addr is None:
            self.plant_addr = addr
        p = self._parser
        p.buf, p.buf_index, p.expected_length, p.have_prefix_error = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2, False
        msgs = p.parse_buffer(data) or []
        self.datagrams.append([m.get_type() for m in msgs])
        for m in msgs:
            self.messages.append(m)
            self.stats.by_type[m.get_type()] = self.stats.by_type.get(m.get_type(), 0) + 1
        return msgs

    def wait_for(self, msg_type: str, timeout: float = 2.0, pred=None):
        """The next message of `msg_type` (satisfying pred), or None after `timeout`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.recv(end - time.monotonic()):
                if m.get_type() == msg_type and (pred is None or pred(m)):
                    return m
        return None

    def of_type(self, msg_type: str) -> list:
        return [m for m in self.messages if m.get_type() == msg_type]

    def next_frame(self, timeout: float = 1.0):
        """The next telemetry frame (an ODOMETRY; the HIGHRES_IMU before it is attached), or None."""
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            for m in self.recv(left):
                t = m.get_type()
                if t == "HIGHRES_IMU":
                    self._imu = m
                elif t == "ODOMETRY":
                    rep = self._seen.get(m.time_usec, 0)
                    self._seen[m.time_usec] = rep + 1
                    imu = self._imu if self._imu is not None and self._imu.time_usec == m.time_usec else None
                    if rep == 0:
                        self.stats.frames += 1
                    else:
                        self.stats.resent_frames_seen += 1
                    return Frame(m.time_usec, m, imu, len(self._seen) - 1, rep)

    # -- sending ---------------------------------------------------------------------------------------------------

    def _encoder(self, sysid):
        sysid = self.system_id if sysid is None else sysid
        mav = self._mav.get(sysid)
        if mav is None:
            mav = self._mav[sysid] = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=self.component_id)
        return mav

    def send(self, msg, sysid: int | None = None):
        mav = self._encoder(sysid)
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        self.send_raw(buf)
        return buf

    def send_raw(self, data: bytes):
        assert self.plant_addr is not None, "no plant address yet: receive something first or set plant_addr"
        try:
            self.sock.sendto(data, self.plant_addr)
        except (ConnectionRefusedError, ConnectionResetError):
            pass

    def setpoint(self, time_usec: int, controls, sysid: int | None = None, group: int = 0, target_system: int = 1):
        c = list(controls) + [0.0] * (8 - len(controls))
        self.send(mavlink.MAVLink_set_actuator_control_target_message(time_usec, group, target_system, 1, c), sysid)

    def command_long(self, command: int, *params, target_system: int = 1, target_component: int = 1):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(target_system, target_component, command, 0, *p))

    def arm(self, armed: bool = True):
        self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)

    def send_garbage(self):
        """Three datagrams that are not valid MAVLink: random bytes, a truncated message, a bad CRC."""
        self.send_raw(os.urandom(37))
        good = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 9, 9))
        self.send_raw(good[:-4])
        bad = bytearray(good)
        bad[-1] ^= 0xFF
        self.send_raw(bytes(bad))

    # -- scripted controller ---------------------------------------------------------------------------------------

    def serve(self, proc, policy, timeout_s: float = 30.0, idle_s: float = 0.05) -> Stats:
        """Answer frames until the plant process `proc` exits (or timeout_s). policy(frame) returns the 8
        controls to send, or None to send nothing for this arrival of the frame."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            frame = self.next_frame(idle_s)
            if frame is None:
                if proc is not None and proc.poll() is not None:
                    break
                continue
            controls = policy(frame)
            if controls is not None:
                self.setpoint(frame.time_usec, controls)
                self.stats.answers += 1
        return self.stats

    def close(self):
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# -- the plant as a process -----------------------------------------------------------------------------------------

def plant_command(args, peer: MavPeer | None, log_dir, listen_port: int | None = None) -> list:
    cmd = [sys.executable, "-m", "sitl_plant.cli"]
    cmd += ["--listen-port", str(listen_port if listen_port is not None else free_udp_port())]
    if peer is not None:
        cmd += ["--controller-address", peer.address]
    cmd += ["--gcs-address", "none", "--log-dir", str(log_dir)]
    return cmd + [str(a) for a in args]


def start_plant(args, peer: MavPeer | None, log_dir, listen_port: int | None = None) -> subprocess.Popen:
    """Start `python -m sitl_plant.cli` talking to `peer`; the caller must stop_process() it."""
    port = listen_port if listen_port is not None else free_udp_port()
    proc = subprocess.Popen(plant_command(args, peer, log_dir, port), cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.listen_port = port
    if peer is not None:
        peer.plant_addr = ("127.0.0.1", port)
    return proc


def stop_process(proc: subprocess.Popen, timeout: float = 5.0):
    """Make sure `proc` is gone (no orphans): wait, then terminate, then kill."""
    if proc.poll() is None:
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    out, err = proc.communicate()
    return out, err


def memory_net():
    """plant (1), controller (2) and GCS (3) MemoryTransport endpoints on one in-memory network."""
    from vehicle_interface.transport import MemoryTransport
    names = (("plant", 1), ("ctrl", 2), ("gcs", 3))
    ts = [MemoryTransport(n) for n in names]
    net = {n: t for n, t in zip(names, ts)}
    for t in ts:
        t._network = net
    return ts
