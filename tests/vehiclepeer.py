"""A scripted fake vehicle for the controller-process tests: MAVLink 2 common over UDP, system 1 component 1.

It sends telemetry frames (HIGHRES_IMU then ODOMETRY, same time_usec, two datagrams) to the controller's
port from a socket bound to 127.0.0.1:0 and collects everything the controller sends back. `exchange`
behaves like a lockstep simulator: it re-sends the frame until the answer stamped with its time_usec
arrives (which also covers the controller still starting up).
"""
from __future__ import annotations

import math
import os
import socket

from mission.launcher import free_udp_port  # noqa: F401  (re-exported for the tests)
import struct
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from offboard_ctrl.measurement import Measurement

REPO = Path(__file__).resolve().parents[1]
HOVER_MISSION = REPO / "vehicle_interface" / "data" / "missions" / "hover.yaml"
PY_PREFIX = []           # e.g. ["-m", "cProfile", "-o", "prof.out"] to profile the controller


def f32(values):
    fmt = f"<{len(values)}f"
    return struct.unpack(fmt, struct.pack(fmt, *values))




def hover_measurement(plan, time_usec: int, gravity_m_s2: float = 9.81, **override) -> Measurement:
    """A vehicle at rest at the mission's start pose, as the wire carries it (float32)."""
    x, y, z = plan.start_pos_m                       # z-up
    yaw_ned = -plan.start_yaw_rad
    fields = {
        "pos_ned_m": (x, -y, -z),
        "vel_ned_m_s": (0.0, 0.0, 0.0),
        "q_wxyz": (math.cos(0.5 * yaw_ned), 0.0, 0.0, math.sin(0.5 * yaw_ned)),
        "omega_frd_rad_s": (0.0, 0.0, 0.0),
        "specific_force_frd_m_s2": (0.0, 0.0, -gravity_m_s2),
    }
    fields.update(override)
    return Measurement(time_usec, **{k: f32(v) for k, v in fields.items()})


def pack(mav, msg) -> bytes:
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


def frame_datagrams(mav, m: Measurement):
    """HIGHRES_IMU and ODOMETRY datagrams carrying `m` (as the sitl-plant sends a frame)."""
    imu = mavlink2.MAVLink_highres_imu_message(
        m.time_usec, *m.specific_force_frd_m_s2, *m.omega_frd_rad_s, 0.0, 0.0, 0.0, 101325.0, 0.0, 0.0,
        20.0, 0x3F, 0)
    odo = mavlink2.MAVLink_odometry_message(
        m.time_usec, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, *m.pos_ned_m, list(m.q_wxyz),
        *m.vel_ned_m_s, *m.omega_frd_rad_s, [math.nan] * 21, [math.nan] * 21, 0, 0, 100)
    return pack(mav, imu), pack(mav, odo)


def start_controller(*args, log_dir, stderr_path=None, capture=False) -> subprocess.Popen:
    """`python -m offboard_ctrl.cli ARGS --log-dir LOG_DIR`; stderr to a file, a pipe (capture) or nowhere."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, *PY_PREFIX, "-m", "offboard_ctrl.cli", *map(str, args), "--log-dir", str(log_dir)]
    if stderr_path:
        with open(stderr_path, "w") as err:
            return subprocess.Popen(cmd, cwd=str(REPO), env=env, stdout=subprocess.DEVNULL, stderr=err, text=True)
    err = subprocess.PIPE if capture else subprocess.DEVNULL
    return subprocess.Popen(cmd, cwd=str(REPO), env=env, stdout=subprocess.DEVNULL, stderr=err, text=True)


def stop(proc: subprocess.Popen, timeout_s: float = 5.0):
    """Kill the process if it is still running; return its exit code."""
    if proc.poll() is None:
        proc.kill()
    return proc.wait(timeout_s)


class VehiclePeer:
    def __init__(self, ctrl_port: int, system_id: int = 1, component_id: int = 1):
        self.ctrl_addr = ("127.0.0.1", ctrl_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=0)
        self.received = []              # every message from the controller, in order
        self.answers = {}               # time_usec -> list of SET_ACTUATOR_CONTROL_TARGET messages

    # -- sending -------------------------------------------------------------------------------------------
    def pack(self, msg) -> bytes:
        return pack(self.mav, msg)

    def send_raw(self, data: bytes):
        try:
            self.sock.sendto(data, self.ctrl_addr)
        except ConnectionRefusedError:
            pass                        # the controller is not listening yet

    def frame_datagrams(self, m: Measurement):
        return frame_datagrams(self.mav, m)

    def send_frame(self, m: Measurement):
        for d in self.frame_datagrams(m):
            self.send_raw(d)

    def send_heartbeat(self, armed: bool = True):
        base_mode = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        self.send_raw(self.pack(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_GENERIC, base_mode, 0, mavlink2.MAV_STATE_ACTIVE, 3)))

    # -- receiving -----------------------------------------------------------------------------------------
    def recv(self, timeout_s: float) -> list:
        self.sock.settimeout(max(timeout_s, 1e-4))
        out = []
        try:
            data, _ = self.sock.recvfrom(65535)
        except (socket.timeout, ConnectionRefusedError):
            return out
        msgs = self.rx.parse_buffer(data) or []
        for msg in msgs:
            self.received.append(msg)
            if msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET":
                self.answers.setdefault(msg.time_usec, []).append(msg)
            out.append(msg)
        return out

    def collect(self, duration_s: float) -> list:
        end = time.monotonic() + duration_s
        out = []
        while (left := end - time.monotonic()) > 0:
            out += self.recv(left)
        return out

    def wait_for(self, predicate, timeout_s: float):
        for msg in self.received:
            if predicate(msg):
                return msg
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            for msg in self.recv(left):
                if predicate(msg):
                    return msg
        return None

    def exchange(self, m: Measurement, timeout_s: float = 15.0, resend_s: float = 0.2):
        """Send the frame, re-sending every resend_s, until its answer arrives; return the answer."""
        n = len(self.answers.get(m.time_usec, []))
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.send_frame(m)
            resend_at = time.monotonic() + resend_s
            while (left := min(resend_at, end) - time.monotonic()) > 0:
                self.recv(left)
                got = self.answers.get(m.time_usec, [])
                if len(got) > n:
                    return got[n]
        raise TimeoutError(f"no answer to frame {m.time_usec}")

    def messages(self, mtype: str) -> list:
        return [m for m in self.received if m.get_type() == mtype]

    def close(self):
        self.sock.close()
