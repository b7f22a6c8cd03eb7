"""offboard_ctrl.handshake, the pure state machine: each step's condition, its messages, its re-sends, its report
and its timeout, fed synthetic observations and events (the firmware-in-memory flights are in
test_autopilot_links.py)."""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from offboard_ctrl import handshake as hs
from offboard_ctrl.handshake import (ARDUPILOT, PX4, CommandAck, Handshake, Observation, ParamValue, Say, Send,
                                     Stream)


def test_mavlink_values_are_common_xmls():
    assert (hs.CMD_NAV_TAKEOFF, hs.CMD_DO_SET_MODE, hs.CMD_SET_MESSAGE_INTERVAL, hs.CMD_COMPONENT_ARM_DISARM) == (
        mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert (hs.RESULT_ACCEPTED, hs.RESULT_IN_PROGRESS, hs.LANDED_ON_GROUND, hs.MSG_EXTENDED_SYS_STATE,
            hs.MSG_HEARTBEAT) == (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS,
                                  mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                                  mavlink.MAVLINK_MSG_ID_HEARTBEAT)


def test_do_set_mode_params_per_firmware():
    assert PX4.mode_params("OFFBOARD") == (1.0, 6.0, 0.0)
    assert PX4.mode_params("AUTO.LAND") == (1.0, 4.0, 6.0)
    assert ARDUPILOT.mode_params("GUIDED_NOGPS") == (1.0, 20.0, 0.0)
    assert ARDUPILOT.mode_params("LAND") == (1.0, 9.0, 0.0)


def _run(step, obs_events, timeouts=None):
    """Feed one step through a Handshake; returns (handshake, [actions per turn])."""
    h = Handshake([step], timeouts or {})
    turns = [h.update(Observation(0.0), [])]
    for obs, events in obs_events:
        turns.append(h.update(obs, events))
    return h, turns


def test_params_are_read_set_with_the_reported_type_and_read_back():
    step = hs.SetParams((("COM_RC_IN_MODE", 4.0),))
    h, turns = _run(step, [
        (Observation(0.1), [ParamValue("COM_RC_IN_MODE", 3.0, 6)]),       # reads 3 (INT32)
        (Observation(0.2), [ParamValue("COM_RC_IN_MODE", 4.0, 6)]),       # the echo of the set
    ])
    assert Send("param_read", ("COM_RC_IN_MODE",)) in turns[0]
    assert turns[1] == [Send("param_set", ("COM_RC_IN_MODE", 4.0, 6))]
    assert h.done and h.report[0].result == "ok" and h.report[0].detail == "COM_RC_IN_MODE=4 (was set)"


def test_a_parameter_that_does_not_stick_times_out_naming_it():
    step = hs.SetParams((("GUID_OPTIONS", 8.0),))
    h, turns = _run(step, [(Observation(0.1), [ParamValue("GUID_OPTIONS", 0.0, 6)]),
                           (Observation(0.2), [ParamValue("GUID_OPTIONS", 0.0, 6)]),
                           (Observation(1.5), []),                                     # re-sent after 1 s
                           (Observation(6.0), [])], {"params": 5.0})
    assert turns[3] == [Send("param_set", ("GUID_OPTIONS", 8.0, 6))]
    assert h.failed == ("set the link's parameters: timed out waiting for PARAM_VALUE GUID_OPTIONS: GUID_OPTIONS "
                        "read back 0, wanted 8 (5 s)")


def test_telemetry_needs_the_acks_and_the_measured_rate():
    step = hs.RequestTelemetry(((31, 250.0), (32, 250.0), (105, 0.0)), 31, 0.5)        # 0 Hz: not requested
    h, turns = _run(step, [(Observation(0.5, telemetry_hz=250.0), [CommandAck(511, 0, "ACCEPTED")] * 4),
                           (Observation(1.2, telemetry_hz=90.0), []),
                           (Observation(1.4, telemetry_hz=200.0), [])])
    sent = turns[0][1:]
    assert sorted(a.args[1:] for a in sent) == [(0.0, 100000.0), (31.0, 4000.0), (32.0, 4000.0), (245.0, 500000.0)]
    assert len(h.report) == 1 and h.report[0].result == "ok" and "200 Hz" in h.report[0].detail
    assert h.report[0].seconds == 1.4                                     # not before the second of measuring


def test_telemetry_too_slow_fails_with_the_figures():
    step = hs.RequestTelemetry(((31, 250.0),), 31, 0.5)
    h, _ = _run(step, [(Observation(0.1), [CommandAck(511, 3, "UNSUPPORTED"), CommandAck(511, 0, "ACCEPTED"),
                                           CommandAck(511, 0, "ACCEPTED")]),
                       (Observation(6.0, telemetry_hz=40.0), [])], {"telemetry": 5.0})
    assert h.failed == ("request telemetry at the control rate: timed out: ACKs HEARTBEAT 10 Hz UNSUPPORTED, "
                        "EXTENDED_SYS_STATE 2 Hz ACCEPTED, ATTITUDE_QUATERNION 250 Hz ACCEPTED; measured 40 Hz of "
                        "complete telemetry (need >= 125) (5 s)")


def test_arm_refusals_are_reported_and_the_command_resent_until_armed():
    rejected = [CommandAck(400, 1, "TEMPORARILY_REJECTED")]
    h, turns = _run(hs.Arm(), [(Observation(0.2, armed=False, mode="OFFBOARD"), rejected),
                               (Observation(1.1, armed=False, mode="OFFBOARD"), []),
                               (Observation(1.2, armed=False, mode="OFFBOARD"), rejected),     # the same reason
                               (Observation(1.5, armed=True, mode="AUTO.LOITER"), [])])
    assert turns[1] == [Say("arm: refused: TEMPORARILY_REJECTED (mode OFFBOARD)", warning=True)]
    assert turns[2] == [Send("command", (400, 1.0))] and turns[3] == []
    assert h.done and h.report[0].detail == "armed in AUTO.LOITER"


def test_takeoff_waits_for_the_altitude_settled_and_px4_back_in_hold():
    step = hs.Takeoff(PX4, 2.0, 0.3)
    ground = (1.0, 2.0, 0.0)
    h, turns = _run(step, [(Observation(0.0, pos_ned_m=ground), []),
                           (Observation(0.1, pos_ned_m=ground), [CommandAck(22, 0, "ACCEPTED")]),
                           (Observation(2.0, pos_ned_m=(1, 2, -1.9), vel_ned_m_s=(0, 0, -0.8), mode="AUTO.TAKEOFF"), []),
                           (Observation(2.5, pos_ned_m=(1, 2, -2.0), vel_ned_m_s=(0, 0, 0.0), mode="AUTO.TAKEOFF"), []),
                           (Observation(2.6, pos_ned_m=(1, 2, -2.0), vel_ned_m_s=(0, 0, 0.0), mode="AUTO.LOITER"), [])])
    h2 = Handshake([hs.Takeoff(PX4, 2.0, 0.3)], {})
    (say, send) = h2.update(Observation(0.0, pos_ned_m=ground), [])
    assert send.args[0] == 22 and math.isnan(send.args[7])               # PX4: MIS_TAKEOFF_ALT, param7 is AMSL
    assert Handshake([hs.Takeoff(ARDUPILOT, 2.0, 0.3)], {}).update(Observation(0.0), [])[1].args[7] == 2.0
    assert [r.seconds for r in h.report] == [2.6] and h.done


def test_the_sequences_per_firmware():
    s = hs.HandshakeSettings(takeoff_altitude_m=5.0)
    assert hs.HandshakeSettings(stream_before_switch_s=1.0).stream_before_switch_s == 1.0
    px4 = [st.title for st in hs.pre_mission_steps(PX4, s)]
    ardu = [st.title for st in hs.pre_mission_steps(ARDUPILOT, s)]
    assert px4[-2:] == ["stream setpoints for 1.5 s before the switch", "switch to OFFBOARD"]
    assert "switch to GUIDED" in ardu and ardu[-1] == "switch to GUIDED_NOGPS"
    # PX4 keeps the last user mode after a disarm (measured: OFFBOARD, which refuses to arm): Hold first
    assert px4.index("switch to AUTO.LOITER") == px4.index("arm") - 1
    assert not any("stream" in t for t in ardu)            # a setpoint in GUIDED would take it off its position hold
    params = next(st for st in hs.pre_mission_steps(PX4, s) if isinstance(st, hs.SetParams)).todo
    assert params == [("COM_RC_IN_MODE", 4.0), ("MIS_TAKEOFF_ALT", 5.0)]
    assert [st.title for st in hs.hand_back_steps(ARDUPILOT, s)] == ["switch to BRAKE", "hold for 2 s",
                                                                     "switch to LAND", "wait for the landing",
                                                                     "wait for the disarm"]


def test_stream_step_turns_the_stream_on_and_a_failed_step_stops_the_sequence():
    h = Handshake([hs.StreamSetpoints(1.5), hs.Arm()], {"stream": 5.0})
    assert Stream(True) in h.update(Observation(0.0), [])
    assert h.update(Observation(1.0), []) == []
    out = h.update(Observation(1.6), [])
    assert h.index == 1 and Send("command", (400, 1.0)) in out
    h.update(Observation(40.0, armed=False), [])                          # arm's timeout: 10 s default
    assert h.failed.startswith("arm: timed out") and not h.done
    assert h.update(Observation(41.0, armed=True), []) == []              # nothing after a failure
