"""QGC WPL 110 missions: read through pymavlink.mavwp with home in row 0 and global frames converted around it
(flat earth, vehicle_interface.geo, the plant's GLOBAL_POSITION_INT convention), and written back (export)."""
import math

import pytest

from mission.cli import main as mission_main
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import MissionError, load_mission, parse_qgc_wpl
from vehicle_interface.geo import DEFAULT_HOME, EARTH_RADIUS_M, FlatEarth

HOME = (47.397742, 8.545594, 488.0)
# As Mission Planner writes it: row 0 home (frame 0, AMSL), then waypoints in the global frames.
MP_FILE = "\n".join("\t".join(str(c) for c in row) for row in [
    ("QGC WPL 110",),
    (0, 1, 0, 16, 0, 0, 0, 0, *HOME, 1),
    (1, 0, 3, 16, 4, 0, 0, 90, 47.3978, 8.5457, 10.0, 1),         # GLOBAL_RELATIVE_ALT
    (2, 0, 6, 16, 3, 0, 0, 0, 47.397742, 8.545594, 12.5, 1),      # GLOBAL_RELATIVE_ALT_INT
    (3, 0, 0, 16, 2, 0, 0, 0, 47.397742, 8.545594, 498.0, 1),     # GLOBAL: AMSL
    (4, 0, 5, 16, 2, 0, 0, 0, 47.397742, 8.545594, 499.0, 1),     # GLOBAL_INT: AMSL
    (5, 0, 1, 16, 1, 0, 0, -45, 2.0, -3.0, -4.0, 1),              # LOCAL_NED around home
]) + "\n"


def test_mission_planner_file_loads_with_global_frames_around_home():
    plan = parse_qgc_wpl(MP_FILE, "mp.waypoints")
    assert plan.home_global == HOME and plan.start_pos_m == (0.0, 0.0, 0.0)
    # 1: north = dlat * R (rad), east = dlon * R cos(lat0); z-up y is west, z up = relative altitude
    n = math.radians(47.3978 - HOME[0]) * EARTH_RADIUS_M
    e = math.radians(8.5457 - HOME[1]) * EARTH_RADIUS_M * math.cos(math.radians(HOME[0]))
    x, y, z = plan.waypoints[0].pos_m
    assert abs(x - n) < 1e-9 and abs(y + e) < 1e-9 and z == pytest.approx(10.0)
    assert abs(n - 6.4565) < 1e-3 and abs(e - 7.9874) < 1e-3
    assert plan.waypoints[0].yaw_rad == pytest.approx(-math.pi / 2) and plan.waypoints[0].hold_s == 4.0
    assert [w.pos_m[2] for w in plan.waypoints[1:]] == pytest.approx([12.5, 10.0, 11.0, 4.0])
    assert plan.waypoints[4].pos_m == (2.0, 3.0, 4.0)
    assert plan.duration_s == 12.0


def test_geo_is_the_inverse_of_itself_and_the_plants_telemetry():
    from sitl_plant.codec import PlantCodec
    from sitl_plant.config import MavlinkConfig
    from sitl_plant.telemetry import TelemetryFields
    from pymavlink.dialects.v20 import common as mavlink
    geo = FlatEarth(*DEFAULT_HOME)
    for ned in [(0.0, 0.0, 0.0), (111.0, -250.0, -10.0), (-3000.0, 4000.0, 50.0)]:
        assert geo.ned_from_global(*geo.global_from_ned(*ned)) == pytest.approx(ned, abs=1e-6)
    f = TelemetryFields(0, (111.0, -250.0, -10.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, -9.81), (0, 0, 0))
    m = mavlink.MAVLink(None, 2, 1).parse_buffer(PlantCodec(MavlinkConfig()).global_position_int(f))[0]
    assert geo.ned_from_global(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3) == pytest.approx(f.pos_ned_m, abs=0.02)


@pytest.mark.parametrize("name", ["square", "hover", "square.waypoints"])
def test_local_export_round_trips_exactly(name, tmp_path):
    plan = resolve_mission(name)
    out = tmp_path / "m.waypoints"
    assert mission_main(["export", name, "--out", str(out)]) == 0
    back = load_mission(out)
    assert back.start_pos_m == plan.start_pos_m
    assert [(w.pos_m, w.hold_s) for w in back.waypoints] == [(w.pos_m, w.hold_s) for w in plan.waypoints]
    assert back.start_yaw_rad == pytest.approx(plan.start_yaw_rad, abs=1e-15)
    assert [w.yaw_rad for w in back.waypoints] == pytest.approx([w.yaw_rad for w in plan.waypoints], abs=1e-15)


def test_global_export_round_trips_around_home(tmp_path):
    src = tmp_path / "mp.waypoints"
    src.write_text(MP_FILE)
    out = tmp_path / "g.waypoints"
    assert mission_main(["export", str(src), "--frame", "global", "--out", str(out)]) == 0
    rows = [ln.split("\t") for ln in out.read_text().splitlines()[1:]]
    assert [r[2] for r in rows] == ["0"] + ["3"] * 5 and tuple(map(float, rows[0][8:11])) == HOME
    a, b = load_mission(src), load_mission(out)
    assert b.home_global == HOME
    for wa, wb in zip(a.waypoints, b.waypoints, strict=True):
        assert wb.pos_m == pytest.approx(wa.pos_m, abs=1e-6) and wb.hold_s == wa.hold_s
    # another home moves lat/lon, not the local mission
    assert mission_main(["export", str(src), "--frame", "global", "--home=-33.9,151.2,20", "--out", str(out)]) == 0
    c = load_mission(out)
    assert c.home_global == (-33.9, 151.2, 20.0)
    for wa, wc in zip(a.waypoints, c.waypoints, strict=True):
        assert wc.pos_m == pytest.approx(wa.pos_m, abs=1e-6)


def test_global_export_of_a_mission_that_starts_off_home_is_a_clear_error(tmp_path, capsys):
    assert mission_main(["export", "square", "--frame", "global", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not at home" in err and "--frame local" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args,msg", [
    (["--home=1,2"], "expected LAT,LON,ALT"),
    (["--out", "/nonexistent-dir/x.waypoints"], "cannot write"),
])
def test_export_bad_arguments_are_one_line(args, msg, tmp_path, capsys):
    argv = ["export", "square.waypoints", "--frame", "global" if args[0].startswith("--home") else "local"]
    argv += args if "--out" in args else args + ["--out", str(tmp_path / "x")]
    if args[0].startswith("--home"):
        argv[1] = str(tmp_path / "mp.waypoints")
        (tmp_path / "mp.waypoints").write_text(MP_FILE)
    assert mission_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and msg in err


def _row(*cols):
    return "\t".join(str(c) for c in cols)


LOCAL0 = _row(0, 1, 1, 16, 0, 0, 0, 0, 0, 0, -2, 1)


@pytest.mark.parametrize("lines,msg", [
    ([LOCAL0, _row(1, 0, 3, 16, 1, 0, 0, 0, 47.39, 8.54, 5, 1)], "line 3: a global frame (3) needs home in row 0"),
    ([_row(0, 1, 3, 16, 0, 0, 0, 0, 47.39, 8.54, 5, 1), _row(1, 0, 1, 16, 1, 0, 0, 0, 0, 0, -2, 1)],
     "line 2: row 0 (home) must be in frame 0"),
    ([LOCAL0, _row(1, 0, 10, 16, 1, 0, 0, 0, 47.39, 8.54, 5, 1)], "line 3: frame 10 is not supported"),
    ([LOCAL0, _row(1, 0, 1, 22, 1, 0, 0, 0, 0, 0, -2, 1)], "line 3: only command 16"),
    ([LOCAL0, _row(1, 0, 1, 16, 0, 0, 0, 0, 0, 0, -2, 1)], "line 3: param1 (hold time, s) must be positive"),
    ([LOCAL0, "1\t0\t1\t16\t1\t0\t0"], "line 3: expected 12 tab-separated columns"),
    ([LOCAL0, _row(1, 0, 1, 16, "x", 0, 0, 0, 0, 0, -2, 1)], "line 3:"),
    ([LOCAL0], "needs a start line and at least one waypoint"),
])
def test_malformed_qgc_files_are_clear_errors(lines, msg):
    with pytest.raises(MissionError) as exc:
        parse_qgc_wpl("QGC WPL 110\n" + "\n".join(lines) + "\n", "bad.waypoints")
    assert str(exc.value).startswith("bad.waypoints: ") and msg in str(exc.value)
    with pytest.raises(MissionError, match="first line must be 'QGC WPL 110'"):
        parse_qgc_wpl("QGC WPL 100\n" + "\n".join(lines), "bad.waypoints")
