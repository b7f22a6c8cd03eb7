"""offboard-ctrl flying the real firmware (../shared/autopilots, unpacked by tests/e2e/firmware.py), through
`sitl-mission fly --autopilot` (mission.autopilot_flight): one firmware boot per link, shared by the tests of
that link (a module-scoped flight; a boot costs most of a flight: ArduCopter's EKF needs ~45 s of simulated time
before it has a position).

- PX4 SIH: a leg of the square (hover 4 s at the first corner, then the 3 m leg, 6 s), SF-DOBC: arm, the
  autopilot's takeoff, OFFBOARD, hover, the leg, hand back (AUTO.LOITER, AUTO.LAND), landed, disarmed, with the
  modes PX4's HEARTBEATs reported at each step; scored from PX4's LOCAL_POSITION_NED as the controller logged it.
- ArduCopter with this plant as its JSON physics (light Dryden wind): the whole square, SF-DOBC, the same
  sequence in GUIDED / GUIDED_NOGPS / BRAKE / LAND, scored from the plant's ground truth.
"""
from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest

from mission.autopilot_flight import fly_autopilot
from mission.logs import read_controller, read_groundtruth
from mission.metrics import mission_frame_log
from vehicle_interface.mission_files import resolve_mission

pytestmark = pytest.mark.e2e

LEG_MISSION = """# the square's first leg (docs/real_autopilot.md): hover at its first corner, then 3 m to the next
name: square-leg
frame: zup
start: {position_m: [0.0, 0.0, 5.0], yaw_deg: 0.0}
acceptance_radius_m: 0.1
waypoints:
  - {position_m: [0.0, 0.0, 5.0], hold_s: 4.0}
  - {position_m: [-3.0, 0.0, 5.0], hold_s: 6.0}
"""
HOVER_TOLERANCE_M = 0.3       # held within this of the corner, mission time 1-4 s
LEG_TOLERANCE_M = 0.3         # at the far corner within this, the leg's last 2 s


def _fly(tmp, autopilot, firmware, mission, **kw):
    run = tmp / "run"
    res = fly_autopilot(str(mission), autopilot, str(firmware.binary), controller="SF-DOBC", run_dir=str(run),
                        seed=1, **kw)
    return res, run


@pytest.fixture(scope="module")
def px4_leg(px4_sitl, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("px4-leg")
    (tmp / "leg.yaml").write_text(LEG_MISSION)
    return _fly(tmp, "px4", px4_sitl, tmp / "leg.yaml")


@pytest.fixture(scope="module")
def ardupilot_square(ardupilot_sitl, tmp_path_factory):
    return _fly(tmp_path_factory.mktemp("ap-square"), "ardupilot", ardupilot_sitl, "square", wind="light")


def _modes(report) -> list:
    """(phase, step, the mode the autopilot's HEARTBEAT said when the step ended) for each step that names one."""
    out = []
    for row in report:
        m = re.search(r"mode ([A-Z_.]+)", row["detail"])
        if m:
            out.append((row["phase"], row["step"], m.group(1)))
    return out


def _check_handshake(res, offboard, hold, land):
    report = res["handshake"]
    assert report, res["status_text"]
    failed = [r for r in report if r["result"] != "ok"]
    assert not failed, failed
    steps = [(r["phase"], r["step"]) for r in report]
    names = " | ".join(s for _, s in steps)
    for needle in ("HEARTBEAT", "telemetry", "parameters", "armable", "arm", "take off", f"switch to {offboard}",
                   f"switch to {hold}", f"switch to {land}", "landing", "disarm"):
        assert needle in names, f"no step {needle!r} in {names}"
    _modes_in_order(report, offboard, hold, land)
    summary = res["controller_summary"]
    assert summary["exit_code"] == 0, summary.get("exit_reason")


def _modes_in_order(report, offboard, hold, land):
    """The firmware's own HEARTBEAT modes as the steps ended: the offboard mode at the switch (the last
    pre-mission step), then in the hand-back the hold mode, then the land mode, still in it when it landed."""
    modes = _modes(report)
    pre = [m for p, _, m in modes if p == "pre-mission"]
    back = [(s, m) for p, s, m in modes if p == "hand-back"]
    assert pre[-1] == offboard, modes
    assert [m for _, m in back] == [hold, land, land], modes
    assert back[-1][0] == "wait for the landing", modes
    assert [r["step"] for r in report][-1] == "wait for the disarm" and report[-1]["result"] == "ok"


def _mission_log(run, plan, groundtruth=None):
    """The scored log in the mission's time and frame: the controller's (already in it), or `groundtruth` moved
    by the controller's summary's mission_frame."""
    if groundtruth is None:
        return mission_frame_log(read_controller(run / "controller"), 0.0, (0.0, 0.0, 0.0), plan.duration_s)
    frame = json.loads((run / "controller" / "summary.json").read_text())["mission_frame"]
    return mission_frame_log(groundtruth, frame["start_time_s"], frame["shift_ned_m"], plan.duration_s)


def _error_m(log, t0, t1, target_ned):
    t = log["time_s"]
    keep = (t >= t0) & (t <= t1)
    pos = np.column_stack([log["pos_n_m"][keep], log["pos_e_m"][keep], log["pos_d_m"][keep]])
    assert len(pos) > 10, f"only {len(pos)} rows between mission time {t0} and {t1} s"
    return float(np.max(np.linalg.norm(pos - np.asarray(target_ned), axis=1)))


def test_px4_offboard_hover_and_a_square_leg_then_hand_back_land_disarm(px4_leg):
    """The paper's SF-DOBC flies PX4 SIH through the whole sequence: the mission completes (no envelope
    hand-back), the modes in order, and the leg is flown: over its last 2 s the vehicle is nearer the far corner
    than the first one along the leg (north, PX4's LOCAL_POSITION_NED)."""
    res, run = px4_leg
    assert res["status"] == "completed", res["status_text"]
    _check_handshake(res, "OFFBOARD", "AUTO.LOITER", "AUTO.LAND")
    assert "LOCAL_POSITION_NED" in res["scored_from"]
    assert all(math.isfinite(v) for v in res["iae"].values())
    plan = resolve_mission(str(run / "mission.yaml"))
    log = _mission_log(run, plan)
    t = log["time_s"]
    north = log["pos_n_m"][t >= plan.duration_s - 2.0]
    assert len(north) > 10 and float(np.mean(north)) < -1.5, float(np.mean(north))


@pytest.mark.xfail(strict=True, reason="PX4 SIH: the leg completes and is handed back, but SF-DOBC does not track "
                   "it within 0.3 m (hover error 0.46-0.88 m, the far corner 1.6-1.8 m off, drifting east; its y "
                   "disturbance estimate swings 3x more than x's) (docs/real_autopilot.md, 'PX4 SIH: flown, not "
                   "tracked within the e2e test's tolerance yet'); strict: remove this mark when it tracks")
def test_px4_tracks_the_hover_and_the_leg_within_0_3_m(px4_leg):
    res, run = px4_leg
    plan = resolve_mission(str(run / "mission.yaml"))
    log = _mission_log(run, plan)
    assert _error_m(log, 1.0, 4.0, (0.0, 0.0, -5.0)) < HOVER_TOLERANCE_M
    assert _error_m(log, plan.duration_s - 2.0, plan.duration_s, (-3.0, 0.0, -5.0)) < LEG_TOLERANCE_M


def test_px4_handshake_modes_and_hand_back_on_the_real_firmware(px4_leg):
    """What flies today whatever the tracking does: every step, PX4's modes in order, landed and disarmed
    (after the mission, or after the envelope's hand-back)."""
    res, run = px4_leg
    report = res["handshake"]
    assert [r for r in report if r["result"] != "ok"] == []
    _modes_in_order(report, "OFFBOARD", "AUTO.LOITER", "AUTO.LAND")


def test_px4_flight_leaves_no_process_and_no_temporary_run_folder(px4_leg):
    res, run = px4_leg
    assert (run / "px4" / "log").is_dir()                    # the ulog was kept in the run folder
    for name in ("px4.out", "controller.out"):
        assert (run / name).stat().st_size > 0
    assert set(res["processes"]) == {"px4", "controller"}
    assert not os.path.exists(res["firmware_run_dir"])      # PX4's temporary run folder is removed
    _no_process_left(res)


def test_ardupilot_guided_nogps_whole_square_on_the_plant(ardupilot_square):
    res, run = ardupilot_square
    assert res["status"] == "completed", res["status_text"]
    _check_handshake(res, "GUIDED_NOGPS", "BRAKE", "LAND")
    assert res["scored_from"] == "the plant's ground truth"
    plan = resolve_mission("square")
    gt = read_groundtruth(run / "plant" / "groundtruth.csv.gz")
    log = _mission_log(run, plan, gt)
    # the first corner's hover, once the 1.4 m start step has settled ((s + 2)^4: 6 cm left of it at 4 s)
    assert _error_m(log, 4.0, 5.0, (0.0, 0.0, -5.0)) < HOVER_TOLERANCE_M
    # the no-wind floor of the square (README: 13.979 / 12.822, the reference's own steps) bounds it below; a
    # missed corner costs at least 3 m x 8 s = 24 more, so 1.5 x the floor tells a flown square from a missed leg
    floor = {"x": 13.979, "y": 12.822}
    for axis, f in floor.items():
        assert f - 0.05 < res["iae"][axis] < 1.5 * f, res["iae"]
    assert -gt["pos_d_m"][-1] < 0.2 and res["plant_summary"]["landed_at_exit"], "not landed at the end"


def test_ardupilot_flight_leaves_no_process(ardupilot_square):
    res, run = ardupilot_square
    assert set(res["processes"]) == {"plant", "ardupilot", "controller"}
    assert (run / "ardupilot" / "eeprom.bin").is_file()     # ArduCopter ran in the run folder
    _no_process_left(res)


def _no_process_left(res):
    """Every process the flight started, and every member of its process group, is gone."""
    for name, pid in res["processes"].items():
        with pytest.raises(ProcessLookupError):
            os.killpg(pid, 0)
        assert not os.path.exists(f"/proc/{pid}"), f"{name} (pid {pid}) still there"     # ours: reaped
