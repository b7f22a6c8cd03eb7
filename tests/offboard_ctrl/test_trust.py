"""The controller under a hostile peer: signed telemetry only (wrong key, unsigned, replayed rejected and
counted), the vehicle pinned by address, system and component, MAVLink 1 ignored, a forged far-future frame
ignored, junk costs O(1), the socket drained to the newest frame, a disarmed vehicle never flown."""
from __future__ import annotations

import io
import random

from pymavlink.dialects.v20 import common as mavlink2

from offboard_ctrl.codec import MavlinkCodec
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.controllers import FeedbackLinearizingController
from offboard_ctrl.links import SitlActuatorLink
from offboard_ctrl.process import EXIT_DISARMED, ControllerProcess, LoopOptions, RunLog
from vehicle_interface import signing as sg
from vehicle_interface.mavlink2 import MAX_DATAGRAM_BYTES
from vehicle_interface.transport import MemoryTransport, UdpTransport
from vehicle_interface.vehicle import load_vehicle
from vehicle_interface.waypoints import load_mission

from vehiclepeer import HOVER_MISSION, frame_datagrams, hover_measurement, pack

from test_ctrl_process import Stepwise

KEY, OTHER_KEY = bytes(range(32)), bytes(range(1, 33))
VEHICLE = load_vehicle()
PLAN = load_mission(HOVER_MISSION)
DT_US = 2000
SHORT = """
name: short
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 0.0}
acceptance_radius_m: 0.1
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 0.1}
"""


def _frame(m, key=None, sysid=1, compid=1):
    """One datagram, HIGHRES_IMU + ODOMETRY, signed with `key` (None: unsigned)."""
    data = b"".join(frame_datagrams(mavlink2.MAVLink(None, sysid, compid), m))
    return sg.Signer(key).sign(data) if key is not None else data


def _heartbeat(armed: bool, key=None) -> bytes:
    data = pack(mavlink2.MAVLink(None, 1, 1), mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_GENERIC,
        mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0, 0, mavlink2.MAV_STATE_ACTIVE, 3))
    return sg.Signer(key).sign(data) if key is not None else data


def test_signed_link_accepts_only_signed_telemetry_from_the_pinned_vehicle():
    ctrl_t, veh_t = MemoryTransport.pair("ctrl", "vehicle")
    stranger = MemoryTransport("stranger")
    stranger._network = ctrl_t._network
    ctrl_t._network["stranger"] = stranger
    link = SitlActuatorLink(sg.signed(ctrl_t, KEY), VEHICLE)
    m0, m1, m2 = (hover_measurement(PLAN, k * DT_US) for k in range(3))
    genuine = _frame(m0, KEY)
    veh_t.send(genuine)
    assert link.poll(0.0) == [m0] and link.vehicle_address == "vehicle"        # learnt, now pinned
    forged = [_frame(m1, OTHER_KEY),                 # wrong key
              _frame(m1),                            # unsigned
              genuine,                               # replayed
              _frame(m1, KEY, compid=42),            # wrong component (signed with the key)
              _frame(m1, KEY, sysid=9),              # another system
              bytes([0xFE]) + _frame(m1)[1:]]        # MAVLink 1 marker
    for data in forged:
        veh_t.send(data)
    stranger.send(_frame(m1, KEY), "ctrl")           # the right key, the wrong address
    assert link.poll(0.0) == []
    veh_t.send(_frame(m2, KEY))
    assert link.poll(0.0) == [m2]
    s = link.stats()
    assert s["signing"]["rejected_by_reason"]["bad_signature"] == 1
    assert s["signing"]["rejected_by_reason"]["unsigned"] == 1
    assert s["signing"]["rejected_by_reason"]["replayed"] == 1
    assert s["signing"]["rejected_by_reason"]["malformed"] == 1                 # the MAVLink 1 marker
    assert s["ignored_by_reason"] == {"wrong_address": 1, "wrong_system": 2, "wrong_component": 2}
    assert s["signing"]["accepted_signed"] == 2 + 2 + 2 + 2 + 2                  # m0, comp 42, sys 9, stranger, m2


def test_unsigned_link_pins_and_ignores_mavlink1():
    ctrl_t, veh_t = MemoryTransport.pair("ctrl", "vehicle")
    link = SitlActuatorLink(ctrl_t, VEHICLE)
    m0, m1 = hover_measurement(PLAN, 0), hover_measurement(PLAN, DT_US)
    veh_t.send(_frame(m0))
    assert link.poll(0.0) == [m0]
    mav1 = mavlink2.MAVLink(None, 1, 1)
    mav1.WIRE_PROTOCOL_VERSION = "1.0"
    hb1 = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav1, force_mavlink1=True)
    assert hb1[0] == 0xFE
    veh_t.send(bytes(hb1))
    veh_t.send(_frame(m1, compid=5))
    assert link.poll(0.0) == []
    assert link.stats()["rejected_datagrams"]["mavlink1"] == 1 and link.ignored["wrong_component"] == 2
    assert link.vehicle_armed is None                # the MAVLink 1 HEARTBEAT (disarmed) was not read


def _fly(tmp_path, frames, **opts):
    plan = load_mission(tmp_path / "m.yaml") if (tmp_path / "m.yaml").exists() else PLAN
    ctrl_t, veh_t = MemoryTransport.pair("ctrl", "vehicle")
    link = SitlActuatorLink(Stepwise(ctrl_t, frames), VEHICLE)
    ctrl = FeedbackLinearizingController(load_controller_config(), VEHICLE, "SF", None, 500.0)
    err = io.StringIO()
    proc = ControllerProcess(link, ctrl, plan, RunLog(tmp_path / "logs"),
                             LoopOptions(listen_port=0, peer_timeout_s=0.5, **opts), stderr=err)
    code = proc.run()
    rx = mavlink2.MAVLink(None, 255, 0)
    sent = [m for data, _ in veh_t.recv(0.0) for m in rx.parse_buffer(data)]
    return code, proc, [m for m in sent if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"], err.getvalue()


def test_a_forged_far_future_frame_neither_ends_the_mission_nor_stalls_it(tmp_path):
    (tmp_path / "m.yaml").write_text(SHORT)
    plan = load_mission(tmp_path / "m.yaml")
    n = int(plan.duration_s * 1e6) // DT_US
    mav = mavlink2.MAVLink(None, 1, 1)
    frames = [frame_datagrams(mav, hover_measurement(plan, k * DT_US)) for k in range(3)]
    frames.append(frame_datagrams(mav, hover_measurement(plan, 10**12)))          # forged: t = 1e12 us
    frames.append(frame_datagrams(mav, hover_measurement(plan, 8_000_000)))       # forged: t = 8 s
    frames += [frame_datagrams(mav, hover_measurement(plan, k * DT_US)) for k in range(3, n + 1)]
    code, proc, answers, err = _fly(tmp_path, frames)
    assert code == 0 and proc.exit_reason == "mission complete"
    assert [a.time_usec for a in answers] == [k * DT_US for k in range(n + 1)]    # every genuine frame flown
    assert proc.time_jumps == 2 and proc.stale_frames == 0
    assert "implausible jump" in err


def test_a_disarmed_vehicle_is_not_flown(tmp_path):
    mav = mavlink2.MAVLink(None, 1, 1)
    frames = [[_heartbeat(armed=False)]] + [frame_datagrams(mav, hover_measurement(PLAN, k * DT_US))
                                            for k in range(5)]
    code, proc, answers, err = _fly(tmp_path, frames)
    assert code == EXIT_DISARMED == 4 and answers == []
    assert "disarmed" in proc.exit_reason and "refusing to fly" in err
    # armed, then disarmed mid-flight (a failsafe touchdown): it stops answering and exits 4
    frames = [[_heartbeat(armed=True)]] + [frame_datagrams(mav, hover_measurement(PLAN, k * DT_US))
                                           for k in range(3)] + [[_heartbeat(armed=False)]] \
        + [frame_datagrams(mav, hover_measurement(PLAN, k * DT_US)) for k in range(3, 6)]
    code, proc, answers, _ = _fly(tmp_path / "2", frames)
    assert code == 4 and [a.time_usec for a in answers] == [0, DT_US, 2 * DT_US]


def test_junk_costs_o1_no_byte_by_byte_parse(monkeypatch):
    """Oversized, MAVLink 1 and random datagrams never reach pymavlink's byte-by-byte stream parser."""
    codec = MavlinkCodec(2, 191, wanted=(mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink2.MAVLINK_MSG_ID_ODOMETRY))
    calls = []
    monkeypatch.setattr(codec.mav, "parse_buffer", lambda data: calls.append(len(data)) or [])

    def decode(data):
        calls.append(len(data))
        raise ValueError("counted")
    monkeypatch.setattr(codec.mav, "decode", decode)
    rng = random.Random(3)
    assert codec.decode(rng.randbytes(65536)) == [] and codec.rejected["oversized"] == 1
    assert codec.decode(bytes([0xFD]) + rng.randbytes(MAX_DATAGRAM_BYTES)) == []
    assert codec.rejected["oversized"] == 2
    for _ in range(2000):
        junk = rng.randbytes(rng.randrange(1, MAX_DATAGRAM_BYTES))
        if rng.random() < 0.5:
            junk = bytes([0xFD]) + junk
        assert codec.decode(junk) == []
    assert calls == []                               # no pymavlink parse at all
    assert codec.malformed + codec.rejected["mavlink1"] == 2000


def test_poll_drains_the_socket_to_the_newest_frame():
    ctrl_t, veh_t = UdpTransport(0), UdpTransport(0)
    try:
        link = SitlActuatorLink(ctrl_t, VEHICLE, vehicle_address=veh_t.address)
        frames = [hover_measurement(PLAN, k * DT_US) for k in range(6)]
        for m in frames:
            veh_t.send(_frame(m), ctrl_t.address)
        for _ in range(50):
            veh_t.send(b"\x00" * 1500, ctrl_t.address)                          # junk behind them
        got = link.poll(1.0)
        assert got == [frames[-1]] and link.superseded_frames == 5
        assert ctrl_t.recv_pending(100) == []                                     # nothing left queued
        assert link.datagrams == 56
    finally:
        ctrl_t.close()
        veh_t.close()


def test_a_bad_key_file_is_a_one_line_error_and_exit_2(tmp_path, capsys):
    from offboard_ctrl.cli import main
    assert main(["--mission", "hover", "--controller", "SF", "--listen-port", "0", "--log-dir", str(tmp_path / "l"),
                 "--signing-key-file", str(tmp_path / "missing.key")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("offboard-ctrl: error: cannot read the signing key file") and "\n" not in err
    assert not (tmp_path / "l").exists()


def test_the_exit_line_names_every_reject():
    from offboard_ctrl.cli import rejects_note
    stats = {"signing": {"rejected_by_reason": {"unsigned": 2, "replayed": 0}}, "malformed_datagrams": 3,
             "ignored_by_reason": {"wrong_address": 1, "wrong_system": 0}, "rejected_datagrams": {"oversized": 4}}
    assert rejects_note(stats, 1) == ", ignored: 2 unsigned, 1 wrong address, 4 oversized, 3 malformed datagrams, " \
                                     "1 time jumps"
    assert rejects_note({"signing": {"enabled": False}, "malformed_datagrams": 0}, 0) == ""
