"""End-to-end `sitl-mission fly` through the CLI: every adaptation law and both activations on both clocks fly,
score and leave readable logs (the robust laws' controller.csv once held numpy reprs), results.json, sizes."""
import json
import os
import re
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
    assert "flight: t=" not in out.stderr                     # --json: no progress line
    iae = json.loads(out.stdout)["tiny-hover"]["SF-iDOBC"]["iae_mean"]
    assert set(iae) == {"x", "y", "z", "psi"} and all(np.isfinite(v) for v in iae.values())
    gt = read_groundtruth(run)
    assert len(gt["time_s"]) == 501
    clog = read_controller(run)
    # realtime: a frame queued behind a newer one is superseded, not answered (the controller drains to the newest)
    superseded = json.loads((run / "controller" / "summary.json").read_text())["link"]["superseded_frames"]
    assert len(clog["time_s"]) + superseded >= 499 and np.isfinite(clog["u_thrust"]).all()
    norms = theta_norms(clog)
    assert set(norms) == {"x", "y", "z", "psi"}
    assert all(np.isfinite(v[1][1:]).all() for v in norms.values())


def test_results_json_holds_scores_end_state_configs_and_provenance(mission_file, tmp_path):
    run = tmp_path / "run"
    out = fly_cli([str(mission_file), "--controller", "SF-DOBC", "--log-dir", str(run), "--seed", "4",
                   "--tlog-frames"], tmp_path)
    assert out.returncode == 0, out.stderr
    res = json.loads((run / "results.json").read_text())
    gt = read_groundtruth(run)
    assert res["iae"].keys() == {"x", "y", "z", "psi"}
    for axis, value in res["iae"].items():
        assert f"{axis} {value:.4f}" in out.stdout
    end = res["end_state"]
    assert end["pos_ned_m"] == [gt[k][-1] for k in ("pos_n_m", "pos_e_m", "pos_d_m")]
    assert end["euler_frd_rad"] == [gt[k][-1] for k in ("roll_rad", "pitch_rad", "yaw_rad")]
    assert end["time_s"] == 1.0 and end["completed"] is True
    assert end["held_steps"] == 0 and end["guarded_steps"] == 0
    assert res["configs"]["plant"]["seed"] == 4 and res["configs"]["plant"]["wind"]["turbulence"] == "light"
    assert res["configs"]["controller"]["gains"]["k_xyz"] == [16.0, 32.0, 24.0, 8.0]
    assert res["configs"]["vehicle"]["mass_kg"] > 0
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True)
    assert res["git_commit"] == (head.stdout.strip() if head.returncode == 0 else None)
    assert res["package_version"]
    assert res["command_line"][1:3] == ["fly", str(mission_file)]
    assert 0 < res["startup_s"] < res["wall_time_s"] and 0 < res["flight_wall_s"] < res["wall_time_s"]
    assert res["startup_s"] + res["flight_wall_s"] == pytest.approx(res["wall_time_s"])
    assert f"wall time {res['wall_time_s']:.1f} s (start-up {res['startup_s']:.1f} s, flight" in out.stdout
    from pymavlink import mavutil           # the tlog is stamped in simulated time: tools see a 1 s flight
    mlog = mavutil.mavlink_connection(str(run / "plant" / "telemetry.tlog"))
    stamps = []
    while (msg := mlog.recv_match()) is not None:
        stamps.append(msg._timestamp)
    assert stamps == sorted(stamps) and max(stamps) - min(stamps) == pytest.approx(1.0, abs=0.003)
    plant = json.loads((run / "plant" / "summary.json").read_text())     # --tlog-frames: every frame is there
    mlog = mavutil.mavlink_connection(str(run / "plant" / "telemetry.tlog"))
    odometry = 0
    while mlog.recv_match(type="ODOMETRY") is not None:
        odometry += 1
    assert odometry == plant["frames"] + 1 + plant["resends"]


PROGRESS = re.compile(r"^flight: t=(\d+\.\d) s of 31\.0 s simulated, (\d+\.\d)x real time$")


def test_the_square_writes_under_5_mb_and_shows_progress(tmp_path):
    """The Quick start's flight (31 s square, SF-iDOBC): the whole run folder under 5 MB (issue 12), the tlog
    without the 500 Hz frames; a progress line about once a wall second on stderr, simulated time rising."""
    run = tmp_path / "run"
    out = fly_cli(["square", "--log-dir", str(run), "--lockstep-wait", "block"], tmp_path)
    assert out.returncode == 0, out.stderr
    sizes = {str(p.relative_to(run)): p.stat().st_size for p in run.rglob("*") if p.is_file()}
    assert sum(sizes.values()) < 5_000_000, sizes
    assert sizes["plant/telemetry.tlog"] < 500_000                        # the GCS link: 50 Hz streams
    assert len(read_groundtruth(run)["time_s"]) == 15501
    progress = [m for line in out.stderr.splitlines() if (m := PROGRESS.match(line))]
    flight_s = json.loads((run / "results.json").read_text())["flight_wall_s"]
    assert len(progress) >= min(3, int(flight_s) - 1), out.stderr
    times = [float(m[1]) for m in progress]
    assert times == sorted(times) and 0 < times[-1] <= 31.0
    assert all(float(m[2]) > 0 for m in progress)
    assert out.stderr.endswith("\n")
