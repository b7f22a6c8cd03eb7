"""The operator's sequence with a real autopilot, as a pure state machine, and its thin runner.

`Handshake(steps)`: `update(obs, events) -> [Action]` once per loop turn with an `Observation` (what the link knows
now: time, mode, armed, landed state, newest position, measured telemetry rate) and the link's new `Event`s
(COMMAND_ACK, PARAM_VALUE, STATUSTEXT records). Each step begins, acts (`Send` commands, `Stream` setpoints on/off),
checks its own condition against what the firmware reports, and ends ok or failed; each has a timeout. Every
begin, result and rejection is a `Say` line; `report` keeps one row per step for the run summary. `done` is set
when the last step ended ok, `failed` (the step's one-line reason) when one did not: the sequence stops there
(the hand-back's `keep_going`: it goes on, see Handshake). A HEARTBEAT mode the handshake did not ask for, once
it set one, is a take-over in any step (`taken`).
The steps (`pre_mission_steps`, `hand_back_steps`) follow issue 10 and docs/real_autopilot.md: heartbeat ->
telemetry intervals (checked by ACK and by the measured rate) -> parameters (read, set, read back) -> armable
(on the ground, telemetry flowing) -> [ArduCopter: GUIDED] -> arm -> the autopilot's own takeoff to the mission's
start altitude -> stream setpoints (PX4: > 2 Hz for > 1 s) -> OFFBOARD / GUIDED_NOGPS; after the mission: hold ->
land -> landed -> disarmed. `AutopilotProfile` holds what differs between PX4 and ArduCopter. No IO here: the
thin runner that feeds it from a link and a clock is offboard_ctrl.autopilot_run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from vehicle_interface.autopilot_modes import ARDUCOPTER_MODE_NUMBERS, px4_mode_number

# MAVLink values the steps use (common.xml; checked against pymavlink by tests/offboard_ctrl/test_handshake.py)
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_SET_MESSAGE_INTERVAL = 511
CMD_COMPONENT_ARM_DISARM = 400
RESULT_ACCEPTED = 0
RESULT_IN_PROGRESS = 5
LANDED_ON_GROUND = 1
MSG_HEARTBEAT = 0
MSG_EXTENDED_SYS_STATE = 245
SLOW_STREAMS_HZ = {MSG_HEARTBEAT: 10.0, MSG_EXTENDED_SYS_STATE: 2.0}   # the mode (a take-over seen within 0.1 s)
MESSAGE_NAMES = {0: "HEARTBEAT", 245: "EXTENDED_SYS_STATE", 31: "ATTITUDE_QUATERNION", 32: "LOCAL_POSITION_NED",
                 105: "HIGHRES_IMU", 26: "SCALED_IMU", 27: "RAW_IMU", 331: "ODOMETRY"}
RESEND_S = 1.0                    # a command or request not answered (or refused) is sent again after this


# -- inputs ---------------------------------------------------------------------------------------------------------

class CommandAck(NamedTuple):
    command: int
    result: int
    result_name: str = ""


class ParamValue(NamedTuple):
    name: str
    value: float                  # decoded (an integer parameter as an integral float)
    param_type: int


class StatusText(NamedTuple):
    severity: int
    text: str


@dataclass(frozen=True)
class Observation:
    now_s: float                            # the runner's clock (wall, monotonic)
    heartbeat: bool = False                 # an autopilot HEARTBEAT was seen (the autopilot is pinned)
    mode: str | None = None                 # its last HEARTBEAT's mode name
    armed: bool | None = None
    landed_state: int | None = None         # EXTENDED_SYS_STATE landed_state (MAV_LANDED_STATE)
    pos_ned_m: tuple | None = None          # newest measured position, the autopilot's local NED
    vel_ned_m_s: tuple | None = None        # and velocity
    telemetry_hz: float | None = None       # complete measurements per second, measured over the last second
    telemetry_missing: str = ""             # which parts of a measurement never arrived ('' none)


# -- outputs --------------------------------------------------------------------------------------------------------

class Send(NamedTuple):
    """A message for the link to encode: kind 'command' (args: command, *params), 'param_read' (name),
    'param_set' (name, value, param_type), 'mode' (a mode name of the profile)."""
    kind: str
    args: tuple


class Stream(NamedTuple):
    on: bool                                # stream hold setpoints from now (True) / stop commanding (False)


class Say(NamedTuple):
    text: str
    warning: bool = False


# -- what differs between the firmwares ------------------------------------------------------------------------------

@dataclass(frozen=True)
class AutopilotProfile:
    name: str                               # "px4" | "ardupilot"
    offboard_mode: str                      # the mode the controller flies in
    arm_mode: str                           # armed and taken off in (PX4: Hold, the takeoff command switches; it
                                            # keeps the last user mode after a disarm, OFFBOARD would refuse to arm)
    hold_mode: str
    land_mode: str
    params: tuple                           # ((name, value), ...) the link needs, set and read back
    takeoff_alt_param: str | None           # PX4 MIS_TAKEOFF_ALT: NAV_TAKEOFF's altitude (param7 is AMSL)
    streams_before_switch: bool             # PX4 needs setpoints streaming before it accepts OFFBOARD; ArduCopter
                                            # not, and one in GUIDED would end its position hold
    bytewise_params: bool                   # PARAM_VALUE/PARAM_SET integer encoding (PX4 bytewise, AP C cast)
    takeoff_modes: tuple = ()               # modes the firmware's own takeoff passes through (PX4 AUTO.TAKEOFF)

    def mode_params(self, mode: str) -> tuple:
        """MAV_CMD_DO_SET_MODE params for a mode name: (base_mode custom flag 1, custom main/number, sub)."""
        if self.name == "px4":
            main, sub = px4_mode_number(mode)
            return (1.0, float(main), float(sub))
        return (1.0, float(ARDUCOPTER_MODE_NUMBERS[mode]), 0.0)


PX4 = AutopilotProfile("px4", "OFFBOARD", "AUTO.LOITER", "AUTO.LOITER", "AUTO.LAND", (("COM_RC_IN_MODE", 4.0),),
                       "MIS_TAKEOFF_ALT", True, True, ("AUTO.TAKEOFF",))
# ArduCopter's hold is BRAKE, not LOITER: LOITER flies the pilot's throttle stick, and without RC (SITL, a
# companion-only vehicle) that is low: measured on ArduCopter SITL, LOITER after GUIDED_NOGPS descended and hit the
# ground at 2.5 m/s; BRAKE holds position and altitude without the sticks.
ARDUPILOT = AutopilotProfile("ardupilot", "GUIDED_NOGPS", "GUIDED", "BRAKE", "LAND", (("GUID_OPTIONS", 8.0),),
                             None, False, False)
PROFILES = {"px4": PX4, "ardupilot": ARDUPILOT}


@dataclass(frozen=True)
class HandshakeSettings:
    """The target's handshake section (offboard_ctrl.targets.HandshakeConfig) as the steps use it: the takeoff
    altitude, the telemetry to request ({message id: Hz}; the measurement's stamping message `rate_message`
    must then arrive at >= min_rate_fraction of its rate), the hold before landing, each step's timeout (s)."""
    takeoff_altitude_m: float = 5.0
    takeoff_tolerance_m: float = 0.3
    telemetry_hz: tuple = ()                 # ((message id, Hz), ...) requested with SET_MESSAGE_INTERVAL
    rate_message: int = 31                   # ATTITUDE_QUATERNION: the stamping message of the measurements
    min_rate_fraction: float = 0.5
    stream_before_switch_s: float = 1.5      # PX4 (ArduCopter streams none: see pre_mission_steps)
    hold_s: float = 2.0                      # the hand-back's hold before landing
    timeouts_s: dict = field(default_factory=lambda: dict.fromkeys(
        ("heartbeat", "telemetry", "params", "armable", "mode", "arm", "takeoff", "stream", "switch", "hold",
         "land", "landed", "disarmed"), 30.0))

    @classmethod
    def from_target(cls, handshake, telemetry_hz: dict, rate_message: int, takeoff_altitude_m: float):
        """From a target's handshake section, its requested rates, and the mission's start altitude."""
        timeouts = dict.fromkeys(cls().timeouts_s, handshake.step_timeout_s)
        timeouts["heartbeat"] = handshake.heartbeat_timeout_s
        return cls(takeoff_altitude_m=takeoff_altitude_m, telemetry_hz=tuple(telemetry_hz.items()),
                   rate_message=rate_message, stream_before_switch_s=handshake.stream_before_switch_s,
                   timeouts_s=timeouts)


# -- the steps ---------------------------------------------------------------------------------------------------------

class Step:
    """One step: `begin(obs)` and `update(obs, events)` return actions; `result` None while running, then
    'ok' or the failure's reason. `name` keys its timeout."""
    name = "step"
    title = ""

    def __init__(self):
        self.result = None
        self.detail = ""                    # what the step found (ACKs, rates, values): the report's words

    def begin(self, obs: Observation) -> list:
        return []

    def update(self, obs: Observation, events: list) -> list:
        return []

    def timeout_reason(self) -> str:
        return f"timed out{': ' + self.detail if self.detail else ''}"

    def watches(self, obs: Observation) -> bool:
        """Whether a mode the handshake did not ask for, seen during this step, is a take-over."""
        return True

    def modes(self) -> tuple:
        """Modes this step itself makes the firmware pass through (besides a SetMode's own)."""
        return ()


class _Resending(Step):
    """Sends `message()` at begin and again every RESEND_S until the step ends; a refusal is said once per new
    reason (`refused`)."""

    def refused(self, text: str) -> list:
        if text == self.detail:
            return []
        self.detail = text
        return [Say(f"{self.title}: {text}", warning=True)]

    def begin(self, obs):
        self._sent_at = obs.now_s
        return [self.message()]

    def resend(self, obs) -> list:
        if obs.now_s - self._sent_at >= RESEND_S:
            self._sent_at = obs.now_s
            return [self.message()]
        return []


class WaitHeartbeat(Step):
    name, title = "heartbeat", "wait for the autopilot's HEARTBEAT"

    def update(self, obs, events):
        if obs.heartbeat:
            self.detail = f"mode {obs.mode}, {'armed' if obs.armed else 'disarmed'}"
            self.result = "ok"
        return []


class RequestTelemetry(Step):
    """SET_MESSAGE_INTERVAL for each message at its rate (plus HEARTBEAT at 10 Hz, so that a mode change by
    someone else is seen within 0.1 s, and EXTENDED_SYS_STATE at 2 Hz); ok once every request is ACKed (any
    result: a firmware that streams a message anyway may refuse the request) and the measurements arrive at
    >= min_fraction of the stamping message's rate."""
    name, title = "telemetry", "request telemetry at the control rate"

    def __init__(self, telemetry_hz: tuple, rate_message: int, min_fraction: float):
        super().__init__()
        rates = dict(SLOW_STREAMS_HZ)
        rates.update((m, hz) for m, hz in telemetry_hz if hz > 0)
        self.rates = rates
        self.min_hz = dict(telemetry_hz).get(rate_message, 0.0) * min_fraction
        self.acks = []

    def _sends(self):
        return [Send("command", (CMD_SET_MESSAGE_INTERVAL, float(m), 1e6 / hz)) for m, hz in self.rates.items()]

    def begin(self, obs):
        self._began = self._sent_at = obs.now_s
        return self._sends()

    def update(self, obs, events):
        for ev in events:
            if isinstance(ev, CommandAck) and ev.command == CMD_SET_MESSAGE_INTERVAL:
                self.acks.append(ev.result_name or str(ev.result))
        hz = obs.telemetry_hz
        acks = [f"{MESSAGE_NAMES.get(m, m)} {self.rates[m]:g} Hz {a}" for m, a in zip(self.rates, self.acks)]
        self.detail = (f"ACKs {', '.join(acks) or 'none'}; measured "
                       f"{'no' if hz is None else f'{hz:.0f} Hz of'} complete telemetry (need >= {self.min_hz:.0f})"
                       + (f": {obs.telemetry_missing}" if obs.telemetry_missing else ""))
        settled = obs.now_s - self._began >= 1.0        # the rate is measured over a second after the request
        if settled and len(self.acks) >= len(self.rates) and hz is not None and hz >= self.min_hz:
            self.result = "ok"
        elif obs.now_s - self._sent_at >= 2.0 and len(self.acks) < len(self.rates):
            self._sent_at = obs.now_s
            self.acks.clear()
            return self._sends()
        return []


class SetParams(Step):
    """Each (name, value): read it; if it differs, set it (the type the firmware reported) and read the echo."""
    name, title = "params", "set the link's parameters"

    def __init__(self, params: tuple):
        super().__init__()
        self.todo = list(params)
        self.done = []

    def _message(self, obs):
        name, value = self.todo[0]
        self._sent_at = obs.now_s
        if self._type is None:
            return Send("param_read", (name,))
        return Send("param_set", (name, value, self._type))

    def begin(self, obs):
        self._type = None
        if not self.todo:
            self.result = "ok"
            return []
        return [self._message(obs)]

    def update(self, obs, events):
        out = []
        for ev in events:
            if not (isinstance(ev, ParamValue) and self.todo and ev.name == self.todo[0][0]):
                continue
            name, want = self.todo[0]
            if ev.value == want:
                self.done.append(f"{name}={ev.value:g}" + (" (was set)" if self._type is not None else ""))
                self.todo.pop(0)
                self._type = None
                if not self.todo:
                    self.result = "ok"
                    break
                out.append(self._message(obs))
            elif self._type is None:
                self._type = ev.param_type
                out.append(self._message(obs))
            else:
                self.detail = f"{name} read back {ev.value:g}, wanted {want:g}"
        self.detail = self.detail if self.result is None and self.detail else ", ".join(self.done)
        if self.result is None and not out and obs.now_s - self._sent_at >= RESEND_S:
            out.append(self._message(obs))
        return out

    def timeout_reason(self):
        missing = self.todo[0][0] if self.todo else "?"
        return f"timed out waiting for PARAM_VALUE {missing}{': ' + self.detail if self.detail else ''}"


class WaitArmable(Step):
    name, title = "armable", "wait until armable (on the ground, telemetry flowing)"

    def update(self, obs, events):
        self.detail = f"landed_state {obs.landed_state}, position {'yes' if obs.pos_ned_m else 'none'}"
        if obs.landed_state == LANDED_ON_GROUND and obs.pos_ned_m is not None and obs.armed is False:
            self.result = "ok"
        return []


class SetMode(_Resending):
    """DO_SET_MODE until the HEARTBEAT reports the mode (refusals are reported and the command re-sent)."""
    name = "mode"

    def __init__(self, mode: str, profile: AutopilotProfile, name: str = "mode"):
        super().__init__()
        self.mode, self.profile, self.name = mode, profile, name
        self.title = f"switch to {mode}"

    def message(self):
        return Send("command", (CMD_DO_SET_MODE, *self.profile.mode_params(self.mode)))

    def update(self, obs, events):
        out = []
        for ev in events:
            if isinstance(ev, CommandAck) and ev.command == CMD_DO_SET_MODE and ev.result != RESULT_ACCEPTED:
                out += self.refused(f"refused: {ev.result_name or ev.result} (mode {obs.mode})")
        if obs.mode == self.mode:
            self.detail = f"HEARTBEAT mode {obs.mode}"
            self.result = "ok"
            return out
        return out + self.resend(obs)


class Arm(_Resending):
    name, title = "arm", "arm"

    def message(self):
        return Send("command", (CMD_COMPONENT_ARM_DISARM, 1.0))

    def update(self, obs, events):
        out = []
        for ev in events:
            if isinstance(ev, CommandAck) and ev.command == CMD_COMPONENT_ARM_DISARM and ev.result != RESULT_ACCEPTED:
                out += self.refused(f"refused: {ev.result_name or ev.result} (mode {obs.mode})")
        if obs.armed:
            self.detail = f"armed in {obs.mode}"
            self.result = "ok"
            return out
        return out + self.resend(obs)


class Takeoff(_Resending):
    """The autopilot's own takeoff to `altitude_m` above where it armed; ok once within tolerance of it and
    settled (vertical speed <= SETTLED_M_S; PX4: and back in Hold, where AUTO.TAKEOFF ends)."""
    name = "takeoff"
    SETTLED_M_S = 0.2

    def __init__(self, profile: AutopilotProfile, altitude_m: float, tolerance_m: float):
        super().__init__()
        self.profile, self.altitude_m, self.tol = profile, altitude_m, tolerance_m
        self.title = f"take off to {altitude_m:g} m"
        self.ground_ned_m = None                 # where it took off (autopilot local NED)
        self._accepted = False

    def message(self):
        alt = math.nan if self.profile.takeoff_alt_param else self.altitude_m
        return Send("command", (CMD_NAV_TAKEOFF, 0.0, 0.0, 0.0, math.nan, math.nan, math.nan, alt))

    def begin(self, obs):
        self.ground_ned_m = tuple(obs.pos_ned_m) if obs.pos_ned_m else (0.0, 0.0, 0.0)
        return super().begin(obs)

    def update(self, obs, events):
        out = []
        for ev in events:
            if isinstance(ev, CommandAck) and ev.command == CMD_NAV_TAKEOFF:
                if ev.result in (RESULT_ACCEPTED, RESULT_IN_PROGRESS):
                    self._accepted = True
                else:
                    out += self.refused(f"refused: {ev.result_name or ev.result}")
        if obs.pos_ned_m is not None:
            height = self.ground_ned_m[2] - obs.pos_ned_m[2]
            self.detail = f"height {height:.2f} m, mode {obs.mode}"
            px4_done = self.profile.name != "px4" or obs.mode == self.profile.hold_mode
            settled = obs.vel_ned_m_s is not None and abs(obs.vel_ned_m_s[2]) <= self.SETTLED_M_S
            if self._accepted and abs(height - self.altitude_m) <= self.tol and settled and px4_done:
                self.result = "ok"
                return out
        return out if self._accepted else out + self.resend(obs)

    def modes(self):
        return self.profile.takeoff_modes


class StreamSetpoints(Step):
    name = "stream"

    def __init__(self, seconds: float):
        super().__init__()
        self.seconds = seconds
        self.title = f"stream setpoints for {seconds:g} s before the switch"

    def begin(self, obs):
        self._began = obs.now_s
        return [Stream(True)]

    def update(self, obs, events):
        if obs.now_s - self._began >= self.seconds:
            self.result = "ok"
        return []


class Wait(Step):
    name = "hold"
    after_ok_only = True                    # skipped when the step before failed (no hold: straight to LAND)

    def __init__(self, seconds: float, title: str):
        super().__init__()
        self.seconds, self.title = seconds, title

    def begin(self, obs):
        self._began = obs.now_s
        return []

    def update(self, obs, events):
        if obs.now_s - self._began >= self.seconds:
            self.result = "ok"
        return []


class WaitLanded(Step):
    name, title = "landed", "wait for the landing"

    def update(self, obs, events):
        self.detail = f"landed_state {obs.landed_state}, mode {obs.mode}"
        if obs.landed_state == LANDED_ON_GROUND or obs.armed is False:
            self.result = "ok"
        return []

    def watches(self, obs):
        return obs.armed is not False       # PX4 returns to the user's mode at the disarm


class WaitDisarmed(_Resending):
    """The firmware disarms after landing by itself; after `grace_s` without it, a disarm command is sent."""
    name, title = "disarmed", "wait for the disarm"
    grace_s = 5.0
    after_ok_only = True                    # never a disarm command unless the landing was seen

    def watches(self, obs):
        return False                        # on the ground: the firmware changes modes at the disarm

    def begin(self, obs):
        self._sent_at = obs.now_s + self.grace_s - RESEND_S
        return []

    def message(self):
        return Send("command", (CMD_COMPONENT_ARM_DISARM, 0.0))

    def update(self, obs, events):
        if obs.armed is False:
            self.result = "ok"
            return []
        return self.resend(obs)


def pre_mission_steps(profile: AutopilotProfile, s: HandshakeSettings) -> list:
    params = profile.params
    if profile.takeoff_alt_param:
        params = params + ((profile.takeoff_alt_param, float(s.takeoff_altitude_m)),)
    steps = [WaitHeartbeat(), RequestTelemetry(s.telemetry_hz, s.rate_message, s.min_rate_fraction),
             SetParams(params), WaitArmable()]
    steps.append(SetMode(profile.arm_mode, profile))
    steps += [Arm(), Takeoff(profile, s.takeoff_altitude_m, s.takeoff_tolerance_m)]
    if profile.streams_before_switch:
        steps.append(StreamSetpoints(s.stream_before_switch_s))
    steps.append(SetMode(profile.offboard_mode, profile, name="switch"))
    return steps


def hand_back_steps(profile: AutopilotProfile, s: HandshakeSettings) -> list:
    return [SetMode(profile.hold_mode, profile, name="hold"), Wait(s.hold_s, f"hold for {s.hold_s:g} s"),
            SetMode(profile.land_mode, profile, name="land"), WaitLanded(), WaitDisarmed()]


class StepReport(NamedTuple):
    step: str
    result: str                  # "ok" or the failure
    detail: str
    seconds: float


class Handshake:
    """Runs `steps` in order (see the module docstring).

    The mode watch: from the first mode a SetMode step saw the HEARTBEAT report, `allowed` holds the modes the
    handshake asked for (during a switch: the one before and the one asked; during a takeoff: the firmware's own
    takeoff modes too); any other HEARTBEAT mode is a take-over: `taken` (the reason) and `failed` are set and the
    sequence stops, whatever `keep_going`. `allowed` may start filled (the hand-back after the mission: the
    offboard mode). `keep_going` (the hand-back): a failed step is said and kept in `failures`, and the sequence
    goes on (a step marked `after_ok_only` is skipped when the one before failed); `done` at the end."""

    def __init__(self, steps: list, timeouts_s: dict, allowed=(), keep_going: bool = False):
        self.steps, self.timeouts_s = list(steps), dict(timeouts_s)
        self.allowed = frozenset(allowed)
        self.keep_going = keep_going
        self.index = -1
        self.report: list[StepReport] = []
        self.done = False
        self.failed: str | None = None
        self.taken: str | None = None
        self.failures: list[str] = []
        self._began = 0.0

    @property
    def current(self) -> Step | None:
        return self.steps[self.index] if 0 <= self.index < len(self.steps) else None

    def _next(self, obs) -> list:
        out = []
        while not self.done and self.failed is None:
            previous_ok = not self.report or self.report[-1].result == "ok"
            self.index += 1
            step = self.current
            if step is None:
                self.done = True
                return out
            self._began = obs.now_s
            if getattr(step, "after_ok_only", False) and not previous_ok:
                step.result = "skipped: the step before failed"
                self.report.append(StepReport(step.title, step.result, "", 0.0))
                out.append(Say(f"step {self.index + 1}/{len(self.steps)}: {step.title}: {step.result}",
                               warning=True))
                continue
            out.append(Say(f"step {self.index + 1}/{len(self.steps)}: {step.title} ..."))
            if self.allowed:
                self.allowed |= {getattr(step, "mode", None) if isinstance(step, SetMode) else None,
                                 *step.modes()} - {None}
            out += step.begin(obs)
            if step.result is None:
                return out
            out += self._ended(step, obs)
        return out

    def _ended(self, step: Step, obs) -> list:
        took = obs.now_s - self._began
        self.report.append(StepReport(step.title, step.result, step.detail, round(took, 3)))
        if step.result == "ok":
            if isinstance(step, SetMode):
                self.allowed = frozenset({step.mode})           # the watch is on from the first mode we set
            elif self.allowed and obs.mode is not None:
                self.allowed = frozenset({obs.mode})
            return [Say(f"step {self.index + 1}/{len(self.steps)}: {step.title}: ok ({took:.1f} s)"
                        + (f": {step.detail}" if step.detail else ""))]
        failure = f"{step.title}: {step.result}"
        if self.keep_going:
            self.failures.append(failure)
            return [Say(f"step {self.index + 1}/{len(self.steps)} FAILED: {failure}; going on", warning=True)]
        self.failed = failure
        return [Say(f"step {self.index + 1}/{len(self.steps)} FAILED: {self.failed}", warning=True)]

    def abort(self, reason: str, obs: Observation, say: bool = True) -> list:
        """Stops the sequence now (a stop signal, a lost link): the running step's row ends with `reason`
        (said unless `say` is False: the caller says it in its own words)."""
        if self.failed is not None or self.done:
            return []
        step = self.current
        if step is not None and step.result is None:
            step.result = reason
            self.report.append(StepReport(step.title, reason, step.detail, round(obs.now_s - self._began, 3)))
        self.failed = reason
        return [Say(f"stopped: {reason}", warning=True)] if say else []

    def _taken_over(self, step: Step, obs: Observation) -> bool:
        """A mode the handshake did not ask for: `taken` (the runner says it), the sequence stops."""
        if not self.allowed or obs.mode is None or obs.mode in self.allowed or not step.watches(obs):
            return False
        self.taken = (f"the autopilot is in {obs.mode} now, not in {' / '.join(sorted(self.allowed))} as the "
                      f"handshake asked (a pilot, a GCS or its failsafe switched it): the vehicle is the "
                      f"autopilot's, nothing more is sent")
        self.abort(self.taken, obs, say=False)
        return True

    def update(self, obs: Observation, events: list) -> list:
        if self.index < 0:
            return self._next(obs)
        step = self.current
        if step is None or self.failed is not None:
            return []
        if self._taken_over(step, obs):
            return []
        out = step.update(obs, events)
        if step.result is None and obs.now_s - self._began > self.timeouts_s.get(step.name, 10.0):
            step.result = step.timeout_reason() + f" ({self.timeouts_s.get(step.name, 10.0):g} s)"
        if step.result is not None:
            out += self._ended(step, obs)
            out += self._next(obs)
        return out
