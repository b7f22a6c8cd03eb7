"""The vehicle's wire (issue 9): the new messages decode with pymavlink to the fields sent, STATUSTEXT chunking,
offboard setpoints from pymavlink-packed bytes, and PlantLink on MemoryTransport: streams from boot,
SET/GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, COMMAND_INT, the relay to the GCS. The e2e tests start the real plant."""
from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavpeer import MavPeer, free_udp_port, memory_net, start_plant, stop_process
from sitl_plant import codec as mc
from sitl_plant.commander import ATT_IGNORE_THRUST, POS_IGNORE_ACCELERATION, POS_IGNORE_YAW
from sitl_plant.config import load_plant_config
from sitl_plant.link import PlantLink
from sitl_plant.logs import TlogWriter
from sitl_plant.telemetry import TelemetryFields
from vehicle_interface.geo import FlatEarth

CFG = load_plant_config()
FIELDS = TelemetryFields(1_234_000, (10.0, -5.0, -2.5), (3.0, 4.0, -0.5), (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3),
                         (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))


def _parse(data: bytes) -> list:
    mav = mavlink.MAVLink(None)
    return mav.parse_buffer(data) or []


def _one(data: bytes):
    msgs = _parse(data)
    assert len(msgs) == 1
    return msgs[0]


def _peer(sysid=2, compid=1):
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)


# -- codec -------------------------------------------------------------------------------------------------------

def test_gps_raw_int_is_a_3d_fix_at_the_simulated_position():
    m = _one(mc.PlantCodec(CFG.mavlink).gps_raw_int(FIELDS))
    lat, lon, alt = FlatEarth(CFG.mavlink.home_lat_deg, CFG.mavlink.home_lon_deg,
                              CFG.mavlink.home_alt_m).global_from_ned(*FIELDS.pos_ned_m)
    assert m.get_type() == "GPS_RAW_INT" and m.time_usec == 1_234_000
    assert m.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and m.satellites_visible == mc.GPS_SATELLITES
    assert (m.lat, m.lon, m.alt) == (round(lat * 1e7), round(lon * 1e7), round(alt * 1000))
    assert m.alt == 490500                                  # 488 m home, 2.5 m up
    assert m.vel == 500                                     # |(3, 4)| m/s in cm/s
    assert m.cog == round(math.degrees(math.atan2(4.0, 3.0)) * 100)
    assert (m.eph, m.epv) == (70, 100) and m.h_acc == mc.GPS_H_ACC_MM


def test_home_extended_sys_state_battery_and_version_decode_to_the_fields_sent():
    codec = mc.PlantCodec(CFG.mavlink)
    h = _one(codec.home_position(5_000_000))
    assert (h.latitude, h.longitude, h.altitude) == (473977420, 85455940, 488000) and h.time_usec == 5_000_000
    assert list(h.q) == [1.0, 0.0, 0.0, 0.0] and (h.x, h.y, h.z) == (0.0, 0.0, 0.0)
    e = _one(codec.extended_sys_state(mavlink.MAV_LANDED_STATE_IN_AIR))
    assert (e.vtol_state, e.landed_state) == (mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_IN_AIR)
    b = mc.BatteryState(15.2, 12.5, 80, 350.0)
    bs = _one(codec.battery_status(b))
    assert bs.voltages[0] == 15200 and bs.voltages[1] == 65535 and bs.current_battery == 1250
    assert bs.current_consumed == 350 and bs.battery_remaining == 80
    s = _one(codec.sys_status_battery(True, b))
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (15200, 1250, 80)
    assert s.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    s0 = _one(codec.sys_status_battery(True, None))
    assert (s0.voltage_battery, s0.current_battery, s0.battery_remaining) == (65535, -1, -1)
    v = _one(codec.autopilot_version())
    for cap in ("MAVLINK2", "PARAM_FLOAT", "MISSION_INT", "COMMAND_INT"):
        assert v.capabilities & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    assert not v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    codec.capabilities |= mc.OFFBOARD_CAPABILITIES          # the dialect's hook
    v = _one(codec.autopilot_version())
    assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert _one(codec.message_interval(24, 200000)).interval_us == 200000


@pytest.mark.parametrize("n", [0, 10, 50, 51, 100, 130])
def test_statustext_chunks_reassemble_to_the_text(n):
    codec = mc.PlantCodec(CFG.mavlink)
    text = "".join(chr(ord("a") + i % 26) for i in range(n))
    msgs = [_one(b) for b in codec.statustexts(text, mavlink.MAV_SEVERITY_WARNING)]
    assert len(msgs) == (1 if n <= 50 else n // 50 + 1)
    assert all(m.severity == mavlink.MAV_SEVERITY_WARNING for m in msgs)
    assert [m.chunk_seq for m in msgs] == list(range(len(msgs)))
    ids = {m.id for m in msgs}
    assert ids == ({0} if n <= 50 else {1})
    assert "".join(m.text for m in msgs) == text
    if n > 50:                                     # the last chunk is shorter than 50: it ends the text
        assert len(msgs[-1].text) < 50
        assert _one(codec.statustexts(text)[0]).id == 2     # a new text, a new id


def test_offboard_setpoints_set_mode_and_command_int_decode_from_pymavlink_bytes():
    codec, peer = mc.PlantCodec(CFG.mavlink), _peer()
    mask = 0b111 | ATT_IGNORE_THRUST
    att = mavlink.MAVLink_set_attitude_target_message(1500, 1, 1, mask, [0.5, 0.5, 0.5, 0.5], 0.1, -0.2, 0.3, 0.625)
    pos = mavlink.MAVLink_set_position_target_local_ned_message(
        2500, 1, 1, mavlink.MAV_FRAME_LOCAL_NED,
        POS_IGNORE_ACCELERATION | POS_IGNORE_YAW, 1.0, 2.0, -3.0, 0.5, -0.25, 0.125, 0.0, 0.0, 0.0,
        1.5, 0.75)
    mode = mavlink.MAVLink_set_mode_message(1, 209, (6 << 16))
    cint = mavlink.MAVLink_command_int_message(1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                               mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0.0, 0.0, 0.0, 1.5,
                                               473977420, 85455940, 10.0)
    data = b"".join(m.pack(peer) for m in (att, pos, mode, cint))
    a, p, s, c = codec.decode(data)
    assert type(a) is mc.SetAttitudeTarget and a.sysid == 2 and a.time_boot_ms == 1500 and a.type_mask == mask
    assert a.q_wxyz == (0.5, 0.5, 0.5, 0.5) and a.thrust_01 == 0.625
    assert a.body_rate_frd_rad_s == pytest.approx((0.1, -0.2, 0.3), abs=1e-7)
    assert a.rates_ignored and a.thrust_ignored and not a.attitude_ignored
    assert type(p) is mc.SetPositionTargetLocal and p.frame == mavlink.MAV_FRAME_LOCAL_NED
    assert p.pos_ned_m == (1.0, 2.0, -3.0) and p.vel_ned_m_s == (0.5, -0.25, 0.125)
    assert (p.yaw_rad, p.yaw_rate_rad_s) == (1.5, 0.75)
    assert not p.pos_ignored and not p.vel_ignored and p.acc_ignored and p.yaw_ignored and not p.yaw_rate_ignored
    assert type(s) is mc.SetMode and (s.base_mode, s.custom_mode, s.target_system) == (209, 6 << 16, 1)
    assert type(c) is mc.Command and c.command == mavlink.MAV_CMD_NAV_TAKEOFF
    assert c.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert c.params == (0.0, 0.0, 0.0, 1.5, 473977420, 85455940, 10.0)


def test_controller_status_messages_decode():
    codec, peer = mc.PlantCodec(CFG.mavlink), _peer()
    msgs = (mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"waypoint 0 reached", 0, 0),
            mavlink.MAVLink_mission_current_message(3, 5, mavlink.MISSION_STATE_ACTIVE, 0),
            mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0,
                                              0, mavlink.MAV_STATE_ACTIVE, 3))
    t, mcur, hb = codec.decode(b"".join(m.pack(peer) for m in msgs))
    assert (type(t), t.text, t.severity, t.sysid) == (mc.StatusText, "waypoint 0 reached", 6, 2)
    assert (type(mcur), mcur.seq, mcur.total, mcur.mission_state) == (mc.MissionCurrent, 3, 5, mavlink.MISSION_STATE_ACTIVE)
    assert (type(hb), hb.type, hb.system_status) == (mc.Heartbeat, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 4)


# -- link on MemoryTransport -------------------------------------------------------------------------------------

class Vehicle:
    armed = True

    def mav_state(self):
        return mavlink.MAV_STATE_ACTIVE

    def set_armed(self, armed):
        self.armed = armed

    def landed_state(self):
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def battery(self):
        return None

    def heartbeat_fields(self):
        return None                     # the generic dialect's HEARTBEAT

    def sys_status_bits(self):
        return None


@pytest.fixture
def wire(tmp_path):
    cfg = dataclasses.replace(CFG, mavlink=dataclasses.replace(CFG.mavlink, controller_address="ctrl:2",
                                                               gcs_address="gcs:3"))
    plant, ctrl, gcs = memory_net()
    tlog = TlogWriter(tmp_path / "t.tlog", now_us=lambda: 0)
    link = PlantLink(cfg, plant, mc.PlantCodec(cfg.mavlink), tlog, Vehicle())
    yield link, ctrl, gcs
    tlog.close()


def _types(transport) -> list:
    return [m.get_type() for data, _ in transport.recv(0.0) for m in _parse(data)]


def _fields_at(t_us):
    return dataclasses.replace(FIELDS, time_usec=t_us)


def _fly(link, seconds, frame_us=2000):
    frame = (b"", b"")
    for k in range(int(seconds * 1e6 / frame_us)):
        link.send_frame(frame, _fields_at(k * frame_us))


def _command(link, sender, command, *params, sysid=255):
    p = list(params) + [0.0] * (7 - len(params))
    msg = mavlink.MAVLink_command_long_message(1, 1, command, 0, *p)
    return link.handle_datagram(msg.pack(_peer(sysid)), sender.address)


def test_streams_at_their_rates_and_set_message_interval_changes_one(wire):
    link, ctrl, gcs = wire
    _fly(link, 2.0)
    counts = {}
    for t in _types(gcs):
        counts[t] = counts.get(t, 0) + 1
    assert counts["GPS_RAW_INT"] == 10 and counts["EXTENDED_SYS_STATE"] == 2 and counts["HOME_POSITION"] == 1
    assert counts["ATTITUDE"] == 100 and "BATTERY_STATUS" not in counts        # no battery modelled
    ctrl.recv(0.0)
    _command(link, gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 20000.0)
    _command(link, gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1.0)
    acks = [m for data, _ in gcs.recv(0.0) for m in _parse(data)]
    assert [(m.get_type(), m.result) for m in acks] == [("COMMAND_ACK", mavlink.MAV_RESULT_ACCEPTED)] * 2
    frame = (b"", b"")
    for k in range(1000, 1500):                       # 1 s more
        link.send_frame(frame, _fields_at(k * 2000))
    types = _types(gcs)
    assert types.count("GPS_RAW_INT") == 50 and types.count("ATTITUDE") == 0
    assert types.count("ATTITUDE_QUATERNION") == 50
    _command(link, gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 0.0)  # default
    _command(link, gcs, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT)
    _command(link, gcs, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE)
    _command(link, gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999.0, 1000.0)          # no such stream
    _command(link, gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -5.0)
    msgs = [m for data, _ in gcs.recv(0.0) for m in _parse(data)]
    intervals = [m.interval_us for m in msgs if m.get_type() == "MESSAGE_INTERVAL"]
    assert intervals == [200000, -1]
    results = [m.result for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert results == [mavlink.MAV_RESULT_ACCEPTED] * 3 + [mavlink.MAV_RESULT_UNSUPPORTED,
                                                          mavlink.MAV_RESULT_DENIED]


def test_request_message_answers_every_stream_and_home_and_version(wire):
    link, ctrl, gcs = wire
    _fly(link, 0.01)
    gcs.recv(0.0)
    wanted = ("HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
              "SYS_STATUS", "GPS_RAW_INT", "EXTENDED_SYS_STATE", "HOME_POSITION", "AUTOPILOT_VERSION")
    for name in wanted:
        _command(link, gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, getattr(mavlink, f"MAVLINK_MSG_ID_{name}"))
    _command(link, gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS)   # no battery
    msgs = [m for data, _ in gcs.recv(0.0) for m in _parse(data)]
    acks = [m.result for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert acks == [mavlink.MAV_RESULT_ACCEPTED] * len(wanted) + [mavlink.MAV_RESULT_UNSUPPORTED]
    assert [m.get_type() for m in msgs if m.get_type() != "COMMAND_ACK"] == list(wanted)
    assert _types(ctrl) == [] or "COMMAND_ACK" not in _types(ctrl)      # replies go to whoever asked


def test_command_int_is_answered_like_command_long(wire):
    link, ctrl, gcs = wire
    _fly(link, 0.01)
    gcs.recv(0.0)
    msg = mavlink.MAVLink_command_int_message(1, 1, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 0,
                                              float(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT), 1e6, 0, 0, 0, 0, 0.0)
    link.handle_datagram(msg.pack(_peer(255)), gcs.address)
    (ack,) = [m for data, _ in gcs.recv(0.0) for m in _parse(data)]
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED)
    assert link.message_interval_us(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT) == 1_000_000
    assert link.commands == {str(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL): 1}


def test_the_controllers_status_is_relayed_to_the_gcs_unchanged_and_setpoints_returned(wire):
    link, ctrl, gcs = wire
    ctrl_mav, other = _peer(2, 191), _peer(7)
    text = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"waypoint 0 reached", 0, 0).pack(ctrl_mav)
    cur = mavlink.MAVLink_mission_current_message(1, 4, mavlink.MISSION_STATE_ACTIVE, 0).pack(ctrl_mav)
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3).pack(ctrl_mav)
    foreign = mavlink.MAVLink_statustext_message(6, b"not the controller", 0, 0).pack(other)
    att = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], 0.0, 0.0, 0.5, 0.6).pack(ctrl_mav)
    wrong = mavlink.MAVLink_set_attitude_target_message(0, 9, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.6).pack(ctrl_mav)
    mode = mavlink.MAVLink_set_mode_message(1, 1, 0).pack(_peer(255))
    out = link.handle_datagram(text + cur + hb + foreign + att + wrong + mode, ctrl.address)
    assert [type(r) for r in out] == [mc.SetAttitudeTarget]
    assert out[0].body_rate_frd_rad_s[2] == 0.5
    got = [data for data, _ in gcs.recv(0.0)]
    assert got == [text, cur, hb]                     # byte for byte, one datagram each
    assert link.relayed == {"STATUSTEXT": 1, "MISSION_CURRENT": 1, "HEARTBEAT": 1}
    assert link.received == {"SET_ATTITUDE_TARGET": 1, "SET_MODE": 1}
    assert link.ignored["wrong_target"] == 1


def test_boot_streams_send_the_initial_state_in_wall_time(wire):
    link, ctrl, gcs = wire
    link.send_frame((b"", b""), FIELDS)             # frame 0 carries the first of every stream
    assert "GPS_RAW_INT" in _types(gcs)
    ctrl.recv(0.0)
    nxt = link.boot_streams(100.0)                  # starts the wall-time schedule
    assert nxt == pytest.approx(100.02) and _types(gcs) == []
    t, sent = 100.0, []
    while t < 101.5:
        t = link.boot_streams(t) if t >= nxt else nxt
        nxt = t
        sent += [m for data, _ in gcs.recv(0.0) for m in _parse(data)]
    names = [m.get_type() for m in sent]
    assert 74 <= names.count("ATTITUDE") <= 76 and 7 <= names.count("GPS_RAW_INT") <= 8
    assert names.count("HEARTBEAT") == 1
    assert all(m.time_usec == FIELDS.time_usec for m in sent if m.get_type() == "GPS_RAW_INT")   # frozen
    assert "ATTITUDE" in _types(ctrl)               # the controller's address gets them too (not frames)


# -- the real process -------------------------------------------------------------------------------------------

@pytest.mark.e2e
def test_a_plant_alone_streams_position_attitude_gps_home_and_landed_state_from_boot(tmp_path):
    gcs_port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255)
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant.cli", "--clock", "realtime",
                             "--listen-port", str(free_udp_port()), "--controller-address",
                             f"127.0.0.1:{free_udp_port()}", "--gcs-address", f"127.0.0.1:{gcs_port}",
                             "--log-dir", str(tmp_path / "alone")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    wanted = {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT", "HOME_POSITION",
              "EXTENDED_SYS_STATE", "HEARTBEAT"}
    seen = {}
    try:
        first = None
        while time.monotonic() - (first or time.monotonic()) < 2.0 and not wanted <= set(seen):
            m = gcs.recv_match(blocking=True, timeout=5.0 if first is None else 0.1)
            if m is None:
                if first is None:
                    break
                continue
            first = first or time.monotonic()      # 2 s from the plant's first message (start-up excluded)
            seen.setdefault(m.get_type(), m)
    finally:
        proc.terminate()
        stop_process(proc)
        gcs.close()
    assert wanted <= set(seen), sorted(seen)
    assert seen["GLOBAL_POSITION_INT"].relative_alt == 2000          # the default start pose, 2 m up
    assert seen["GPS_RAW_INT"].fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
    assert seen["HOME_POSITION"].latitude == round(CFG.mavlink.home_lat_deg * 1e7)
    assert seen["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_IN_AIR    # armed, hovering


def _tool(name, *args) -> str:
    out = subprocess.run([sys.executable, "-m", f"pymavlink.tools.{name}", *map(str, args)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.mark.e2e
def test_the_tlog_of_a_flight_gives_the_pymavlink_tools_its_simulated_duration(tmp_path):
    duration_s = 6.0
    peer = MavPeer()
    proc = start_plant(["--duration-s", duration_s], peer, tmp_path / "flight")
    try:
        peer.serve(proc, lambda f: peer.hover_controls, timeout_s=120)
    finally:
        stop_process(proc)
        peer.close()
    assert proc.returncode == 0
    tlog = tmp_path / "flight" / "telemetry.tlog"
    log = mavutil.mavlink_connection(str(tlog))
    gps = []
    while (m := log.recv_match(type="GPS_RAW_INT")) is not None:
        gps.append(m.time_usec)
    assert len(gps) == round(duration_s * CFG.mavlink.gps_rate_hz) + 1 and gps[-1] == duration_s * 1e6
    # a hover has no ground speed: --groundspeed -1 counts every 3D fix as airborne
    flight = _tool("mavflighttime", "--groundspeed", "-1", tlog)
    mm, ss = re.search(r"Total time in air: (\d+):(\d+)", flight).groups()
    assert abs(int(mm) * 60 + int(ss) - duration_s) <= 1, flight
    summary = _tool("mavsummarize", tlog)
    assert "No GPS data" not in summary
    mm, ss = re.search(r"Total time \(mm:ss\):\s+(\d+):(\d+)", summary).groups()
    assert abs(int(mm) * 60 + int(ss) - duration_s) <= 1, summary
    assert json.loads((tmp_path / "flight" / "summary.json").read_text())["relayed_to_gcs"] == {}
