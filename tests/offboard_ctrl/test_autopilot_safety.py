"""The vehicle's safety around the mission with a real autopilot (in-memory firmware, tests/offboard_ctrl/
autopilot_world.py): a pilot's take-over is never undone in any phase, the hand-back always tries LAND and runs
after an exception or a signal, and a lost link (a closed peer, a failed device, no HEARTBEAT) ends every phase."""
from __future__ import annotations

import dataclasses
import signal
import types

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard_ctrl import handshake as hs
from offboard_ctrl.autopilot_links import EXIT_DEAD_PEER, EXIT_MODE_TAKEN
from offboard_ctrl.handshake import PX4, CommandAck, Handshake, Observation, Send
from vehicle_interface.waypoints import Waypoint
from test_autopilot_links import ALT_M, PLAN, Flight, _summary, settings

POSCTL = (1.0, 3.0)                                   # DO_SET_MODE params of PX4's POSCTL (custom main mode 3)
LONG = dataclasses.replace(PLAN, waypoints=(Waypoint((0.0, 0.0, ALT_M), 0.0, 5.0),))


def _when(world, condition, action):
    """Runs action(world) at the first 0.02 s tick where condition(world) holds."""
    def check(w):
        if condition(w):
            action(w)
        else:
            w.at(w.now() + 0.02, check)
    world.at(0.0, check)


def _take_over(world):
    world.gcs_command(mavlink.MAV_CMD_DO_SET_MODE, *POSCTL)


def _after(modes, mode):
    return modes[len(modes) - 1 - modes[::-1].index(mode) + 1:]


# -- 1: a pilot's mode is never undone ------------------------------------------------------------------------------

def test_px4_take_over_while_streaming_before_the_switch_is_kept(tmp_path):
    f = Flight("px4", tmp_path)
    _when(f.world, lambda w: f.link.streaming, _take_over)
    assert f.run() == EXIT_MODE_TAKEN, f.text
    assert "POSCTL" in f.reason and "not handing back" in f.reason
    assert "OFFBOARD" not in f.modes and f.modes[-1] == "POSCTL"       # no DO_SET_MODE OFFBOARD after it
    assert f.world.commander.armed and not f.link.streaming
    f.world.step()                                                    # the last one in flight arrives
    assert f.world.received() == f.link.setpoints_sent                # and no setpoint after it was seen


def test_px4_take_over_during_the_takeoff_is_not_handed_back(tmp_path):
    f = Flight("px4", tmp_path)
    _when(f.world, lambda w: w.commander.mode == "AUTO.TAKEOFF" and not w.proc.plant.landed, _take_over)
    assert f.run() == EXIT_MODE_TAKEN, f.text
    assert _after(f.modes, "POSCTL") == []                            # no AUTO.LOITER, no AUTO.LAND
    assert "handing the vehicle back" not in f.text and "hand-back (" not in f.text
    assert f.world.commander.armed


def test_take_over_during_the_hand_back_hold_stops_the_hand_back(tmp_path):
    f = Flight("px4", tmp_path, settings=settings("px4", hold_s=2.0))
    _when(f.world, lambda w: w.commander.mode == "AUTO.LOITER" and f.link.mission_frame() is not None,
          lambda w: w.at(w.now() + 0.5, _take_over))
    assert f.run() == EXIT_MODE_TAKEN, f.text
    assert "POSCTL" in f.reason
    assert _after(f.modes, "POSCTL") == [] and "AUTO.LAND" not in f.modes
    rows = [(r["step"], r["result"]) for r in _summary(f)["handshake"] if r["phase"] == "hand-back"]
    assert rows[0] == ("switch to AUTO.LOITER", "ok") and rows[1][0] == "hold for 2 s" and "POSCTL" in rows[1][1]
    assert len(rows) == 2                                             # nothing after the take-over


def test_a_disarm_in_the_mission_is_not_handed_back(tmp_path):
    f = Flight("px4", tmp_path, plan=LONG)
    _when(f.world, lambda w: w.commander.mode == "OFFBOARD",
          lambda w: w.at(w.now() + 0.3, lambda w2: w2.gcs_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0,
                                                                   21196.0)))
    assert f.run() == 4, f.text                                       # process.EXIT_DISARMED
    assert "not handing back: the vehicle is disarmed" in f.text
    assert not any(r["phase"] == "hand-back" for r in _summary(f)["handshake"])


def test_the_hand_back_is_decided_from_what_the_link_saw():
    from offboard_ctrl.autopilot_run import not_ours
    link = types.SimpleNamespace(lost=None, exit=None, vehicle_armed=True, vehicle_ended=None)
    assert not_ours(link, 0) is None and not_ours(link, 74) is None and not_ours(link, None) is None
    assert not_ours(types.SimpleNamespace(**dict(vars(link), exit=(0, "stopped by SIGINT"))), 0) is None
    assert not_ours(types.SimpleNamespace(**dict(vars(link), exit=(7, "envelope"))), 7) is None
    assert "POSTCTL" in not_ours(types.SimpleNamespace(**dict(vars(link), exit=(6, "in POSTCTL now"))), 0)
    assert "ended" in not_ours(types.SimpleNamespace(**dict(vars(link), vehicle_ended="system_status 7")), 0)
    assert "lost" in not_ours(types.SimpleNamespace(**dict(vars(link), lost="link lost")), 0)
    assert not_ours(link, 3) is not None and not_ours(link, 4) is not None


def test_the_mode_watch_starts_at_the_first_mode_set_and_allows_the_takeoff_modes():
    h = Handshake([hs.SetMode("AUTO.LOITER", PX4), hs.Takeoff(PX4, 1.0, 0.3), hs.Arm()], {})
    h.update(Observation(0.0, mode="MANUAL"), [])
    h.update(Observation(0.1, mode="POSCTL"), [])                     # not ours yet: no watch
    assert h.failed is None
    h.update(Observation(0.2, mode="AUTO.LOITER", pos_ned_m=(0, 0, 0)), [])
    assert h.index == 1 and h.allowed == {"AUTO.LOITER", "AUTO.TAKEOFF"}
    h.update(Observation(0.3, mode="AUTO.TAKEOFF", pos_ned_m=(0, 0, 0)), [])
    assert h.failed is None
    h.update(Observation(0.4, mode="ALTCTL", pos_ned_m=(0, 0, -0.5)), [])
    assert h.taken and "ALTCTL" in h.failed and h.update(Observation(0.5, mode="ALTCTL"), []) == []


# -- 3: the hand-back always tries LAND ------------------------------------------------------------------------------

def test_a_refused_hold_goes_straight_to_land_and_no_disarm_in_the_air():
    s = hs.HandshakeSettings(timeouts_s=dict.fromkeys(hs.HandshakeSettings().timeouts_s, 3.0))
    h = Handshake(hs.hand_back_steps(PX4, s), s.timeouts_s, allowed={"OFFBOARD"}, keep_going=True)
    air = dict(mode="OFFBOARD", armed=True, landed_state=2)
    h.update(Observation(0.0, **air), [])
    h.update(Observation(0.5, **air), [CommandAck(hs.CMD_DO_SET_MODE, 4, "DENIED")])
    out = h.update(Observation(3.5, **air), [])                       # the hold timed out: the land at once
    assert Send("command", (hs.CMD_DO_SET_MODE, *PX4.mode_params("AUTO.LAND"))) in out
    assert [r.result for r in h.report][:2][1] == "skipped: the step before failed"
    h.update(Observation(3.6, **dict(air, mode="AUTO.LAND")), [])
    sent = [a for t in (4.0, 8.0, 12.0, 20.0) for a in h.update(Observation(t, **dict(air, mode="AUTO.LAND")), [])]
    assert h.done and h.failures[0].startswith("switch to AUTO.LOITER") and "wait for the landing" in h.failures[1]
    assert Send("command", (hs.CMD_COMPONENT_ARM_DISARM, 0.0)) not in sent   # the landing never seen
    assert h.report[-1].result == "skipped: the step before failed"


# -- 2: an exception, a signal ---------------------------------------------------------------------------------------

def test_an_exception_in_the_controller_loop_still_hands_back(tmp_path):
    f = Flight("px4", tmp_path, plan=LONG)
    real = f.run.__func__

    class Boom(RuntimeError):
        pass

    def run_with_a_bug():
        import offboard_ctrl.process as process
        on_frame = process.ControllerProcess._on_frame
        count = [0]

        def buggy(self, meas):
            count[0] += 1
            if count[0] == 50:
                raise Boom("a bug")
            return on_frame(self, meas)
        process.ControllerProcess._on_frame = buggy
        try:
            return real(f)
        finally:
            process.ControllerProcess._on_frame = on_frame
    with pytest.raises(Boom):
        run_with_a_bug()
    assert _after(f.modes, "OFFBOARD")[:2] == ["AUTO.LOITER", "AUTO.LAND"]
    assert not f.world.commander.armed and f.world.proc.plant.landed


def test_one_signal_during_the_hand_back_is_said_a_second_aborts(tmp_path):
    stops = []
    f = Flight("px4", tmp_path, stops=stops, settings=settings("px4", hold_s=1.0))
    _when(f.world, lambda w: w.commander.mode == "AUTO.LOITER" and f.link.mission_frame() is not None,
          lambda w: stops.append("SIGINT"))
    assert f.run() == 0, f.text
    assert "SIGINT during the hand-back: it goes on" in f.text
    assert not f.world.commander.armed and f.world.proc.plant.landed

    stops2 = []
    g = Flight("px4", tmp_path / "g", stops=stops2, settings=settings("px4", hold_s=1.0))
    _when(g.world, lambda w: w.commander.mode == "AUTO.LOITER" and g.link.mission_frame() is not None,
          lambda w: stops2.extend(["SIGINT", "SIGTERM"]))
    assert g.run() != 0 and "aborted by a second SIGTERM" in g.reason
    assert "AUTO.LAND" not in g.modes


def test_the_cli_signal_handler_never_raises(monkeypatch):
    from offboard_ctrl import cli
    seen = {}
    link = types.SimpleNamespace(commanding=False, exit=None, close=lambda: None, stats=lambda: {"setpoints_sent": 0})

    class FakeFlight:
        log_dir = "logs"

        def __init__(self):
            self.link = link

        def run(self, stops=None):
            signal.raise_signal(signal.SIGINT)                        # e.g. during the hand-back
            seen["went_on"], seen["stops"] = True, list(stops)
            return 0, "mission complete", None
    monkeypatch.setattr(cli, "AutopilotFlight", FakeFlight)
    old = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        assert cli.run_autopilot(FakeFlight()) == 0
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
    assert seen == {"went_on": True, "stops": ["SIGINT"]}


# -- 7: a lost link in every phase -----------------------------------------------------------------------------------

def test_a_closed_tcp_peer_during_the_handshake_ends_it_at_once(tmp_path):
    f = Flight("ardupilot", tmp_path)
    marks = {}

    def close(w):
        marks["at"] = w.now()
        w.ctrl.closed_by_peer = True
    _when(f.world, lambda w: w.commander.mode == "GUIDED" and not w.proc.plant.landed, close)
    assert f.run() == EXIT_DEAD_PEER, f.text
    assert f.world.now() - marks["at"] < 0.1
    assert "closed by the peer" in f.reason and "not handing back" in f.reason
    assert f.text.count("closed by the peer") == 1                    # said in one line
    assert "GUIDED_NOGPS" not in f.modes


def test_heartbeat_loss_during_the_takeoff_and_the_hand_back(tmp_path):
    f = Flight("ardupilot", tmp_path)
    marks = {}

    def cut(w):
        marks["at"] = w.now()
        w.silent = True
    _when(f.world, lambda w: w.commander.mode == "GUIDED" and not w.proc.plant.landed, cut)
    assert f.run() == EXIT_DEAD_PEER, f.text
    assert f.world.now() - marks["at"] == pytest.approx(f.link.heartbeat_loss_s, abs=0.2)   # not the 30 s step
    assert "no HEARTBEAT" in f.reason

    g = Flight("ardupilot", tmp_path / "g", settings=settings("ardupilot", hold_s=5.0))
    _when(g.world, lambda w: w.commander.mode == "BRAKE", cut)
    assert g.run() == EXIT_DEAD_PEER, g.text
    assert "LAND" not in g.modes and "no HEARTBEAT" in g.reason


def test_an_unplugged_serial_device_is_a_closed_peer():
    import serial

    from vehicle_interface.transport import SerialTransport
    t = SerialTransport.__new__(SerialTransport)

    class Unplugged:
        def read(self, n):
            raise serial.SerialException("device reports readiness to read but returned no data")
    t._port = Unplugged()
    t.closed_by_peer = False
    t._fd = [0]
    assert t._read() == b"" and t.closed_by_peer and t._fd == []

    class Eof:                                        # readable, no bytes: gone too
        def read(self, n):
            return b""
    t._port, t.closed_by_peer, t._fd = Eof(), False, [0]
    assert t._read() == b"" and t.closed_by_peer and t._fd == []

