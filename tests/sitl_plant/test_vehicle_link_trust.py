"""What a px4-dialect plant's link refuses from strangers (issue 11), and the interval commands' range checks:
parameters and the mission plan are changed only by the controller or a configured GCS system id; offboard
setpoints travel as MAVLink 2 only; an out-of-range MESSAGE_INTERVAL request is DENIED, never a traceback."""
from __future__ import annotations

import dataclasses

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavpeer import memory_net
from sitl_plant.config import load_plant_config
from sitl_plant.process import PlantProcess, RunOptions
from vehicle_interface.vehicle import load_vehicle

CFG = load_plant_config()


@pytest.fixture
def px4(tmp_path):
    mav = dataclasses.replace(CFG.mavlink, dialect="px4", controller_address="ctrl:2", gcs_address="gcs:3")
    cfg = dataclasses.replace(CFG, mavlink=mav, clock=dataclasses.replace(CFG.clock, mode="realtime"))
    plant_t, ctrl_t, gcs_t = memory_net()
    proc = PlantProcess(cfg, load_vehicle(), RunOptions(start_ned_m=(0.0, 0.0, 0.0), log_dir=tmp_path),
                        plant_t)
    yield proc, gcs_t
    proc._close(0)


def _send(proc, gcs_t, msg, sysid, mavlink1=False):
    peer = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if mavlink1:
        peer.WIRE_PROTOCOL_VERSION = "1.0"
        peer.mavlink20 = lambda: False
    return proc.link.handle_datagram(msg.pack(peer, force_mavlink1=mavlink1), gcs_t.address)


def _param_set(name, value):
    return mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)


def test_a_stranger_cannot_set_a_parameter_a_gcs_can(px4):
    proc, gcs_t = px4
    params = proc.autopilot.params
    before = params.get("COM_OF_LOSS_T")
    _send(proc, gcs_t, _param_set("COM_OF_LOSS_T", 9.0), sysid=99)
    assert params.get("COM_OF_LOSS_T") == before and proc.link.denied == {"99": 1}
    _send(proc, gcs_t, _param_set("COM_OF_LOSS_T", 2.0), sysid=255)
    assert params.get("COM_OF_LOSS_T") == 2.0


def test_a_stranger_cannot_replace_or_clear_the_mission(px4):
    proc, gcs_t = px4
    _send(proc, gcs_t, mavlink.MAVLink_mission_count_message(1, 1, 3, mavlink.MAV_MISSION_TYPE_MISSION), sysid=99)
    _send(proc, gcs_t, mavlink.MAVLink_mission_clear_all_message(1, 1, mavlink.MAV_MISSION_TYPE_MISSION), sysid=99)
    assert proc.link.denied == {"99": 2}
    assert not [d for d, _ in gcs_t.recv(0.0) if b"" in d and _has(d, "MISSION_REQUEST_INT")]


def _has(data, name):
    return any(m.get_type() == name for m in mavlink.MAVLink(None).parse_buffer(data) or [])


def test_offboard_setpoints_as_mavlink1_are_ignored(px4):
    proc, gcs_t = px4
    sp = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0], 0.0, 0.0, 0.0, 0.5)
    _send(proc, gcs_t, sp, sysid=255, mavlink1=True)
    assert proc.link.ignored["mavlink1"] == 1
    _send(proc, gcs_t, sp, sysid=255)
    assert proc.link.ignored["mavlink1"] == 1 and proc.link.received["SET_ATTITUDE_TARGET"] == 2


@pytest.mark.parametrize("param1, param2", [(70000.0, 0.0), (1e30, 0.0), (-5.0, 0.0)])
def test_get_message_interval_out_of_range_is_denied(px4, param1, param2):
    proc, gcs_t = px4
    cmd = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, param1, param2,
                                               0, 0, 0, 0, 0)
    _send(proc, gcs_t, cmd, sysid=255)
    acks = [m for d, _ in gcs_t.recv(0.0) for m in mavlink.MAVLink(None).parse_buffer(d) or []
            if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [mavlink.MAV_RESULT_DENIED]


def test_set_message_interval_beyond_int32_is_denied_and_get_still_answers(px4):
    proc, gcs_t = px4
    for params in ((mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e30), (mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.0)):
        _send(proc, gcs_t, mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                               *params, 0, 0, 0, 0, 0), sysid=255)
    _send(proc, gcs_t, mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                                           mavlink.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0),
          sysid=255)
    msgs = [m for d, _ in gcs_t.recv(0.0) for m in mavlink.MAVLink(None).parse_buffer(d) or []]
    assert [m.result for m in msgs if m.get_type() == "COMMAND_ACK"][:2] == [mavlink.MAV_RESULT_DENIED,
                                                                               mavlink.MAV_RESULT_ACCEPTED]
    assert [m.interval_us for m in msgs if m.get_type() == "MESSAGE_INTERVAL"] == [20000]
