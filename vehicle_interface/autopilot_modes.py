"""Flight-mode numbers of the two autopilots as HEARTBEAT custom_mode carries them. Pure; shared by the plant's
dialects (which play the firmware) and the controller's autopilot links (which command it).

PX4: custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h); names "POSCTL", "OFFBOARD",
"AUTO.LOITER", ... ArduCopter: custom_mode = the mode number (ArduCopter/mode.h Mode::Number).
"""
from __future__ import annotations

PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_SUB_AUTO = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "FOLLOW_TARGET": 8,
                "PRECLAND": 9}
ARDUCOPTER_MODE_NUMBERS = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
    "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18,
    "AVOID_ADSB": 19, "GUIDED_NOGPS": 20, "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23, "ZIGZAG": 24,
    "SYSTEMID": 25, "AUTOROTATE": 26, "AUTO_RTL": 27, "TURTLE": 28,
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """'OFFBOARD', 'AUTO.LOITER', ...; an unknown number as 'PX4 main M sub S'."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = next((k for k, v in PX4_MAIN.items() if v == main), None)
    if name == "AUTO":
        sub_name = next((k for k, v in PX4_SUB_AUTO.items() if v == sub), None)
        if sub_name is not None:
            return "AUTO." + sub_name
    elif name is not None:
        return name
    return f"PX4 main {main} sub {sub}"


def px4_mode_number(name: str) -> tuple:
    """(main, sub) of a PX4 mode name ('AUTO.LAND' -> (4, 6)); KeyError if it is none."""
    main, _, sub = name.partition(".")
    return PX4_MAIN[main], PX4_SUB_AUTO[sub] if sub else 0


def arducopter_mode_name(custom_mode: int) -> str:
    return next((k for k, v in ARDUCOPTER_MODE_NUMBERS.items() if v == custom_mode), f"mode {custom_mode}")
