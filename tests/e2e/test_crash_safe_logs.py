"""Crash-safe logs through the real processes (`sitl-mission fly`): kill -9 of the plant or the controller in
mid-flight loses at most 0.1 s of simulated time and leaves a summary.json that parses ("complete": false); a full
disk (a log file symlinked to /dev/full) is one line naming the file and a failed flight; the launcher reports a
child's last output even when its .out file cannot be written."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mission.launcher import _start
from mission.logs import read_controller, read_groundtruth
from sitl_plant.logs import STATUS_FILE, read_status
from vehicle_interface.logformat import FLUSH_PERIOD_S

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[2]
FRAME_S = 0.002                       # the packaged 500 Hz frames
MISSION_YAML = """name: long-hover
frame: zup
start: {position_m: [0.0, 0.0, 2.0], yaw_deg: 0.0}
waypoints:
  - {position_m: [0.0, 0.0, 2.0], hold_s: 30.0}
"""
needs_dev_full = pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux /dev/full")


def _fly(mission_file, run: Path, *extra) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen([sys.executable, "-m", "mission.cli", "fly", str(mission_file), "--controller", "SF-DOBC",
                             "--log-dir", str(run), "--lockstep-wait", "block", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=run.parent)


class Lines(threading.Thread):
    """A pipe's lines, collected as they come."""

    def __init__(self, pipe):
        super().__init__(daemon=True)
        self.pipe, self.lines = pipe, []
        self.start()

    def run(self):
        for line in self.pipe:
            self.lines.append(line)

    def wait_for(self, pattern: str, timeout_s: float = 120.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                m = re.search(pattern, line)
                if m:
                    return m
            time.sleep(0.01)
        raise AssertionError(f"no {pattern!r} in {''.join(self.lines)}")


def _kill_mid_flight(mission_file, tmp_path, which: str):
    """Fly, SIGKILL `which` (plant | controller) once the plant's status says >= 2 s simulated; returns (status
    simulated seconds after the kill, run folder, the launcher's return code, its stderr)."""
    run = tmp_path / "run"
    proc = _fly(mission_file, run)
    err = Lines(proc.stderr)
    try:
        m = err.wait_for(r"plant pid (\d+) .* controller pid (\d+)")
        pid = int(m.group(1) if which == "plant" else m.group(2))
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            status = read_status(run / "plant" / STATUS_FILE)
            if status is not None and status[0] >= 2.0:
                break
            time.sleep(0.002)
        os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    err.join(5)
    sim_s = read_status(run / "plant" / STATUS_FILE)[0]
    assert 2.0 <= sim_s < 30.0
    return sim_s, run, proc.returncode, "".join(err.lines)


def test_kill_9_of_the_plant_loses_at_most_a_tenth_of_a_second(mission_file, tmp_path):
    sim_s, run, code, err = _kill_mid_flight(mission_file, tmp_path, "plant")
    assert code == 1 and "sitl-mission fly: flight failed: plant exited with code -9 (killed by SIGKILL)" in err, err
    gt = read_groundtruth(run / "plant")                       # the plain groundtruth.csv the kill left
    last = gt["time_s"][-1]
    assert sim_s - last <= FLUSH_PERIOD_S + FRAME_S + 1e-9, (sim_s, last)
    assert len(gt["time_s"]) == round(last / FRAME_S) + 1      # every row up to there, none lost in between
    summary = json.loads((run / "plant" / "summary.json").read_text())
    assert summary["complete"] is False and summary["exit_reason"] == "running"
    assert summary["run"]["duration_s"] == 30.0
    # the last interim summary: at most one simulated second (+ its writer thread's lag) behind the status
    assert 500 <= summary["frames"] <= round(sim_s / FRAME_S) and summary["frames"] % 500 == 0
    assert (run / "plant" / "telemetry.tlog").stat().st_size > 0
    ctrl = json.loads((run / "controller" / "summary.json").read_text())   # stopped by the launcher: complete
    assert ctrl["complete"] is True and ctrl["exit_reason"] == "stopped by SIGTERM"


def test_kill_9_of_the_controller_loses_at_most_a_tenth_of_a_second(mission_file, tmp_path):
    sim_s, run, code, err = _kill_mid_flight(mission_file, tmp_path, "controller")
    assert code == 1 and "flight failed: controller exited with code -9 (killed by SIGKILL)" in err, err
    clog = read_controller(run / "controller")                 # the plain controller.csv the kill left
    assert sim_s - clog["time_s"][-1] <= FLUSH_PERIOD_S + FRAME_S + 1e-9, (sim_s, clog["time_s"][-1])
    summary = json.loads((run / "controller" / "summary.json").read_text())
    assert summary["complete"] is False and summary["controller"] == "SF-DOBC"
    assert summary["mission"] == "long-hover" and summary["frames_answered"] >= 500
    plant = json.loads((run / "plant" / "summary.json").read_text())        # stopped by the launcher: complete
    assert plant["complete"] is True and plant["exit_reason"] == "signal"


@needs_dev_full
@pytest.mark.parametrize("who,log", [("plant", "groundtruth.csv"), ("controller", "controller.csv")])
def test_a_full_disk_is_one_line_and_a_failed_flight(mission_file, tmp_path, who, log):
    run = tmp_path / "run"
    (run / who).mkdir(parents=True)
    (run / who / log).symlink_to("/dev/full")                 # every write to it: ENOSPC
    proc = _fly(mission_file, run, "--json")
    out, err = proc.communicate(timeout=120)
    prog = {"plant": "sitl-plant", "controller": "offboard-ctrl"}[who]
    line = f"{prog}: cannot write {run / who / log}: No space left on device"
    assert proc.returncode == 1 and out == ""
    assert f"sitl-mission fly: flight failed: {who} exited with code 74; its last output:\n" in err, err
    assert err.count(line) == 1 and "Traceback" not in err
    summary = json.loads((run / who / "summary.json").read_text())
    assert summary["complete"] is False and summary["log_errors"] == [line.split(": ", 1)[1]]


@needs_dev_full
def test_the_launcher_reports_a_childs_output_its_out_file_could_not_keep(tmp_path):
    (tmp_path / "child.out").symlink_to("/dev/full")
    child = _start("child", ["no_such_module_for_this_test"], tmp_path)
    child.proc.wait(timeout=30)
    assert child.proc.returncode == 1
    assert "No module named no_such_module_for_this_test" in child.last_output()
    child.stop()
