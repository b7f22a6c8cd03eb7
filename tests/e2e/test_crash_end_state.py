"""A crash through the real processes: `sitl-mission fly` with a controller that flips the vehicle exits 4 and
says CRASHED (text and JSON), the plant process exits 4 with `crashed` in summary.json, and the in-process
flight (the same sitl_plant.crash rule) crashes at the same time."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from mission.inprocess import fly
from mission.launcher import EXIT_FLIGHT_CRASHED
from offboard_ctrl.config import load_controller_config
from sitl_plant.config import load_plant_config
from sitl_plant.process import EXIT_CRASHED
from vehicle_interface.vehicle import load_vehicle
from vehicle_interface.waypoints import load_mission

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]
FLIP = "tests.flip_controller:FlipController"
MISSION_YAML = """name: short-hover
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 3.0, yaw_deg: 0.0}
"""
                                # read by conftest's mission_file fixture


def _fly(args, tmp_path):
    return subprocess.run([sys.executable, "-m", "mission.cli", "fly", *args, "--log-dir", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_fly_reports_a_flip_as_crashed_with_exit_4(mission_file, tmp_path, clock):
    out = _fly([str(mission_file), "--controller", FLIP, "--clock", clock, "--wind", "none"], tmp_path)
    assert out.returncode == EXIT_FLIGHT_CRASHED == 4, out.stderr
    assert "CRASHED at t=" in out.stdout and "tilt" in out.stdout and "not a score" in out.stdout
    summary = json.loads((tmp_path / "run" / "plant" / "summary.json").read_text())
    assert summary["exit_reason"] == "crashed" and summary["exit_code"] == EXIT_CRASHED
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert results["status"] == "crashed" and results["crash"]["t_s"] == summary["crash"]["t_s"]
    if clock == "lockstep":                  # the in-process flight crashes at the same frame, for the same reason
        plan = load_mission(mission_file)
        f = fly(load_plant_config().with_wind("none"), load_vehicle(), load_controller_config(), load_vehicle(),
                FLIP, plan, 1)
        assert f.crash == (summary["crash"]["t_s"], summary["crash"]["reason"])


def test_fly_json_carries_the_crashed_status(mission_file, tmp_path):
    out = _fly([str(mission_file), "--controller", FLIP, "--json", "--wind", "none"], tmp_path)
    assert out.returncode == 4, out.stderr
    data = json.loads(out.stdout)["short-hover"][FLIP]
    assert data["status"] == "crashed" and data["status_text"].startswith("CRASHED at t=")
    assert "tilt" in data["crash"]["reason"] and "CRASHED" in out.stderr
