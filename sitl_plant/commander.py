"""The vehicle's commander: arming, modes, commands, offboard rules and failsafes per dialect. Pure (no IO).

`Commander(dialect, params, vehicle_params, home, fence)`; per frame `update(t_us, est, landed, offboard_input)`
returns the target for the inner loops (RateTarget, AttitudeTarget, VelocityTarget, PositionTarget,
ClimbRateAttitudeTarget), MOTORS_OFF (disarmed: zero thrust and torques) or NATIVE (generic dialect: today's
SET_ACTUATOR_CONTROL_TARGET thrust/torque path). Per command `on_command(cmd, t_us)` -> (MAV_RESULT, [(severity,
text)]) or None if the command is not the commander's (the link answers it); `on_set_mode(base_mode,
custom_mode, t_us)` for the SET_MODE message. STATUSTEXTs raised inside `update` (failsafes, takeoff/landing
detected, auto disarm) wait in `take_texts()`. Telemetry state: `armed`, `mode`, `heartbeat()`, `landed_state`,
`system_status`, `failsafe`.

`est`: the autopilot's estimate, NED / body FRD (fields pos_ned_m, vel_ned_m_s, q_wxyz, as
vehicle_interface.telemetry.TelemetryFrame); `landed`: the ground model's landed flag (PlantSim.landed);
`offboard_input`: the newest offboard setpoint decoded since the last frame (SetAttitudeTarget or
SetPositionTargetLocal), or None. `params`: anything with `get(name) -> float` (sitl_plant.parameters.ParamStore); the
names read are PX4_PARAMS / ARDUPILOT_PARAMS. Rules, texts and their sources: docs/vehicle.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from .dialects import Dialect, Mav
from .inner_loops import (AttitudeTarget, ClimbRateAttitudeTarget, PositionTarget, RateTarget,  # noqa: F401
                          VelocityTarget)

NATIVE = "native"
MOTORS_OFF = "motors_off"
FORCE_MAGIC = 21196          # COMPONENT_ARM_DISARM param2: forced (both firmwares)


# -- offboard setpoints as decoded from the wire: sitl_plant.codec's decoders make these records ----------------

class SetAttitudeTarget(NamedTuple):
    """SET_ATTITUDE_TARGET: q_wxyz body FRD -> NED, body rates FRD (rad/s), thrust 0..1 (thrust_body_frd_01 None
    when the message has no thrust_body); type_mask bits 1|2|4 ignore body roll/pitch/yaw rate, 64 thrust, 128
    attitude. sysid/compid: the sender; raw: the message's bytes (for the tlog)."""
    type_mask: int
    q_wxyz: tuple
    body_rate_frd_rad_s: tuple
    thrust_01: float
    sysid: int = 0
    compid: int = 0
    time_boot_ms: int = 0
    target_system: int = 0
    target_component: int = 0
    thrust_body_frd_01: tuple | None = None
    raw: bytes = b""

    @property
    def rates_ignored(self) -> bool:
        return self.type_mask & ATT_IGNORE_RATES == ATT_IGNORE_RATES

    @property
    def attitude_ignored(self) -> bool:
        return bool(self.type_mask & ATT_IGNORE_ATTITUDE)

    @property
    def thrust_ignored(self) -> bool:
        return bool(self.type_mask & ATT_IGNORE_THRUST)


class SetPositionTargetLocal(NamedTuple):
    """SET_POSITION_TARGET_LOCAL_NED in `frame` (MAV_FRAME, 1 = LOCAL_NED): type_mask bits 1|2|4 ignore x/y/z
    position, 8|16|32 velocity, 64|128|256 acceleration, 1024 yaw, 2048 yaw rate."""
    type_mask: int
    pos_ned_m: tuple
    vel_ned_m_s: tuple
    yaw_rad: float
    yaw_rate_rad_s: float
    frame: int = 1
    acc_ned_m_s2: tuple = (math.nan, math.nan, math.nan)
    sysid: int = 0
    compid: int = 0
    time_boot_ms: int = 0
    target_system: int = 0
    target_component: int = 0
    raw: bytes = b""

    @property
    def pos_ignored(self) -> bool:
        return self.type_mask & POS_IGNORE_POSITION == POS_IGNORE_POSITION

    @property
    def vel_ignored(self) -> bool:
        return self.type_mask & POS_IGNORE_VELOCITY == POS_IGNORE_VELOCITY

    @property
    def acc_ignored(self) -> bool:
        return self.type_mask & POS_IGNORE_ACCELERATION == POS_IGNORE_ACCELERATION

    @property
    def yaw_ignored(self) -> bool:
        return bool(self.type_mask & POS_IGNORE_YAW)

    @property
    def yaw_rate_ignored(self) -> bool:
        return bool(self.type_mask & POS_IGNORE_YAW_RATE)


ATT_IGNORE_RATES = 1 | 2 | 4
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128
POS_IGNORE_POSITION = 1 | 2 | 4
POS_IGNORE_VELOCITY = 8 | 16 | 32
POS_IGNORE_YAW = 1024
POS_IGNORE_YAW_RATE = 2048
POS_IGNORE_ACCELERATION = 64 | 128 | 256


@dataclass(frozen=True)
class Home:
    """Home: local NED position (m) and AMSL altitude (m) of the NED origin (PX4's NAV_TAKEOFF param7 is AMSL)."""
    pos_ned_m: tuple = (0.0, 0.0, 0.0)
    origin_alt_amsl_m: float = 0.0


@dataclass(frozen=True)
class GeofenceBox:
    """Allowed box relative to home: north/east limits (m) and the maximum height above home (m)."""
    north_m: tuple = (-100.0, 100.0)
    east_m: tuple = (-100.0, 100.0)
    max_height_m: float = 50.0

    def contains(self, pos_ned_m, home_ned_m) -> bool:
        n, e = pos_ned_m[0] - home_ned_m[0], pos_ned_m[1] - home_ned_m[1]
        h = home_ned_m[2] - pos_ned_m[2]
        return (self.north_m[0] <= n <= self.north_m[1] and self.east_m[0] <= e <= self.east_m[1]
                and h <= self.max_height_m)


PX4_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT", "MIS_TAKEOFF_ALT",
              "MPC_TKO_SPEED", "MPC_LAND_SPEED", "MPC_Z_V_AUTO_DN", "MPC_LAND_ALT1", "MPC_LAND_ALT2",
              "MPC_XY_CRUISE", "RTL_RETURN_ALT", "RTL_CONE_ANG", "RTL_LAND_DELAY", "GF_ACTION")
ARDUPILOT_PARAMS = ("GUID_OPTIONS", "GUID_TIMEOUT", "DISARM_DELAY", "PILOT_SPEED_UP", "LAND_SPEED",
                    "LAND_ALT_LOW", "WPNAV_SPEED_DN", "WPNAV_SPEED", "RTL_ALT", "RTL_LOIT_TIME", "FENCE_ACTION")
PX4_BATTERY_PARAMS = ("BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR", "COM_LOW_BAT_ACT")
ARDUPILOT_BATTERY_PARAMS = ("BATT_LOW_VOLT", "BATT_CRT_VOLT", "BATT_LOW_TIMER", "BATT_FS_LOW_ACT",
                            "BATT_FS_CRT_ACT")

# Time the land detector needs to call a touchdown "landed" (PX4 LNDMC_TRIG_TIME 1 s; ArduCopter
# LAND_DETECTOR_TRIGGER_SEC 1 s).
LAND_DETECT_S = 1.0
STREAM_MAX_GAP_S = 0.5       # offboard setpoints at >= 2 Hz ...
STREAM_MIN_LENGTH_S = 1.0    # ... for more than 1 s before PX4 accepts OFFBOARD

PX4_ARMABLE_WITHOUT_RC = frozenset({"POSCTL", "ALTCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER",
                                    "AUTO.MISSION", "AUTO.RTL", "AUTO.LAND", "AUTO.PRECLAND",
                                    "AUTO.FOLLOW_TARGET"})
# PX4 UserModeIntention: after a disarm the vehicle returns to the last mode the user chose that is not one of these
PX4_NOT_KEPT_AFTER_DISARM = frozenset({"AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL", "AUTO.PRECLAND"})
PX4_ARMING_DENIED = "Arming denied: Resolve system health failures first\t"
ARDUCOPTER_ARMABLE = frozenset({"STABILIZE", "ACRO", "ALT_HOLD", "GUIDED", "GUIDED_NOGPS", "LOITER", "POSHOLD",
                                "DRIFT", "SPORT", "FLOWHOLD", "THROW", "ZIGZAG", "SYSTEMID"})
ARDUCOPTER_GUIDED = frozenset({"GUIDED", "GUIDED_NOGPS"})
ARDUCOPTER_USER_TAKEOFF = frozenset({"GUIDED", "LOITER", "ALT_HOLD", "POSHOLD", "SPORT", "FLOWHOLD", "ZIGZAG"})


def _finite(v) -> bool:
    return all(math.isfinite(x) for x in v)


def _level_q(q_wxyz) -> tuple:
    """The attitude with the same heading, level (roll = pitch = 0)."""
    yaw = _yaw(q_wxyz)
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _yaw(q_wxyz) -> float:
    w, x, y, z = q_wxyz
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _step_towards(a: tuple, b: tuple, max_step: float) -> tuple:
    """a moved towards b by at most max_step (Euclidean)."""
    d = [bi - ai for ai, bi in zip(a, b)]
    n = math.sqrt(sum(x * x for x in d))
    if n <= max_step or n == 0.0:
        return tuple(b)
    k = max_step / n
    return tuple(ai + k * di for ai, di in zip(a, d))


class Commander:
    """The vehicle's state machine for one dialect (see the module docstring for the interface)."""

    def __init__(self, dialect: Dialect, params, vehicle_params=None, home: Home = Home(),
                 fence: GeofenceBox | None = None, mission=None, armed: bool = False, battery=None):
        self.dialect = dialect
        self.params = params
        self.vehicle_params = vehicle_params
        self.home = home
        self.fence = fence
        self.mission = mission          # MissionRunner-like: .available, .start(t_us), .step(est, t_us)
        self.battery = battery          # sitl_plant.battery.Battery, stepped here, or None (not modelled)
        self._battery_level = 0         # 0 ok, 1 low, 2 critical, 3 emergency (PX4 battery_warning)
        self._battery_below_us: dict = {}
        self.generic = dialect.name == "generic"
        self.px4 = dialect.name == "px4"
        self.armed = armed
        self.mode = dialect.initial_mode
        self._mode_after_disarm = self.mode
        self._offboard_attitude = False           # PX4: the offboard stream engages attitude control
        self.failsafe: str | None = None        # cause of an active failsafe ("offboard", "fence", ...)
        self._resume_mode: str | None = None    # PX4 fallback failsafes give the mode back when the cause clears
        self._texts: list = []
        self._events: list = []
        self._landed = True
        self._landed_since_us: int | None = 0
        self._land_detected_us = 0
        self._armed_us = 0
        self._took_off = False
        self._last_us: int | None = None
        self._est = None
        self._sp_first_us: int | None = None
        self._sp_last_us: int | None = None
        self._sp = None
        self._sp_target = None
        self._hold = None                 # PositionTarget of the current hold / trajectory
        self._phase = ""                  # takeoff / rtl phase
        self._phase_until_us = 0
        self._goal_down_m = 0.0

    # -- parameters and texts ---------------------------------------------------------------------------------

    def p(self, name: str) -> float:
        return float(self.params.get(name))

    def _say(self, severity: int, text: str):
        self._texts.append((severity, text))

    def take_texts(self) -> list:
        """The (severity, text) STATUSTEXTs raised since the last call."""
        texts, self._texts = self._texts, []
        return texts

    def take_events(self) -> list:
        """The mission runner's events (MISSION_CURRENT, MISSION_ITEM_REACHED, ...) since the last call."""
        events, self._events = self._events, []
        return events

    # -- telemetry state ------------------------------------------------------------------------------------

    @property
    def landed(self) -> bool:
        """The land detector's verdict (the ground model's landed flag held LAND_DETECT_S)."""
        return self._landed

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE (PX4 mavlink EXTENDED_SYS_STATE stream; ArduCopter
        GCS_MAVLINK_Copter::landed_state)."""
        if self._landed:
            return Mav.LANDED_ON_GROUND
        if self.mode in ("AUTO.TAKEOFF",) or self._phase == "takeoff":
            return Mav.LANDED_TAKEOFF
        if self.mode in ("AUTO.LAND", "LAND", "AUTO.PRECLAND") or self._phase == "land":
            return Mav.LANDED_LANDING
        return Mav.LANDED_IN_AIR

    @property
    def system_status(self) -> int:
        """MAV_STATE: PX4 ACTIVE armed, CRITICAL armed in a failsafe, disarmed STANDBY if it could arm in this mode
        else UNINIT; ArduCopter CRITICAL in a
        failsafe of any_failsafe_triggered() (battery here; a fence breach is not one), STANDBY while land_complete
        (armed or not), else ACTIVE; generic as before (ACTIVE armed, else STANDBY)."""
        if self.px4:
            if self.armed:
                return Mav.STATE_CRITICAL if self.failsafe is not None else Mav.STATE_ACTIVE
            ok = self.arming_failure(self._last_us or 0) is None
            return Mav.STATE_STANDBY if ok else Mav.STATE_UNINIT      # measured: UNINIT while arming would fail
        if self.dialect.name == "ardupilot":
            if self.failsafe == "battery":
                return Mav.STATE_CRITICAL
            return Mav.STATE_STANDBY if self._landed else Mav.STATE_ACTIVE
        return Mav.STATE_ACTIVE if self.armed else Mav.STATE_STANDBY

    def heartbeat(self):
        return self.dialect.heartbeat(self.mode, self.armed, self.system_status, flying=not self._landed,
                                      offboard_attitude=self._offboard_attitude)

    # -- offboard stream ------------------------------------------------------------------------------------

    def _note_setpoint(self, sp, t_us: int):
        if self._sp_last_us is None or (t_us - self._sp_last_us) > STREAM_MAX_GAP_S * 1e6:
            self._sp_first_us = t_us
        self._sp_last_us = t_us
        self._sp = sp
        # PX4 mavlink_receiver: attitude (not ignored), velocity or position setpoints engage attitude control
        self._offboard_attitude = not (isinstance(sp, SetAttitudeTarget) and sp.type_mask & ATT_IGNORE_ATTITUDE)

    def offboard_available(self, t_us: int) -> bool:
        """Setpoints stream at >= 2 Hz (no gap over 0.5 s) for more than 1 s, the newest under 0.5 s old."""
        if self._sp_last_us is None:
            return False
        fresh = t_us - self._sp_last_us <= STREAM_MAX_GAP_S * 1e6
        return fresh and (self._sp_last_us - self._sp_first_us) > STREAM_MIN_LENGTH_S * 1e6

    def _offboard_lost(self, t_us: int, timeout_s: float) -> bool:
        return self._sp_last_us is None or (t_us - self._sp_last_us) > timeout_s * 1e6

    # -- commands ---------------------------------------------------------------------------------------------

    def on_command(self, cmd, t_us: int):
        """(MAV_RESULT, [(severity, text)]) for a COMMAND_LONG/INT record (.command, .params), or None if the
        commander does not handle it."""
        c, prm = int(cmd.command), tuple(cmd.params)
        if c == Mav.CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(prm, t_us)
        if self.generic:
            return None
        if c == Mav.CMD_DO_SET_MODE:
            mode = self.dialect.mode_from_do_set_mode(prm)
            return self._unknown_mode(prm) if mode is None else self.request_mode(mode, t_us)
        if c in self._MODE_COMMANDS:
            return self._mode_command(c, t_us)
        handler = {Mav.CMD_NAV_TAKEOFF: self._takeoff, Mav.CMD_MISSION_START: self._mission_start,
                   Mav.CMD_DO_REPOSITION: self._reposition}.get(c)
        return None if handler is None else handler(prm, t_us)

    def on_set_mode(self, base_mode: int, custom_mode: int, t_us: int):
        """SET_MODE message: (MAV_RESULT, texts) as for DO_SET_MODE (ArduPilot acks with command 11, PX4 with
        176)."""
        if self.generic:
            return Mav.RESULT_UNSUPPORTED, []
        mode = self.dialect.mode_from_set_mode(base_mode, custom_mode)
        if mode is None:
            return self._unknown_mode((float(base_mode), float(custom_mode), 0.0))
        return self.request_mode(mode, t_us)

    def _unknown_mode(self, prm):
        if self.px4:
            return Mav.RESULT_TEMPORARILY_REJECTED, [(Mav.SEVERITY_CRITICAL, "Unsupported auto mode\t")]
        number = int(prm[1]) if math.isfinite(prm[1]) else -1
        return Mav.RESULT_FAILED, [(Mav.SEVERITY_WARNING, f"No such mode {number}")]

    # arming ---------------------------------------------------------------------------------------------------

    def _arm_disarm(self, prm, t_us):
        action = round(prm[0]) if math.isfinite(prm[0]) else -1
        forced = math.isfinite(prm[1]) and round(prm[1]) == FORCE_MAGIC
        if self.generic:
            self._set_armed(prm[0] >= 0.5, t_us)    # as before dialects: accepted, no checks
            return Mav.RESULT_ACCEPTED, []
        if action == 1:
            return self._arm(t_us, forced)
        if action == 0:
            return self._disarm(t_us, forced)
        if self.px4:
            return Mav.RESULT_UNSUPPORTED, [(Mav.SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {prm[0]:.3f}")]
        return Mav.RESULT_UNSUPPORTED, []

    def arming_failure(self, t_us: int) -> str | None:
        """The pre-arm check that fails in the current state, as the firmware words it, or None."""
        if not self._landed:                   # the simulator's rule (issue 9): arm on the ground only
            return "Vehicle not landed" if self.px4 else "Arm: Vehicle not landed"
        if self.px4:                           # the health checks' texts; PX4 reports them as EVENTs only
            if self.mode == "OFFBOARD" and not self.offboard_available(t_us):
                return "No offboard signal"
            if self.mode == "AUTO.MISSION" and not self._mission_available():
                return "No valid mission available"
            if self.mode not in PX4_ARMABLE_WITHOUT_RC:
                return "No manual control input"
            return None
        if self.mode == "AUTO" and not self._mission_available():
            return "Arm: Mode requires mission"
        if self.mode not in ARDUCOPTER_ARMABLE:
            return f"Arm: {self.mode} mode not armable"
        return None

    def _arm(self, t_us, forced):
        if self.armed:
            return Mav.RESULT_ACCEPTED, []
        failure = None if forced else self.arming_failure(t_us)
        if failure is not None:
            if self.px4:
                return Mav.RESULT_TEMPORARILY_REJECTED, [(Mav.SEVERITY_CRITICAL, PX4_ARMING_DENIED)]
            texts = [(Mav.SEVERITY_CRITICAL, failure)]
            if failure == "Arm: Mode requires mission":          # measured: both lines, in this order
                texts.append((Mav.SEVERITY_CRITICAL, "PreArm: Mode requires mission"))
            return Mav.RESULT_FAILED, texts
        self._set_armed(True, t_us)
        if self.px4:
            return Mav.RESULT_ACCEPTED, [(Mav.SEVERITY_INFO, "Armed by external command\t")]
        return Mav.RESULT_ACCEPTED, [(Mav.SEVERITY_INFO, "Arming motors")]

    def _disarm(self, t_us, forced):
        if not self.armed:
            return Mav.RESULT_ACCEPTED, []
        if not forced and not self._landed:
            if self.px4:
                return Mav.RESULT_TEMPORARILY_REJECTED, [(Mav.SEVERITY_CRITICAL, "Disarming denied: not landed\t")]
            return Mav.RESULT_FAILED, []
        self._set_armed(False, t_us)
        if self.px4:
            return Mav.RESULT_ACCEPTED, [(Mav.SEVERITY_INFO, "Disarmed by external command\t")]
        return Mav.RESULT_ACCEPTED, [(Mav.SEVERITY_INFO, "Disarming motors")]

    def _set_armed(self, armed: bool, t_us: int):
        self.armed = armed
        self._armed_us = t_us
        self._took_off = False
        if not armed:
            self.failsafe = None
            self._resume_mode = None
            self._phase = ""
            if self.px4 and self.mode != self._mode_after_disarm:
                self.mode = self._mode_after_disarm        # UserModeIntention::onDisarm
                self._hold = None
        else:
            self._hold = None

    # modes ----------------------------------------------------------------------------------------------------

    def request_mode(self, mode: str, t_us: int):
        """A mode change asked for by a GCS or the companion: (MAV_RESULT, texts) as the firmware answers."""
        if self.px4:
            return self._px4_request(mode, t_us)
        return self._ardu_request(mode, t_us)

    def _px4_request(self, mode, t_us):
        # PX4 UserModeIntention: any mode while disarmed (arming then checks it); armed, only a mode that can run.
        # (printRejectMode's "Switching to ... is currently not available" goes only to Mission Planner, comp 190)
        if self.armed and not self._px4_mode_can_run(mode, t_us):
            return Mav.RESULT_TEMPORARILY_REJECTED, []
        self._enter(mode, t_us)
        if mode not in PX4_NOT_KEPT_AFTER_DISARM:
            self._mode_after_disarm = mode
        return Mav.RESULT_ACCEPTED, []

    def _px4_mode_can_run(self, mode, t_us) -> bool:
        if mode == "OFFBOARD":
            return self.offboard_available(t_us)
        if mode == "AUTO.MISSION":
            return self._mission_available()
        return mode in PX4_ARMABLE_WITHOUT_RC

    def _ardu_request(self, mode, t_us):
        # Copter::set_mode: disarmed, any mode (ignore_checks; arming checks it); armed, ModeAuto::init needs a
        # mission.
        if mode == "AUTO" and self.armed and not self._mission_available():
            return Mav.RESULT_FAILED, [(Mav.SEVERITY_WARNING, "Mode change to AUTO failed: init failed")]
        self._enter(mode, t_us)
        return Mav.RESULT_ACCEPTED, []

    def _enter(self, mode: str, t_us: int):
        """Switch to `mode` now; a user mode change clears a latched failsafe."""
        if mode != self.mode:
            self._phase = ""
            self._hold = None
        self.mode = mode
        self.failsafe = None
        self._resume_mode = None
        if mode in ("AUTO.MISSION", "AUTO") and self.mission is not None:
            self.mission.start(t_us)
        if mode in ("AUTO.RTL", "RTL"):
            self._phase = "climb"
        if mode == "AUTO.TAKEOFF":
            self._goal_down_m = self.home.pos_ned_m[2] - self.p("MIS_TAKEOFF_ALT")

    def _mission_available(self) -> bool:
        return self.mission is not None and bool(self.mission.available)

    # flight commands ------------------------------------------------------------------------------------------

    def _takeoff(self, prm, t_us):
        if self.px4:
            # measured: accepted on the ground and in the air (a new climb from where it is)
            alt_amsl = prm[6]
            self._enter("AUTO.TAKEOFF", t_us)
            self._hold = None
            if math.isfinite(alt_amsl):
                self._goal_down_m = -(alt_amsl - self.home.origin_alt_amsl_m)
                return Mav.RESULT_ACCEPTED, []
            return Mav.RESULT_ACCEPTED, [
                (Mav.SEVERITY_INFO, f"Using default takeoff altitude: {self.p('MIS_TAKEOFF_ALT'):.1f} m\t")]
        # ArduCopter Mode::do_user_takeoff: armed, landed, a mode with user takeoff, above the current height.
        height = prm[6]
        est_down = self._est.pos_ned_m[2] if self._est is not None else self.home.pos_ned_m[2]
        ok = (self.armed and self._landed and self.mode in ARDUCOPTER_USER_TAKEOFF and math.isfinite(height)
              and self.home.pos_ned_m[2] - height < est_down)
        if not ok:
            return Mav.RESULT_FAILED, []
        self._phase = "takeoff"
        self._goal_down_m = self.home.pos_ned_m[2] - height
        self._hold = None
        return Mav.RESULT_ACCEPTED, []

    # NAV_LAND / NAV_RETURN_TO_LAUNCH: (PX4 mode, PX4's INFO text, ArduCopter mode); both always accepted
    _MODE_COMMANDS = {Mav.CMD_NAV_LAND: ("AUTO.LAND", "Landing at current position\t", "LAND"),
                      Mav.CMD_NAV_RETURN_TO_LAUNCH: ("AUTO.RTL", "Returning to launch\t", "RTL")}

    def _mode_command(self, command, t_us):
        px4_mode, px4_text, ardu_mode = self._MODE_COMMANDS[command]
        self._enter(px4_mode if self.px4 else ardu_mode, t_us)
        return Mav.RESULT_ACCEPTED, [(Mav.SEVERITY_INFO, px4_text)] if self.px4 else []

    def _mission_start(self, prm, t_us):
        if not self._mission_available():
            if self.px4:
                return Mav.RESULT_DENIED, [(Mav.SEVERITY_CRITICAL, "Mission start denied! No valid mission\t")]
            return Mav.RESULT_FAILED, [(Mav.SEVERITY_WARNING, "Mode change to AUTO failed: init failed")]
        self._enter("AUTO.MISSION" if self.px4 else "AUTO", t_us)
        self._mode_after_disarm = "AUTO.MISSION" if self.px4 else self._mode_after_disarm
        if self.px4 and not self.armed:
            result, texts = self._arm(t_us, False)       # PX4 MISSION_START arms too
            return result, texts
        return Mav.RESULT_ACCEPTED, []

    def _reposition(self, prm, t_us):
        if not self.px4:
            return None
        if not (math.isfinite(prm[1]) and int(prm[1]) & 1):
            return Mav.RESULT_UNSUPPORTED, []
        return self._px4_request("AUTO.LOITER", t_us)

    # -- the frame step ---------------------------------------------------------------------------------------

    def update(self, t_us: int, est, landed: bool, offboard_input=None):
        """The target of this frame (see the module docstring)."""
        dt_s = 0.0 if self._last_us is None else max(0.0, (t_us - self._last_us) * 1e-6)
        self._last_us = t_us
        self._est = est
        if offboard_input is not None:
            self._note_setpoint(offboard_input, t_us)
        self._track_landing(t_us, landed)
        if self.battery is not None:
            self.battery.step(dt_s, self.armed)
        if self.generic:
            return NATIVE if self.armed else MOTORS_OFF
        self._auto_disarm(t_us)
        if self.armed:
            self._check_failsafes(t_us)
        if not self.armed:
            return MOTORS_OFF
        return self._mode_target(t_us, est, dt_s)

    def _track_landing(self, t_us, landed):
        """The land detector: airborne at once when the ground model says so, landed LAND_DETECT_S after."""
        if landed:
            if self._landed_since_us is None:
                self._landed_since_us = t_us
            if not self._landed and t_us - self._landed_since_us >= LAND_DETECT_S * 1e6:
                self._landed = True
                self._land_detected_us = t_us
                if self.px4 and self.armed:
                    self._say(Mav.SEVERITY_INFO, "Landing detected\t")
            return
        self._landed_since_us = None
        if self._landed:
            self._landed = False
            if self.armed:
                self._took_off = True
                if self.px4:
                    self._say(Mav.SEVERITY_INFO, "Takeoff detected\t")

    def _auto_disarm(self, t_us):
        """PX4: COM_DISARM_LAND s after the land detector (COM_DISARM_PRFLT s after arming without a takeoff);
        ArduCopter: at land_complete in LAND/RTL, else DISARM_DELAY s landed (Copter::auto_disarm_check)."""
        if not self.armed or not self._landed:
            return
        landed_s = (t_us - max(self._land_detected_us, self._armed_us)) * 1e-6
        if self.px4:
            if self._took_off and landed_s >= self.p("COM_DISARM_LAND") > 0:
                self._set_armed(False, t_us)
                self._say(Mav.SEVERITY_INFO, "Disarmed by landing\t")
            elif not self._took_off and (t_us - self._armed_us) * 1e-6 >= self.p("COM_DISARM_PRFLT") > 0:
                self._set_armed(False, t_us)
                self._say(Mav.SEVERITY_INFO, "Disarmed by auto preflight disarming\t")
        elif (self._took_off and self.mode in ("LAND", "RTL")) or landed_s >= self.p("DISARM_DELAY") > 0:
            self._set_armed(False, t_us)
            self._say(Mav.SEVERITY_INFO, "Disarming motors")

    # failsafes ------------------------------------------------------------------------------------------------

    def _check_failsafes(self, t_us):
        if self.px4:
            self._px4_offboard_loss(t_us)
        if self.battery is not None:
            self._battery_check(t_us)
        if self.fence is not None and self._est is not None and not self._landed \
                and self.failsafe != "fence" and not self.fence.contains(self._est.pos_ned_m, self.home.pos_ned_m):
            self._fence_breach(t_us)

    _PX4_OBL_ACTIONS = {0: "POSCTL", 1: "ALTCTL", 3: "AUTO.RTL", 4: "AUTO.LAND", 5: "AUTO.LOITER"}

    def _px4_offboard_loss(self, t_us):
        if self.mode == "OFFBOARD" and self._offboard_lost(t_us, self.p("COM_OF_LOSS_T")):
            action = int(self.p("COM_OBL_RC_ACT"))
            if action == 7:
                self._set_armed(False, t_us)
                self._say(Mav.SEVERITY_CRITICAL, "Failsafe activated\t")
                return
            mode = self._PX4_OBL_ACTIONS.get(action, "AUTO.LAND")
            self._enter(mode, t_us)
            self.failsafe = "offboard"
            self._resume_mode = "OFFBOARD" if action in (0, 1) else None    # fallbacks clear with the cause
            self._say(Mav.SEVERITY_CRITICAL, "Failsafe activated\t")
        elif self.failsafe == "offboard" and self._resume_mode and self.offboard_available(t_us):
            self._enter(self._resume_mode, t_us)

    def _battery_check(self, t_us):
        level = self._px4_battery_level() if self.px4 else self._ardu_battery_level(t_us)
        if level <= self._battery_level:
            return
        self._battery_level = level
        mode = self._px4_battery_action(level) if self.px4 else self._ardu_battery_action(level)
        if mode == "DISARM":
            self._set_armed(False, t_us)
            if not self.px4:
                self._say(Mav.SEVERITY_INFO, "Disarming motors")
            return
        if mode is not None and mode != self.mode:
            self._enter(mode, t_us)
        if mode is not None or not self.px4:     # ArduCopter: failsafe.battery is set whatever the action
            self.failsafe = "battery"
        if mode is not None and self.px4:
            self._say(Mav.SEVERITY_CRITICAL, "Failsafe activated\t")

    def _px4_battery_level(self) -> int:
        r = self.battery.remaining_01
        return 3 if r < self.p("BAT_EMERGEN_THR") else 2 if r < self.p("BAT_CRIT_THR") else \
            1 if r < self.p("BAT_LOW_THR") else 0

    _PX4_BATTERY_WARNINGS = {1: (Mav.SEVERITY_WARNING, "Low battery level, return advised\t"),
                             2: (Mav.SEVERITY_CRITICAL, "Critical battery level, land now\t"),
                             3: (Mav.SEVERITY_EMERGENCY, "Emergency battery level, land immediately\t")}

    def _px4_battery_action(self, level):
        """failsafe.cpp fromBatteryWarningActParam: COM_LOW_BAT_ACT 0 warning, 1 return, 2 land, 3 return at
        critical / land at emergency; the low level only warns."""
        act = int(self.p("COM_LOW_BAT_ACT"))
        mode = None
        if level >= 2 and act in (1, 2, 3):
            mode = "AUTO.LAND" if act == 2 or (act == 3 and level == 3) else "AUTO.RTL"
        if mode is None:
            self._say(*self._PX4_BATTERY_WARNINGS[level])
        return mode

    def _ardu_battery_level(self, t_us) -> int:
        """AP_BattMonitor: below BATT_LOW_VOLT (BATT_CRT_VOLT) for BATT_LOW_TIMER s -> low (critical); 0 V off."""
        v, level = self.battery.voltage_v, 0
        for lvl, name in ((1, "BATT_LOW_VOLT"), (2, "BATT_CRT_VOLT")):
            threshold = self.p(name)
            if threshold > 0 and v < threshold:
                since = self._battery_below_us.setdefault(lvl, t_us)
                if (t_us - since) * 1e-6 >= self.p("BATT_LOW_TIMER"):
                    level = lvl
            else:
                self._battery_below_us.pop(lvl, None)
        return level

    _ARDU_BATTERY_ACTIONS = {1: "LAND", 2: "RTL", 3: "RTL", 4: "LAND", 5: "DISARM", 6: "RTL", 7: "LAND"}

    def _ardu_battery_action(self, level):
        b = self.battery
        kind = "low" if level == 1 else "critical"
        self._say(Mav.SEVERITY_CRITICAL, f"Battery 1 is {kind} {b.voltage_v:.2f}V used {b.consumed_mah:.0f} mAh")
        act = int(self.p("BATT_FS_LOW_ACT" if level == 1 else "BATT_FS_CRT_ACT"))
        if act == 0:
            return None
        if self._landed:
            return "DISARM"                   # Copter::handle_battery_failsafe: landed -> disarm
        return self._ARDU_BATTERY_ACTIONS.get(act, "LAND")

    def _px4_fence_text(self) -> str:
        """Geofence.cpp: the measured horizontal text (no tab); the height one reconstructed."""
        home_down, down = self.home.pos_ned_m[2], self._est.pos_ned_m[2]
        if home_down - down > self.fence.max_height_m:
            return "Geofence: exceeding maximum altitude"
        return "Geofence: exceeding maximum distance to Home"

    def _fence_breach(self, t_us):
        if self.px4:
            action = int(self.p("GF_ACTION"))        # 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land
            mode = {2: "AUTO.LOITER", 3: "AUTO.RTL", 5: "AUTO.LAND"}.get(action)
            self._say(Mav.SEVERITY_CRITICAL, self._px4_fence_text())
            if mode is not None:
                self._say(Mav.SEVERITY_CRITICAL, "Failsafe activated\t")
        else:
            action = int(self.p("FENCE_ACTION"))     # 0 report only, 1 RTL or land, 2 land, ...
            mode = {1: "RTL", 2: "LAND", 3: "RTL", 4: "BRAKE"}.get(action)
            self._say(Mav.SEVERITY_CRITICAL, "Fence Breached")
        if mode is not None:
            self._enter(mode, t_us)
        self.failsafe = "fence"

    # targets --------------------------------------------------------------------------------------------------

    def _mode_target(self, t_us, est, dt_s):
        mode = self.mode
        if mode == "OFFBOARD":
            return self._px4_offboard_target(est)
        if mode in ARDUCOPTER_GUIDED and not self.px4 and self._phase != "takeoff":
            target = self._guided_target(t_us, est)
            if target is not None:
                return target
        if mode in ("AUTO.TAKEOFF",) or self._phase == "takeoff":
            return self._takeoff_target(est, dt_s, t_us)
        if mode in ("AUTO.LAND", "LAND", "AUTO.PRECLAND"):
            return self._land_target(est, dt_s)
        if mode in ("AUTO.RTL", "RTL"):
            return self._rtl_target(est, dt_s, t_us)
        if mode in ("AUTO.MISSION", "AUTO") and self.mission is not None:
            target, events = self.mission.step(est, t_us)
            self._events.extend(events)
            kind = type(target).__name__
            if kind == "LandRequest":             # mission_protocol: NAV_LAND, the commander flies the descent
                if self._hold is None and target.pos_ne_m is not None:      # at the item's position
                    self._hold = PositionTarget((*target.pos_ne_m, est.pos_ned_m[2]), _yaw(est.q_wxyz))
                return self._land_target(est, dt_s)
            if kind == "ReturnRequest":           # NAV_RETURN_TO_LAUNCH: RTL takes over
                self._enter("AUTO.RTL" if self.px4 else "RTL", t_us)
                return self._rtl_target(est, dt_s, t_us)
            if target is not None:
                return target
        return self._hold_target(est)

    def _hold_target(self, est) -> PositionTarget:
        """Position hold where the vehicle is when the hold starts (PX4 Hold/Position, ArduCopter Loiter...)."""
        if self._hold is None:
            self._hold = PositionTarget(tuple(est.pos_ned_m), _yaw(est.q_wxyz))
        return self._hold

    def _takeoff_target(self, est, dt_s, t_us) -> PositionTarget:
        speed = self.p("MPC_TKO_SPEED") if self.px4 else self.p("PILOT_SPEED_UP") / 100.0
        hold = self._hold_target(est)
        down = max(hold.pos_ned_m[2] - speed * dt_s, self._goal_down_m)
        self._hold = replace(hold, pos_ned_m=(hold.pos_ned_m[0], hold.pos_ned_m[1], down),
                                   vel_ff_ned_m_s=(0.0, 0.0, -speed if down > self._goal_down_m else 0.0))
        if abs(est.pos_ned_m[2] - self._goal_down_m) < 0.2 and down == self._goal_down_m:
            self._phase = ""
            if self.px4:
                self.mode = "AUTO.LOITER"             # navigator: takeoff done -> Hold
        return self._hold

    def _land_speed(self, height_m: float) -> float:
        if self.px4:
            lo, hi = self.p("MPC_LAND_ALT2"), self.p("MPC_LAND_ALT1")
            slow, fast = self.p("MPC_LAND_SPEED"), self.p("MPC_Z_V_AUTO_DN")
            if height_m <= lo:
                return slow
            if height_m >= hi:
                return fast
            return slow + (fast - slow) * (height_m - lo) / (hi - lo)
        if height_m < self.p("LAND_ALT_LOW") / 100.0:
            return self.p("LAND_SPEED") / 100.0
        return self.p("WPNAV_SPEED_DN") / 100.0

    def _land_target(self, est, dt_s) -> PositionTarget:
        hold = self._hold_target(est)
        height = self.home.pos_ned_m[2] - est.pos_ned_m[2]
        v = self._land_speed(height)
        down = min(hold.pos_ned_m[2] + v * dt_s, est.pos_ned_m[2] + 1.0)
        self._hold = replace(hold, pos_ned_m=(hold.pos_ned_m[0], hold.pos_ned_m[1], down),
                                   vel_ff_ned_m_s=(0.0, 0.0, v))
        return self._hold

    def _rtl_return_height_m(self, est) -> float:
        """Height above home RTL returns at: ArduCopter RTL_ALT; PX4 RTL_RETURN_ALT, lower near home inside the
        cone of half-angle RTL_CONE_ANG (measured: 9 m above home from about 9 m away, cone 45 deg)."""
        if not self.px4:
            return self.p("RTL_ALT") / 100.0
        dist = math.dist(est.pos_ned_m[:2], self.home.pos_ned_m[:2])
        cone = math.radians(self.p("RTL_CONE_ANG"))
        if cone <= 0.0:
            return self.p("RTL_RETURN_ALT")
        return min(self.p("RTL_RETURN_ALT"), dist / math.tan(cone))

    def _rtl_start(self, est):
        home = self.home.pos_ned_m
        height = self._rtl_return_height_m(est)
        self._goal_down_m = min(home[2] - height, est.pos_ned_m[2])   # climb only if below the return altitude
        if self.px4:
            alt = self.home.origin_alt_amsl_m - self._goal_down_m
            above = home[2] - self._goal_down_m
            self._say(Mav.SEVERITY_INFO, f"RTL: start return at {alt:.0f} m ({above:.0f} m above destination)\t")

    def _rtl_target(self, est, dt_s, t_us) -> PositionTarget:
        home = self.home.pos_ned_m
        if self.px4:
            speed, climb = self.p("MPC_XY_CRUISE"), self.p("MPC_TKO_SPEED")
        else:
            speed, climb = self.p("WPNAV_SPEED") / 100.0, self.p("PILOT_SPEED_UP") / 100.0
        if self._hold is None:
            self._rtl_start(est)
        hold = self._hold_target(est)
        if self._phase == "climb":
            down = max(hold.pos_ned_m[2] - climb * dt_s, self._goal_down_m)
            self._hold = replace(hold, pos_ned_m=(hold.pos_ned_m[0], hold.pos_ned_m[1], down))
            if abs(est.pos_ned_m[2] - self._goal_down_m) < 0.3:
                self._phase = "return"
            return self._hold
        if self._phase == "return":
            ne = _step_towards(hold.pos_ned_m[:2], home[:2], speed * dt_s)
            self._hold = replace(hold, pos_ned_m=(ne[0], ne[1], hold.pos_ned_m[2]))
            if math.dist(est.pos_ned_m[:2], home[:2]) < 0.5:
                self._phase = "loiter"
                delay = self.p("RTL_LAND_DELAY") if self.px4 else self.p("RTL_LOIT_TIME") / 1000.0
                self._phase_until_us = t_us + int(max(delay, 0.0) * 1e6)
            return self._hold
        if self._phase == "loiter" and t_us < self._phase_until_us:
            return self._hold
        if self._phase != "land" and self.px4:
            self._say(Mav.SEVERITY_INFO, "RTL: land at destination\t")
        self._phase = "land"
        return self._land_target(est, dt_s)

    # offboard -------------------------------------------------------------------------------------------------

    def _px4_offboard_target(self, est):
        """PX4 OFFBOARD: SET_ATTITUDE_TARGET (attitude wins over rates if both; q with norm < 0.001 ignored) or
        SET_POSITION_TARGET_LOCAL_NED (position, else velocity)."""
        sp = self._sp
        if isinstance(sp, SetAttitudeTarget):
            target = _attitude_or_rates(sp)
        elif isinstance(sp, SetPositionTargetLocal):
            target = _local_ned(sp)
        else:
            target = None
        if target is not None:
            self._sp_target = target
        return self._sp_target if self._sp_target is not None else self._hold_target(est)

    def _guided_target(self, t_us, est):
        """ArduCopter GUIDED / GUIDED_NOGPS: the offboard setpoint while fresh; GUID_TIMEOUT without one -> level,
        zero rates, zero climb (mode and arming kept). None: no setpoint yet (position hold)."""
        sp = self._sp
        if sp is None:
            return ClimbRateAttitudeTarget(_level_q(est.q_wxyz), 0.0) if self.mode == "GUIDED_NOGPS" else None
        if self._offboard_lost(t_us, self.p("GUID_TIMEOUT")):
            if isinstance(sp, SetAttitudeTarget):
                return ClimbRateAttitudeTarget(_level_q(est.q_wxyz), 0.0)
            return VelocityTarget((0.0, 0.0, 0.0), None)
        if isinstance(sp, SetAttitudeTarget):
            return self._ardu_attitude(sp, est)
        if isinstance(sp, SetPositionTargetLocal) and self.mode == "GUIDED":
            return _local_ned(sp)
        return None

    def _ardu_attitude(self, sp: SetAttitudeTarget, est):
        """GCS_MAVLink_Copter handle SET_ATTITUDE_TARGET: thrust is thrust with GUID_OPTIONS bit 3, else a climb
        rate (0.5 hold; 0..1 -> -max down .. +max up); THROTTLE_IGNORE rejected; rates all or none."""
        if sp.type_mask & ATT_IGNORE_THRUST:
            return self._sp_target
        thrust_is_thrust = int(self.p("GUID_OPTIONS")) & 8
        q = _level_q(est.q_wxyz) if sp.type_mask & ATT_IGNORE_ATTITUDE else tuple(sp.q_wxyz)
        if thrust_is_thrust:
            target = AttitudeTarget(q, sp.thrust_01)
            if sp.type_mask & ATT_IGNORE_ATTITUDE and not sp.type_mask & ATT_IGNORE_RATES:
                target = RateTarget(tuple(sp.body_rate_frd_rad_s), sp.thrust_01)
        else:
            up = self.p("PILOT_SPEED_UP") / 100.0
            down = self.p("WPNAV_SPEED_DN") / 100.0
            c = sp.thrust_01 - 0.5
            climb = c * 2.0 * (up if c > 0 else down)
            target = ClimbRateAttitudeTarget(q, climb)
        self._sp_target = target
        return target


def _attitude_or_rates(sp: SetAttitudeTarget):
    q = sp.q_wxyz
    if not sp.type_mask & ATT_IGNORE_ATTITUDE and _finite(q) and math.sqrt(sum(x * x for x in q)) >= 0.001:
        return AttitudeTarget(tuple(q), sp.thrust_01)
    if (sp.type_mask & ATT_IGNORE_RATES) != ATT_IGNORE_RATES and _finite(sp.body_rate_frd_rad_s):
        return RateTarget(tuple(sp.body_rate_frd_rad_s), sp.thrust_01)
    return None


def _local_ned(sp: SetPositionTargetLocal):
    yaw = None if sp.type_mask & POS_IGNORE_YAW or not math.isfinite(sp.yaw_rad) else sp.yaw_rad
    if not sp.type_mask & POS_IGNORE_POSITION and _finite(sp.pos_ned_m):
        vel = sp.vel_ned_m_s if not sp.type_mask & POS_IGNORE_VELOCITY and _finite(sp.vel_ned_m_s) else (0.0,) * 3
        return PositionTarget(tuple(sp.pos_ned_m), yaw, tuple(vel))
    if not sp.type_mask & POS_IGNORE_VELOCITY and _finite(sp.vel_ned_m_s):
        return VelocityTarget(tuple(sp.vel_ned_m_s), yaw)
    return None
