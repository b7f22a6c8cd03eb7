"""Waypoint missions and the time-based sequencer the controller flies. Pure (parsing takes text, not paths).

A mission is a start pose and a list of waypoints, each the reference for `hold_s` seconds, in order; the
reference for t in [t_i, t_i + hold_i) is waypoint i (the paper's "for t_i < t <= t_i+1" sampled at the start
of each control step). Positions are stored in the paper's z-up frame; files state their frame explicitly.

YAML: name, frame (ned | zup), start {position_m, yaw_deg}, waypoints [{position_m, hold_s, yaw_deg}],
acceptance_radius_m (for "waypoint reached" reports), flight_box {horizontal_m, up_m} (optional). Every number is
finite (yaw_deg, position_m), hold_s and acceptance_radius_m > 0; every position (start and waypoints, of both
formats) is on or above the ground (home altitude: z-up z >= 0, NED down <= 0) and inside the flight box around
home (default 10 km horizontally from home, 1 km above it: `FlightBox`). QGC WPL 110 (read by pymavlink.mavwp; `parse_qgc_wpl`
states the rows), written back by `format_qgc_wpl`.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from functools import cached_property

from vehicle_interface.frames import ned_from_zup, zup_from_ned
from vehicle_interface.geo import DEFAULT_HOME, FlatEarth
from vehicle_interface.yamlconfig import ConfigError, Positive, Vec3, build, check_value, parse_mapping, read_text


class MissionError(ValueError):
    """A mission file is malformed; the message names the file and the problem."""


@dataclass(frozen=True)
class FlightBox:
    """Where a mission may go, around home (the local origin): within `horizontal_m` of it horizontally and at
    most `up_m` above it. The default is generous (10 km, 1 km): it catches a unit slip or a typo (1e9 m), not a
    real mission."""
    horizontal_m: Positive = 10_000.0
    up_m: Positive = 1_000.0

    def problem(self, pos_zup_m) -> str | None:
        """None if `pos_zup_m` (x, y, z up, m) is above ground and inside the box, else what is wrong."""
        x, y, z = pos_zup_m
        if z < 0:
            return f"is {-z:g} m below the ground (home altitude; z-up z and NED down must put it at or above 0)"
        if z > self.up_m:
            return f"is {z:g} m above home, outside the flight box (flight_box.up_m = {self.up_m:g})"
        if math.hypot(x, y) > self.horizontal_m:
            return (f"is {math.hypot(x, y):g} m from home horizontally, outside the flight box "
                    f"(flight_box.horizontal_m = {self.horizontal_m:g})")
        return None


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
    home_global: tuple | None = None     # (lat deg, lon deg, alt m AMSL) of a global QGC file's row 0, else None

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
    data = parse_mapping(text, source, MissionError)
    _check_keys(data, ("name", "frame", "start", "waypoints", "acceptance_radius_m", "description", "flight_box"),
                ("frame", "start", "waypoints"), "", source)
    frame = data["frame"]
    if frame not in ("ned", "zup"):
        raise MissionError(f"{source}: frame must be 'ned' or 'zup', got {frame!r}")
    conv = _ned_to_zup if frame == "ned" else (lambda p: tuple(float(x) for x in p))
    ysign = -1.0 if frame == "ned" else 1.0      # NED yaw is clockwise, z-up yaw counter-clockwise

    box = FlightBox()
    if "flight_box" in data:
        try:
            box = build(FlightBox, data["flight_box"], source, "flight_box")
        except ConfigError as exc:
            raise MissionError(str(exc)) from None

    def value(tp, item, key, where, default=None):
        if key not in item:
            return default
        return check_value(tp, item[key], f"{source}: {where}{key}", MissionError)

    def pos(item, where):
        p = item.get("position_m")
        if not isinstance(p, (list, tuple)) or len(p) != 3:
            raise MissionError(f"{source}: {where}.position_m needs 3 numbers, got {p!r}")
        zup = conv(value(Vec3, item, "position_m", f"{where}."))
        problem = box.problem(zup)
        if problem is not None:
            raise MissionError(f"{source}: {where}.position_m {list(p)} {problem}")
        return zup

    start = data["start"]
    if not isinstance(start, dict):
        raise MissionError(f"{source}: start must be a mapping")
    _check_keys(start, ("position_m", "yaw_deg"), ("position_m",), "start", source)
    if not isinstance(data["waypoints"], list) or not data["waypoints"]:
        raise MissionError(f"{source}: waypoints must be a non-empty list")
    wps = []
    for i, item in enumerate(data["waypoints"]):
        where = f"waypoints[{i}]"
        _check_keys(item, ("position_m", "hold_s", "yaw_deg"), ("hold_s",), where, source)
        hold = value(Positive, item, "hold_s", f"{where}.")
        yaw = value(float, item, "yaw_deg", f"{where}.", 0.0)
        wps.append(Waypoint(pos(item, where), ysign * math.radians(yaw), hold))
    name = data.get("name", source)
    if not isinstance(name, str):
        raise MissionError(f"{source}: name: expected a string, got {name!r}")
    return MissionPlan(name, pos(start, "start"), ysign * math.radians(value(float, start, "yaw_deg", "start.", 0.0)),
                       tuple(wps), value(Positive, data, "acceptance_radius_m", "", 0.1))


_LOCAL_NED = 1
_GLOBAL_ABSOLUTE = (0, 5)        # MAV_FRAME_GLOBAL, GLOBAL_INT: altitude AMSL
_GLOBAL_RELATIVE = (3, 6)        # MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT): altitude above home
_NAV_WAYPOINT = 16


def _qgc_items(text: str, source: str) -> list:
    """The MISSION_ITEMs of a QGC WPL 110 text, read by pymavlink's mavwp one line at a time (errors name it)."""
    from pymavlink import mavwp         # imports mavutil: only when a WPL file is read
    lines = text.splitlines()
    if not lines or lines[0].strip() != "QGC WPL 110":
        raise MissionError(f"{source}: first line must be 'QGC WPL 110'")
    loader = mavwp.MAVWPLoader()
    for n, line in enumerate(lines[1:], start=2):
        try:
            loader._read_waypoints_v110([line])   # what MAVWPLoader.load(path) does per line, minus the open()
        except mavwp.MAVWPError as exc:
            raise MissionError(f"{source}: line {n}: expected 12 tab-separated columns ({exc})") from None
        except ValueError:
            raise MissionError(f"{source}: line {n}: not a number") from None
    return [loader.wp(i) for i in range(loader.count())]


def _local_ned(item, geo, source: str, n: int) -> tuple:
    """An item's position in local NED (m): frame 1 as it is, global frames around home (`geo`)."""
    if item.frame == _LOCAL_NED:
        return (item.x, item.y, item.z)
    if item.frame in _GLOBAL_ABSOLUTE + _GLOBAL_RELATIVE:
        if geo is None:
            raise MissionError(f"{source}: line {n}: a global frame ({item.frame}) needs home in row 0 "
                               "(frame 0, MAV_FRAME_GLOBAL)")
        alt = item.z if item.frame in _GLOBAL_ABSOLUTE else geo.home_alt_m + item.z
        return geo.ned_from_global(item.x, item.y, alt)
    raise MissionError(f"{source}: line {n}: frame {item.frame} is not supported (1 MAV_FRAME_LOCAL_NED, "
                       "0/5 GLOBAL, 3/6 GLOBAL_RELATIVE_ALT)")


def _qgc_position(ned, source: str, n: int) -> tuple:
    """A QGC row's local NED position as z-up, checked like a YAML mission's (finite, above ground, default box)."""
    zup = _ned_to_zup(ned)
    if not all(math.isfinite(v) for v in zup):
        raise MissionError(f"{source}: line {n}: the position must be finite numbers, got {tuple(ned)}")
    problem = FlightBox().problem(zup)
    if problem is not None:
        raise MissionError(f"{source}: line {n}: the position (NED {tuple(round(v, 3) for v in ned)} m) {problem}")
    return zup


def parse_qgc_wpl(text: str, source: str) -> MissionPlan:
    """QGC WPL 110 through pymavlink.mavwp. Row 0: home (frame 0 or 5, as Mission Planner and QGC write it:
    the origin of local NED and the start, yaw param4) or the start pose in local NED (frame 1). Other rows:
    NAV_WAYPOINT (16), param1 hold (s), param4 yaw (deg), in frame 1 or a global frame, converted around home
    by vehicle_interface.geo."""
    items = _qgc_items(text, source)
    if len(items) < 2:
        raise MissionError(f"{source}: needs a start line and at least one waypoint")
    home = items[0]
    geo = None
    if home.frame in _GLOBAL_ABSOLUTE:
        geo = FlatEarth(home.x, home.y, home.z)
    elif home.frame != _LOCAL_NED:
        raise MissionError(f"{source}: line 2: row 0 (home) must be in frame 0 (MAV_FRAME_GLOBAL, altitude AMSL) "
                           f"or 1 (MAV_FRAME_LOCAL_NED), got {home.frame}")
    wps = []
    for n, item in enumerate(items[1:], start=3):
        if item.command != _NAV_WAYPOINT:
            raise MissionError(f"{source}: line {n}: only command 16 (MAV_CMD_NAV_WAYPOINT) is supported, "
                               f"got {item.command}")
        if not math.isfinite(item.param4):
            raise MissionError(f"{source}: line {n}: param4 (yaw, deg) must be a finite number, got {item.param4}")
        if not (item.param1 > 0 and math.isfinite(item.param1)):
            raise MissionError(f"{source}: line {n}: param1 (hold time, s) must be positive: the missions here "
                               "are time-based, each waypoint the reference for its hold time")
        wps.append(Waypoint(_qgc_position(_local_ned(item, geo, source, n), source, n), -math.radians(item.param4),
                            item.param1))
    start = _qgc_position(_local_ned(home, None, source, 2), source, 2) if geo is None else (0.0, 0.0, 0.0)
    home_global = None if geo is None else (home.x, home.y, home.z)
    return MissionPlan(source, start, -math.radians(home.param4), tuple(wps), home_global=home_global)


def format_qgc_wpl(plan: MissionPlan, frame: str = "local", home=None) -> str:
    """`plan` as QGC WPL 110 text. local: row 0 the start pose, waypoints in frame 1. global: row 0 home
    (frame 0: `home` (lat deg, lon deg, alt m AMSL), else the plan's own, else geo.DEFAULT_HOME), waypoints in
    frame 3 (altitude above home); the start must be home then (a global file starts there)."""
    def row(seq, current, frm, w_hold, yaw_rad, xyz):
        cols = (seq, current, frm, _NAV_WAYPOINT, w_hold, 0.0, 0.0, -math.degrees(yaw_rad), *xyz, 1)
        return "\t".join(repr(c + 0.0) if isinstance(c, float) else str(c) for c in cols)   # no "-0.0"
    ned = [tuple(float(v) for v in ned_from_zup(w.pos_m)) for w in plan.waypoints]
    if frame == "local":
        rows = [row(0, 1, _LOCAL_NED, 0.0, plan.start_yaw_rad, tuple(float(v) for v in ned_from_zup(plan.start_pos_m)))]
        rows += [row(i, 0, _LOCAL_NED, w.hold_s, w.yaw_rad, p) for i, (w, p) in enumerate(zip(plan.waypoints, ned), 1)]
    elif frame == "global":
        if any(abs(v) > 1e-9 for v in plan.start_pos_m):
            raise MissionError(f"{plan.name}: starts at {tuple(ned_from_zup(plan.start_pos_m))} (NED), not at home: "
                               "a global QGC file starts at home (row 0); export it with --frame local")
        h = tuple(float(v) for v in (home or plan.home_global or DEFAULT_HOME))
        geo = FlatEarth(*h)
        rows = [row(0, 1, 0, 0.0, plan.start_yaw_rad, h)]
        for i, (w, p) in enumerate(zip(plan.waypoints, ned), 1):
            lat, lon, _ = geo.global_from_ned(*p)
            rows.append(row(i, 0, 3, w.hold_s, w.yaw_rad, (lat, lon, -p[2])))
    else:
        raise MissionError(f"frame must be 'local' or 'global', got {frame!r}")
    return "QGC WPL 110\n" + "\n".join(rows) + "\n"


def parse_mission(text: str, source: str) -> MissionPlan:
    """YAML or QGC WPL 110 (recognised by its first line)."""
    if text.lstrip().startswith("QGC WPL"):
        return parse_qgc_wpl(text, source)
    return parse_yaml_mission(text, source)


def load_mission(path) -> MissionPlan:
    """The mission in the file at `path` (YAML or QGC WPL 110); MissionError naming the file on any problem."""
    return parse_mission(read_text(path, MissionError), str(path))
