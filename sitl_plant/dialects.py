"""Autopilot dialects: HEARTBEAT identity, flight-mode tables and mode-request decoding, per firmware. Pure.

`dialect_for(name)` -> `Dialect` for "px4", "ardupilot" or "generic". A dialect answers:
- `heartbeat(mode, armed, system_status, flying, offboard_attitude)` -> `HeartbeatFields` (type, autopilot,
  base_mode, custom_mode, system_status) exactly as that firmware fills HEARTBEAT (PX4 streams/HEARTBEAT.hpp,
  ArduCopter GCS_MAVLINK_Copter::base_mode / GCS_Copter::custom_mode, both checked against the real firmware in
  SITL; `generic` is the plant's HEARTBEAT before dialects);
- `mode_from_do_set_mode(params)` / `mode_from_set_mode(base_mode, custom_mode)` -> a mode name of its table, or
  None (the firmware's own decoding of MAV_CMD_DO_SET_MODE and SET_MODE);
- `mode_for_command(command)` (PX4: the MAV_CMD_NAV_* -> mode mapping of its commander).
Mode names are the firmware's: PX4 "MANUAL", "POSCTL", "AUTO.LOITER", "OFFBOARD", ...; ArduCopter "STABILIZE",
"GUIDED", "GUIDED_NOGPS", ... Sources and tables: docs/vehicle.md. No pymavlink here: the MAVLink enum values this
package needs are below, checked against pymavlink's common.xml by tests/sitl_plant/test_dialects.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from vehicle_interface.autopilot_modes import (ARDUCOPTER_MODE_NUMBERS, PX4_MAIN, PX4_SUB_AUTO,  # noqa: F401
                                             px4_custom_mode)


class Mav:
    """MAVLink common.xml enum values used by the dialects and the commander."""
    TYPE_QUADROTOR = 2
    AUTOPILOT_GENERIC = 0
    AUTOPILOT_ARDUPILOTMEGA = 3
    AUTOPILOT_PX4 = 12
    # MAV_MODE_FLAG
    CUSTOM_MODE_ENABLED = 1
    TEST_ENABLED = 2
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    HIL_ENABLED = 32
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128
    # MAV_STATE
    STATE_UNINIT = 0
    STATE_BOOT = 1
    STATE_STANDBY = 3
    STATE_ACTIVE = 4
    STATE_CRITICAL = 5
    STATE_EMERGENCY = 6
    STATE_POWEROFF = 7
    # MAV_RESULT
    RESULT_ACCEPTED = 0
    RESULT_TEMPORARILY_REJECTED = 1
    RESULT_DENIED = 2
    RESULT_UNSUPPORTED = 3
    RESULT_FAILED = 4
    # MAV_CMD
    CMD_NAV_WAYPOINT = 16
    CMD_NAV_LOITER_UNLIM = 17
    CMD_NAV_RETURN_TO_LAUNCH = 20
    CMD_NAV_LAND = 21
    CMD_NAV_TAKEOFF = 22
    CMD_DO_SET_MODE = 176
    CMD_DO_REPOSITION = 192
    CMD_MISSION_START = 300
    CMD_COMPONENT_ARM_DISARM = 400
    # MAV_LANDED_STATE
    LANDED_UNDEFINED = 0
    LANDED_ON_GROUND = 1
    LANDED_IN_AIR = 2
    LANDED_TAKEOFF = 3
    LANDED_LANDING = 4
    # MAV_SEVERITY
    SEVERITY_EMERGENCY = 0
    SEVERITY_ALERT = 1
    SEVERITY_CRITICAL = 2
    SEVERITY_ERROR = 3
    SEVERITY_WARNING = 4
    SEVERITY_NOTICE = 5
    SEVERITY_INFO = 6
    # MAVLink message id of SET_MODE (ArduPilot acks SET_MODE with COMMAND_ACK.command = 11)
    MSG_ID_SET_MODE = 11


class HeartbeatFields(NamedTuple):
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int


@dataclass(frozen=True)
class ModeSpec:
    """One flight mode: its name, HEARTBEAT custom_mode and the base_mode flags the firmware sets in it (not
    counting SAFETY_ARMED, nor the flags that depend on the flight: ArduCopter's GUIDED_ENABLED, PX4 OFFBOARD's
    STABILIZE_ENABLED)."""
    name: str
    custom_mode: int
    base_flags: int


class Dialect:
    """Common part: a name -> ModeSpec table and the HEARTBEAT identity."""
    name = "generic"
    autopilot = Mav.AUTOPILOT_GENERIC
    mav_type = Mav.TYPE_QUADROTOR
    modes: dict = {}
    initial_mode = ""

    def __init__(self):
        self._by_custom = {m.custom_mode: m.name for m in self.modes.values()}

    def spec(self, mode: str) -> ModeSpec:
        return self.modes[mode]

    def mode_name(self, custom_mode: int) -> str | None:
        """The mode a HEARTBEAT custom_mode stands for, or None."""
        return self._by_custom.get(custom_mode)

    def heartbeat(self, mode: str, armed: bool, system_status: int, flying: bool = False,
                  offboard_attitude: bool = False) -> HeartbeatFields:
        spec = self.modes[mode]
        base = spec.base_flags | (Mav.SAFETY_ARMED if armed else 0)
        return HeartbeatFields(self.mav_type, self.autopilot, base, spec.custom_mode, system_status)

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> str | None:
        """SET_MODE (message 11): custom_mode is the HEARTBEAT encoding when the custom flag is set."""
        if not int(base_mode) & Mav.CUSTOM_MODE_ENABLED:
            return None
        return self.mode_name(int(custom_mode))

    def mode_from_do_set_mode(self, params) -> str | None:
        return None

    def mode_for_command(self, command: int) -> str | None:
        return None


def _uint8(x: float) -> int | None:
    """The firmware's (uint8_t) cast of a float command parameter; None for NaN/inf or outside 0..255."""
    if not math.isfinite(x) or x < 0 or x >= 256:
        return None
    return int(x)


# ---------------------------------------------------------------------------------------------------------------
# PX4: custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h); base_mode from the control-mode flags
# (src/modules/mavlink/streams/HEARTBEAT.hpp): MANUAL_INPUT if manual control, STABILIZE if attitude control, AUTO |
# STABILIZE | GUIDED if auto; per nav_state the flags of mode_util getVehicleControlMode (multicopter). OFFBOARD's
# follow the setpoints streamed: attitude, velocity or position engage attitude control (STABILIZE), body rates
# alone do not. Measured on PX4 SITL (docs/vehicle.md).
# ---------------------------------------------------------------------------------------------------------------

_PX4_AUTO_FLAGS = Mav.AUTO_ENABLED | Mav.STABILIZE_ENABLED | Mav.GUIDED_ENABLED



def _px4_modes() -> dict:
    c, man, stab = Mav.CUSTOM_MODE_ENABLED, Mav.MANUAL_INPUT_ENABLED, Mav.STABILIZE_ENABLED
    table = [
        ModeSpec("MANUAL", px4_custom_mode(1), c | man | stab),           # rotary wing: attitude stabilised
        ModeSpec("ALTCTL", px4_custom_mode(2), c | man | stab),
        ModeSpec("POSCTL", px4_custom_mode(3), c | man | stab),
        ModeSpec("ACRO", px4_custom_mode(5), c | man),
        ModeSpec("OFFBOARD", px4_custom_mode(6), c),
        ModeSpec("STABILIZED", px4_custom_mode(7), c | man | stab),
    ]
    for sub in ("TAKEOFF", "LOITER", "MISSION", "RTL", "LAND", "FOLLOW_TARGET", "PRECLAND"):
        table.append(ModeSpec("AUTO." + sub, px4_custom_mode(4, PX4_SUB_AUTO[sub]), c | _PX4_AUTO_FLAGS))
    return {m.name: m for m in table}


class Px4Dialect(Dialect):
    """PX4 (MAV_AUTOPILOT_PX4). Commander.cpp handle_command decodes DO_SET_MODE: param1 base mode (custom flag),
    param2 custom main mode, param3 custom sub mode (AUTO with sub 0 = MISSION)."""
    name = "px4"
    autopilot = Mav.AUTOPILOT_PX4
    modes = _px4_modes()
    initial_mode = "AUTO.LOITER"     # measured: without RC (COM_RC_IN_MODE 4) PX4 boots in Hold

    def heartbeat(self, mode: str, armed: bool, system_status: int, flying: bool = False,
                  offboard_attitude: bool = False) -> HeartbeatFields:
        hb = super().heartbeat(mode, armed, system_status, flying)
        if mode == "OFFBOARD" and offboard_attitude:
            hb = hb._replace(base_mode=hb.base_mode | Mav.STABILIZE_ENABLED)
        return hb

    _MAIN_NAMES = {v: k for k, v in PX4_MAIN.items()}
    _SUB_NAMES = {v: k for k, v in PX4_SUB_AUTO.items()}

    def mode_from_do_set_mode(self, params) -> str | None:
        base, main, sub = _uint8(params[0]), _uint8(params[1]), _uint8(params[2])
        if base is None:
            return None
        if not base & Mav.CUSTOM_MODE_ENABLED:
            return self._from_base_mode(base)
        return self._from_main_sub(main, sub)

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> str | None:
        """PX4's mavlink_receiver turns SET_MODE into DO_SET_MODE(base, custom main, custom sub)."""
        custom_mode = int(custom_mode)
        return self.mode_from_do_set_mode((float(base_mode & 0xFF), float((custom_mode >> 16) & 0xFF),
                                           float((custom_mode >> 24) & 0xFF)))

    def _from_main_sub(self, main, sub) -> str | None:
        name = self._MAIN_NAMES.get(main)
        if name is None:
            return None
        if name != "AUTO":
            return name
        if not sub:
            return "AUTO.MISSION"               # Commander.cpp: AUTO without a sub mode -> mission
        sub_name = self._SUB_NAMES.get(sub)
        if sub_name is None or sub_name == "READY":
            return None                          # "Unsupported auto mode" (READY, 7 RTGS (removed), 10 VTOL, ...)
        return "AUTO." + sub_name

    @staticmethod
    def _from_base_mode(base: int) -> str | None:
        if base & Mav.AUTO_ENABLED:
            return "AUTO.MISSION"
        if base & Mav.MANUAL_INPUT_ENABLED:
            if base & Mav.GUIDED_ENABLED:
                return "POSCTL"
            return "STABILIZED" if base & Mav.STABILIZE_ENABLED else "MANUAL"
        return None

    _COMMAND_MODES = {Mav.CMD_NAV_TAKEOFF: "AUTO.TAKEOFF", Mav.CMD_NAV_LAND: "AUTO.LAND",
                      Mav.CMD_NAV_RETURN_TO_LAUNCH: "AUTO.RTL", Mav.CMD_MISSION_START: "AUTO.MISSION",
                      Mav.CMD_DO_REPOSITION: "AUTO.LOITER"}

    def mode_for_command(self, command: int) -> str | None:
        return self._COMMAND_MODES.get(int(command))


# ---------------------------------------------------------------------------------------------------------------
# ArduCopter: custom_mode = mode number (ArduCopter/mode.h Mode::Number); base_mode per GCS_MAVLink_Copter.cpp.
# ---------------------------------------------------------------------------------------------------------------

# base_mode has GUIDED_ENABLED while the horizontal (NE) position controller runs (pos_control->is_active_NE()).
# Measured on ArduCopter 4.7 SITL (docs/vehicle.md): GUIDED, LOITER, LAND, AUTO set it disarmed, armed and flying
# (their ground handling, make_safe_ground_handling, updates the NE controller too); RTL only when flying (81
# disarmed, 217 flying); GUIDED_NOGPS only on the ground (217 armed on the ground, 209 flying: angle control);
# STABILIZE never. The modes not measured follow the code path they share with a measured one.
ARDUCOPTER_NE_ALWAYS = frozenset({"AUTO", "GUIDED", "LOITER", "LAND", "CIRCLE", "POSHOLD", "BRAKE", "AVOID_ADSB",
                                  "FOLLOW", "ZIGZAG", "AUTO_RTL"})
ARDUCOPTER_NE_FLYING = frozenset({"RTL", "SMART_RTL"})
ARDUCOPTER_NE_GROUND = frozenset({"GUIDED_NOGPS"})


class ArduCopterDialect(Dialect):
    """ArduCopter (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_QUADROTOR for a quad frame). DO_SET_MODE: param1 base mode
    with the custom flag, param2 = mode number (GCS_MAVLINK::handle_command_do_set_mode -> _set_mode_common)."""
    name = "ardupilot"
    autopilot = Mav.AUTOPILOT_ARDUPILOTMEGA
    modes = {n: ModeSpec(n, v, Mav.CUSTOM_MODE_ENABLED | Mav.STABILIZE_ENABLED | Mav.MANUAL_INPUT_ENABLED)
             for n, v in ARDUCOPTER_MODE_NUMBERS.items()}
    initial_mode = "STABILIZE"

    def heartbeat(self, mode: str, armed: bool, system_status: int, flying: bool = False,
                  offboard_attitude: bool = False) -> HeartbeatFields:
        hb = super().heartbeat(mode, armed, system_status, flying)
        flying = armed and flying
        if mode in ARDUCOPTER_NE_ALWAYS or (flying and mode in ARDUCOPTER_NE_FLYING) \
                or (not flying and mode in ARDUCOPTER_NE_GROUND):
            hb = hb._replace(base_mode=hb.base_mode | Mav.GUIDED_ENABLED)
        return hb

    def mode_from_do_set_mode(self, params) -> str | None:
        base, number = _uint8(params[0]), params[1]
        if base is None or not base & Mav.CUSTOM_MODE_ENABLED or not math.isfinite(number):
            return None
        return self.mode_name(int(number))


class GenericDialect(Dialect):
    """The plant before dialects: MAV_AUTOPILOT_GENERIC, one mode (custom_mode 0, CUSTOM_MODE_ENABLED)."""
    name = "generic"
    modes = {"NATIVE": ModeSpec("NATIVE", 0, Mav.CUSTOM_MODE_ENABLED)}
    initial_mode = "NATIVE"


DIALECTS = {"px4": Px4Dialect, "ardupilot": ArduCopterDialect, "generic": GenericDialect}


def dialect_for(name: str) -> Dialect:
    """The dialect called `name`; ValueError naming the known ones otherwise."""
    try:
        return DIALECTS[name]()
    except KeyError:
        raise ValueError(f"unknown dialect {name!r} (known: {', '.join(sorted(DIALECTS))})") from None
