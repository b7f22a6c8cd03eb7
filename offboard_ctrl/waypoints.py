"""Waypoint missions and the time-based sequencer the controller flies. Pure (parsing takes text, not paths).

A mission is a start pose and a list of waypoints, each the reference for `hold_s` seconds, in order; the
reference for t in [t_i, t_i + hold_i) is waypoint i (the paper's "for t_i < t <= t_i+1" sampled at the start
of each control step). Positions are stored in the paper's z-up frame; files state their frame explicitly.

YAML: name, frame (ned | zup), start {position_m, yaw_deg}, waypoints [{position_m, hold_s, yaw_deg}],
acceptance_radius_m (for "waypoint reached" reports). QGC WPL 110: tab-separated, 12 columns; line 0 is the
start, each NAV_WAYPOINT (16) in MAV_FRAME_LOCAL_NED (1) gives x, y, z (m), param1 hold (s), param4 yaw (deg).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from functools import cached_property

import yaml

from vehicle_interface.frames import zup_from_ned


class MissionError(ValueError):
    """A mission file is malformed; the message names the file and the problem."""


@dataclass(frozen=True)
class Waypoint:
    pos_m: tuple          # z-up
    yaw_rad: float        # z-up (counter-clockwise from north)
    hold_s: float


@dataclass(frozen=True)
class MissionPlan:
    name: str
    start_pos_m: tuple
    start_yaw_rad: float
    waypoints: tuple
    acceptance_radius_m: float = 0.1

    @property
    def duration_s(self) -> float:
        return sum(w.hold_s for w in self.waypoints)

    @cached_property
    def switch_times_s(self) -> tuple:
        """Start time of each waypoint's window."""
        out, t = [], 0.0
        for w in self.waypoints:
            out.append(t)
            t += w.hold_s
        return tuple(out)

    def index_at(self, t_s: float) -> int:
        """Index of the waypoint that is the reference at time t (clamped to the last one)."""
        i = bisect_right(self.switch_times_s, t_s + 1e-9) - 1
        return min(max(i, 0), len(self.waypoints) - 1)

    def next_switch_s(self, t_s: float) -> float:
        """The first time after t at which `index_at` changes (inf after the last switch): t + 1e-9 >= it."""
        i = bisect_right(self.switch_times_s, t_s + 1e-9)
        return self.switch_times_s[i] if i < len(self.switch_times_s) else math.inf

    def reference_at(self, t_s: float):
        w = self.waypoints[self.index_at(t_s)]
        return w.pos_m, w.yaw_rad


def _ned_to_zup(p):
    return zup_from_ned(tuple(float(x) for x in p))


def _check_keys(item, allowed, required, where: str, source: str) -> None:
    """MissionError naming the first unknown or missing key of mapping `item` (at `where`, '' for the top)."""
    if not isinstance(item, dict):
        raise MissionError(f"{source}: {where or 'the file'} must be a mapping")
    prefix = f"{where}." if where else ""
    for key in item:
        if key not in allowed:
            raise MissionError(f"{source}: unknown key '{prefix}{key}'")
    for key in required:
        if key not in item:
            raise MissionError(f"{source}: missing key '{prefix}{key}'")


def parse_yaml_mission(text: str, source: str) -> MissionPlan:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MissionError(f"{source}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise MissionError(f"{source}: expected a mapping")
    _check_keys(data, ("name", "frame", "start", "waypoints", "acceptance_radius_m", "description"),
                ("frame", "start", "waypoints"), "", source)
    frame = data["frame"]
    if frame not in ("ned", "zup"):
        raise MissionError(f"{source}: frame must be 'ned' or 'zup', got {frame!r}")
    conv = _ned_to_zup if frame == "ned" else (lambda p: tuple(float(x) for x in p))
    ysign = -1.0 if frame == "ned" else 1.0      # NED yaw is clockwise, z-up yaw counter-clockwise

    def pos(item, where):
        p = item.get("position_m")
        if not isinstance(p, (list, tuple)) or len(p) != 3 or not all(isinstance(x, (int, float)) for x in p):
            raise MissionError(f"{source}: {where}.position_m needs 3 numbers")
        return conv(p)

    start = data["start"]
    if not isinstance(start, dict):
        raise MissionError(f"{source}: start must be a mapping")
    if not isinstance(data["waypoints"], list) or not data["waypoints"]:
        raise MissionError(f"{source}: waypoints must be a non-empty list")
    wps = []
    for i, item in enumerate(data["waypoints"]):
        where = f"waypoints[{i}]"
        _check_keys(item, ("position_m", "hold_s", "yaw_deg"), ("hold_s",), where, source)
        hold = item["hold_s"]
        if not isinstance(hold, (int, float)) or hold <= 0:
            raise MissionError(f"{source}: {where}.hold_s must be a positive number")
        wps.append(Waypoint(pos(item, where), ysign * math.radians(float(item.get("yaw_deg", 0.0))), float(hold)))
    return MissionPlan(str(data.get("name", source)), pos(start, "start"),
                       ysign * math.radians(float(start.get("yaw_deg", 0.0))), tuple(wps),
                       float(data.get("acceptance_radius_m", 0.1)))


def parse_qgc_wpl(text: str, source: str) -> MissionPlan:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise MissionError(f"{source}: first line must be 'QGC WPL 110'")
    rows = []
    for n, ln in enumerate(lines[1:], start=2):
        cols = ln.split("\t")
        if len(cols) != 12:
            raise MissionError(f"{source}: line {n}: expected 12 tab-separated columns, got {len(cols)}")
        try:
            rows.append([int(cols[0]), int(cols[1]), int(cols[2]), int(cols[3])] + [float(c) for c in cols[4:11]]
                        + [int(cols[11])])
        except ValueError:
            raise MissionError(f"{source}: line {n}: not a number") from None
    if len(rows) < 2:
        raise MissionError(f"{source}: needs a start line and at least one waypoint")
    for n, r in enumerate(rows, start=2):
        if r[2] != 1:
            raise MissionError(f"{source}: line {n}: only frame 1 (MAV_FRAME_LOCAL_NED) is supported, got {r[2]}")
        if r[3] != 16:
            raise MissionError(f"{source}: line {n}: only command 16 (MAV_CMD_NAV_WAYPOINT) is supported")
    start = rows[0]
    wps = []
    for n, r in enumerate(rows[1:], start=3):
        if r[4] <= 0:
            raise MissionError(f"{source}: line {n}: param1 (hold time, s) must be positive")
        wps.append(Waypoint(_ned_to_zup(r[8:11]), -math.radians(r[7]), r[4]))
    return MissionPlan(source, _ned_to_zup(start[8:11]), -math.radians(start[7]), tuple(wps))


def parse_mission(text: str, source: str) -> MissionPlan:
    """YAML or QGC WPL 110 (recognised by its first line)."""
    if text.lstrip().startswith("QGC WPL"):
        return parse_qgc_wpl(text, source)
    return parse_yaml_mission(text, source)


def load_mission(path) -> MissionPlan:
    try:
        with open(path) as fh:
            text = fh.read()
    except OSError as exc:
        raise MissionError(f"{path}: cannot read: {exc.strerror}") from None
    return parse_mission(text, str(path))
