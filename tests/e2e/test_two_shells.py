"""The two-shell workflow (README "Two shells"): `sitl-plant` started first waits for a controller (realtime:
indefinitely), starts where `--mission` starts, and ends every run with STATUSTEXT + HEARTBEAT
MAV_STATE_POWEROFF, on which `offboard-ctrl` exits 0 at once instead of reporting a dead peer."""
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink

from mavpeer import REPO, free_udp_port, stop_process
from sitl_plant.config import default_path
from sitl_plant.groundtruth import COLUMNS
from sitl_plant.logs import GROUNDTRUTH_FILE
from vehicle_interface.frames import ned_from_zup
from vehicle_interface.logformat import open_log_read
from vehicle_interface.mission_files import resolve_mission

pytestmark = pytest.mark.e2e

ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _impatient_plant_yaml(tmp_path):
    """The packaged plant.yaml with a 0.5 s give-up: realtime must ignore it, lockstep must honour it."""
    cfg = yaml.safe_load(default_path("plant.yaml").read_text())
    cfg["clock"]["give_up_after_wall_s"] = 0.5
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _start(module, args, cwd):
    return subprocess.Popen([sys.executable, "-m", module, *map(str, args)], cwd=cwd, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_realtime_plant_waits_starts_at_the_mission_and_ends_the_controller(tmp_path):
    plant_port, ctrl_port = free_udp_port(), free_udp_port()
    plant = _start("sitl_plant.cli", ["--config", _impatient_plant_yaml(tmp_path), "--clock", "realtime",
                                      "--mission", "hover", "--duration-s", "1.5", "--listen-port", plant_port,
                                      "--controller-address", f"127.0.0.1:{ctrl_port}", "--gcs-address", "none",
                                      "--log-dir", "plant"], tmp_path)
    ctrl = None
    try:
        time.sleep(2.5)                                     # 5x the file's give-up: realtime keeps waiting
        assert plant.poll() is None, stop_process(plant)
        ctrl = _start("offboard_ctrl.cli", ["--mission", "hover", "--controller", "SF", "--listen-port", ctrl_port,
                                            "--vehicle-address", f"127.0.0.1:{plant_port}", "--log-dir", "ctrl"],
                      tmp_path)
        plant.wait(timeout=60)
        t_plant_end = time.monotonic()
        ctrl.wait(timeout=60)
        ctrl_lag_s = time.monotonic() - t_plant_end
    finally:
        p_out, p_err = stop_process(plant)
        c_out, c_err = stop_process(ctrl) if ctrl is not None else ("", "")
    assert plant.returncode == 0, p_err
    assert "waiting for a controller" in p_err and "giving up" not in p_err
    assert ctrl.returncode == 0, c_err
    assert ctrl_lag_s < 2.0                                 # not the 10 s dead-peer timeout
    assert "the vehicle ended the run (sim ended t=1.50s: duration reached)" in c_err, c_err
    assert "dead peer" not in c_err
    summary = json.loads((tmp_path / "ctrl" / "summary.json").read_text())
    assert summary["exit_reason"].startswith("vehicle ended the run") and summary["exit_code"] == 0
    plan = resolve_mission("hover")
    with open_log_read(tmp_path / "plant" / GROUNDTRUTH_FILE) as fh:
        row = dict(zip(COLUMNS, map(float, fh.read().splitlines()[1].split(","))))
    n, e, d = ned_from_zup(plan.start_pos_m)
    assert (row["pos_n_m"], row["pos_e_m"], row["pos_d_m"]) == (1.0, 1.0, -2.0) == (n, e, d)
    assert row["yaw_rad"] == pytest.approx(-math.pi / 4) == -plan.start_yaw_rad
    assert json.loads((tmp_path / "plant" / "summary.json").read_text())["run"]["mission"] == "hover"


def _end_of_run(sock, timeout_s=10.0):
    """(STATUSTEXT text, HEARTBEAT system_status) of the plant's end-of-run datagram seen on `sock`."""
    mav = mavlink.MAVLink(None, 2, 191)
    sock.settimeout(0.2)
    text, deadline = None, time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            data = sock.recv(65536)
        except socket.timeout:
            continue
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "STATUSTEXT":
                text = m.text
            elif m.get_type() == "HEARTBEAT" and m.system_status == mavlink.MAV_STATE_POWEROFF:
                return text, m.system_status
    return text, None


@pytest.mark.parametrize("give_up", [None, "never"])
def test_lockstep_keeps_its_give_up_unless_asked_and_says_when_it_ends(give_up, tmp_path):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))                             # a controller that never answers
    args = ["--config", _impatient_plant_yaml(tmp_path), "--mission", "square.waypoints",
            "--listen-port", free_udp_port(), "--controller-address", f"127.0.0.1:{sock.getsockname()[1]}",
            "--gcs-address", "none", "--log-dir", "plant"]
    plant = _start("sitl_plant.cli", args + (["--give-up-after-wall-s", give_up] if give_up else []), tmp_path)
    try:
        if give_up is None:
            plant.wait(timeout=20)
            expected = "no controller"
        else:
            time.sleep(2.0)
            assert plant.poll() is None                     # asked to wait: still waiting after 4x the give-up
            plant.send_signal(signal.SIGINT)
            plant.wait(timeout=20)
            expected = "stopped"
        text, state = _end_of_run(sock)
    finally:
        out, err = stop_process(plant)
        sock.close()
    assert plant.returncode == (3 if give_up is None else 0), err
    assert state == mavlink.MAV_STATE_POWEROFF and text == f"sim ended t=0.00s: {expected}"
