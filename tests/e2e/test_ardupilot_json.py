"""The plant as the physics of the real ArduCopter SITL (`sitl-plant --physics-for ardupilot-json`, lockstep over
ArduPilot's JSON interface): GUIDED, arm, NAV_TAKEOFF to 5 m, hold, LAND, disarmed; the plant's own ground truth
(what a flight is scored from) climbs to 5 m and holds it. Firmware: tests/e2e/firmware.py."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from firmware import ArduCopterPorts, arducopter_json_command
from gcs_clients import MavutilLink, t
from mavpeer import REPO, stop_process
from mission.logs import read_groundtruth

pytestmark = pytest.mark.e2e

TAKEOFF_M = 5.0
# Lockstep: ArduPilot's clock follows the plant's timestamps, so --speedup changes how fast wall time passes, not
# the flight (the same ~85,000 frames of 1/1200 s). Measured on the loaded 2-core host (load 10): speedup 1 /
# 2 / 3 -> 1,094 / 1,710 / 2,343 frames/s, this test 85 / 60 / 54 s; where the plant cannot keep up, ArduPilot
# just runs slower than asked.
SPEEDUP = 3.0
HOLD_S = 3.0            # checked in the ground truth from 1 s after reaching 5 m; the script holds 1 s longer


def wait_bound(port: int, proc, timeout_s: float = 20.0):
    """Until something holds UDP `port` (the plant, once it listens); fails if the plant exited first."""
    deadline = time.monotonic() + t(timeout_s)
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the plant exited with {proc.returncode}: {proc.communicate()[1][-2000:]}"
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return
        time.sleep(0.05)
    raise AssertionError(f"the plant did not bind UDP {port} within {t(timeout_s):.0f} s")


def takeoff(link: MavutilLink, alt_m: float, timeout_s: float = 20.0):
    """MAV_CMD_NAV_TAKEOFF (param7 the altitude) every second until ArduCopter ACKs it ACCEPTED."""
    m, mav = link.m, link.mavutil.mavlink
    last = [0.0]

    def send():
        if time.monotonic() - last[0] > 1.0:
            m.mav.command_long_send(m.target_system, m.target_component, mav.MAV_CMD_NAV_TAKEOFF, 0,
                                    0, 0, 0, 0, 0, 0, alt_m)
            last[0] = time.monotonic()

    def accepted():
        ack = link.latest("COMMAND_ACK")
        return ack is not None and ack.command == mav.MAV_CMD_NAV_TAKEOFF and ack.result == mav.MAV_RESULT_ACCEPTED

    link.until(accepted, f"NAV_TAKEOFF {alt_m} m accepted", timeout_s, tick=send)


def fly(url: str) -> dict:
    """The operator's sequence; `seen` holds what ArduCopter reported and the wall time of each step."""
    t0 = time.monotonic()
    link = MavutilLink(url, timeout_s=60.0)
    try:
        seen = {"boot_mode": link.m.flightmode, "wall_s": {"heartbeat": time.monotonic() - t0}}
        steps = seen["wall_s"]
        link.until(lambda: (g := link.latest("GPS_RAW_INT")) is not None and g.fix_type >= 3, "GPS 3D fix", 90.0)
        steps["gps_fix"] = time.monotonic() - t0
        link.set_mode("GUIDED")
        link.arm(timeout_s=90.0)
        steps["armed"] = time.monotonic() - t0
        takeoff(link, TAKEOFF_M)
        link.until(lambda: link.relative_alt_m() > TAKEOFF_M - 0.2, f"climb to {TAKEOFF_M} m", 20.0)
        steps["at_5_m"] = time.monotonic() - t0
        end = time.monotonic() + HOLD_S + 1.0
        link.until(lambda: time.monotonic() > end, "hold", HOLD_S + 5.0)
        seen["hold_alt_m"] = link.relative_alt_m()
        link.set_mode("LAND")
        link.until(lambda: not link.m.motors_armed(), "disarmed on the ground after LAND", 40.0)
        steps["disarmed"] = time.monotonic() - t0
        seen["landed_alt_m"] = link.relative_alt_m()
        seen["modes"] = list(link.modes)
        return seen
    finally:
        link.close()


def test_arducopter_takes_off_to_5_m_on_the_plant_and_lands(ardupilot_sitl, tmp_path):
    ports = ArduCopterPorts.free()
    plant_log = tmp_path / "plant"
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant.cli", "--physics-for", "ardupilot-json",
                              "--listen-port", str(ports.physics), "--wind", "light", "--log-dir", str(plant_log)],
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run_dir = tmp_path / "arducopter"
    run_dir.mkdir()
    ap = None
    try:
        wait_bound(ports.physics, plant)
        with open(run_dir / "arducopter.out", "w") as out:
            ap = subprocess.Popen(arducopter_json_command(ardupilot_sitl, ports, speedup=SPEEDUP), cwd=run_dir, stdout=out,
                                  stderr=subprocess.STDOUT)
        seen = fly(ports.mavlink_url)
    finally:
        if ap is not None:
            ap.terminate()
            stop_process(ap)
        plant.terminate()
        _, err = stop_process(plant, timeout=10.0)
    assert plant.returncode == 0, err
    summary = json.loads((plant_log / "summary.json").read_text())
    gt = read_groundtruth(plant_log)
    alt = -gt["pos_d_m"]
    time_s = gt["time_s"]

    assert seen["boot_mode"] == "STABILIZE" and "GUIDED" in seen["modes"] and seen["modes"][-1] == "LAND", seen
    assert summary["malformed_datagrams"] == 0 and summary["frame_rate_hz"] == 1200, summary
    assert summary["frames"]["stepped"] == len(time_s) - 1 == summary["groundtruth_rows"] - 1, summary
    print(f"\nlockstep with ArduCopter: {summary['frames_per_wall_s']:.0f} frames/s, real-time factor "
          f"{summary['real_time_factor']:.3f}, frames {summary['frames']}, steps (wall s) {seen['wall_s']}")
    # the plant's ground truth: up to 5 m, held there, back on the ground
    top = int(np.argmax(alt))
    assert TAKEOFF_M - 0.3 < alt[top] < TAKEOFF_M + 0.5, f"highest point {alt[top]:.3f} m"
    reached = int(np.argmax(alt > TAKEOFF_M - 0.2))
    hold = (time_s >= time_s[reached] + 1.0) & (time_s <= time_s[reached] + 1.0 + HOLD_S)    # before LAND
    assert hold.sum() > 0.9 * HOLD_S * summary["frame_rate_hz"]
    assert np.all(np.abs(alt[hold] - TAKEOFF_M) < 0.3), f"hold between {alt[hold].min():.3f} and {alt[hold].max():.3f} m"
    assert abs(seen["hold_alt_m"] - alt[hold].mean()) < 0.5, (seen, alt[hold].mean())
    assert abs(alt[-1]) < 0.05 and summary["landed_at_exit"], f"ended at {alt[-1]:.3f} m"
    assert summary["touchdowns"] and summary["crash"] is None, summary["touchdowns"]
