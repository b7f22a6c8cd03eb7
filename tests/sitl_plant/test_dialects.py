"""HEARTBEAT encodings and mode-request decoding per dialect, checked with pymavlink's own mode naming (what
MAVProxy shows) and against the plant's HEARTBEAT before dialects."""
import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from sitl_plant import codec as mc
from sitl_plant.config import MavlinkConfig
from sitl_plant.dialects import ARDUCOPTER_MODE_NUMBERS, Mav, dialect_for

NAN = float("nan")

MAV_NAMES = {  # sitl_plant.dialects.Mav attribute -> pymavlink common.xml name
    "TYPE_QUADROTOR": "MAV_TYPE_QUADROTOR", "AUTOPILOT_GENERIC": "MAV_AUTOPILOT_GENERIC",
    "AUTOPILOT_ARDUPILOTMEGA": "MAV_AUTOPILOT_ARDUPILOTMEGA", "AUTOPILOT_PX4": "MAV_AUTOPILOT_PX4",
    "CUSTOM_MODE_ENABLED": "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED", "TEST_ENABLED": "MAV_MODE_FLAG_TEST_ENABLED",
    "AUTO_ENABLED": "MAV_MODE_FLAG_AUTO_ENABLED", "GUIDED_ENABLED": "MAV_MODE_FLAG_GUIDED_ENABLED",
    "STABILIZE_ENABLED": "MAV_MODE_FLAG_STABILIZE_ENABLED", "HIL_ENABLED": "MAV_MODE_FLAG_HIL_ENABLED",
    "MANUAL_INPUT_ENABLED": "MAV_MODE_FLAG_MANUAL_INPUT_ENABLED", "SAFETY_ARMED": "MAV_MODE_FLAG_SAFETY_ARMED",
    "STATE_UNINIT": "MAV_STATE_UNINIT", "STATE_BOOT": "MAV_STATE_BOOT", "STATE_STANDBY": "MAV_STATE_STANDBY",
    "STATE_ACTIVE": "MAV_STATE_ACTIVE", "STATE_CRITICAL": "MAV_STATE_CRITICAL",
    "STATE_EMERGENCY": "MAV_STATE_EMERGENCY", "STATE_POWEROFF": "MAV_STATE_POWEROFF",
    "RESULT_ACCEPTED": "MAV_RESULT_ACCEPTED", "RESULT_TEMPORARILY_REJECTED": "MAV_RESULT_TEMPORARILY_REJECTED",
    "RESULT_DENIED": "MAV_RESULT_DENIED", "RESULT_UNSUPPORTED": "MAV_RESULT_UNSUPPORTED",
    "RESULT_FAILED": "MAV_RESULT_FAILED", "CMD_NAV_WAYPOINT": "MAV_CMD_NAV_WAYPOINT",
    "CMD_NAV_LOITER_UNLIM": "MAV_CMD_NAV_LOITER_UNLIM", "CMD_NAV_RETURN_TO_LAUNCH": "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "CMD_NAV_LAND": "MAV_CMD_NAV_LAND", "CMD_NAV_TAKEOFF": "MAV_CMD_NAV_TAKEOFF",
    "CMD_DO_SET_MODE": "MAV_CMD_DO_SET_MODE", "CMD_DO_REPOSITION": "MAV_CMD_DO_REPOSITION",
    "CMD_MISSION_START": "MAV_CMD_MISSION_START", "CMD_COMPONENT_ARM_DISARM": "MAV_CMD_COMPONENT_ARM_DISARM",
    "LANDED_UNDEFINED": "MAV_LANDED_STATE_UNDEFINED", "LANDED_ON_GROUND": "MAV_LANDED_STATE_ON_GROUND",
    "LANDED_IN_AIR": "MAV_LANDED_STATE_IN_AIR", "LANDED_TAKEOFF": "MAV_LANDED_STATE_TAKEOFF",
    "LANDED_LANDING": "MAV_LANDED_STATE_LANDING", "SEVERITY_EMERGENCY": "MAV_SEVERITY_EMERGENCY",
    "SEVERITY_ALERT": "MAV_SEVERITY_ALERT", "SEVERITY_CRITICAL": "MAV_SEVERITY_CRITICAL",
    "SEVERITY_ERROR": "MAV_SEVERITY_ERROR", "SEVERITY_WARNING": "MAV_SEVERITY_WARNING",
    "SEVERITY_NOTICE": "MAV_SEVERITY_NOTICE", "SEVERITY_INFO": "MAV_SEVERITY_INFO",
    "MSG_ID_SET_MODE": "MAVLINK_MSG_ID_SET_MODE",
}


def test_mav_constants_are_common_xml():
    own = {k for k in vars(Mav) if not k.startswith("_")}
    assert own == set(MAV_NAMES)
    for ours, theirs in MAV_NAMES.items():
        assert getattr(Mav, ours) == getattr(mavlink, theirs), ours


def _wire(hb):
    """The HEARTBEAT through pymavlink: packed and parsed back, as MAVProxy receives it."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = False
    buf = mavlink.MAVLink_heartbeat_message(hb.type, hb.autopilot, hb.base_mode, hb.custom_mode,
                                            hb.system_status, 3).pack(mav)
    return mavlink.MAVLink(None).parse_char(buf)


PX4_NAMES = {"MANUAL": "MANUAL", "ALTCTL": "ALTCTL", "POSCTL": "POSCTL", "ACRO": "ACRO", "OFFBOARD": "OFFBOARD",
             "STABILIZED": "STABILIZED", "AUTO.TAKEOFF": "TAKEOFF", "AUTO.LOITER": "LOITER",
             "AUTO.MISSION": "MISSION", "AUTO.RTL": "RTL", "AUTO.LAND": "LAND", "AUTO.FOLLOW_TARGET": "FOLLOWME",
             "AUTO.PRECLAND": "UNKNOWN"}      # mavutil has no name for precision landing (PX4 SITL shows the same)


@pytest.mark.parametrize("mode", sorted(PX4_NAMES))
@pytest.mark.parametrize("armed", [False, True])
def test_px4_heartbeat_names_every_mode(mode, armed):
    d = dialect_for("px4")
    msg = _wire(d.heartbeat(mode, armed, Mav.STATE_ACTIVE))
    assert msg.autopilot == mavlink.MAV_AUTOPILOT_PX4 and msg.type == mavlink.MAV_TYPE_QUADROTOR
    assert mavutil.mode_string_v10(msg) == PX4_NAMES[mode]
    assert bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) == armed


def test_px4_custom_mode_and_flags_as_its_heartbeat_stream_sets_them():
    """streams/HEARTBEAT.hpp: MANUAL_INPUT if manual control, STABILIZE if attitude control, AUTO|STABILIZE|GUIDED
    if auto; values marked * measured on PX4 SITL."""
    d = dialect_for("px4")
    c, man, stab, guid, auto = 1, 64, 16, 8, 4
    expected = {"MANUAL": (0x00010000, c | man | stab), "ALTCTL": (0x00020000, c | man | stab),
                "POSCTL": (0x00030000, c | man | stab),                                          # * 209 armed
                "ACRO": (0x00050000, c | man), "OFFBOARD": (0x00060000, c),                      # * 1 disarmed
                "STABILIZED": (0x00070000, c | man | stab),
                "AUTO.TAKEOFF": (0x02040000, c | auto | stab | guid),                             # * 157 armed
                "AUTO.LOITER": (0x03040000, c | auto | stab | guid),                              # * 29, 157
                "AUTO.MISSION": (0x04040000, c | auto | stab | guid),                             # * 29
                "AUTO.RTL": (0x05040000, c | auto | stab | guid),
                "AUTO.LAND": (0x06040000, c | auto | stab | guid),                                # * 157
                "AUTO.FOLLOW_TARGET": (0x08040000, c | auto | stab | guid),
                "AUTO.PRECLAND": (0x09040000, c | auto | stab | guid)}                            # * 157
    assert set(expected) == set(d.modes)
    for mode, (custom, base) in expected.items():
        hb = d.heartbeat(mode, False, Mav.STATE_STANDBY)
        assert (hb.custom_mode, hb.base_mode) == (custom, base), mode
        assert d.heartbeat(mode, True, Mav.STATE_ACTIVE).base_mode == base | 128
    assert d.heartbeat("OFFBOARD", True, Mav.STATE_ACTIVE, offboard_attitude=True).base_mode == 145    # *
    assert d.heartbeat("OFFBOARD", False, Mav.STATE_UNINIT, offboard_attitude=True).base_mode == 17    # *


@pytest.mark.parametrize("name", sorted(ARDUCOPTER_MODE_NUMBERS))
def test_arducopter_heartbeat_names_every_mode(name):
    d = dialect_for("ardupilot")
    msg = _wire(d.heartbeat(name, True, Mav.STATE_ACTIVE, flying=True))
    assert msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and msg.type == mavlink.MAV_TYPE_QUADROTOR
    assert mavutil.mode_string_v10(msg) == name
    assert msg.custom_mode == ARDUCOPTER_MODE_NUMBERS[name]


def test_arducopter_mode_numbers_are_mavutils():
    acm = mavutil.mode_mapping_acm
    for name, number in ARDUCOPTER_MODE_NUMBERS.items():
        assert acm[number] == name


# HEARTBEAT base_mode of ArduCopter V4.7.0-dev SITL (../shared/autopilots), read with pymavlink:
# (mode, armed, flying) -> base_mode
ARDUCOPTER_MEASURED = {("STABILIZE", False, False): 81, ("GUIDED", False, False): 89, ("GUIDED", True, False): 217,
                       ("GUIDED", True, True): 217, ("GUIDED_NOGPS", False, False): 89,
                       ("GUIDED_NOGPS", True, False): 217, ("GUIDED_NOGPS", True, True): 209,
                       ("LOITER", False, False): 89, ("LOITER", True, True): 217, ("LAND", False, False): 89,
                       ("RTL", False, False): 81, ("RTL", True, True): 217, ("AUTO", False, False): 89}


def test_arducopter_base_mode_flags_as_measured_on_arducopter_sitl():
    d = dialect_for("ardupilot")
    for (mode, armed, flying), base in ARDUCOPTER_MEASURED.items():
        assert d.heartbeat(mode, armed, Mav.STATE_ACTIVE, flying=flying).base_mode == base, (mode, armed, flying)


@pytest.mark.parametrize("armed", [False, True])
def test_generic_heartbeat_is_the_plants_heartbeat_byte_for_byte(armed):
    codec = mc.PlantCodec(MavlinkConfig())
    state = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
    before = codec.heartbeat(armed)
    hb = dialect_for("generic").heartbeat("NATIVE", armed, state)
    mav = mavlink.MAVLink(None, srcSystem=codec.sysid, srcComponent=codec.compid)
    mav.seq = before[4]
    ours = mavlink.MAVLink_heartbeat_message(hb.type, hb.autopilot, hb.base_mode, hb.custom_mode,
                                             hb.system_status, 3).pack(mav)
    assert ours == before


def test_px4_do_set_mode_decoding():
    d = dialect_for("px4")
    assert d.mode_from_do_set_mode((1, 6, 0, 0, 0, 0, 0)) == "OFFBOARD"
    assert d.mode_from_do_set_mode((1, 4, 3, 0, 0, 0, 0)) == "AUTO.LOITER"
    assert d.mode_from_do_set_mode((1, 4, 0, 0, 0, 0, 0)) == "AUTO.MISSION"     # AUTO without a sub mode
    assert d.mode_from_do_set_mode((129, 3, 0, 0, 0, 0, 0)) == "POSCTL"         # armed flag in param1 too
    assert d.mode_from_do_set_mode((1, 4, 7, 0, 0, 0, 0)) is None               # "Unsupported auto mode"
    assert d.mode_from_do_set_mode((1, 4, 1, 0, 0, 0, 0)) is None               # READY
    assert d.mode_from_do_set_mode((1, 4, 9, 0, 0, 0, 0)) == "AUTO.PRECLAND"
    assert d.mode_from_do_set_mode((1, 9, 0, 0, 0, 0, 0)) is None
    assert d.mode_from_do_set_mode((NAN, 6, 0, 0, 0, 0, 0)) is None
    assert d.mode_from_do_set_mode((64 | 16, 0, 0, 0, 0, 0, 0)) == "STABILIZED"  # base mode only
    assert d.mode_from_do_set_mode((64 | 8, 0, 0, 0, 0, 0, 0)) == "POSCTL"
    assert d.mode_from_do_set_mode((4, 0, 0, 0, 0, 0, 0)) == "AUTO.MISSION"
    assert d.mode_from_set_mode(1, 0x00060000) == "OFFBOARD"
    assert d.mode_from_set_mode(1, 0x05040000) == "AUTO.RTL"
    assert d.mode_for_command(mavlink.MAV_CMD_NAV_TAKEOFF) == "AUTO.TAKEOFF"
    assert d.mode_for_command(mavlink.MAV_CMD_NAV_LAND) == "AUTO.LAND"
    assert d.mode_for_command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == "AUTO.RTL"
    assert d.mode_for_command(mavlink.MAV_CMD_MISSION_START) == "AUTO.MISSION"
    assert d.mode_for_command(mavlink.MAV_CMD_NAV_WAYPOINT) is None


def test_px4_set_mode_round_trips_mavutils_mode_request():
    """pymavlink's set_mode_px4 (what MAVProxy sends) decodes to the mode its name stands for."""
    d = dialect_for("px4")
    for name, (base, main, sub) in mavutil.px4_map.items():
        if name in ("RTGS", "RATTITUDE"):
            continue
        got = d.mode_from_do_set_mode((base, main, sub, 0, 0, 0, 0))
        assert PX4_NAMES[got] == name


def test_arducopter_mode_request_decoding():
    d = dialect_for("ardupilot")
    assert d.mode_from_do_set_mode((1, 20, 0, 0, 0, 0, 0)) == "GUIDED_NOGPS"
    assert d.mode_from_do_set_mode((1, 4, 0, 0, 0, 0, 0)) == "GUIDED"
    assert d.mode_from_do_set_mode((0, 4, 0, 0, 0, 0, 0)) is None        # no custom flag
    assert d.mode_from_do_set_mode((1, 8, 0, 0, 0, 0, 0)) is None        # no such mode
    assert d.mode_from_do_set_mode((1, math.inf, 0, 0, 0, 0, 0)) is None
    assert d.mode_from_set_mode(1, 9) == "LAND"
    assert d.mode_from_set_mode(0, 9) is None
    assert d.mode_for_command(mavlink.MAV_CMD_NAV_LAND) is None


def test_unknown_dialect_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown dialect 'inav' \\(known: ardupilot, generic, px4\\)"):
        dialect_for("inav")
