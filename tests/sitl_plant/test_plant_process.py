"""The vehicle process against a scripted MAVLink peer (tests/mavpeer.py): lockstep, resend, give-up, bad input,
arm/disarm, the GCS handshake, SIGTERM, the realtime clock and its failsafe; plus the codec on its own."""
from __future__ import annotations

import json
import math
import signal
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavpeer import MavPeer, f32, free_udp_port, start_plant, stop_process
from sitl_plant import codec as mc
from sitl_plant.config import load_plant_config
from sitl_plant.groundtruth import COLUMNS, groundtruth_row
from sitl_plant.logs import GROUNDTRUTH_FILE
from sitl_plant.plant import PlantSim
from sitl_plant.process import start_state
from sitl_plant.telemetry import TelemetryFields, fields_from_sensors
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.geo import EARTH_RADIUS_M
from vehicle_interface.logformat import open_log_read
from vehicle_interface.transport import parse_address
from vehicle_interface.vehicle import load_vehicle

pytestmark = pytest.mark.e2e    # every test here talks to a real sitl-plant process

CFG = load_plant_config()
VEHICLE = load_vehicle()
FRAME_S = 1.0 / CFG.frame_rate_hz
FRAME_US = int(round(1e6 * FRAME_S))
HOVER = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / VEHICLE.max_thrust_n
I_THRUST = COLUMNS.index("thrust_n")
I_TIME = COLUMNS.index("time_s")


def read_text(path):
    with open_log_read(path) as f:
        return f.read()


def read_csv(path):
    lines = read_text(path).splitlines()
    assert tuple(lines[0].split(",")) == COLUMNS
    return [[float(x) for x in line.split(",")] for line in lines[1:]]


def run_plant(tmp_path, name, args, policy, peer=None, timeout_s=30.0):
    """Start the plant, let the peer serve it with `policy` until it exits; return (code, out, err, dir, peer)."""
    peer = peer or MavPeer()
    log_dir = tmp_path / name
    proc = start_plant(args, peer, log_dir)
    try:
        peer.serve(proc, policy, timeout_s=timeout_s)
    finally:
        out, err = stop_process(proc)
        peer.close()
    return proc.returncode, out, err, log_dir, peer


def summary(log_dir):
    return json.loads((log_dir / "summary.json").read_text())


def varying_controls(time_usec):
    """A deterministic, time-varying setpoint (so a held or misplaced setpoint shows in the log)."""
    t = time_usec * 1e-6
    return [0.02 * math.sin(2 * math.pi * t), 0.01 * math.cos(3 * t), 0.005 * math.sin(7 * t),
            HOVER + 0.01 * math.sin(5 * t), 0.0, 0.0, 0.0, 0.0]


# ---------------------------------------------------------------------------------------------------------------
# Shared runs (module scope: each plant run is started once)
# ---------------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tmp_mod(tmp_path_factory):
    return tmp_path_factory.mktemp("plant")


@pytest.fixture(scope="module")
def gcs():
    peer = MavPeer(system_id=255)
    yield peer
    peer.close()


@pytest.fixture(scope="module")
def hover_run(tmp_mod, gcs):
    """0.5 s lockstep, no wind, the peer answers every frame with hover thrust; a GCS peer listens; the tlog
    records the per-frame control traffic too (--tlog-frames)."""
    peer = MavPeer()
    return run_plant(tmp_mod, "hover", ["--duration-s", "0.5", "--gcs-address", gcs.address, "--tlog-frames"],
                     lambda f: peer.hover_controls, peer=peer)


@pytest.fixture(scope="module")
def light_runs(tmp_mod):
    """Two 0.5 s runs in light turbulence, seed 7, time-varying setpoints; the second polls for its answers
    (clock.spin_wait_wall_s) instead of sleeping at once: waiting differently must change nothing. Its peer
    answers after 0.5 ms, as a real controller computes, so the answers arrive while the plant polls (this peer
    answers faster than the plant compresses its ground-truth row: without the delay it would never poll)."""
    args = ["--duration-s", "0.5", "--wind", "light", "--seed", "7"]

    def computing(f):
        time.sleep(0.0005)
        return varying_controls(f.time_usec)
    return [run_plant(tmp_mod, f"light{i}", args + ["--spin-wait-wall-s", "0" if i == 0 else "0.002"],
                      (lambda f: varying_controls(f.time_usec)) if i == 0 else computing) for i in range(2)]


# ---------------------------------------------------------------------------------------------------------------
# Lockstep
# ---------------------------------------------------------------------------------------------------------------

def test_lockstep_short_run_logs(hover_run):
    code, out, err, log_dir, peer = hover_run
    assert code == 0, err
    n = int(round(0.5 * CFG.frame_rate_hz))
    rows = read_csv(log_dir / GROUNDTRUTH_FILE)
    assert len(rows) == n + 1                         # one per stepped frame + the final state
    times = [r[I_TIME] for r in rows]
    steps = {round(b - a, 12) for a, b in zip(times, times[1:])}
    assert steps == {round(FRAME_S, 12)} and times[0] == 0.0
    assert all(b > a for a, b in zip(times, times[1:]))
    assert rows[0][I_THRUST] == f32(HOVER) * VEHICLE.max_thrust_n
    s = summary(log_dir)
    assert s["exit_reason"] == "duration" and s["frames"] == n
    assert s["setpoints"]["accepted"] == n and s["malformed_datagrams"] == 0
    assert s["latency_ms"]["count"] == n
    # the peer saw every frame, the final one at t_N included, IMU and odometry with one stamp (a loaded
    # machine may make the plant re-send a frame after 50 ms of wall time: a re-sent frame is the same frame)
    assert peer.stats.frames == n + 1 and peer.stats.resent_frames_seen == s["resends"]
    odo = peer.of_type("ODOMETRY")
    assert sorted({m.time_usec for m in odo}) == [k * FRAME_US for k in range(n + 1)]
    assert [m.time_usec for m in peer.of_type("HIGHRES_IMU")] == [m.time_usec for m in odo]
    for name in ("groundtruth", "telemetry", "summary"):
        assert f"{name}: " in out


def test_tlog_reads_back_with_mavutil(hover_run):
    code, _, _, log_dir, _ = hover_run
    mlog = mavutil.mavlink_connection(str(log_dir / "telemetry.tlog"))
    counts = {}
    first_ts = None
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        first_ts = first_ts or getattr(m, "_timestamp", None)
    n = int(round(0.5 * CFG.frame_rate_hz))
    resends = summary(log_dir)["resends"]      # a loaded machine may re-send a frame (same bytes, logged again)
    assert counts["ODOMETRY"] == n + 1 + resends and counts["HIGHRES_IMU"] == n + 1 + resends
    # received messages are logged too, a late second answer to a re-sent frame (counted stale) included
    s = summary(log_dir)
    assert s["setpoints"]["accepted"] == n
    assert counts["SET_ACTUATOR_CONTROL_TARGET"] == n + s["setpoints"]["ignored_by_reason"]["stale_time"]
    assert counts["HEARTBEAT"] >= 1
    assert "BAD_DATA" not in counts
    assert first_ts is not None and first_ts > 1.6e9    # wall-clock unix seconds, as MAVProxy/QGC write them


def test_heartbeat_identifies_a_quadrotor(hover_run):
    _, _, _, _, peer = hover_run
    hb = peer.of_type("HEARTBEAT")[0]
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    assert hb.get_srcComponent() == 1 and hb.get_srcSystem() == CFG.mavlink.system_id
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED                    # starts armed, at hover
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    gpi = peer.of_type("GLOBAL_POSITION_INT")[0]
    assert gpi.relative_alt == 2000 and gpi.alt == round((CFG.mavlink.home_alt_m + 2.0) * 1000)
    assert gpi.lat == round(CFG.mavlink.home_lat_deg * 1e7)
    # streams at their configured rates in simulated time: 50 Hz over 0.5 s (+ the final frame)
    assert len(peer.of_type("ATTITUDE")) == int(0.5 * CFG.mavlink.attitude_rate_hz) + 1


def test_gcs_gets_the_streams_but_not_the_frames(hover_run, gcs):
    assert hover_run[0] == 0
    while gcs.recv(0.2):
        pass
    types = gcs.stats.by_type
    # after t = 0 (at t = 0 the streams may repeat in wall time until the first answer: boot streams)
    later = {}
    for m in gcs.messages:
        if getattr(m, "time_boot_ms", 0) > 0:
            later[m.get_type()] = later.get(m.get_type(), 0) + 1
    assert types["HEARTBEAT"] >= 1 and later["ATTITUDE"] == 25 and later["GLOBAL_POSITION_INT"] == 25
    assert types["SYS_STATUS"] >= 1 and later["LOCAL_POSITION_NED"] == 25
    assert "ODOMETRY" not in types and "HIGHRES_IMU" not in types      # 500 Hz frames: controller only


STREAMS = {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS",
           "GPS_RAW_INT", "EXTENDED_SYS_STATE", "HOME_POSITION"}


def test_a_frame_and_the_streams_due_with_it_travel_in_one_datagram(hover_run, gcs):
    assert hover_run[0] == 0
    while gcs.recv(0.2):
        pass
    ctrl = hover_run[4].datagrams
    frames = [d for d in ctrl if "ODOMETRY" in d]
    assert frames and all(d[:2] == ["HIGHRES_IMU", "ODOMETRY"] for d in frames)
    started = [i for i, d in enumerate(ctrl) if "ODOMETRY" in d][1]     # before frame 0's answer: boot streams
    assert not [d for d in ctrl[started:] if "ODOMETRY" not in d and STREAMS & set(d)]   # none on its own
    with_streams = [d[2:] for d in frames if len(d) > 2]
    assert sum(d.count("ATTITUDE") for d in with_streams) == 26                  # 50 Hz over 0.5 s + final frame
    assert all(set(d) <= STREAMS | {"HEARTBEAT"} for d in with_streams)
    # the GCS gets each frame's streams as one datagram too, the same messages in the same order
    gcs_streams = [d for d in gcs.datagrams if STREAMS & set(d)]
    assert gcs_streams[-len(with_streams):] == with_streams


def test_absent_gcs_costs_nothing(tmp_path):
    peer = MavPeer()
    closed = f"127.0.0.1:{free_udp_port()}"                              # nobody listens there
    code, _, err, log_dir, _ = run_plant(tmp_path, "nogcs", ["--duration-s", "0.2", "--gcs-address", closed],
                                         lambda f: peer.hover_controls, peer=peer)
    assert code == 0, err
    s = summary(log_dir)
    assert s["frames"] == 100 and s["exit_reason"] == "duration" and s["run"]["gcs_address"] == closed


def test_parse_address():
    assert parse_address("127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert parse_address("none") is None and parse_address("None") is None
    for bad in ("localhost", ":14550", "host:port", "host:70000"):
        with pytest.raises(ValueError):
            parse_address(bad)


def test_two_runs_with_one_seed_are_byte_identical(light_runs):
    (c1, _, e1, d1, _), (c2, _, e2, d2, _) = light_runs
    assert c1 == 0 and c2 == 0, (e1, e2)
    a, b = (d1 / GROUNDTRUTH_FILE).read_bytes(), (d2 / GROUNDTRUTH_FILE).read_bytes()
    assert a == b
    sleeping, polling = summary(d1)["lockstep_wait"], summary(d2)["lockstep_wait"]
    assert sleeping["spin_wait_wall_s"] == 0.0 and sleeping["answers_while_polling"] == 0
    assert polling["spin_wait_wall_s"] == 0.002 and polling["answers_while_polling"] > 0
    gust = [r[COLUMNS.index("gust_u_m_s")] for r in read_csv(d1 / GROUNDTRUTH_FILE)]
    assert len(set(gust)) > 100                        # the wind is really on


def test_lockstep_log_equals_the_in_process_loop(light_runs):
    """mission.inprocess.fly()'s order (sensors, setpoint, row, step; final row), same seed, same floats."""
    _, _, _, log_dir, _ = light_runs[0]
    cfg = CFG.with_wind("light")
    plant = PlantSim(cfg, VEHICLE, start_state((0.0, 0.0, -2.0), 0.0), 7)
    rows = []
    for _ in range(int(round(0.5 * cfg.frame_rate_hz))):
        fields = fields_from_sensors(plant.sensors())
        c = [f32(x) for x in varying_controls(fields.time_usec)]
        plant.apply_setpoint(ActuatorSetpoint.from_controls(c))
        rows.append(groundtruth_row(plant))
        plant.step_frame()
    rows.append(groundtruth_row(plant))
    got = read_csv(log_dir / GROUNDTRUTH_FILE)
    assert len(got) == len(rows)
    for k, (g, r) in enumerate(zip(got, rows)):
        assert g == [float(x) for x in r], f"row {k} differs"


def test_lost_answer_is_survived_by_the_resend(tmp_path, hover_run):
    peer = MavPeer()
    dropped = []

    def policy(frame):
        if frame.index in (3, 100) and frame.repeat == 0:     # drop the first answer of these frames
            dropped.append(frame.index)
            return None
        return peer.hover_controls

    code, _, err, log_dir, peer = run_plant(tmp_path, "resend", ["--duration-s", "0.5"], policy, peer=peer)
    assert code == 0, err
    assert dropped == [3, 100]
    s = summary(log_dir)
    assert s["resends"] >= 2 and s["exit_reason"] == "duration"
    assert peer.stats.resent_frames_seen >= 2
    # the resent frame is the same bytes, so the result is the clean run's, to the byte
    assert (log_dir / GROUNDTRUTH_FILE).read_bytes() == (hover_run[3] / GROUNDTRUTH_FILE).read_bytes()


def test_waiting_diagnostic_then_give_up_with_logs_flushed(tmp_path):
    peer = MavPeer()
    code, out, err, log_dir, _ = run_plant(
        tmp_path, "giveup", ["--give-up-after-wall-s", "1"],
        lambda f: peer.hover_controls if f.index < 20 else None, peer=peer, timeout_s=15)
    assert code == 3, err
    assert "waiting for controller at t=0.040 s (no setpoint for" in err
    assert "giving up" in err
    s = summary(log_dir)
    assert s["exit_reason"] == "gave_up" and s["exit_code"] == 3 and s["frames"] == 20
    assert s["resends"] >= 10                                     # every 50 ms of wall time
    assert len(read_csv(log_dir / GROUNDTRUTH_FILE)) == 21
    assert (log_dir / "telemetry.tlog").stat().st_size > 0
    assert "summary: " in out


def test_malformed_wrong_sysid_nan_and_stale_setpoints_are_counted_and_ignored(tmp_path):
    peer = MavPeer()

    def policy(frame):
        k, t = frame.index, frame.time_usec
        if frame.repeat:
            return varying_controls(t)
        if k == 5:
            peer.send_garbage()                                         # 3 malformed datagrams
        if k in (10, 11, 12):
            peer.setpoint(t, [0.0, 0.0, 0.0, 0.9], sysid=7)             # not the controller
        if k == 15:
            peer.setpoint(t, [0.0, 0.0, 0.0, 0.9], group=1)             # not group 0
        if k == 16:
            peer.setpoint(t, [0.0, 0.0, 0.0, 0.9], target_system=42)    # not for us
        if k == 18:
            peer.setpoint(0, [0.0, 0.0, 0.0, 0.9])                      # an old frame's time
        if k == 20:
            return [0.0, float("nan"), 0.0, 0.5]                         # answers frame 20, rejected
        if k == 21:
            return [0.0, 0.0, float("inf"), 0.5]
        return varying_controls(t)

    code, _, err, log_dir, _ = run_plant(tmp_path, "bad", ["--duration-s", "0.2"], policy, peer=peer)
    assert code == 0, err
    s = summary(log_dir)
    assert s["malformed_datagrams"] == 3
    ign = s["setpoints"]["ignored_by_reason"]
    assert ign["wrong_system"] == 3 and ign["wrong_group"] == 1 and ign["wrong_target"] == 1
    assert ign["stale_time"] >= 1
    assert s["setpoints"]["rejected_nonfinite"] == 2
    assert s["setpoints"]["accepted"] == s["frames"] - 2 == 100 - 2
    rows = read_csv(log_dir / GROUNDTRUTH_FILE)
    assert len(rows) == 101
    thrust = [r[I_THRUST] for r in rows]
    assert thrust[20] == thrust[21] == thrust[19]                       # the previous setpoint is held
    assert thrust[19] != thrust[18] and thrust[22] != thrust[21]        # (it changes every frame otherwise)
    assert max(thrust) < 0.5 * VEHICLE.max_thrust_n                     # no 0.9 ever got through
    assert all(math.isfinite(x) for r in rows for x in r)


def test_arm_disarm_and_the_gcs_handshake(tmp_path):
    peer = MavPeer()

    def policy(frame):
        k = frame.index
        if frame.repeat == 0:
            if k == 5:
                peer.command_long(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0)
                peer.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
                peer.send(mavlink.MAVLink_param_request_list_message(1, 1))
                peer.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0))
                peer.command_long(31000, 1.0)                            # something we do not support
            if k == 10:
                peer.arm(False)
            if k == 15:
                peer.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_HEARTBEAT))
            if k == 30:
                peer.arm(True)
        return peer.hover_controls

    code, _, err, log_dir, peer = run_plant(tmp_path, "arm", ["--duration-s", "0.1"], policy, peer=peer)
    assert code == 0, err
    acks = [(m.command, m.result) for m in peer.of_type("COMMAND_ACK")]
    arm_acks = [a for a in acks if a[0] == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert arm_acks == [(400, mavlink.MAV_RESULT_ACCEPTED)] * 2
    assert (520, mavlink.MAV_RESULT_ACCEPTED) in acks and (512, mavlink.MAV_RESULT_ACCEPTED) in acks
    assert (31000, mavlink.MAV_RESULT_UNSUPPORTED) in acks
    assert all(m.get_srcComponent() == 1 for m in peer.of_type("COMMAND_ACK"))
    assert all(m.target_system == 2 for m in peer.of_type("COMMAND_ACK"))
    assert len(peer.of_type("AUTOPILOT_VERSION")) == 2
    pv = peer.of_type("PARAM_VALUE")
    assert len(pv) == pv[0].param_count >= 1
    assert [m.count for m in peer.of_type("MISSION_COUNT")] == [0]
    *_, hb_disarmed, hb_end = peer.of_type("HEARTBEAT")                  # the one asked for at frame 15, the end
    assert hb_end.system_status == mavlink.MAV_STATE_POWEROFF and hb_end.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert peer.of_type("STATUSTEXT")[-1].text == "sim ended t=0.10s: duration reached"
    assert not hb_disarmed.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb_disarmed.system_status == mavlink.MAV_STATE_STANDBY
    thrust = [r[I_THRUST] for r in read_csv(log_dir / GROUNDTRUTH_FILE)]
    hover_n = f32(HOVER) * VEHICLE.max_thrust_n
    assert thrust[:10] == [hover_n] * 10
    assert thrust[10:30] == [0.0] * 20                                    # disarmed: zero thrust
    assert thrust[30:50] == [hover_n] * 20
    assert summary(log_dir)["armed_at_exit"] is True


def test_sigterm_stops_with_exit_0_and_flushed_logs(tmp_path):
    peer = MavPeer()
    holder = {}

    def policy(frame):
        if frame.index == 100 and frame.repeat == 0:
            holder["proc"].send_signal(signal.SIGTERM)
        return peer.hover_controls

    proc = start_plant([], peer, tmp_path / "term")                       # no duration: runs until told
    holder["proc"] = proc
    try:
        peer.serve(proc, policy, timeout_s=20)
    finally:
        out, err = stop_process(proc)
        peer.close()
    assert proc.returncode == 0, err
    s = summary(tmp_path / "term")
    assert s["exit_reason"] == "signal" and s["signal"] == signal.SIGTERM
    rows = read_csv(tmp_path / "term" / GROUNDTRUTH_FILE)
    assert s["frames"] >= 100 and len(rows) == s["frames"] + 1
    assert read_text(tmp_path / "term" / GROUNDTRUTH_FILE).endswith("\n")
    assert "groundtruth: " in out


# ---------------------------------------------------------------------------------------------------------------
# Realtime
# ---------------------------------------------------------------------------------------------------------------

def test_realtime_latency_figures_and_failsafe(tmp_path):
    """Answer for 0.5 s, then go silent: after 1 s of simulated time the hold-position-and-descend failsafe takes over
    and disarms on touchdown (start 0.3 m above home)."""
    peer = MavPeer()
    code, _, err, log_dir, _ = run_plant(
        tmp_path, "rt", ["--clock", "realtime", "--duration-s", "3.0", "--start-ned", "0,0,-0.3"],
        lambda f: peer.hover_controls if f.time_usec < 500_000 else None, peer=peer, timeout_s=20)
    assert code == 0, err
    s = summary(log_dir)
    assert s["clock"] == "realtime" and s["frames"] == 1500
    lat = s["latency_ms"]
    assert lat["count"] >= 200 and 0 < lat["median"] <= lat["p99"] < 50
    assert s["missed_frames"] >= 1500 - 260                               # every frame after the silence
    assert 2.9 < s["wall_time_s"] < 6.0                                   # paced by the wall clock
    fs = s["failsafe"]
    assert fs["entries"] == 1 and 1.45 < fs["first_entry_t_s"] < 1.6
    assert fs["touchdown_disarm_t_s"] is not None and fs["touchdown_disarm_t_s"] < 2.95
    assert s["armed_at_exit"] is False
    assert err.count("failsafe at t=") == 1 and "disarmed" in err
    [td] = s["touchdowns"]                                                 # sitl_plant.ground: a gentle landing
    assert td["crash"] is False and 0.3 < td["speed_m_s"] < 0.6 and td["tilt_deg"] < 1.0
    assert td["t_s"] <= fs["touchdown_disarm_t_s"] < td["t_s"] + 0.01 and fs["touchdown_crash"] is False
    assert (f"failsafe: landed at t={td['t_s']:.3f} s: impact {td['speed_m_s']:.2f} m/s, "
            f"tilt {td['tilt_deg']:.1f} deg: disarmed") in err
    assert s["landed_at_exit"] is True and td["pos_ned_m"][2] == 0.0
    rows = read_csv(log_dir / GROUNDTRUTH_FILE)
    i_vd, i_d = COLUMNS.index("vel_d_m_s"), COLUMNS.index("pos_d_m")
    k_fs = int(round(fs["first_entry_t_s"] / FRAME_S))
    assert max(r[i_vd] for r in rows[k_fs:]) > 0.3                         # it descends
    assert rows[-1][i_d] == 0.0 and rows[-1][I_THRUST] == 0.0             # on the ground, motors off


# ---------------------------------------------------------------------------------------------------------------
# The codec alone
# ---------------------------------------------------------------------------------------------------------------

def _fields():
    return TelemetryFields(123456, (1.5, -2.25, -3.0), (0.1, 0.2, -0.3), (0.9, 0.1, -0.2, 0.3),
                           (0.01, -0.02, 0.03), (0.5, -0.25, -9.75), (0.2, -0.1, 1.0))


def test_codec_frame_fields_and_frame_ids():
    codec = mc.PlantCodec(CFG.mavlink)
    imu_b, odo_b = codec.encode_frame(_fields())
    peer = mavlink.MAVLink(None, 2, 1)
    imu, odo = peer.parse_buffer(imu_b)[0], peer.parse_buffer(odo_b)[0]
    assert imu.get_type() == "HIGHRES_IMU" and odo.get_type() == "ODOMETRY"
    assert imu.time_usec == odo.time_usec == 123456
    assert (imu.xacc, imu.yacc, imu.zacc) == (0.5, -0.25, -9.75) and imu.fields_updated == 0b111111
    assert (imu.xgyro, imu.ygyro, imu.zgyro) == tuple(f32(x) for x in (0.01, -0.02, 0.03))
    assert odo.frame_id == mavlink.MAV_FRAME_LOCAL_NED and odo.child_frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert (odo.x, odo.y, odo.z) == (1.5, -2.25, -3.0)
    assert odo.q == [f32(x) for x in (0.9, 0.1, -0.2, 0.3)]
    assert (odo.vx, odo.vy, odo.vz) == tuple(f32(x) for x in (0.1, 0.2, -0.3))
    assert (odo.rollspeed, odo.pitchspeed, odo.yawspeed) == (imu.xgyro, imu.ygyro, imu.zgyro)
    assert math.isnan(odo.pose_covariance[0]) and math.isnan(odo.velocity_covariance[0])
    assert imu.get_srcSystem() == 1 and imu.get_srcComponent() == 1
    assert odo.get_seq() == (imu.get_seq() + 1) % 256


def test_codec_decode_setpoints_and_garbage():
    codec = mc.PlantCodec(CFG.mavlink)
    ctrl = mavlink.MAVLink(None, 2, 1)
    sp = mavlink.MAVLink_set_actuator_control_target_message(4000, 0, 1, 1, [0.1, -0.2, 0.3, 0.4, 0, 0, 0, 0])
    raw = sp.pack(ctrl)
    (ev,) = codec.decode(raw)
    assert isinstance(ev, mc.Setpoint) and ev.sysid == 2 and ev.time_usec == 4000
    assert ev.controls[:4] == [f32(0.1), f32(-0.2), f32(0.3), f32(0.4)] and ev.raw == raw
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(ctrl)
    two = codec.decode(hb + raw)                                         # two messages in one datagram
    assert [type(e) for e in two] == [mc.Heartbeat, mc.Setpoint]
    assert codec.decode(b"") is None
    assert codec.decode(b"\x00garbage" * 5) is None
    assert codec.decode(raw[:-1]) is None                                 # truncated
    assert codec.decode(raw + b"\x01") is None                            # trailing bytes
    bad = bytearray(raw)
    bad[12] ^= 0x40
    assert codec.decode(bytes(bad)) is None                               # CRC
    assert codec.decode(raw) is not None                                  # and the parser is not stuck
    assert not mc.controls_finite([0.0, float("nan"), 0.0, 0.4]) and mc.controls_finite([0, 0, 0, 1])


def test_codec_global_position_is_flat_earth_around_home():
    codec = mc.PlantCodec(CFG.mavlink)
    f = TelemetryFields(2_000_000, (111.0, 0.0, -10.0), (1.0, -2.0, 0.5), (1, 0, 0, 0), (0, 0, 0), (0, 0, -9.81),
                        (0.0, 0.0, -math.pi / 2))
    m = mavlink.MAVLink(None, 2, 1).parse_buffer(codec.global_position_int(f))[0]
    dlat_deg = (m.lat - round(CFG.mavlink.home_lat_deg * 1e7)) * 1e-7
    assert abs(dlat_deg * math.pi / 180 * EARTH_RADIUS_M - 111.0) < 0.02
    assert m.lon == round(CFG.mavlink.home_lon_deg * 1e7)
    assert m.relative_alt == 10000 and m.alt == round((CFG.mavlink.home_alt_m + 10.0) * 1000)
    assert (m.vx, m.vy, m.vz) == (100, -200, 50) and m.hdg == 27000 and m.time_boot_ms == 2000
    nan = TelemetryFields(0, (math.nan,) * 3, (math.nan,) * 3, (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (math.nan,) * 3)
    assert codec.global_position_int(nan)                                  # a diverged state does not crash


def tlog_counts(path) -> dict:
    mlog = mavutil.mavlink_connection(str(path))
    counts = {}
    while (m := mlog.recv_match()) is not None:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    return counts


def test_default_tlog_holds_what_the_gcs_link_carries(light_runs, hover_run):
    """Without --tlog-frames: the streams and the controller's other messages, no 500 Hz frame or setpoint."""
    log_dir = light_runs[0][3]
    counts = tlog_counts(log_dir / "telemetry.tlog")
    assert not {"ODOMETRY", "HIGHRES_IMU", "SET_ACTUATOR_CONTROL_TARGET"} & set(counts)
    assert counts["ATTITUDE"] == int(0.5 * CFG.mavlink.attitude_rate_hz) + 1 and counts["HEARTBEAT"] >= 1
    assert counts["LOCAL_POSITION_NED"] == counts["GLOBAL_POSITION_INT"] == counts["ATTITUDE"]
    assert summary(log_dir)["tlog_messages"] == sum(counts.values())
    frames = tlog_counts(hover_run[3] / "telemetry.tlog")      # the same flight length with --tlog-frames
    assert {k: frames[k] for k in STREAMS} == {k: counts[k] for k in STREAMS}
    assert frames["ODOMETRY"] > 250


def test_tlog_record_format(hover_run):
    """8-byte big-endian microseconds + one raw MAVLink 2 message, back to back."""
    data = (hover_run[3] / "telemetry.tlog").read_bytes()
    i, n = 0, 0
    while i < len(data):
        (t_us,) = struct.unpack(">Q", data[i:i + 8])
        assert data[i + 8] == 0xFD
        i += 8 + data[i + 9] + 12
        n += 1
    assert i == len(data) and n == summary(hover_run[3])["tlog_messages"]
