"""The plant process in-process, over MemoryTransport (no subprocess, no UDP): the lockstep loop gives the
in-process flight's ground truth bit for bit, counts and ignores bad setpoints, gives up with logs flushed; the
link answers commands and parameter requests; the realtime loop paces, matches latencies and enters failsafe; the
logs are on disk within 0.1 s of simulated time while it flies and a full disk ends it with one line."""
from __future__ import annotations

import errno
import io
import json
import math
import struct
import threading
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.config import load_plant_config
from sitl_plant.groundtruth import COLUMNS, groundtruth_row
from sitl_plant.logs import GROUNDTRUTH_FILE, STATUS_FILE, read_status
from sitl_plant.plant import PlantSim
from sitl_plant.process import EXIT_GAVE_UP, EXIT_LOG_ERROR, EXIT_OK, PlantProcess, RunOptions, start_state
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.logformat import FLUSH_PERIOD_S, open_log_read
from vehicle_interface.transport import MemoryTransport
from vehicle_interface.vehicle import load_vehicle

VEHICLE = load_vehicle()
HOVER = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / VEHICLE.max_thrust_n
PLANT_ADDR, CTRL_ADDR = ("127.0.0.1", 14560), ("127.0.0.1", 14540)

def _cfg(**clock):
    cfg = load_plant_config()
    return replace(cfg, mavlink=replace(cfg.mavlink, gcs_address="none",
                                        controller_address="%s:%d" % CTRL_ADDR), clock=replace(cfg.clock, **clock))

def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]

def varying(time_usec):
    t = time_usec * 1e-6
    return [0.02 * math.sin(2 * math.pi * t), 0.01 * math.cos(3 * t), 0.005 * math.sin(7 * t),
            HOVER + 0.01 * math.sin(5 * t), 0.0, 0.0, 0.0, 0.0]

class Controller(threading.Thread):
    """Answers every ODOMETRY with policy(time_usec, repeat) -> controls, None (no answer) or a list of raw
    datagrams to send instead; runs until stopped."""

    def __init__(self, transport, policy):
        super().__init__(daemon=True)
        self.transport, self.policy = transport, policy
        self.mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)
        self.parser = mavlink.MAVLink(None, 255, 0)
        self.seen = {}
        self.received = []
        self.stop = threading.Event()

    def pack(self, msg, sysid=None):
        mav = self.mav if sysid is None else mavlink.MAVLink(None, srcSystem=sysid, srcComponent=191)
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return data

    def setpoint(self, t, controls, sysid=None, group=0, target_system=1):
        c = list(controls) + [0.0] * (8 - len(controls))
        return self.pack(mavlink.MAVLink_set_actuator_control_target_message(t, group, target_system, 1, c), sysid)

    def run(self):
        while not self.stop.is_set():
            for data, addr in self.transport.recv(0.02):
                for m in self.parser.parse_buffer(data) or []:
                    self.received.append(m)
                    if m.get_type() != "ODOMETRY":
                        continue
                    t = m.time_usec
                    repeat = self.seen.get(t, -1) + 1
                    self.seen[t] = repeat
                    answer = self.policy(t, repeat)
                    if answer is None:
                        continue
                    for d in (answer if isinstance(answer[0], bytes) else [self.setpoint(t, answer)]):
                        self.transport.send(d, addr)

def fly(tmp_path, policy, cfg=None, duration_s=0.2, start=True):
    plant_t, ctrl_t = MemoryTransport.pair(PLANT_ADDR, CTRL_ADDR)
    ctrl = Controller(ctrl_t, policy)
    err = io.StringIO()
    proc = PlantProcess(cfg or _cfg(), VEHICLE, RunOptions(duration_s=duration_s, log_dir=tmp_path), plant_t,
                        err=err)
    if start:
        ctrl.start()
    try:
        code = proc.run()
    finally:
        ctrl.stop.set()
        if start:
            ctrl.join(5)
    return code, proc, ctrl, err.getvalue(), json.loads((tmp_path / "summary.json").read_text())

def test_lockstep_over_memory_equals_the_in_process_loop(tmp_path):
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: varying(t), cfg=_cfg().with_wind("light"), duration_s=0.3)
    assert code == EXIT_OK and s["exit_reason"] == "duration" and s["frames"] == 150, err
    cfg = _cfg().with_wind("light")
    plant = PlantSim(cfg, VEHICLE, start_state((0.0, 0.0, -2.0), 0.0), cfg.seed)
    fmt = ",".join(["%.17g"] * len(COLUMNS)) + "\n"
    want = [",".join(COLUMNS) + "\n"]
    for _ in range(150):
        fields = fields_from_sensors(plant.sensors())
        c = [f32(x) for x in varying(fields.time_usec)]
        plant.apply_setpoint(ActuatorSetpoint.from_controls(c))
        want.append(fmt % groundtruth_row(plant))
        plant.step_frame()
    want.append(fmt % groundtruth_row(plant))
    assert gt_text(tmp_path) == "".join(want)
    assert s["setpoints"]["accepted"] == 150 and s["resends"] == 0
    assert max(ctrl.seen) == 150 * 2000                            # the final frame at t_N was sent too
    assert s["run"]["listen_port"] == PLANT_ADDR[1]
    sim_s, wall_s = read_status(tmp_path / STATUS_FILE)           # the status line at the end: t_N, the wall
    assert sim_s == 0.3 and 0 < wall_s <= s["wall_time_s"] + 5e-4  # time of the run so far (3 decimals)

def test_bad_setpoints_are_counted_and_the_previous_one_held(tmp_path):
    ctrl_box = {}

    def policy(t, repeat):
        c, k = ctrl_box["c"], t // 2000
        sp = varying(t)
        if k == 5:
            return [b"\x00garbage", c.setpoint(t, [0.0, 0.0, 0.0, 0.9], sysid=7), c.setpoint(t, sp)]
        if k == 6:
            return [c.setpoint(t, [0.0, 0.0, 0.0, 0.9], group=1), c.setpoint(t, [0.0, 0.0, 0.0, 0.9],
                                                                            target_system=42), c.setpoint(t, sp)]
        if k == 7:
            return [c.setpoint(0, [0.0, 0.0, 0.0, 0.9]), c.setpoint(t, sp)]          # a stale time first
        if k == 8:
            return [0.0, math.nan, 0.0, 0.5, 0, 0, 0, 0]
        return sp

    plant_t, ctrl_t = MemoryTransport.pair(PLANT_ADDR, CTRL_ADDR)
    ctrl = ctrl_box["c"] = Controller(ctrl_t, policy)
    proc = PlantProcess(_cfg(), VEHICLE, RunOptions(duration_s=0.1, log_dir=tmp_path), plant_t, err=io.StringIO())
    ctrl.start()
    try:
        assert proc.run() == EXIT_OK
    finally:
        ctrl.stop.set()
        ctrl.join(5)
    s = json.loads((tmp_path / "summary.json").read_text())
    ign = s["setpoints"]["ignored_by_reason"]
    assert s["malformed_datagrams"] == 1 and ign["wrong_system"] == 1 and ign["wrong_group"] == 1
    assert ign["wrong_target"] == 1 and ign["stale_time"] == 1
    assert s["setpoints"]["rejected_nonfinite"] == 1 and s["setpoints"]["accepted"] == 50 - 1
    rows = gt_text(tmp_path).splitlines()[1:]
    thrust = [float(r.split(",")[COLUMNS.index("thrust_n")]) for r in rows]
    assert thrust[8] == thrust[7] != thrust[6] and max(thrust) < 0.5 * VEHICLE.max_thrust_n

def test_resend_then_give_up_with_logs_flushed(tmp_path):
    cfg = _cfg(resend_after_wall_s=0.02, give_up_after_wall_s=0.3)
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: varying(t) if t < 10 * 2000 else None, cfg=cfg,
                                   duration_s=None)
    assert code == EXIT_GAVE_UP and s["exit_reason"] == "gave_up" and s["frames"] == 10
    assert "giving up: no setpoint from the controller (system 2, frames sent to 127.0.0.1:14540)" in err
    assert "waiting for controller at t=0.020 s" in err
    assert s["resends"] >= 5 and ctrl.seen[10 * 2000] >= 5                   # the same frame, again
    assert len(gt_text(tmp_path).splitlines()) == 1 + 11

def test_link_answers_arm_params_and_mission_to_the_sender(tmp_path):
    plant_t, ctrl_t = MemoryTransport.pair(PLANT_ADDR, CTRL_ADDR)
    gcs = MemoryTransport(("127.0.0.1", 14550))
    gcs._network = plant_t._network
    plant_t._network[gcs.address] = gcs
    proc = PlantProcess(_cfg(), VEHICLE, RunOptions(duration_s=0.1, log_dir=tmp_path), plant_t, err=io.StringIO())
    g = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(msg):
        data = msg.pack(g)
        g.seq = (g.seq + 1) & 0xFF
        assert proc.link.handle_datagram(data, gcs.address) == ()

    def replies():
        p = mavlink.MAVLink(None, 1, 1)
        return [m for d, src in gcs.recv(0.0) for m in p.parse_buffer(d)]

    send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
    ack, = replies()
    assert ack.get_type() == "COMMAND_ACK" and ack.result == mavlink.MAV_RESULT_ACCEPTED and not proc.plant.armed
    send(mavlink.MAVLink_param_request_list_message(1, 1))
    assert [m.param_id for m in replies()] == ["SIM_FRAME_HZ", "SIM_PHYS_HZ", "SIM_CTRL_SYSID"]
    send(mavlink.MAVLink_mission_request_list_message(1, 1, 0))
    (count,) = replies()
    assert count.get_type() == "MISSION_COUNT" and count.count == 0 and count.target_system == 255
    send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    send(mavlink.MAVLink_command_long_message(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0))
    acks = replies()
    assert [a.result for a in acks] == [mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_UNSUPPORTED]
    assert proc.plant.armed and proc.link.commands == {"400": 2, "31000": 1}
    send(mavlink.MAVLink_command_long_message(9, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
    assert replies() == [] and proc.plant.armed                            # for another vehicle: ignored
    assert ctrl_t.recv(0.0) == []                                           # replies go to the sender only
    proc.gt.close()
    proc.tlog.close()

def test_realtime_over_memory_latencies_then_failsafe(tmp_path):
    cfg = _cfg(mode="realtime", setpoint_timeout_sim_s=0.05)
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: varying(t) if t < 100 * 2000 else None, cfg=cfg,
                                   duration_s=0.4)
    assert code == EXIT_OK and s["exit_reason"] == "duration" and s["frames"] == 200, err
    assert s["latency_ms"]["count"] >= 90 and s["missed_frames"] >= 90
    assert s["failsafe"]["entries"] == 1 and 0.24 <= s["failsafe"]["first_entry_t_s"] <= 0.26
    assert "failsafe at t=" in err and s["failsafe"]["frames"] > 0


def gt_text(log_dir):
    with open_log_read(log_dir / GROUNDTRUTH_FILE) as f:
        return f.read()


# ---------------------------------------------------------------------------------------------------------------
# Crash-safe logs: what is on disk while the plant flies, and a full disk
# ---------------------------------------------------------------------------------------------------------------

def _plain_rows(log_dir):
    """Ground-truth rows on disk right now (the plain file the plant writes during the flight)."""
    text = (log_dir / GROUNDTRUTH_FILE.removesuffix(".gz")).read_text()
    assert text.startswith(",".join(COLUMNS) + "\n") or text == ""
    return [line for line in text.splitlines()[1:]]


def test_rows_and_summary_are_on_disk_during_the_flight(tmp_path):
    """Seen by the controller while it computes each answer (the plant then waits): the ground truth on disk
    reaches within FLUSH_PERIOD_S + one frame of the frame's time, and summary.json parses, complete false, with
    the run's parameters, from the first frame on and each simulated second; at the end complete true."""
    seen = []

    def policy(t, repeat):
        if repeat == 0:
            rows = _plain_rows(tmp_path)
            last = float(rows[-1].split(",")[0]) if rows else None
            seen.append((t * 1e-6, last, len(rows), json.loads((tmp_path / "summary.json").read_text())))
        return varying(t)
    code, proc, ctrl, err, s = fly(tmp_path, policy, duration_s=1.3)
    assert code == EXIT_OK and s["complete"] is True and s["log_errors"] == [], err
    frame_s = 1.0 / proc.cfg.frame_rate_hz
    assert proc.flush_every_frames == 50
    for t, last, n, summ in seen:
        assert summ["complete"] is False and summ["run"]["duration_s"] == 1.3 and summ["exit_reason"] == "running"
        if t > FLUSH_PERIOD_S:
            assert last is not None and t - last <= FLUSH_PERIOD_S + frame_s + 1e-9, (t, last)
    assert max(t - last for t, last, _, _ in seen if last is not None) > FLUSH_PERIOD_S - 2 * frame_s  # buffered
    frames_in_summary = sorted({summ["frames"] for _, _, _, summ in seen})
    assert frames_in_summary == [0, 500]                        # at start, then after each simulated second
    assert [summ["latency_ms"] for _, _, _, summ in seen][-1] is None and s["latency_ms"]["count"] == 650


def test_a_full_disk_stops_the_plant_with_one_line_and_exit_74(tmp_path):
    """ENOSPC injected into the ground truth at 0.12 s: the next row fails; one line names the file; the
    controller is told the run ended; the tlog and summary.json are still written; the rows written out before
    the failure read back; exit 74."""
    box = {}

    def policy(t, repeat):
        if t == 60 * 2000 and repeat == 0:
            box["proc"].gt._f.inject_error(errno.ENOSPC)
        return varying(t)
    plant_t, ctrl_t = MemoryTransport.pair(PLANT_ADDR, CTRL_ADDR)
    ctrl = Controller(ctrl_t, policy)
    err = io.StringIO()
    proc = box["proc"] = PlantProcess(_cfg(), VEHICLE, RunOptions(duration_s=1.0, log_dir=tmp_path), plant_t,
                                      err=err)
    ctrl.start()
    try:
        code = proc.run()
    finally:
        ctrl.stop.set()
        ctrl.join(5)
    assert code == EXIT_LOG_ERROR == 74
    line = f"sitl-plant: cannot write {tmp_path / 'groundtruth.csv'}: No space left on device\n"
    assert err.getvalue() == line
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["complete"] is False and s["exit_code"] == 74 and s["log_errors"] == [line[12:-1]]
    assert s["exit_reason"] == "log error: " + line[12:-1] and s["frames"] == 61    # frame 60's row failed
    ended = [m for m in ctrl.received if m.get_type() == "STATUSTEXT"]
    assert ended and ended[-1].text.endswith("log error")
    rows = _plain_rows(tmp_path)
    assert len(rows) == 60 and float(rows[-1].split(",")[0]) == pytest.approx(0.118)   # what inject_error wrote
    assert (tmp_path / "telemetry.tlog").stat().st_size > 0 and not (tmp_path / GROUNDTRUTH_FILE).exists()
