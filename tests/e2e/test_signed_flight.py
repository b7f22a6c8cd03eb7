"""`sitl-mission fly hover` signs by default: both processes get a fresh key in their environment (never on a
command line), every setpoint and telemetry frame is signed and accepted, nothing is rejected; --no-signing
flies the same hover unsigned, to the same IAE (signing changes the bytes, never the flight)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[2]


def _fly(tmp_path: Path, name: str, *extra):
    run = tmp_path / name
    env = {k: v for k, v in os.environ.items() if k != "SITL_SIGNING_KEY"}
    env["PYTHONPATH"] = str(REPO)
    out = subprocess.run([sys.executable, "-m", "mission.cli", "fly", "hover", "--controller", "SF", "--log-dir",
                          str(run), "--lockstep-wait", "block", "--json", *extra], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stderr[-2000:]
    plant = json.loads((run / "plant" / "summary.json").read_text())
    ctrl = json.loads((run / "controller" / "summary.json").read_text())
    return json.loads(out.stdout.strip().splitlines()[-1]), plant, ctrl, run


def test_fly_hover_is_signed_end_to_end_and_flies_as_unsigned(tmp_path):
    iae, plant, ctrl, run = _fly(tmp_path, "signed")
    frames = plant["frames"]
    assert frames == 15_500 and plant["setpoints"]["accepted"] == frames
    ps, cs = plant["signing"], ctrl["link"]["signing"]
    assert ps["enabled"] and cs["enabled"]
    assert ps["rejected"] == 0 and cs["rejected"] == 0
    assert ps["accepted_signed"] >= frames and cs["accepted_signed"] >= 2 * frames    # setpoints; IMU + ODOMETRY
    assert cs["signed_sent"] >= frames and ps["signed_sent"] >= 2 * frames
    assert ctrl["exit_reason"] == "mission complete" and ctrl["time_jumps_ignored"] == 0
    assert sum(ctrl["link"]["ignored_by_reason"].values()) == 0
    for out in ("plant.out", "controller.out"):
        assert "SITL_SIGNING_KEY" not in (run / out).read_text()
    unsigned_iae, plant_u, ctrl_u, _ = _fly(tmp_path, "unsigned", "--no-signing")
    assert plant_u["signing"] == {"enabled": False} and ctrl_u["link"]["signing"] == {"enabled": False}
    assert unsigned_iae == iae
