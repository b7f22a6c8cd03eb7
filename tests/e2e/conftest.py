"""The `vehicle` fixture: a real `sitl-plant` process with a dialect, realtime from boot, on the ground, on free
loopback ports, its logs in tmp_path; stopped (SIGTERM, then kill) when the test ends.

    def test_x(vehicle):
        v = vehicle("px4")                     # MAVSDK listens where the plant sends the offboard link
        run(mavsdk_px4_flight(v.mavsdk_url))
        v.stop(); v.tlog                       # after the run: telemetry.tlog

The client's port is where the plant streams: `link="controller"` (PX4's offboard/companion link, MAVSDK's
udpin://0.0.0.0:14540 convention) or `link="gcs"` (MAVProxy's udpin on 14550); the other address points at a
socket the fixture holds and never reads, so nothing else on the machine gets the plant's traffic.
"""
from __future__ import annotations

import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from mavpeer import REPO, free_udp_port, stop_process


@dataclass
class Vehicle:
    proc: subprocess.Popen
    dialect: str
    client_port: int
    log_dir: Path
    cmd: list
    _sink: socket.socket = field(repr=False)
    output: tuple = ("", "")
    stopped: bool = False

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://0.0.0.0:{self.client_port}"

    @property
    def mavutil_url(self) -> str:
        return f"udpin:127.0.0.1:{self.client_port}"

    @property
    def tlog(self) -> Path:
        return self.log_dir / "telemetry.tlog"

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> tuple:
        """SIGTERM (the plant closes its logs), wait, kill if needed; (stdout, stderr)."""
        if not self.stopped:
            if self.proc.poll() is None:
                self.proc.terminate()
            self.output = stop_process(self.proc, timeout=10.0)
            self._sink.close()
            self.stopped = True
        return self.output

    def describe(self) -> str:
        """The plant's command line and what it printed (for failure messages)."""
        return f"plant: {' '.join(self.cmd)}\nexit code: {self.proc.returncode}\nstderr: {self.output[1][-2000:]}"


@pytest.fixture
def vehicle(tmp_path):
    """A factory: vehicle(dialect, link=None, *extra_args) starts a plant (link: 'controller' for px4,
    'gcs' for ardupilot unless given) and returns a Vehicle; every one started is stopped at teardown."""
    started = []

    def start(dialect: str, link: str | None = None, *extra) -> Vehicle:
        link = link or ("controller" if dialect == "px4" else "gcs")
        client = free_udp_port()
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", 0))
        other = f"127.0.0.1:{sink.getsockname()[1]}"
        mine = f"127.0.0.1:{client}"
        log_dir = tmp_path / f"plant-{dialect}-{len(started)}"
        cmd = [sys.executable, "-m", "sitl_plant.cli", "--dialect", dialect, "--clock", "realtime",
               "--start-ned", "0,0,0", "--listen-port", str(free_udp_port()),
               "--controller-address", mine if link == "controller" else other,
               "--gcs-address", mine if link == "gcs" else other, "--log-dir", str(log_dir), *map(str, extra)]
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        v = Vehicle(proc, dialect, client, log_dir, cmd, sink)
        started.append(v)
        return v

    yield start
    for v in started:
        v.stop()


@pytest.fixture
def explain(request):
    """explain(vehicle) -> str: what the plant printed, for an assertion message."""
    def text(v: Vehicle) -> str:
        if v.alive():
            return f"plant still running: {' '.join(v.cmd)}"
        v.stop()
        return v.describe()
    return text


from firmware import ardupilot_sitl, px4_sitl  # noqa: E402,F401  (the firmware fixtures, tests/e2e/firmware.py)
