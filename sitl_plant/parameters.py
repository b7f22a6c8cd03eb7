"""The autopilot's parameters: definitions, a store with range/type checks, and the MAVLink wire encoding. Pure.

`ParamStore(definitions, encoding)`: `get`, `set(name, value) -> (ok, reason)`, `set_wire(name, wire_float)`,
`index`, `count`, `value_record(name | index) -> ParamValue` (the PARAM_VALUE fields), change listeners
`add_listener(fn(name, old, new))` so the process applies a change at run time. Wire encoding of the float
field (mavlink.io parameter protocol, "Parameter encoding"): `bytewise` (PX4,
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) copies an integer's little-endian bytes into the float's low
bytes, the rest zero; `cast` (ArduPilot, PARAM_ENCODE_C_CAST) sends float(value). REAL32 is itself either way.
Definition tables per dialect (`px4_params`, `ardupilot_params`, `generic_params`) take `extra` definitions
(e.g. sitl_plant.inner_loops.default_params(dialect)) merged by name. Values and sources: docs/autopilot.md.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Callable, NamedTuple

# MAV_PARAM_TYPE (common.xml); 64-bit types do not fit the 32-bit field and are not used.
UINT8, INT8, UINT16, INT16, UINT32, INT32, REAL32 = 1, 2, 3, 4, 5, 6, 9
_INT_FORMAT = {UINT8: "<B", INT8: "<b", UINT16: "<H", INT16: "<h", UINT32: "<I", INT32: "<i"}
_INT_RANGE = {UINT8: (0, 255), INT8: (-128, 127), UINT16: (0, 65535), INT16: (-32768, 32767),
              UINT32: (0, 2**32 - 1), INT32: (-2**31, 2**31 - 1)}
ENCODINGS = ("bytewise", "cast")
NAME_MAX_CHARS = 16
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")      # SIM_WIND_TURB 0..3


@dataclass(frozen=True)
class ParamDef:
    """One parameter: name (<= 16 ASCII characters), MAV_PARAM_TYPE, default, [min, max], read-only."""
    name: str
    param_type: int
    default: float
    min: float = -math.inf
    max: float = math.inf
    read_only: bool = False

    def __post_init__(self):
        if not self.name or len(self.name) > NAME_MAX_CHARS or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r}: 1..{NAME_MAX_CHARS} ASCII characters")
        if self.param_type != REAL32 and self.param_type not in _INT_FORMAT:
            raise ValueError(f"parameter {self.name}: MAV_PARAM_TYPE {self.param_type} not supported")


class ParamValue(NamedTuple):
    """The fields of one PARAM_VALUE: `value` is the wire float (already encoded)."""
    param_id: str
    value: float
    param_type: int
    param_count: int
    param_index: int


def is_integer_type(param_type: int) -> bool:
    return param_type in _INT_FORMAT


def encode_wire(value: float, param_type: int, encoding: str) -> float:
    """The float field for `value`: bytewise puts an integer's bytes in the float's low bytes; cast: float."""
    if encoding == "bytewise" and param_type in _INT_FORMAT:
        raw = struct.pack(_INT_FORMAT[param_type], int(value)).ljust(4, b"\x00")
        return struct.unpack("<f", raw)[0]
    return float(value)


def decode_wire(wire: float, param_type: int, encoding: str) -> float:
    """The value a float field carries (inverse of `encode_wire`); integers come back as integral floats."""
    if encoding == "bytewise" and param_type in _INT_FORMAT:
        fmt = _INT_FORMAT[param_type]
        return float(struct.unpack(fmt, struct.pack("<f", wire)[:struct.calcsize(fmt)])[0])
    return float(wire)


def check_value(d: ParamDef, value) -> str:
    """'' if `value` fits `d` (finite, integral for integer types, in the type's and [min, max] range),
    else the reason."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return f"{d.name}: {value!r} is not a number"
    if not math.isfinite(v):
        return f"{d.name}: {v} is not finite"
    if d.param_type in _INT_FORMAT:
        if v != int(v):
            return f"{d.name}: {v:g} is not an integer"
        lo, hi = _INT_RANGE[d.param_type]
        if not lo <= v <= hi:
            return f"{d.name}: {v:g} outside its type's range {lo}..{hi}"
    if not d.min <= v <= d.max:
        return f"{d.name}: {v:g} outside {d.min:g}..{d.max:g}"
    return ""


class ParamStore:
    """Values of a fixed, ordered set of definitions (the PARAM_VALUE index is the order)."""

    def __init__(self, definitions, encoding: str = "cast"):
        if encoding not in ENCODINGS:
            raise ValueError(f"parameter encoding {encoding!r}: one of {', '.join(ENCODINGS)}")
        self.encoding = encoding
        self._defs = tuple(definitions)
        self._index = {}
        for i, d in enumerate(self._defs):
            if d.name in self._index:
                raise ValueError(f"parameter {d.name} defined twice")
            self._index[d.name] = i
        self._values = {d.name: float(d.default) for d in self._defs}
        self._listeners: list[Callable] = []

    @property
    def count(self) -> int:
        return len(self._defs)

    @property
    def names(self) -> tuple:
        return tuple(d.name for d in self._defs)

    def index(self, name: str) -> int | None:
        return self._index.get(name)

    def definition(self, name: str) -> ParamDef | None:
        i = self._index.get(name)
        return None if i is None else self._defs[i]

    def get(self, name: str) -> float:
        """The value (KeyError for an unknown name)."""
        return self._values[name]

    def add_listener(self, fn: Callable) -> None:
        """fn(name, old, new) after each change (a set to the same value calls nothing)."""
        self._listeners.append(fn)

    def set(self, name: str, value) -> tuple:
        """(True, '') and the value stored, or (False, reason) and nothing changed."""
        d = self.definition(name)
        if d is None:
            return False, f"{name}: no such parameter"
        if d.read_only:
            return False, f"{name}: read-only"
        reason = check_value(d, value)
        if reason:
            return False, reason
        old, new = self._values[name], float(value)
        if new != old:
            self._values[name] = new
            for fn in self._listeners:
                fn(name, old, new)
        return True, ""

    def set_wire(self, name: str, wire: float) -> tuple:
        """PARAM_SET: decode the float field by this store's encoding and the parameter's type, then `set`."""
        d = self.definition(name)
        if d is None:
            return False, f"{name}: no such parameter"
        return self.set(name, decode_wire(wire, d.param_type, self.encoding))

    def wire_value(self, name: str) -> float:
        d = self.definition(name)
        return encode_wire(self._values[name], d.param_type, self.encoding)

    def value_record(self, key) -> ParamValue | None:
        """PARAM_VALUE fields of a parameter by name or index (None if there is no such parameter)."""
        i = key if isinstance(key, int) else self._index.get(key)
        if i is None or not 0 <= i < len(self._defs):
            return None
        d = self._defs[i]
        return ParamValue(d.name, self.wire_value(d.name), d.param_type, len(self._defs), i)

    def records(self) -> list:
        """PARAM_VALUE fields of every parameter in index order (the answer to PARAM_REQUEST_LIST)."""
        return [self.value_record(i) for i in range(len(self._defs))]


# ---------------------------------------------------------------------------------------------------------------
# Definition tables. Merge rule: `extra` definitions replace a same-named base one in place, others append.
# ---------------------------------------------------------------------------------------------------------------

def merge_definitions(base, extra=()) -> tuple:
    """`base` with `extra` merged by name. `extra`: ParamDef items, or a mapping name -> ParamDef | value
    (a bare value becomes a REAL32 parameter with that default and no limits)."""
    if isinstance(extra, Mapping):
        extra = [v if isinstance(v, ParamDef) else ParamDef(k, REAL32, float(v)) for k, v in extra.items()]
    out = list(base)
    pos = {d.name: i for i, d in enumerate(out)}
    for d in extra:
        if d.name in pos:
            out[pos[d.name]] = d
        else:
            pos[d.name] = len(out)
            out.append(d)
    return tuple(out)


def sim_params(wind_speed_m_s: float = 0.0, wind_from_deg: float = 0.0, turbulence: str = "none",
               accel_noise_std_m_s2: float = 0.0, gyro_noise_std_rad_s: float = 0.0) -> tuple:
    """The simulator's run-time settable SIM_* parameters (every dialect), defaults from the plant config.
    SIM_WIND_TURB 0 none, 1 light, 2 moderate, 3 severe; a `custom` config reports 4 (settable 0..3 only)."""
    turb = TURBULENCE_LEVELS.index(turbulence) if turbulence in TURBULENCE_LEVELS else 4
    return (
        ParamDef("SIM_WIND_SPD", REAL32, wind_speed_m_s, 0.0, 50.0),
        ParamDef("SIM_WIND_DIR", REAL32, wind_from_deg, -360.0, 360.0),
        ParamDef("SIM_WIND_TURB", INT32, turb, 0, 3),
        ParamDef("SIM_ACC_NOISE", REAL32, accel_noise_std_m_s2, 0.0, 10.0),
        ParamDef("SIM_GYR_NOISE", REAL32, gyro_noise_std_rad_s, 0.0, 1.0),
    )


def sim_params_from(cfg) -> tuple:
    """`sim_params` with the defaults of a PlantConfig (its wind and imu sections)."""
    w, imu = cfg.wind, cfg.imu
    return sim_params(w.mean_speed_m_s, w.mean_from_deg, w.turbulence, imu.accel_noise_std_m_s2,
                      imu.gyro_noise_std_rad_s)


def generic_params(frame_hz: float, physics_hz: float, controller_sysid: int, sim=(), extra=()) -> tuple:
    """Today's three read-only REAL32 parameters (indices 0..2, unchanged answers), then `sim`, then `extra`."""
    base = (ParamDef("SIM_FRAME_HZ", REAL32, frame_hz, read_only=True),
            ParamDef("SIM_PHYS_HZ", REAL32, physics_hz, read_only=True),
            ParamDef("SIM_CTRL_SYSID", REAL32, controller_sysid, read_only=True))
    return merge_definitions(base + tuple(sim), extra)


# PX4 defaults: PX4-Autopilot parameters.json of ../shared/autopilots/px4-sitl-sih.tgz (commit 289f3203ec).
_PX4 = (
    ParamDef("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0),
    ParamDef("COM_OBL_RC_ACT", INT32, 0, 0, 7),
    ParamDef("COM_RC_IN_MODE", INT32, 3, 0, 4),
    ParamDef("COM_DISARM_LAND", REAL32, 2.0),
    ParamDef("COM_DL_LOSS_T", INT32, 10, 5, 300),
    ParamDef("NAV_DLL_ACT", INT32, 0, 0, 6),
    ParamDef("COM_LOW_BAT_ACT", INT32, 0, 0, 3),
    ParamDef("MPC_THR_HOVER", REAL32, 0.5, 0.1, 0.8),
    ParamDef("MPC_LAND_SPEED", REAL32, 0.7, 0.6),
    ParamDef("MPC_TKO_SPEED", REAL32, 1.5, 1.0, 5.0),
    ParamDef("MPC_XY_CRUISE", REAL32, 5.0, 3.0, 20.0),
    ParamDef("MPC_XY_VEL_MAX", REAL32, 12.0, 0.0, 20.0),
    ParamDef("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0),
    ParamDef("MPC_Z_VEL_MAX_DN", REAL32, 1.5, 0.5, 4.0),
    ParamDef("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0),
    ParamDef("NAV_ACC_RAD", REAL32, 10.0, 0.05, 200.0),
    ParamDef("RTL_RETURN_ALT", REAL32, 60.0, 0.0),
    ParamDef("RTL_DESCEND_ALT", REAL32, 30.0, 0.0),
    ParamDef("GF_ACTION", INT32, 2, 0, 5),
    ParamDef("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0),
    ParamDef("GF_MAX_VER_DIST", REAL32, 0.0, 0.0, 10000.0),
    ParamDef("BAT1_N_CELLS", INT32, 0, 0, 16),
    ParamDef("BAT1_CAPACITY", REAL32, -1.0, -1.0, 100000.0),
    ParamDef("BAT1_V_CHARGED", REAL32, 4.05),
    ParamDef("BAT1_V_EMPTY", REAL32, 3.6),
    ParamDef("BAT_LOW_THR", REAL32, 0.15, 0.12, 0.5),
    ParamDef("BAT_CRIT_THR", REAL32, 0.07, 0.05, 0.5),
    ParamDef("BAT_EMERGEN_THR", REAL32, 0.05, 0.03, 0.5),
    # read by the commander (sitl_plant.commander.PX4_PARAMS; PX4 defaults, docs/vehicle.md)
    ParamDef("COM_DISARM_PRFLT", REAL32, 10.0),
    ParamDef("MPC_Z_V_AUTO_DN", REAL32, 1.5, 0.5, 4.0),
    ParamDef("MPC_LAND_ALT1", REAL32, 10.0, 0.0, 122.0),
    ParamDef("MPC_LAND_ALT2", REAL32, 5.0, 0.0, 122.0),
    ParamDef("RTL_CONE_ANG", INT32, 45, 0, 90),
    ParamDef("RTL_LAND_DELAY", REAL32, 0.0, -1.0, 300.0),
)

# ArduCopter defaults: ArduCopter 4.7.0-dev source (Parameters.cpp, AP_Motors, AC_WPNav, AC_Fence,
# AP_BattMonitor), with the SITL overrides of its copter.parm (MOT_THST_HOVER 0.39, FENCE_RADIUS 150,
# BATT_MONITOR 4). Integer widths as the firmware's AP_Int8/16/32.
_ARDUCOPTER = (
    ParamDef("GUID_OPTIONS", INT32, 0, 0, 2**31 - 1),
    ParamDef("GUID_TIMEOUT", REAL32, 3.0, 0.1, 5.0),
    ParamDef("FS_GCS_ENABLE", INT8, 0, 0, 7),
    ParamDef("FS_GCS_TIMEOUT", REAL32, 5.0, 2.0, 120.0),
    ParamDef("FS_OPTIONS", INT32, 16, 0, 2**31 - 1),
    ParamDef("FS_THR_ENABLE", INT8, 1, 0, 7),
    ParamDef("MOT_THST_HOVER", REAL32, 0.39, 0.2, 0.8),
    ParamDef("RTL_ALT", INT32, 1500, 30, 300000),          # cm
    ParamDef("LAND_SPEED", INT16, 50, 30, 200),            # cm/s
    ParamDef("PILOT_TKOFF_ALT", REAL32, 0.0, 0.0, 1000.0),  # cm
    ParamDef("WPNAV_SPEED", REAL32, 1000.0, 10.0, 2000.0),  # cm/s
    ParamDef("WPNAV_RADIUS", REAL32, 200.0, 5.0, 1000.0),   # cm
    ParamDef("WPNAV_SPEED_UP", REAL32, 250.0, 10.0, 1000.0),
    ParamDef("WPNAV_SPEED_DN", REAL32, 150.0, 10.0, 500.0),
    ParamDef("FENCE_ENABLE", INT8, 0, 0, 1),
    ParamDef("FENCE_TYPE", INT8, 7, 0, 15),
    ParamDef("FENCE_ACTION", INT8, 1, 0, 7),
    ParamDef("FENCE_ALT_MAX", REAL32, 100.0, 10.0, 1000.0),
    ParamDef("FENCE_RADIUS", REAL32, 150.0, 30.0, 10000.0),
    ParamDef("FENCE_MARGIN", REAL32, 2.0, 1.0, 10.0),
    ParamDef("BATT_MONITOR", INT8, 4, 0, 50),
    ParamDef("BATT_CAPACITY", INT32, 3300, 0, 2**31 - 1),   # mAh
    ParamDef("BATT_LOW_VOLT", REAL32, 10.5, 0.0, 100.0),
    ParamDef("BATT_CRT_VOLT", REAL32, 0.0, 0.0, 100.0),
    ParamDef("BATT_FS_LOW_ACT", INT8, 0, 0, 7),
    ParamDef("BATT_FS_CRT_ACT", INT8, 0, 0, 7),
    # read by the commander (sitl_plant.commander.ARDUPILOT_PARAMS; ArduCopter defaults, docs/vehicle.md)
    ParamDef("DISARM_DELAY", INT16, 10, 0, 127),              # s
    ParamDef("PILOT_SPEED_UP", INT16, 250, 50, 500),          # cm/s
    ParamDef("LAND_ALT_LOW", INT16, 1000, 100, 10000),        # cm
    ParamDef("RTL_LOIT_TIME", INT32, 5000, 0, 60000),         # ms
    ParamDef("BATT_LOW_TIMER", INT8, 10, 0, 120),             # s
)


def px4_params(sim=(), extra=()) -> tuple:
    """PX4's parameters (issue 9's subset), then `sim`, then `extra` (e.g. the inner-loop gains)."""
    return merge_definitions(_PX4 + tuple(sim), extra)


def ardupilot_params(sim=(), extra=()) -> tuple:
    """ArduCopter's parameters (issue 9's subset), then `sim`, then `extra`."""
    return merge_definitions(_ARDUCOPTER + tuple(sim), extra)


ENCODING_OF_DIALECT = {"px4": "bytewise", "ardupilot": "cast", "generic": "cast"}
