"""The examples/ folder and the controller choices, through the real processes: the pymavlink script flies the
plant with no controller of this package, a user's controller flies `sitl-mission fly`, fly's default law is the
recommended one, and offboard-ctrl trains the same centres `fly` does."""
import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from mission.experiments import load_configs
from mission.inprocess import train_centres
from mission.launcher import free_udp_port
from sitl_plant.logs import GROUNDTRUTH_FILE
from offboard_ctrl import cli
from vehicle_interface.mission_files import resolve_mission
from offboard_ctrl.selection import RECOMMENDED_ADAPTATION

pytestmark = pytest.mark.e2e
ROOT = Path(__file__).resolve().parents[2]
MISSION_YAML = """name: short-hover
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 3.0, yaw_deg: 0.0}
"""


def _run(args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300, cwd=ROOT, **kw)


def test_the_pymavlink_example_flies_the_plant_alone(tmp_path):
    plant_port, ctrl_port = free_udp_port(), free_udp_port()
    out = _run(["examples/fly_with_pymavlink.py", str(tmp_path / "log"), str(plant_port), str(ctrl_port)])
    assert out.returncode == 0, out.stderr
    altitude = float(out.stdout.split("altitude")[1].split()[0])
    assert altitude == pytest.approx(3.0, abs=0.05)             # climbed from 2 m to the script's 3 m
    assert (tmp_path / "log" / GROUNDTRUTH_FILE).stat().st_size > 0


def test_a_users_controller_flies_the_two_processes(mission_file, tmp_path):
    out = _run(["-m", "mission.cli", "fly", str(mission_file), "--controller", "examples.pd_controller:PDController",
                "--json", "--log-dir", str(tmp_path / "run")])
    assert out.returncode == 0, out.stderr
    iae = json.loads(out.stdout)["short-hover"]["examples.pd_controller:PDController"]["iae_mean"]
    assert 0.0 < iae["x"] < 1.0 and 0.0 < iae["z"] < 1.0        # light wind, 3 s at the start point


def test_fly_defaults_to_the_recommended_law(mission_file, tmp_path):
    out = _run(["-m", "mission.cli", "fly", str(mission_file), "--log-dir", str(tmp_path / "run")])
    assert out.returncode == 0, out.stderr
    assert f"adaptation {RECOMMENDED_ADAPTATION}" in out.stdout
    assert "WARNING" not in out.stderr


def test_offboard_ctrl_trains_the_centres_fly_trains(capsys, tmp_path):
    args = argparse.Namespace(mission="hover", seed=3, wind="light", config=None)
    centres = cli.train_centres(args, tmp_path)
    plant_cfg, veh, ctrl_cfg, cveh = load_configs()
    want = train_centres(plant_cfg.with_wind("light"), veh, ctrl_cfg, cveh, resolve_mission("hover"), 3)
    assert centres.to_dict() == want.to_dict()
    err = capsys.readouterr().err
    assert "no --centres given: training the RBF centres" in err and "centres written to" in err
