"""The vehicle's autopilot for the px4 / ardupilot dialects: Commander + InnerLoops + ParamStore + MissionServer /
MissionRunner behind one object. Pure (no IO): decoded records in, records to send out.

`Autopilot(dialect, cfg, vehicle)`:
- `on_event(record, t_us) -> [out]` for a decoded command (codec.Command), SET_MODE (codec.SetMode), offboard
  setpoint (commander.SetAttitudeTarget / SetPositionTargetLocal), parameter request (codec.ParamRequest) or
  mission record (mission_protocol.*, codec.MissionRequest for MISSION_REQUEST_LIST); None if the autopilot does
  not handle it (the link answers as before). `out`: Ack, Text, parameters.ParamValue, mission_protocol records;
  replies go to the sender, Text and MISSION_CURRENT / MISSION_ITEM_REACHED to every destination.
- `actuate(est, t_us, landed, dt_s) -> ((thrust_n, torque_frd_nm), [out])`: the commander's target of this frame
  flown by the inner loops (zero thrust and torque disarmed, and on the ground unless the target climbs: the
  firmwares' ground idle); `est` a TelemetryFields (NED / FRD).
Counters for summary.json: `modes` [(mode, t_s)], `arming` [(armed, t_s)], `command_results` {result name: n}.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

from vehicle_interface.geo import FlatEarth

from . import mission_protocol as mp
from . import parameters as pm
from .commander import MOTORS_OFF, NATIVE, Commander, GeofenceBox, Home, SetAttitudeTarget, SetPositionTargetLocal
from .dialects import Mav, dialect_for
from .inner_loops import (ClimbRateAttitudeTarget, InnerLoops, PositionTarget, VelocityTarget, default_params,
                          gains_for)

GROUND_IDLE_CLIMB_M = 0.3        # on the ground, a position target this far above keeps the motors idle
RESULT_NAMES = {Mav.RESULT_ACCEPTED: "accepted", Mav.RESULT_TEMPORARILY_REJECTED: "temporarily_rejected",
                Mav.RESULT_DENIED: "denied", Mav.RESULT_UNSUPPORTED: "unsupported", Mav.RESULT_FAILED: "failed"}


class Ack(NamedTuple):
    """COMMAND_ACK to the sender (command: MAV_CMD, or 11 for ArduPilot's SET_MODE)."""
    command: int
    result: int
    target_system: int
    target_component: int


class Text(NamedTuple):
    """A STATUSTEXT (chunked by the codec) for every destination."""
    severity: int
    text: str


BROADCAST = (Text, mp.MissionCurrent, mp.MissionItemReached)


def params_for(dialect: str, cfg) -> tuple:
    """The dialect's parameter definitions: its table, the SIM_* of the plant config, the inner-loop gains."""
    sim = pm.sim_params_from(cfg)
    table = pm.px4_params if dialect == "px4" else pm.ardupilot_params
    base = {d.name: d for d in table(sim)}
    # a gain the table also defines keeps the table's type and limits, with the inner loops' default value
    extra = [replace(base[k], default=v) if k in base else pm.ParamDef(k, pm.REAL32, float(v))
             for k, v in default_params(dialect).items()]
    return table(sim, extra)


class MissionPlan:
    """The commander's mission interface (`available`, `start(t_us)`, `step(est, t_us)`) over a MissionServer's
    stored items flown by a MissionRunner. ArduPilot keeps item 0 for home (not flown) and sends no
    MISSION_ITEM_REACHED for NAV_LAND; PX4 flies from item 0 and reports every item (measured, tests/e2e)."""

    def __init__(self, server: mp.MissionServer, geo: FlatEarth, dialect: str, params, landed):
        self.server, self.geo, self.dialect, self.params, self._landed = server, geo, dialect, params, landed
        self.runner = None

    @property
    def first_seq(self) -> int:
        return 1 if self.dialect == "ardupilot" else 0

    @property
    def available(self) -> bool:
        return len(self.server.items()) > self.first_seq

    def start(self, t_us: int):
        p = self.params.get
        cruise = p("MPC_XY_CRUISE") if self.dialect == "px4" else p("WPNAV_SPEED") / 100.0
        climb = p("MPC_TKO_SPEED") if self.dialect == "px4" else p("PILOT_SPEED_UP") / 100.0
        items = self.server.items()
        self.runner = mp.MissionRunner(items, self.geo, max(self.server.current_seq, self.first_seq),
                                       cruise_m_s=cruise, climb_m_s=climb) if items else None

    def step(self, est, t_us: int):
        if self.runner is None:
            return None, []
        target, events = self.runner.step(est.pos_ned_m, est.vel_ned_m_s, t_us, self._landed())
        if self.dialect == "ardupilot":
            items = self.runner.items
            events = [e for e in events if not (type(e) is mp.MissionItemReached
                                                and items[e.seq].command == mp.NAV_LAND)]
        return target, events


@dataclass
class _Offboard:
    newest: object = None


class Autopilot:
    def __init__(self, dialect: str, cfg, vehicle, fence: GeofenceBox | None = None, battery=None):
        mav = cfg.mavlink
        self.name = dialect
        self.dialect = dialect_for(dialect)
        self.vehicle = vehicle
        self.params = pm.ParamStore(params_for(dialect, cfg), pm.ENCODING_OF_DIALECT[dialect])
        self.mission_server = mp.MissionServer(mav.system_id, mav.component_id)
        geo = FlatEarth(mav.home_lat_deg, mav.home_lon_deg, mav.home_alt_m)
        self.commander = Commander(self.dialect, self.params, vehicle, Home((0.0, 0.0, 0.0), mav.home_alt_m), fence,
                                   battery=battery)
        self.commander.mission = MissionPlan(self.mission_server, geo, dialect, self.params,
                                             lambda: self.commander.landed)
        self.loops = InnerLoops(self._gains(), vehicle)
        self._gain_names = frozenset(default_params(dialect))
        self.params.add_listener(self._on_param)
        self._sp = _Offboard()
        self.modes = [(self.commander.mode, 0.0)]
        self.arming = []
        self.command_results = {}
        self._armed = self.commander.armed

    # -- parameters ------------------------------------------------------------------------------------------------

    def _gains(self):
        return gains_for(self.name, {k: self.params.get(k) for k in default_params(self.name)})

    def _on_param(self, name, _old, _new):
        if name in self._gain_names:             # the inner loops fly with the new gains from the next frame
            self.loops = InnerLoops(self._gains(), self.vehicle)

    def _param(self, ev, t_us) -> list:
        store = self.params
        if ev.kind == "list":
            return store.records()
        if ev.kind == "read":
            rec = store.value_record(ev.param_index if ev.param_index >= 0 else ev.param_id)
            return [] if rec is None else [rec]
        ok, reason = store.set_wire(ev.param_id, ev.param_value)
        rec = store.value_record(ev.param_id)
        out = [] if rec is None else [rec]       # refused: the unchanged value, as both firmwares answer
        if not ok:
            out.append(Text(Mav.SEVERITY_WARNING, f"Param set failed: {reason}"[:200]))
        return out

    # -- events ----------------------------------------------------------------------------------------------------

    def on_event(self, ev, t_us: int):
        """Records to send for one decoded record, or None (not the autopilot's: the link answers)."""
        kind = type(ev).__name__
        if kind == "Command":
            return self._command(ev, t_us)
        if kind == "SetMode":
            result, texts = self.commander.on_set_mode(ev.base_mode, ev.custom_mode, t_us)
            command = Mav.MSG_ID_SET_MODE if self.name == "ardupilot" else Mav.CMD_DO_SET_MODE
            return self._answer(command, result, texts, ev, t_us)
        if isinstance(ev, (SetAttitudeTarget, SetPositionTargetLocal)):
            self._sp.newest = ev
            return []
        if kind == "ParamRequest":
            return self._param(ev, t_us)
        if kind == "MissionRequest":
            return self.mission_server.request_list(ev.sysid, ev.compid, ev.mission_type, t_us)
        if isinstance(ev, (mp.MissionCount, mp.MissionRequestItem, mp.MissionItemMsg, mp.MissionAck,
                           mp.MissionClearAll, mp.MissionSetCurrent)):
            return self.mission_server.handle(ev, t_us)
        return None

    def _command(self, ev, t_us):
        answer = self.commander.on_command(ev, t_us)
        if answer is None:
            return None
        result, texts = answer
        return self._answer(ev.command, result, texts, ev, t_us)

    def _answer(self, command, result, texts, ev, t_us) -> list:
        name = RESULT_NAMES.get(result, str(result))
        self.command_results[name] = self.command_results.get(name, 0) + 1
        self._note(t_us)
        return [Ack(command, result, ev.sysid, ev.compid)] + [Text(s, x) for s, x in texts]

    def _note(self, t_us: int):
        c, t_s = self.commander, t_us * 1e-6
        if c.mode != self.modes[-1][0]:
            self.modes.append((c.mode, t_s))
        if c.armed != self._armed:
            self._armed = c.armed
            self.arming.append((c.armed, t_s))

    # -- the frame -------------------------------------------------------------------------------------------------

    def actuate(self, est, t_us: int, landed: bool, dt_s: float):
        """((thrust_n, torque_frd_nm), [out]) of this frame (see the module docstring)."""
        c = self.commander
        sp, self._sp.newest = self._sp.newest, None
        target = c.update(t_us, est, landed, sp)
        out = [Text(s, x) for s, x in c.take_texts()] + list(c.take_events()) + self.mission_server.tick(t_us)
        self._note(t_us)
        if target is NATIVE or target is MOTORS_OFF or (c.landed and not _climbs(target, est)):
            self.loops.reset()
            return (0.0, (0.0, 0.0, 0.0)), out
        return self.loops.step(target, est, dt_s), out


def _climbs(target, est) -> bool:
    """The target asks to leave the ground: a position above, an upward velocity, climb rate or any thrust
    target (attitude and rate targets fly their thrust; the ground model holds the vehicle while it is short of
    the weight)."""
    if isinstance(target, PositionTarget):
        return target.pos_ned_m[2] < est.pos_ned_m[2] - GROUND_IDLE_CLIMB_M
    if isinstance(target, VelocityTarget):
        return target.vel_ned_m_s[2] < -0.1
    if isinstance(target, ClimbRateAttitudeTarget):
        return target.climb_rate_m_s > 0.1
    return True
