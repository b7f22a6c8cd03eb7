"""The PX4 OFFBOARD and ArduCopter GUIDED_NOGPS links flown against the plant's px4 / ardupilot dialects in memory
(tests/offboard_ctrl/autopilot_world.py): the whole handshake, the mission, the hand-back; a mode change by a GCS
(stop commanding at once, never switch back), an envelope breach (hold, then land), the loss of the link, and
foreign or malformed packets."""
from __future__ import annotations

import dataclasses
import io
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot_world import World
from offboard_ctrl.autopilot_links import EXIT_DEAD_PEER, EXIT_ENVELOPE, EXIT_MODE_TAKEN, LINKS, telemetry_plan
from offboard_ctrl.envelope import SafetyEnvelope
from offboard_ctrl.setpoint_path import SetpointPath
from offboard_ctrl.targets import load_target
from offboard_ctrl.autopilot_run import EXIT_HANDSHAKE, fly_autopilot
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.handshake import HandshakeSettings
from offboard_ctrl.process import ControllerProcess, LoopOptions, RunLog
from offboard_ctrl.selection import make_controller
from vehicle_interface.vehicle import load_vehicle
from vehicle_interface.waypoints import MissionPlan, Waypoint

VEHICLE = load_vehicle()
ALT_M = 1.0
PLAN = MissionPlan("hover1", (0.0, 0.0, ALT_M), 0.0, (Waypoint((0.0, 0.0, ALT_M), 0.0, 1.0),))
PACKAGED = {"px4": "px4_sih", "ardupilot": "ardupilot_json"}


def plant_target(dialect: str):
    """The packaged target of the firmware, flying the plant's vehicle: its dialects take the thrust linearly
    (sitl_plant.inner_loops: t x max_thrust_n), so the curve is linear through m g / max_thrust_n."""
    t = load_target(PACKAGED[dialect])
    sp = t.config.setpoint
    curve = dataclasses.replace(sp.thrust_curve, hover_thrust_01=VEHICLE.mass_kg * VEHICLE.gravity_m_s2
                                / VEHICLE.max_thrust_n, firmware_expo=0.0, spin_min_01=0.0, spin_max_01=1.0,
                                motor_expo=0.0, motor_actuator_range_01=(0.0, 1.0), angle_boost=False)
    cfg = dataclasses.replace(t.config, setpoint=dataclasses.replace(sp, thrust_curve=curve))
    return dataclasses.replace(t, config=cfg, vehicle=VEHICLE)


def settings(dialect, **kw):
    t = plant_target(dialect)
    tel = telemetry_plan(t.config.telemetry)
    s = HandshakeSettings.from_target(t.config.handshake, tel.rates_hz, tel.rate_message, ALT_M)
    return dataclasses.replace(s, **{"hold_s": 0.5, **kw})


class Flight:
    """One flight of a link against a World; `run()` -> exit code; the measurements the controller flew on and
    the stderr lines are kept."""

    def __init__(self, dialect, tmp_path, limits=None, plan=PLAN, settings=None, accel_filter=None,
                 controller="SF-DOBC", centres=None, stops=None):
        self.world = World(dialect, tmp_path / "plant")
        target = plant_target(dialect)
        tel = telemetry_plan(target.config.telemetry)
        envelope = SafetyEnvelope(dataclasses.replace(target.config.envelope, **(limits or {})))
        self.link = LINKS[dialect](self.world.ctrl, SetpointPath.for_target(target), envelope.with_home,
                                   source=tel.source, imu_message=tel.imu_message, clock=self.world.now,
                                   link_loss_s=target.config.handshake.link_loss_timeout_s,
                                   accel_filter=accel_filter, stale_after_s=tel.stale_after_s)
        self.controller, self.centres = controller, centres
        self.rate_hz = tel.rates_hz[tel.rate_message]
        self.plan, self.settings, self.tmp = plan, settings or globals()["settings"](dialect), tmp_path
        self.flown = []                       # (mission t_s, pos_ned_m) of every measurement the controller got
        self.stops = stops                    # the stop signals "received" (cli's handler appends)
        self.err = io.StringIO()

    def run(self) -> int:
        controller = make_controller(self.controller, load_controller_config(None), VEHICLE, self.centres,
                                     self.rate_hz)
        log = RunLog(self.tmp / "ctrl")
        opts = LoopOptions(listen_port=0, peer_timeout_s=1.0, max_time_jump_s=10 / self.rate_hz)
        link, flown = self.link, self.flown
        poll = link.poll

        def recording_poll(timeout_s):
            got = poll(timeout_s)
            if link.commanding:
                flown.extend((m.time_usec * 1e-6, m.pos_ned_m) for m in got)
            return got
        link.poll = recording_poll
        self.code, self.reason, self.proc = fly_autopilot(
            link, self.settings, self.plan, lambda lk: ControllerProcess(lk, controller, self.plan, log, opts,
                                                                         clock=self.world.now, stderr=self.err),
            VEHICLE.mass_kg * VEHICLE.gravity_m_s2, clock=self.world.now, stderr=self.err,
            **({} if self.stops is None else {"stops": self.stops}))
        return self.code

    @property
    def modes(self) -> list:
        return [m for m, _ in self.world.autopilot.modes]

    @property
    def text(self) -> str:
        return self.err.getvalue()


@pytest.mark.parametrize("dialect, offboard, hold, land", [("px4", "OFFBOARD", "AUTO.LOITER", "AUTO.LAND"),
                                                           ("ardupilot", "GUIDED_NOGPS", "BRAKE", "LAND")])
def test_handshake_mission_and_hand_back_each_step_checked(tmp_path, dialect, offboard, hold, land):
    f = Flight(dialect, tmp_path)
    assert f.run() == 0, f.text
    assert f.reason == "mission complete"
    rows = [(r["phase"], r["step"], r["result"]) for r in _summary(f)["handshake"]]
    assert all(result == "ok" for _, _, result in rows), rows
    pre = [s for p, s, _ in rows if p == "pre-mission"]
    assert pre[0] == "wait for the autopilot's HEARTBEAT" and pre[-1] == f"switch to {offboard}"
    assert "arm" in pre and f"take off to {ALT_M:g} m" in pre and "set the link's parameters" in pre
    assert [s for p, s, _ in rows if p == "hand-back"] == [f"switch to {hold}", "hold for 0.5 s",
                                                           f"switch to {land}", "wait for the landing",
                                                           "wait for the disarm"]
    # the firmware's own record: the modes in order, the parameter the link needs, disarmed on the ground at the end
    modes = f.modes
    assert modes.index(offboard) < modes.index(hold, modes.index(offboard)) < modes.index(land)
    params = f.world.autopilot.params
    assert (params.get("COM_RC_IN_MODE") == 4 if dialect == "px4" else params.get("GUID_OPTIONS") == 8)
    assert not f.world.commander.armed and f.world.proc.plant.landed
    # the mission: time from 0 at the switch, 250 Hz of the autopilot's telemetry, flown at the start point
    times = [t for t, _ in f.flown]
    assert 0.0 < times[0] <= 2.0 / f.rate_hz and times[-1] >= PLAN.duration_s   # the first after the switch
    assert len(times) == pytest.approx(f.rate_hz * PLAN.duration_s, rel=0.05)
    assert all(b > a for a, b in zip(times, times[1:]))                       # newest only, never a re-send
    start = (0.0, 0.0, -ALT_M)
    worst = max(math.dist(p, start) for _, p in f.flown)
    assert worst < 0.25, worst
    assert f.world.received() == f.link.setpoints_sent > 0


def _summary(f):
    import json
    return json.loads((f.tmp / "ctrl" / "summary.json").read_text())


def test_px4_mode_change_by_a_gcs_stops_commanding_at_once_and_never_switches_back(tmp_path):
    f = Flight("px4", tmp_path, plan=dataclasses.replace(PLAN, waypoints=(Waypoint((0.0, 0.0, ALT_M), 0.0, 5.0),)))
    marks = {}

    def take_over(world):
        marks["sent_before"] = world.received()
        world.gcs_command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 3.0)           # POSCTL
        marks["after_switch"] = world.now()

    def arm_timer(world):
        if world.commander.mode == "OFFBOARD":
            world.at(world.now() + 0.5, take_over)
        else:
            world.at(world.now() + 0.1, arm_timer)
    f.world.at(0.0, arm_timer)
    assert f.run() == EXIT_MODE_TAKEN
    assert "POSCTL" in f.reason and "stopped commanding" in f.reason
    # the HEARTBEAT streams at 10 Hz (the handshake asked): the take-over is seen within 0.1 s + a frame, and
    # nothing is sent after it was seen
    assert f.world.received() - marks["sent_before"] <= 0.1 * f.rate_hz + 1
    assert f.world.received() == f.link.setpoints_sent
    assert f.modes[-1] == "POSCTL" and f.modes.count("OFFBOARD") == 1
    assert "not handing back" in f.text
    assert f.world.commander.armed                                          # the pilot has it, in the air


def test_envelope_breach_hands_back_hold_then_land_and_says_why(tmp_path):
    # a geofence 0.5 m high: the vehicle hovering at 1 m is outside it at the first setpoint
    f = Flight("px4", tmp_path, limits={"geofence_max_up_m": 0.5})
    assert f.run() == EXIT_ENVELOPE
    assert "safety envelope: geofence: 1.0 m above the takeoff point (limit 0.5 m)" in f.reason
    assert "handing the vehicle back" in f.reason
    modes = f.modes
    assert modes[modes.index("OFFBOARD") + 1:][:2] == ["AUTO.LOITER", "AUTO.LAND"]
    assert not f.world.commander.armed and f.world.proc.plant.landed
    assert f.link.setpoints_sent == f.world.received()
    assert "hand-back (envelope breach)" in f.text


def test_a_non_finite_setpoint_is_never_sent_and_hands_back(tmp_path):
    f = Flight("px4", tmp_path)
    f.link.commanding = True
    f.link.newest = _meas()
    f.link.envelope = SafetyEnvelope(plant_target("px4").config.envelope)
    f.link._t0_us = 0
    sent = f.link.send_setpoint(0, math.nan, (0.0, 0.0, 0.0))
    assert all(math.isnan(x) for x in sent) and f.link.setpoints_sent == 0
    assert f.link.exit[0] == EXIT_ENVELOPE and "not finite" in f.link.exit[1]
    assert not f.link.commanding


def test_link_loss_stops_with_exit_3_and_sends_nothing_more(tmp_path):
    f = Flight("ardupilot", tmp_path, plan=dataclasses.replace(PLAN, waypoints=(Waypoint((0.0, 0.0, ALT_M), 0.0,
                                                                                          5.0),)))
    marks = {}

    def cut(world):
        if world.commander.mode == "GUIDED_NOGPS":
            world.silent = True
            marks["at"], marks["sent"] = world.now(), world.received()
        else:
            world.at(world.now() + 0.1, cut)
    f.world.at(0.0, cut)
    assert f.run() == EXIT_DEAD_PEER
    assert f.world.now() - marks["at"] == pytest.approx(1.0, abs=0.15)         # link_loss_s / peer_timeout_s
    assert f.world.received() - marks["sent"] <= 1
    assert f.modes[-1] == "GUIDED_NOGPS"                # ArduCopter's GUID_TIMEOUT levels it; we do not command


def test_a_handshake_step_that_times_out_is_named_and_nothing_is_flown(tmp_path):
    s = settings("px4")
    s = dataclasses.replace(s, telemetry_hz=tuple((m, 5000.0) for m, _ in s.telemetry_hz),   # beyond the plant
                            timeouts_s=dict(s.timeouts_s, telemetry=3.0))
    f = Flight("px4", tmp_path, settings=s)
    assert f.run() == EXIT_HANDSHAKE
    assert f.reason.startswith("handshake failed: request telemetry at the control rate: timed out")
    assert f.reason.endswith("(3 s)")
    assert "need >= 2500" in f.reason          # half the 5000 Hz asked for
    assert not f.world.commander.armed and f.world.received() == 0


def _meas():
    from offboard_ctrl.measurement import Measurement
    return Measurement(1000, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                       (0.0, 0.0, -9.81))


# -- pinning, foreign and malformed packets ----------------------------------------------------------------------

def _packet(msg, sysid=1, compid=1):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return msg.pack(mav)


def _heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4, custom_mode=0x03040000):
    return mavlink.MAVLink_heartbeat_message(2, autopilot, 0, custom_mode, 3, 3)


def _frame(t_ms, z=-1.0):
    return [mavlink.MAVLink_local_position_ned_message(t_ms, 0.0, 0.0, z, 0.0, 0.0, 0.0),
            mavlink.MAVLink_highres_imu_message(t_ms * 1000, 0.0, 0.0, -9.81, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
            mavlink.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]


@pytest.fixture
def bare_link():
    from vehicle_interface.transport import MemoryTransport
    ours, theirs = MemoryTransport.pair("ctrl", "ap")
    target = plant_target("px4")
    return LINKS["px4"](ours, SetpointPath.for_target(target), SafetyEnvelope(target.config.envelope).with_home,
                        clock=lambda: 0.0), theirs


def test_the_autopilot_is_pinned_at_its_heartbeat_and_strangers_are_ignored(bare_link):
    link, ap = bare_link
    link.on_datagram(_packet(_heartbeat(mavlink.MAV_AUTOPILOT_INVALID), sysid=255, compid=190), "gcs")   # a GCS
    assert link.target_system is None and link.ignored["not_an_autopilot"] == 1
    link.on_datagram(_packet(_heartbeat()), "ap")
    assert (link.target_system, link.target_component, link.pinned_address) == (1, 1, "ap")
    assert link.mode == "AUTO.LOITER" and link.vehicle_armed is False
    for m in _frame(100, z=-50.0):                        # a forged frame from another address
        link.on_datagram(_packet(m), "elsewhere")
    for m in _frame(100, z=-50.0):                        # ... and from another system at the right address
        link.on_datagram(_packet(m, sysid=7), "ap")
    assert link.poll(0.0) == []
    assert link.ignored["wrong_address"] == 3 and link.ignored["wrong_system"] == 3


def test_malformed_and_truncated_datagrams_are_counted_and_lose_nothing(bare_link):
    link, ap = bare_link
    link.on_datagram(_packet(_heartbeat()), "ap")
    frame = b"".join(_packet(m) for m in _frame(100))
    link.on_datagram(b"\xfd\x09junk" + bytes(30), "ap")
    link.on_datagram(frame[:-5], "ap")                      # truncated: the messages before the cut still count
    link.on_datagram(frame, "ap")
    (meas,) = link.poll(0.0)
    assert meas.time_usec == 100_000 and meas.pos_ned_m == (0.0, 0.0, -1.0)
    assert link.codec.malformed == 2


def test_a_measurement_needs_every_part_and_a_newer_stamp(bare_link):
    link, ap = bare_link
    link.on_datagram(_packet(_heartbeat()), "ap")
    att = _frame(100)[2]
    link.on_datagram(_packet(att), "ap")
    assert link.poll(0.0) == []                             # no position, no IMU yet
    assert link.missing_parts() == "none yet of LOCAL_POSITION_NED, an IMU message"
    for m in _frame(100):
        link.on_datagram(_packet(m), "ap")
    assert len(link.poll(0.0)) == 1
    link.on_datagram(_packet(att), "ap")                    # the same stamp again: not a new measurement
    assert link.poll(0.0) == []
    for t in (104, 108, 112):                               # three in one poll: the newest only
        for m in _frame(t):
            link.on_datagram(_packet(m), "ap")
    (meas,) = link.poll(0.0)
    assert meas.time_usec == 112_000 and link.superseded_frames == 2


def test_scaled_imu_is_milli_g(bare_link):
    link, ap = bare_link
    link.on_datagram(_packet(_heartbeat()), "ap")
    pos, _, att = _frame(100)
    imu = mavlink.MAVLink_scaled_imu_message(100, 0, 0, -1000, 0, 0, 0, 0, 0, 0)
    for m in (pos, imu, att):
        link.on_datagram(_packet(m), "ap")
    (meas,) = link.poll(0.0)
    assert meas.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.80665))


def _foreign_dialect_packet(msg_id=42001, payload=b"\x01\x02\x03"):
    """A MAVLink 2 packet of an id outside common.xml (as PX4's development.xml or ArduPilot's own messages)."""
    import struct
    head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 1, 1, msg_id & 0xFFFF, msg_id >> 16)
    return head + payload + b"\x00\x00"                     # its CRC cannot be checked without its dialect


def test_a_message_of_the_firmwares_own_dialect_is_stepped_over_not_the_datagram_lost(bare_link):
    link, ap = bare_link
    pos, imu, att = (_packet(m) for m in _frame(100))
    link.on_datagram(_packet(_heartbeat()) + _foreign_dialect_packet() + pos + imu + _foreign_dialect_packet() + att,
                     "ap")
    (meas,) = link.poll(0.0)
    assert meas.time_usec == 100_000 and link.mode == "AUTO.LOITER"
    assert link.codec.unknown == 2 and link.codec.malformed == 0
    assert link.stats()["other_dialect_messages"] == 2


def _px4_link(**kw):
    from vehicle_interface.transport import MemoryTransport
    ours, theirs = MemoryTransport.pair("ctrl", "ap")
    target = plant_target("px4")
    kw.setdefault("stale_after_s", telemetry_plan(target.config.telemetry).stale_after_s)
    link = LINKS["px4"](ours, SetpointPath.for_target(target, **kw.pop("path", {})),
                        SafetyEnvelope(target.config.envelope).with_home, clock=lambda: 0.0, **kw)
    link.on_datagram(_packet(_heartbeat()), "ap")
    return link


def _feed(link, *msgs) -> list:
    for m in msgs:
        link.on_datagram(_packet(m), "ap")
    return link.poll(0.0)


def test_the_stale_age_is_a_few_periods_of_the_targets_slowest_part():
    assert telemetry_plan(load_target("px4_sih").config.telemetry).stale_after_s == pytest.approx(5 / 250)
    assert telemetry_plan(load_target("ardupilot_json").config.telemetry).stale_after_s == pytest.approx(5 / 200)


@pytest.mark.parametrize("stopped", ["position", "imu"])
def test_a_stopped_position_or_imu_stream_is_never_flown_as_fresh(stopped):
    """One whole frame, then 30 s of attitude (and the other part) at 250 Hz: measurements only while the stopped
    part is within 20 ms (5 periods) of the stamp, then none (the loop's telemetry-loss exit takes over)."""
    link = _px4_link()
    pos, imu, att = _frame(100)
    assert len(_feed(link, pos, imu, att)) == 1
    got = 0
    for t_ms in range(104, 30_100, 4):
        fresh = _frame(t_ms)
        got += len(_feed(link, fresh[1] if stopped == "position" else fresh[0], fresh[2]))
    assert got == 5                                  # 104 .. 120 ms: 4 .. 20 ms after the last sample
    assert link.newest.time_usec == 120_000 and link.stale_frames == 7_499 - 5
    assert link.stats()["stale_frames"] == 7_494
    assert len(_feed(link, *_frame(30_104))) == 1   # the stream back: measurements again


def test_the_odometry_source_takes_no_attitude_or_local_position():
    link = _px4_link(source="odometry")
    odo = mavlink.MAVLink_odometry_message(100_000, 1, 12, 1.5, -2.25, -3.0, [1.0, 0.0, 0.0, 0.0], 0.5, -0.25,
                                           0.125, 0.0, 0.0, 0.0, [0.0] * 21, [0.0] * 21, 0, 0, 0)
    imu = mavlink.MAVLink_highres_imu_message(100_000, 0.0, 0.0, -9.81, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    (meas,) = _feed(link, imu, odo)
    assert meas.pos_ned_m == (1.5, -2.25, -3.0)
    pos, _, att = _frame(110, z=-50.0)              # newer, but not this source's: no measurement, nothing mixed
    assert _feed(link, pos, att) == []
    odo.time_usec = 104_000
    (meas,) = _feed(link, odo)
    assert meas.time_usec == 104_000 and meas.pos_ned_m == (1.5, -2.25, -3.0) and meas.q_wxyz == (1.0, 0, 0, 0)


def _sent_attitude_targets(ap) -> list:
    mav = mavlink.MAVLink(None)
    out = []
    for data, _ in ap.recv(0.0) + ap.recv_pending(1000):
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                out.append(m)
    return out


@pytest.mark.parametrize("kind", ["rates", "attitude"])
def test_the_hold_before_the_switch_holds_still_at_hover_thrust(kind):
    """Spinning at 0.5 rad/s and yawed 90 deg: the hold asks for zero rates (rates) or level at 90 deg (attitude),
    never the measured rates; a NaN measurement sends nothing."""
    from vehicle_interface.transport import MemoryTransport
    ours, ap = MemoryTransport.pair("ctrl", "ap")
    target = plant_target("px4")
    link = LINKS["px4"](ours, SetpointPath.for_target(target, kind=kind),
                        SafetyEnvelope(target.config.envelope).with_home, clock=lambda: 0.0)
    link.on_datagram(_packet(_heartbeat()), "ap")
    pos, imu, _ = _frame(100)
    s = math.sqrt(0.5)
    att = mavlink.MAVLink_attitude_quaternion_message(100, s, 0.0, 0.0, s, 0.5, -0.5, 0.5)
    _feed(link, pos, imu, att)
    link.streaming = True
    assert link.send_hold_setpoint(VEHICLE.mass_kg * VEHICLE.gravity_m_s2)
    (sp,) = _sent_attitude_targets(ap)
    assert sp.thrust == pytest.approx(target.config.setpoint.thrust_curve.hover_thrust_01, rel=1e-6)
    if kind == "rates":
        assert (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == (0.0, 0.0, 0.0)
    else:
        assert list(sp.q) == pytest.approx([s, 0.0, 0.0, s], abs=1e-6)
    nan = mavlink.MAVLink_attitude_quaternion_message(104, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    _feed(link, *_frame(104)[:2], nan)
    assert not link.send_hold_setpoint(VEHICLE.mass_kg * VEHICLE.gravity_m_s2)
    assert _sent_attitude_targets(ap) == [] and link.hold_not_finite == 1
