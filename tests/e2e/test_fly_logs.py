"""End-to-end `sitl-mission fly` through the CLI: every adaptation law and both activations on both clocks fly,
score and leave readable logs (the robust laws' controller.csv once held numpy reprs), results.json, sizes."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mission.logs import read_controller, read_groundtruth, theta_norms
from offboard_ctrl.config import default_path as controller_default_path

pytestmark = pytest.mark.e2e    # every test here starts the real processes

MISSION_YAML = """name: tiny-hover
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 1.0, yaw_deg: 0.0}
"""
LAWS = ("paper", "sigma", "emod", "projection", "deadzone")
CASES = [(law, "paper") for law in LAWS] + [("sigma", "gaussian")]


def controller_yaml(tmp_path: Path, adaptation: str, activation: str) -> Path:
    """The packaged controller.yaml with rbf.adaptation and rbf.activation replaced."""
    text = Path(controller_default_path("controller.yaml")).read_text()
    text = text.replace("  activation: paper ", f"  activation: {activation} ", 1)
    text = text.replace("  adaptation: paper ", f"  adaptation: {adaptation} ", 1)
    assert f"adaptation: {adaptation}" in text and f"activation: {activation}" in text
    path = tmp_path / f"ctrl-{adaptation}-{activation}.yaml"
    path.write_text(text)
    return path


def fly_cli(args, cwd: Path):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    return subprocess.run([sys.executable, "-m", "mission.cli", "fly", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("clock", ("lockstep", "realtime"))
@pytest.mark.parametrize("adaptation,activation", CASES)
def test_every_law_and_activation_flies_and_its_logs_read(adaptation, activation, clock, mission_file, tmp_path):
    run = tmp_path / "run"
    out = fly_cli([str(mission_file), "--controller-config", str(controller_yaml(tmp_path, adaptation, activation)),
                   "--clock", clock, "--log-dir", str(run), "--lockstep-wait", "block", "--json"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    iae = json.loads(out.stdout)["tiny-hover"]["SF-iDOBC"]["iae_mean"]
    assert set(iae) == {"x", "y", "z", "psi"} and all(np.isfinite(v) for v in iae.values())
    gt = read_groundtruth(run)
    assert len(gt["time_s"]) == 501
    clog = read_controller(run)
    assert len(clog["time_s"]) >= 499 and np.isfinite(clog["u_thrust"]).all()
    norms = theta_norms(clog)
    assert set(norms) == {"x", "y", "z", "psi"}
    assert all(np.isfinite(v[1][1:]).all() for v in norms.values())
