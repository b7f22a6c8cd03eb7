"""The plant's log writers: groundtruth.csv.gz, telemetry.tlog, status, summary.json (formats: docs/protocol.md, Logs).

GroundTruthLog writes sitl_plant.groundtruth.COLUMNS as %.17g (every float64 reloads exactly), gzip-compressed
(vehicle_interface.logformat); TlogWriter writes each MAVLink message as an 8-byte big-endian microsecond stamp
(simulated time by default) + its raw bytes (MAVProxy/QGC tlog); both buffer until flush() (the process flushes
them every logformat.flush_every_frames) and raise logformat.LogWriteError naming the file on a write error.
StatusFile keeps one line of progress (simulated and wall seconds) for a supervisor (summary.json:
logformat.JsonFile). No clock decisions and no MAVLink here.
"""
from __future__ import annotations

import math
import os
import struct
import time
from pathlib import Path

from vehicle_interface.logformat import open_log, row_format

from .groundtruth import COLUMNS


GROUNDTRUTH_FILE = "groundtruth.csv.gz"
TLOG_FILE = "telemetry.tlog"
STATUS_FILE = "status"


class GroundTruthLog:
    """CSV with sitl_plant.groundtruth.COLUMNS; %.17g round-trips every float64 exactly; gzip when path ends .gz."""

    def __init__(self, path: Path):
        self.path = path
        self._f = open_log(path)
        self._f.write(",".join(COLUMNS) + "\n")
        self._fmt = row_format("f" * len(COLUMNS))
        self.rows = 0

    def write(self, row):
        self._f.write(self._fmt % row)
        self.rows += 1

    def flush(self):
        self._f.flush()

    def close(self):
        self._f.close()


class TlogWriter:
    """MAVLink telemetry log: per message, uint64 big-endian microseconds + the raw bytes. `now_us()` gives the
    stamp (wall_us, or sim_stamp_us: the plant process's default)."""

    _ts = struct.Struct(">Q").pack

    def __init__(self, path: Path, now_us=None):
        self.path = path
        self.now_us = now_us if now_us is not None else wall_us
        self._f = open_log(path, binary=True)
        self.messages = 0

    def write(self, data: bytes, t_us: int):
        self._f.write(self._ts(t_us) + data)
        self.messages += 1

    def write_pair(self, first: bytes, second: bytes, t_us: int):
        """Two messages with one timestamp (a telemetry frame), in one buffered write."""
        ts = self._ts(t_us)
        self._f.write(ts + first + ts + second)
        self.messages += 2

    def flush(self):
        self._f.flush()

    def close(self):
        self._f.close()


class StatusFile:
    """One line, rewritten in place: 'sim_time_s wall_time_s' (fixed width, one write each), so a supervisor can
    show progress while the plant flies (sitl-mission fly). wall_time_s counts from the flight loop's start."""

    WIDTH = 16

    def __init__(self, path: Path):
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)

    def write(self, sim_time_s: float, wall_time_s: float):
        w = self.WIDTH
        os.pwrite(self._fd, f"{sim_time_s:{w}.3f} {wall_time_s:{w}.3f}\n".encode(), 0)

    def close(self):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_status(path) -> tuple | None:
    """(sim_time_s, wall_time_s) of a StatusFile, or None while it is absent, empty or being rewritten."""
    try:
        with open(path) as f:
            sim, wall = (float(v) for v in f.read().split())
    except (OSError, ValueError):
        return None
    return sim, wall


def wall_us() -> int:
    return time.time_ns() // 1000


def sim_stamp_us(plant, epoch_us: int):
    """A tlog clock in simulated time: epoch_us (the wall clock at start) + the plant's simulated time_us."""
    return lambda: epoch_us + plant.time_us


def latency_ms(latencies) -> dict:
    """count, and median / p99 / max / mean in milliseconds of wall-clock latencies in seconds."""
    lat = sorted(latencies)
    out = {"count": len(lat)}
    if lat:
        out.update(median=1e3 * percentile(lat, 50.0), p99=1e3 * percentile(lat, 99.0), max=1e3 * lat[-1],
                   mean=1e3 * sum(lat) / len(lat))
    return out


def percentile(sorted_values, q: float) -> float:
    """Linear-interpolation percentile (numpy's default) of an already sorted list."""
    n = len(sorted_values)
    if n == 1:
        return sorted_values[0]
    pos = (n - 1) * q / 100.0
    lo = int(math.floor(pos))
    hi = min(lo + 1, n - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)
