"""Third-party clients flying a vehicle, written against the real firmware's behaviour (PX4 SIH, ArduCopter
SITL: ../shared/autopilots/README.md) so the same script runs against real firmware and against `sitl-plant`.

- `Watch`: wait on a MAVSDK telemetry subscription until a condition holds (timeout, last value in the error).
- `mavsdk_px4_flight(url)`: MAVSDK-Python 4 (asyncio API) the way a user scripts a PX4 vehicle: discover,
  telemetry before anything flies, arm, takeoff, hold, offboard attitude rates, hold, land, disarm.
- `MavutilLink`: pymavlink's mavutil the way MAVProxy drives ArduCopter (mode names from mode_mapping(),
  arducopter_arm, motors_armed_wait, PARAM_SET, SET_ATTITUDE_TARGET).
- mission helpers (mavwp upload / download, MISSION_ITEM_REACHED) shared by the mission tests.

Every wait is on a condition with a timeout; `SCALE` (env E2E_TIMEOUT_SCALE, default 1) stretches them on a
slow machine. Failures are AssertionErrors saying what the client saw.
"""
from __future__ import annotations

import asyncio
import math
import os
import time

SCALE = float(os.environ.get("E2E_TIMEOUT_SCALE", "1"))


def t(seconds: float) -> float:
    """A timeout, stretched by E2E_TIMEOUT_SCALE."""
    return seconds * SCALE


# ---------------------------------------------------------------------------------------------------- MAVSDK

async def first_value(subscribe, what: str, timeout_s: float):
    """The first value a MAVSDK subscription yields (AssertionError naming `what` after timeout_s)."""
    return await until(subscribe, lambda v: True, what, timeout_s)


async def until(subscribe, pred, what: str, timeout_s: float):
    """The first value of subscription `subscribe()` with pred(value) true; AssertionError with the last value
    seen after timeout_s."""
    last = ["nothing"]

    async def scan():
        async for value in subscribe():
            last[0] = value
            if pred(value):
                return value

    try:
        return await asyncio.wait_for(scan(), t(timeout_s))
    except asyncio.TimeoutError:
        raise AssertionError(f"{what}: not seen within {t(timeout_s):.0f} s (last value: {last[0]})") from None


class Px4Flight:
    """The plugins of one MAVSDK system and what the scenario saw (`seen`: step -> observations)."""

    def __init__(self, system):
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        self.mission_raw = MissionRawAsync(system)
        self.seen = {}

    async def state(self, step: str, mode: str, in_air: bool, landed: str, timeout_s: float = 10.0):
        """Wait until flight_mode, in_air and landed_state all read as given; record them under `step`."""
        tm = self.telemetry
        fm = await until(tm.subscribe_flight_mode, lambda v: v.name == mode, f"{step}: flight_mode {mode}",
                         timeout_s)
        air = await until(tm.subscribe_in_air, lambda v: v is in_air, f"{step}: in_air {in_air}", timeout_s)
        ls = await until(tm.subscribe_landed_state, lambda v: v.name == landed, f"{step}: landed_state {landed}",
                         timeout_s)
        self.seen[step] = (fm.name, air, ls.name)

    async def relative_alt_m(self) -> float:
        return (await first_value(self.telemetry.subscribe_position, "position", 5.0)).relative_altitude_m


async def connect(url: str, timeout_s: float = 20.0):
    """(Mavsdk, System): a ground-station MAVSDK on `url` (e.g. udpin://0.0.0.0:14540) and the first autopilot."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await sdk.add_any_connection(url)
    system = await sdk.first_autopilot(timeout_s=t(timeout_s))
    if system is None:
        sdk.destroy()
        raise AssertionError(f"no autopilot discovered on {url} within {t(timeout_s):.0f} s")
    return sdk, system


async def preflight(f: Px4Flight) -> dict:
    """Telemetry a GCS sees on the ground before anything flies (returns what it saw)."""
    tm = f.telemetry
    pos = await first_value(tm.subscribe_position, "position", 10.0)
    att = await first_value(tm.subscribe_attitude_euler, "attitude_euler", 10.0)
    gps = await until(tm.subscribe_gps_info, lambda g: g.fix_type.name in ("FIX_3D", "FIX_DGPS", "RTK_FLOAT",
                                                                           "RTK_FIXED") and g.num_satellites >= 6,
                      "gps_info 3D fix, >= 6 satellites", 20.0)
    home = await until(tm.subscribe_home, lambda h: abs(h.latitude_deg) > 1e-6 or abs(h.longitude_deg) > 1e-6,
                       "home position", 20.0)
    health = await until(tm.subscribe_health, lambda h: h.is_armable and h.is_global_position_ok
                         and h.is_home_position_ok, "health: is_armable, global position and home ok", 30.0)
    assert abs(pos.relative_altitude_m) < 0.5, f"on the ground, relative altitude {pos.relative_altitude_m} m"
    assert abs(att.roll_deg) < 5 and abs(att.pitch_deg) < 5, f"level on the ground: {att}"
    assert math.hypot(pos.latitude_deg - home.latitude_deg, pos.longitude_deg - home.longitude_deg) < 1e-4, \
        f"position {pos} is not at home {home}"
    armed = await first_value(tm.subscribe_armed, "armed", 5.0)
    assert armed is False, "the vehicle boots disarmed"
    return {"position": pos, "attitude": att, "gps": gps, "home": home, "health": health}


async def offboard_rates(f: Px4Flight, thrust_01: float, roll_rate_deg_s: float = 30.0):
    """Stream attitude-rate setpoints, switch to OFFBOARD, pulse a roll rate and level again. Returns the peak
    body roll rate seen (deg/s)."""
    from mavsdk.asyncio.plugins.offboard import AttitudeRate
    ob, tm = f.offboard, f.telemetry
    await ob.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, thrust_01))   # MAVSDK resends it at 20 Hz
    await asyncio.sleep(1.5)        # PX4 takes OFFBOARD only after > 1 s of setpoints at > 2 Hz
    await ob.start()
    await f.state("offboard", "OFFBOARD", True, "IN_AIR", 5.0)
    peak = [0.0]

    def rolling(w):
        peak[0] = max(peak[0], math.degrees(w.roll_rad_s))
        return math.degrees(w.roll_rad_s) > roll_rate_deg_s / 2

    await ob.set_attitude_rate(AttitudeRate(roll_rate_deg_s, 0.0, 0.0, thrust_01))
    await until(tm.subscribe_attitude_angular_velocity_body, rolling,
                f"offboard: body roll rate > {roll_rate_deg_s / 2} deg/s", 3.0)
    await ob.set_attitude_rate(AttitudeRate(-roll_rate_deg_s, 0.0, 0.0, thrust_01))
    await until(tm.subscribe_attitude_angular_velocity_body, lambda w: math.degrees(w.roll_rad_s) < 0,
                "offboard: body roll rate back below 0 deg/s", 3.0)
    await ob.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, thrust_01))
    return peak[0]


async def mavsdk_px4_flight(url: str, takeoff_alt_m: float = 2.5) -> dict:
    """The whole MAVSDK scenario against a PX4 vehicle on `url`; returns what it saw (per step)."""
    sdk, system = await connect(url)
    try:
        f = Px4Flight(system)
        seen = await preflight(f)
        seen_mode = (await first_value(f.telemetry.subscribe_flight_mode, "flight_mode", 5.0)).name
        assert seen_mode in ("HOLD", "POSCTL", "READY", "MANUAL"), f"boot flight_mode {seen_mode}"
        await f.state("boot", seen_mode, False, "ON_GROUND")
        await f.param.set_param_int("COM_RC_IN_MODE", 4)          # fly without RC, as the README says
        hover = await f.param.get_param_float("MPC_THR_HOVER")
        await f.action.set_takeoff_altitude(takeoff_alt_m)
        await f.action.arm()
        await until(f.telemetry.subscribe_armed, lambda a: a is True, "armed after action.arm", 5.0)
        await f.action.takeoff()
        await f.state("takeoff", "TAKEOFF", True, "IN_AIR", 10.0)
        await until(f.telemetry.subscribe_position, lambda p: p.relative_altitude_m > takeoff_alt_m - 0.3,
                    f"takeoff: relative altitude > {takeoff_alt_m - 0.3} m", 20.0)
        await f.action.hold()
        await f.state("hold", "HOLD", True, "IN_AIR", 5.0)
        alt_hold = await f.relative_alt_m()
        assert abs(alt_hold - takeoff_alt_m) < 0.6, f"hold at {alt_hold} m, takeoff altitude {takeoff_alt_m} m"
        seen["peak_roll_rate_deg_s"] = await offboard_rates(f, hover)
        await f.action.hold()
        await f.state("hold after offboard", "HOLD", True, "IN_AIR", 5.0)
        await f.action.land()
        await f.state("land", "LAND", True, "LANDING", 5.0)
        await until(f.telemetry.subscribe_landed_state, lambda s: s.name == "ON_GROUND", "land: ON_GROUND", 30.0)
        await until(f.telemetry.subscribe_in_air, lambda v: v is False, "land: in_air False", 5.0)
        if await first_value(f.telemetry.subscribe_armed, "armed", 5.0):
            try:
                await f.action.disarm()
            except Exception as exc:      # PX4 may have auto-disarmed in between (COM_DISARM_LAND)
                seen["disarm_error"] = str(exc)
        await until(f.telemetry.subscribe_armed, lambda a: a is False, "disarmed after landing", 10.0)
        seen["steps"] = dict(f.seen)
        seen["takeoff_alt_m"], seen["hold_alt_m"], seen["hover_thrust"] = takeoff_alt_m, alt_hold, hover
        return seen
    finally:
        sdk.destroy()


def run(coro):
    """Run an asyncio scenario from a (sync) test."""
    return asyncio.run(coro)


def wait(pred, timeout_s: float, what: str, poll_s: float = 0.05):
    """Poll pred() until true (returns its value) or raise AssertionError naming `what`."""
    deadline = time.monotonic() + t(timeout_s)
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(poll_s)
    raise AssertionError(f"{what}: not within {t(timeout_s):.0f} s")


# ---------------------------------------------------------------------------------------------------- mavutil

class MavutilLink:
    """pymavlink's mavutil as MAVProxy uses it: one connection, source system 255, mode names from
    mode_mapping(), the connection's own state (flightmode, motors_armed) updated by every message received."""

    def __init__(self, url: str, timeout_s: float = 20.0, tlog=None):
        from pymavlink import mavutil
        self.mavutil = mavutil
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=0)
        if tlog is not None:            # what MAVProxy records: every message received, wall-clock stamped
            self.m.setup_logfile(str(tlog))
        hb = self.m.wait_heartbeat(timeout=t(timeout_s))
        if hb is None:
            raise AssertionError(f"no HEARTBEAT on {url} within {t(timeout_s):.0f} s")
        self.heartbeat = hb
        self.reached = []            # MISSION_ITEM_REACHED seq, in order
        self.texts = []              # STATUSTEXT text, in order
        self.modes = [self.m.flightmode]
        # MAVProxy asks for the streams on connect (REQUEST_DATA_STREAM, all, 4 Hz)
        self.m.mav.request_data_stream_send(self.m.target_system, self.m.target_component,
                                            mavutil.mavlink.MAV_DATA_STREAM_ALL, 4, 1)

    def pump(self, timeout_s: float = 0.05):
        """Receive what has arrived (up to timeout_s for the first message); returns the messages."""
        out = []
        msg = self.m.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            out.append(msg)
            kind = msg.get_type()
            if kind == "MISSION_ITEM_REACHED":
                if not self.reached or self.reached[-1] != msg.seq:     # PX4 repeats it at its stream rate
                    self.reached.append(msg.seq)
            elif kind == "STATUSTEXT":
                self.texts.append(msg.text)
            elif kind == "HEARTBEAT" and self.m.flightmode != self.modes[-1]:
                self.modes.append(self.m.flightmode)
            msg = self.m.recv_match(blocking=False)
        return out

    def until(self, pred, what: str, timeout_s: float, tick=None):
        """Pump until pred() is true (calling tick() between pumps, e.g. to stream setpoints)."""
        deadline = time.monotonic() + t(timeout_s)
        while time.monotonic() < deadline:
            if tick is not None:
                tick()
            self.pump()
            v = pred()
            if v:
                return v
        raise AssertionError(f"{what}: not within {t(timeout_s):.0f} s (mode {self.m.flightmode}, armed "
                             f"{self.m.motors_armed()}, MISSION_ITEM_REACHED {self.reached}, MISSION_CURRENT "
                             f"{getattr(self.latest('MISSION_CURRENT'), 'seq', None)}, relative altitude "
                             f"{self.relative_alt_m()} m, last STATUSTEXT {self.texts[-3:]})")

    def latest(self, kind: str):
        return self.m.messages.get(kind)

    def set_mode(self, name: str, timeout_s: float = 5.0, tick=None):
        """MAVProxy's `mode NAME`: the number from mode_mapping(), sent until the HEARTBEAT shows the name."""
        mapping = self.m.mode_mapping()
        assert name in mapping, f"{name} not in mode_mapping() {sorted(mapping)}"
        last = [0.0]

        def send():
            if time.monotonic() - last[0] > 1.0:
                mode = mapping[name]        # ArduPilot: a number; PX4: (base_mode, main, sub)
                self.m.set_mode(*mode) if isinstance(mode, tuple) else self.m.set_mode(mode)
                last[0] = time.monotonic()
            if tick is not None:
                tick()

        self.until(lambda: self.m.flightmode == name, f"mode {name}", timeout_s, tick=send)

    def param_set(self, name: str, value: float, timeout_s: float = 5.0):
        """PARAM_SET until the vehicle's PARAM_VALUE echoes the value."""
        self.m.param_set_send(name, value)

        def echoed():
            pv = self.latest("PARAM_VALUE")
            return pv is not None and pv.param_id == name and abs(pv.param_value - value) < 1e-6

        self.until(echoed, f"PARAM_VALUE {name} = {value}", timeout_s)

    def param_set_bytewise_int(self, name: str, value: int, timeout_s: float = 5.0):
        """PX4's integer PARAM_SET: the int32's bytes in the float field (MAV_PARAM_TYPE_INT32 = 6)."""
        import struct
        as_float = struct.unpack("<f", struct.pack("<i", value))[0]
        self.m.mav.param_set_send(self.m.target_system, self.m.target_component, name.encode(), as_float, 6)

        def echoed():
            pv = self.latest("PARAM_VALUE")
            return pv is not None and pv.param_id == name and \
                struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == value

        self.until(echoed, f"PARAM_VALUE {name} = {value} (bytewise int)", timeout_s)

    def param_get(self, name: str, timeout_s: float = 5.0) -> float:
        self.m.param_fetch_one(name)
        pv = self.until(lambda: (p := self.latest("PARAM_VALUE")) is not None and p.param_id == name and p,
                        f"PARAM_VALUE {name}", timeout_s)
        return pv.param_value

    def arm(self, timeout_s: float = 10.0, tick=None):
        """arducopter_arm, repeated every 2 s until armed (pre-arm checks may need the estimator to settle);
        then motors_armed() as motors_armed_wait polls it (without its endless wait)."""
        last = [0.0]

        def send():
            if time.monotonic() - last[0] > 2.0:
                self.m.arducopter_arm()
                last[0] = time.monotonic()
            if tick is not None:
                tick()

        self.until(self.m.motors_armed, "armed after arducopter_arm", timeout_s, tick=send)

    def relative_alt_m(self) -> float:
        gp = self.latest("GLOBAL_POSITION_INT")
        return -1.0 if gp is None else gp.relative_alt / 1000.0

    def roll_deg(self) -> float:
        a = self.latest("ATTITUDE")
        return math.nan if a is None else math.degrees(a.roll)

    def attitude_target(self, roll_deg: float, thrust_01: float):
        """SET_ATTITUDE_TARGET: a quaternion (roll, level pitch, yaw 0) and thrust, body rates ignored (7)."""
        r = math.radians(roll_deg) / 2
        q = [math.cos(r), math.sin(r), 0.0, 0.0]
        self.m.mav.set_attitude_target_send(0, self.m.target_system, self.m.target_component, 0b00000111, q,
                                            0.0, 0.0, 0.0, thrust_01)

    def close(self):
        self.m.close()


def stream(link: MavutilLink, roll_deg: float, thrust_01: float, period_s: float = 0.05):
    """A tick that sends the attitude target every period_s (20 Hz, as a companion computer does)."""
    last = [0.0]

    def tick():
        if time.monotonic() - last[0] >= period_s:
            link.attitude_target(roll_deg, thrust_01)
            last[0] = time.monotonic()
    return tick


def ardupilot_guided_nogps_flight(url: str, climb_m: float = 3.0, ready_timeout_s: float = 60.0) -> dict:
    """The MAVProxy-style scenario against an ArduCopter vehicle on `url`: GUIDED_NOGPS, arm, GUID_OPTIONS=8,
    climb on thrust, a 10-degree roll, LAND, disarmed on the ground. Returns what it saw."""
    link = MavutilLink(url)
    try:
        seen = {"boot_mode": link.m.flightmode, "mav_type": link.heartbeat.type,
                "autopilot": link.heartbeat.autopilot}
        assert link.m.flightmode == "STABILIZE", f"ArduCopter boots in STABILIZE, saw {link.m.flightmode}"
        link.until(lambda: (g := link.latest("GPS_RAW_INT")) is not None and g.fix_type >= 3, "GPS 3D fix",
                   ready_timeout_s)
        link.param_set("GUID_OPTIONS", 8)
        hover = link.param_get("MOT_THST_HOVER")
        link.set_mode("GUIDED_NOGPS")
        hold = stream(link, 0.0, 0.0)
        link.arm(timeout_s=ready_timeout_s, tick=hold)
        seen["armed_mode"] = link.m.flightmode
        climb = stream(link, 0.0, 0.75)
        link.until(lambda: link.relative_alt_m() > climb_m, f"climb above {climb_m} m on thrust 0.75", 10.0,
                   tick=climb)
        seen["climb_alt_m"] = link.relative_alt_m()
        roll = stream(link, 10.0, hover)
        link.until(lambda: abs(link.roll_deg() - 10.0) < 1.0, "roll 10 +- 1 deg", 5.0, tick=roll)
        seen["roll_deg"] = link.roll_deg()
        link.set_mode("LAND", tick=stream(link, 0.0, hover))
        seen["land_mode"] = link.m.flightmode
        link.until(lambda: not link.m.motors_armed(), "disarmed on the ground after LAND", 40.0)
        seen["landed_alt_m"] = link.relative_alt_m()
        assert abs(seen["landed_alt_m"]) < 0.5, f"landed at relative altitude {seen['landed_alt_m']} m"
        seen["modes"] = list(link.modes)
        return seen
    finally:
        link.close()


# ---------------------------------------------------------------------------------------------------- missions

NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF, MISSION_START = 16, 21, 22, 300


def request_home(link: MavutilLink, timeout_s: float = 10.0):
    """(lat deg, lon deg, alt m AMSL) of HOME_POSITION, asked for with MAV_CMD_REQUEST_MESSAGE (242)."""
    last = [0.0]

    def ask():
        if time.monotonic() - last[0] > 1.0:
            link.m.mav.command_long_send(link.m.target_system, link.m.target_component, 512, 0, 242,
                                         0, 0, 0, 0, 0, 0)
            last[0] = time.monotonic()

    h = link.until(lambda: link.latest("HOME_POSITION"), "HOME_POSITION", timeout_s, tick=ask)
    return h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1e3


def square_items(home, hold_s: float, ardupilot: bool, acceptance_m: float = 0.5) -> list:
    """The packaged square as MISSION_ITEM_INT rows around `home` (sitl_plant.mission_protocol.items_from_plan:
    takeoff, start, five corners; holds shortened to hold_s, acceptance radius acceptance_m instead of 0.1 m:
    PX4 needs ~15 s to settle within 0.1 m of each corner) then NAV_LAND. ArduPilot keeps seq 0 for home: a
    home row goes first there."""
    import dataclasses

    from sitl_plant import mission_protocol as mp
    from vehicle_interface.geo import FlatEarth
    from vehicle_interface.mission_files import resolve_mission
    plan = resolve_mission("square")
    plan = dataclasses.replace(plan, acceptance_radius_m=acceptance_m, waypoints=tuple(dataclasses.replace(w, hold_s=hold_s)
                                                     for w in plan.waypoints))
    items = mp.items_from_plan(plan, FlatEarth(*home))
    last = items[-1]
    items.append(last._replace(seq=last.seq + 1, command=NAV_LAND, param1=0.0, param2=0.0, param4=math.nan,
                               z=0.0))
    if ardupilot:
        lat, lon = int(round(home[0] * 1e7)), int(round(home[1] * 1e7))
        items = [mp.MissionItem(0, 0, NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, lat, lon, home[2])] + \
                [it._replace(seq=it.seq + 1, current=0) for it in items]
    return items


def upload(link: MavutilLink, items, timeout_s: float = 15.0):
    """MISSION_COUNT, answer each MISSION_REQUEST(_INT) with its MISSION_ITEM_INT, until MISSION_ACK accepted."""
    m = link.m
    m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)
    deadline = time.monotonic() + t(timeout_s)
    while time.monotonic() < deadline:
        for msg in link.pump():
            kind = msg.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.seq < len(items):
                it = items[msg.seq]
                m.mav.mission_item_int_send(m.target_system, m.target_component, it.seq, it.frame, it.command,
                                            it.current, it.autocontinue, it.param1, it.param2, it.param3,
                                            it.param4, it.x, it.y, it.z, 0)
            elif kind == "MISSION_ACK":
                assert msg.type == 0, f"upload: MISSION_ACK type {msg.type} (0 = accepted)"
                return
    raise AssertionError(f"upload: no MISSION_ACK within {t(timeout_s):.0f} s")


def download(link: MavutilLink, timeout_s: float = 15.0) -> list:
    """MISSION_REQUEST_LIST, MISSION_REQUEST_INT each seq, MISSION_ACK: the vehicle's MISSION_ITEM_INT rows."""
    m = link.m
    m.mav.mission_request_list_send(m.target_system, m.target_component, 0)
    count, got = None, {}
    deadline = time.monotonic() + t(timeout_s)
    while time.monotonic() < deadline:
        for msg in link.pump():
            kind = msg.get_type()
            if kind == "MISSION_COUNT" and count is None:
                count = msg.count
                if count:
                    m.mav.mission_request_int_send(m.target_system, m.target_component, 0, 0)
            elif kind == "MISSION_ITEM_INT" and count is not None and msg.seq == len(got):
                got[msg.seq] = msg
                if len(got) < count:
                    m.mav.mission_request_int_send(m.target_system, m.target_component, len(got), 0)
        if count is not None and len(got) == count:
            m.mav.mission_ack_send(m.target_system, m.target_component, 0, 0)
            return [got[i] for i in range(count)]
    raise AssertionError(f"download: count {count}, {len(got)} items within {t(timeout_s):.0f} s")


def same_item(sent, got, ardupilot: bool = False) -> bool:
    """Equal as the wire carries them: integers exact, floats as float32 (NaN == NaN). ArduPilot (measured on
    ArduCopter 4.7 SITL) keeps less: it answers the *_INT frames by their float twins (6 -> 3, 5 -> 0) and keeps
    a waypoint's hold time but not its acceptance radius, yaw or NaN params: there, frame (modulo _INT), command,
    x, y, z and a waypoint's param1 must come back."""
    import struct

    def f32(v):
        return struct.unpack("<f", struct.pack("<f", v))[0]

    def eq(a, b):
        a, b = f32(a), f32(b)
        return (math.isnan(a) and math.isnan(b)) or a == b

    if ardupilot:
        float_twin = {6: 3, 5: 0}
        return (float_twin.get(sent.frame, sent.frame), sent.command, sent.x, sent.y) == \
            (float_twin.get(got.frame, got.frame), got.command, got.x, got.y) and eq(sent.z, got.z) and \
            (sent.command != NAV_WAYPOINT or eq(sent.param1, got.param1))
    return (sent.frame, sent.command, sent.x, sent.y) == (got.frame, got.command, got.x, got.y) and \
        all(eq(getattr(sent, k), getattr(got, k)) for k in ("param1", "param2", "param3", "param4", "z"))


def fly_mission(link: MavutilLink, ardupilot: bool, n_items: int, timeout_s: float = 90.0) -> dict:
    """Arm and fly the stored mission in AUTO (ArduCopter: arm in GUIDED, AUTO, MISSION_START) / AUTO.MISSION
    (PX4 via mavutil: mode MISSION, then arm), until disarmed after the NAV_LAND. Returns what it saw."""
    m = link.m
    link.reached.clear()
    if ardupilot:
        link.set_mode("GUIDED")
        link.arm(timeout_s=60.0)
        link.set_mode("AUTO")
        m.mav.command_long_send(m.target_system, m.target_component, MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    else:
        link.set_mode("MISSION")
        link.arm(timeout_s=30.0)
    auto_mode = m.flightmode
    t0 = time.monotonic()
    link.until(lambda: m.motors_armed() and link.relative_alt_m() > 1.0, "mission: took off", 20.0)
    link.until(lambda: not m.motors_armed(), "mission: disarmed after NAV_LAND", timeout_s)
    return {"auto_mode": auto_mode, "reached": list(link.reached), "wall_s": time.monotonic() - t0,
            "modes": list(link.modes), "landed_alt_m": link.relative_alt_m()}


def mission_round_trip(url: str, ardupilot: bool, hold_s: float = 1.0, tlog=None) -> dict:
    """Upload the square, download it back, fly it; returns what was sent, downloaded and seen."""
    link = MavutilLink(url, tlog=tlog)
    try:
        link.until(lambda: (g := link.latest("GPS_RAW_INT")) is not None and g.fix_type >= 3, "GPS 3D fix", 60.0)
        home = request_home(link, 30.0)
        if not ardupilot:
            link.param_set_bytewise_int("COM_RC_IN_MODE", 4)       # fly without RC (PX4)
        items = square_items(home, hold_s, ardupilot)
        upload(link, items)
        back = download(link)
        flown = fly_mission(link, ardupilot, len(items))
        return {"home": home, "sent": items, "back": back, **flown}
    finally:
        link.close()
