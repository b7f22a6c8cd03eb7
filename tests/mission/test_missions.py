"""Mission files (YAML, QGC WPL 110), the time-based sequencer, and IAE."""
import math

import numpy as np
import pytest

from mission.metrics import iae_per_axis
from vehicle_interface.mission_files import resolve_mission, resolve_mission_path
from vehicle_interface.waypoints import MissionError, load_mission, parse_mission


def test_square_yaml_and_qgc_wpl_agree():
    a = resolve_mission("square")
    b = load_mission(resolve_mission_path("square.waypoints"))
    assert a.start_pos_m == b.start_pos_m == (-1.0, -1.0, 5.0)
    assert [w.pos_m for w in a.waypoints] == [w.pos_m for w in b.waypoints]
    assert a.duration_s == b.duration_s == 31.0


def test_reference_switches_at_the_papers_times():
    plan = resolve_mission("square")
    assert plan.reference_at(0.0)[0] == (0.0, 0.0, 5.0)
    assert plan.reference_at(4.998)[0] == (0.0, 0.0, 5.0)
    assert plan.reference_at(5.0)[0] == (-3.0, 0.0, 5.0)     # for 5 < t <= 13, sampled at step starts
    assert plan.reference_at(29.5)[0] == (0.0, 0.0, 5.0)
    assert plan.reference_at(100.0)[0] == (0.0, 0.0, 5.0)


def test_hover_starts_on_the_point_with_psi0_pi_over_4():
    plan = resolve_mission("hover")
    assert plan.start_pos_m == (1.0, -1.0, 2.0)
    assert plan.start_yaw_rad == pytest.approx(math.pi / 4)
    assert plan.reference_at(1.0) == ((1.0, -1.0, 2.0), 0.0)


def test_ned_frame_flips_y_z_and_yaw():
    text = "frame: ned\nstart: {position_m: [1, 2, -3], yaw_deg: 90}\nwaypoints:\n  - {position_m: [0, 1, -2], hold_s: 1}\n"
    plan = parse_mission(text, "m.yaml")
    assert plan.start_pos_m == (1.0, -2.0, 3.0)
    assert plan.start_yaw_rad == pytest.approx(-math.pi / 2)


@pytest.mark.parametrize("text, msg", [
    ("frame: ned\nwaypoints: []\nstart: {position_m: [0,0,0]}", "waypoints must be a non-empty list"),
    ("start: {position_m: [0,0,0]}\nwaypoints: [{position_m: [0,0,0], hold_s: 1}]", "missing key 'frame'"),
    ("frame: up\nstart: {position_m: [0,0,0]}\nwaypoints: [{position_m: [0,0,0], hold_s: 1}]", "frame must be"),
    ("frame: zup\nstart: {position_m: [0,0]}\nwaypoints: [{position_m: [0,0,0], hold_s: 1}]", "start.position_m"),
    ("frame: zup\nstart: {position_m: [0,0,0]}\nwaypoints: [{position_m: [0,0,0]}]", "waypoints\\[0\\].hold_s"),
    ("frame: zup\nstart: {position_m: [0,0,0]}\nwaypoints: [{position_m: [0,0,0], hold_s: 1, speed: 2}]",
     "unknown key 'waypoints\\[0\\].speed'"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t2\t16\t1\t0\t0\t0\t1\t2\t3\t1\n", "frame 2 is not"),
    ("QGC WPL 110\n0\t1\t1\t16\t0\n", "12 tab-separated"),
    ("QGC WPL 100\n", "first line"),
])
def test_malformed_missions_are_clear_errors(text, msg):
    with pytest.raises(MissionError, match=msg):
        parse_mission(text, "m.yaml")


def test_iae_of_a_known_signal():
    plan = resolve_mission("hover")
    t = np.linspace(0.0, 31.0, 15501)
    x = 1.0 + 0.1 * np.sin(t)   # |E| = 0.1 |sin t|
    log = {"time_s": t, "pos_n_m": x, "pos_e_m": np.full_like(t, 1.0), "pos_d_m": np.full_like(t, -2.0),
           "yaw_rad": np.zeros_like(t)}
    iae = iae_per_axis(log, plan)
    exact = 0.1 * (9 * 2 + (1 - math.cos(31.0 - 9 * math.pi)))   # integral of |sin| over [0, 31]
    assert iae["x"] == pytest.approx(exact, rel=1e-6)
    assert iae["y"] == 0.0 and iae["z"] == 0.0 and iae["psi"] == 0.0


@pytest.mark.e2e
def test_repro_json_shape_and_no_wind_floor():
    import json
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "mission.cli", "repro", "--experiment", "hover", "--seeds", "1",
                          "--wind", "none", "--json", "--jobs", "1"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"hover"} and set(data["hover"]) == {"SF", "SF-DOBC", "SF-iDOBC"}
    for kind, stats in data["hover"].items():
        assert set(stats) == {"iae_mean", "iae_std"}
        assert set(stats["iae_mean"]) == {"x", "y", "z", "psi"}
        assert stats["iae_mean"]["psi"] == pytest.approx(math.pi / 2, abs=0.001)
        assert set(stats["iae_std"]) == {"x", "y", "z", "psi"}
        assert all(v is None for v in stats["iae_std"].values())    # sample std (ddof 1) of one seed: undefined
    assert "flight sets done" in out.stderr        # the progress line


def test_resolver_packaged_names_and_files(tmp_path):
    from vehicle_interface.mission_files import packaged_dir, packaged_missions
    assert packaged_missions() == ("hover", "square", "square.waypoints")
    assert resolve_mission_path("hover") == packaged_dir() / "hover.yaml"
    assert resolve_mission_path("square.yaml") == packaged_dir() / "square.yaml"
    hover = resolve_mission("hover")
    assert hover.name == "hover" and hover.duration_s == pytest.approx(31.0)
    qgc, yml = resolve_mission("square.waypoints"), resolve_mission("square")     # the packaged QGC example by name
    assert [w.pos_m for w in qgc.waypoints] == [w.pos_m for w in yml.waypoints]
    own = tmp_path / "hover"                         # a file wins over a packaged name
    own.write_text("name: mine\nframe: zup\nstart: {position_m: [0, 0, 1]}\n"
                   "waypoints: [{position_m: [0, 0, 2], hold_s: 3}]\n")
    assert resolve_mission_path(own) == own and resolve_mission(str(own)).name == "mine"


@pytest.mark.parametrize("text", ["nope", "hover.waypoints", "../missions/hover", ""])
def test_resolver_bad_name_is_one_clear_error(text):
    with pytest.raises(MissionError) as err:
        resolve_mission(text)
    assert str(err.value) == (f"{text}: no such mission file, and not a packaged mission "
                              f"(hover, square, square.waypoints)")


def test_offboard_ctrl_takes_a_packaged_mission_name(tmp_path):
    from offboard_ctrl.cli import build_parser, setup
    args = build_parser().parse_args(["--mission", "hover", "--controller", "SF", "--listen-port", "0",
                                      "--log-dir", str(tmp_path / "log")])
    proc = setup(args)
    try:
        assert proc.plan == resolve_mission("hover")
    finally:
        proc.link.close()


def test_realtime_warnings_name_missed_frames_and_latency_over_target():
    from mission.launcher import realtime_warnings
    bad = {"clock": "realtime", "frames": 15500, "missed_frames": 1995, "latency_ms": {"p99": 4.3}}
    lines = realtime_warnings(bad)
    assert len(lines) == 2 and "missed 1995 of 15500" in lines[0] and "p99 4.30 ms exceeds the 1 ms" in lines[1]
    assert realtime_warnings({**bad, "missed_frames": 0, "latency_ms": {"p99": 0.7}}) == []
    assert realtime_warnings({**bad, "clock": "lockstep"}) == []
