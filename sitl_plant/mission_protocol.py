"""The MAVLink mission protocol (server side) and the AUTO-mode mission runner. Pure: records in, records out.

`MissionServer.handle(msg, t_us) -> [records to send]` on the decoded records below (sitl_plant.codec makes
and encodes them), `request_list(sysid, compid, mission_type, t_us)` for MISSION_REQUEST_LIST, and
`tick(t_us)` for timeouts: upload MISSION_COUNT -> MISSION_REQUEST_INT(seq) ... -> MISSION_ACK; download
MISSION_COUNT -> MISSION_ITEM(_INT) per request -> the client's MISSION_ACK; MISSION_CLEAR_ALL,
MISSION_SET_CURRENT. Missions, fences and rally points are stored separately (mavlink.io mission protocol);
a failed or timed-out upload keeps the stored plan. Items are kept in MISSION_ITEM_INT form (global x/y in
degE7, local x/y in m * 1e4). `MissionRunner.step(pos_ned_m, vel_ned_m_s, t_us)` flies the stored items in
AUTO and returns (PositionTarget | LandRequest | ReturnRequest | None, events). Spec: docs/autopilot.md.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from vehicle_interface.frames import ned_from_zup
from vehicle_interface.geo import FlatEarth

from .inner_loops import PositionTarget

# common.xml values (checked against pymavlink in tests).
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 0, 1, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
TYPE_MISSION, TYPE_FENCE, TYPE_RALLY, TYPE_ALL = 0, 1, 2, 255
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE = 0, 1, 2, 3, 4
INVALID_SEQUENCE, DENIED, OPERATION_CANCELLED = 13, 14, 15
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH = 16, 17, 19, 20
NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 21, 22, 178
STATE_NO_MISSION, STATE_NOT_STARTED, STATE_ACTIVE, STATE_COMPLETE = 1, 2, 3, 5   # MISSION_STATE

SUPPORTED_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF,
                      DO_CHANGE_SPEED)
_POSITIONLESS = (NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED)      # their frame and x/y/z are not used
_GLOBAL_REL = (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT)
_GLOBAL_ABS = (FRAME_GLOBAL, FRAME_GLOBAL_INT)
POSITION_FRAMES = _GLOBAL_REL + _GLOBAL_ABS + (FRAME_LOCAL_NED,)
LOCAL_SCALE = 1e4          # MISSION_ITEM_INT local x/y: m * 1e4
GLOBAL_SCALE = 1e7         # MISSION_ITEM_INT global x/y: deg * 1e7
DEFAULT_TIMEOUT_US = 1_500_000      # mavlink.io: 1500 ms default, 5 retries
DEFAULT_RETRIES = 5


class MissionItem(NamedTuple):
    """One item as MISSION_ITEM_INT carries it (x/y integers: degE7 global, m * 1e4 local; z m)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = TYPE_MISSION


def is_global(frame: int) -> bool:
    return frame in _GLOBAL_REL or frame in _GLOBAL_ABS


def item_from_float(seq, frame, command, current, autocontinue, p1, p2, p3, p4, x, y, z, mission_type) -> MissionItem:
    """A MISSION_ITEM (float x/y: deg or m) as a MissionItem (integer x/y)."""
    scale = GLOBAL_SCALE if is_global(frame) else LOCAL_SCALE
    xi = int(round(x * scale)) if math.isfinite(x) else 0
    yi = int(round(y * scale)) if math.isfinite(y) else 0
    return MissionItem(seq, frame, command, current, autocontinue, p1, p2, p3, p4, xi, yi, z, mission_type)


def float_xy(item: MissionItem) -> tuple:
    """(x, y) as MISSION_ITEM carries them: degrees for global frames, metres otherwise."""
    scale = GLOBAL_SCALE if is_global(item.frame) else LOCAL_SCALE
    return item.x / scale, item.y / scale


def item_position_ned(item: MissionItem, geo: FlatEarth) -> tuple:
    """(n, e, d) m of an item around home; n and e None when x = y = 0 in a global frame ("here")."""
    if item.frame == FRAME_LOCAL_NED:
        return item.x / LOCAL_SCALE, item.y / LOCAL_SCALE, item.z
    lat, lon = item.x / GLOBAL_SCALE, item.y / GLOBAL_SCALE
    alt_amsl = geo.home_alt_m + item.z if item.frame in _GLOBAL_REL else item.z
    n, e, d = geo.ned_from_global(lat, lon, alt_amsl)
    if item.x == 0 and item.y == 0:
        return None, None, d
    return n, e, d


# ---------------------------------------------------------------------------------------------------------------
# Protocol records: decoded from (sysid/compid the sender) and encoded to (target the peer) by sitl_plant.codec.
# ---------------------------------------------------------------------------------------------------------------

class MissionCount(NamedTuple):
    sysid: int
    compid: int
    target_system: int
    target_component: int
    count: int
    mission_type: int
    raw: bytes = b""


class MissionRequestItem(NamedTuple):
    """MISSION_REQUEST_INT (int_variant) or the deprecated float MISSION_REQUEST."""
    sysid: int
    compid: int
    target_system: int
    target_component: int
    seq: int
    mission_type: int
    int_variant: bool = True
    raw: bytes = b""


class MissionItemMsg(NamedTuple):
    """MISSION_ITEM_INT (int_variant) or MISSION_ITEM (float x/y, converted by item_from_float)."""
    sysid: int
    compid: int
    target_system: int
    target_component: int
    item: MissionItem
    int_variant: bool = True
    raw: bytes = b""


class MissionAck(NamedTuple):
    sysid: int
    compid: int
    target_system: int
    target_component: int
    result: int
    mission_type: int
    raw: bytes = b""


class MissionClearAll(NamedTuple):
    sysid: int
    compid: int
    target_system: int
    target_component: int
    mission_type: int
    raw: bytes = b""


class MissionSetCurrent(NamedTuple):
    sysid: int
    compid: int
    target_system: int
    target_component: int
    seq: int
    raw: bytes = b""


class MissionCurrent(NamedTuple):
    """MISSION_CURRENT (broadcast): the active item, the item count, MISSION_STATE."""
    seq: int
    total: int
    mission_state: int


class MissionItemReached(NamedTuple):
    seq: int


class _Transfer:
    """One upload or download in progress with one peer."""

    def __init__(self, upload: bool, peer: tuple, mission_type: int, count: int, t_us: int):
        self.upload, self.peer, self.mission_type, self.count = upload, peer, mission_type, count
        self.items: list = []
        self.last_sent = None
        self.sent_us = t_us
        self.retries = 0


class MissionServer:
    """The vehicle's side of the mission protocol for one system/component id. `items(type)` the stored plan,
    `current_seq`, `version` (+1 on every change of the stored mission: a runner restarts on it)."""

    def __init__(self, sysid: int, compid: int, capacity: int = 500, timeout_us: int = DEFAULT_TIMEOUT_US,
                 max_retries: int = DEFAULT_RETRIES):
        self.sysid, self.compid = sysid, compid
        self.capacity, self.timeout_us, self.max_retries = capacity, timeout_us, max_retries
        self._plans = {TYPE_MISSION: (), TYPE_FENCE: (), TYPE_RALLY: ()}
        self.current_seq = 0
        self.version = 0
        self._tx: _Transfer | None = None

    def items(self, mission_type: int = TYPE_MISSION) -> tuple:
        return self._plans[mission_type]

    @property
    def busy(self) -> bool:
        return self._tx is not None

    def _for_me(self, msg) -> bool:
        return msg.target_system in (0, self.sysid) and msg.target_component in (0, self.compid)

    def _ack(self, peer, result: int, mission_type: int) -> MissionAck:
        return MissionAck(self.sysid, self.compid, peer[0], peer[1], result, mission_type)

    def _send(self, tx: _Transfer, rec, t_us: int) -> list:
        tx.last_sent, tx.sent_us, tx.retries = rec, t_us, 0
        return [rec]

    # -- entry points ----------------------------------------------------------------------------------------------

    def handle(self, msg, t_us: int) -> list:
        """The records to send in answer to one decoded mission record (ignored if not addressed here)."""
        if not self._for_me(msg):
            return []
        kind = type(msg)
        if kind is MissionCount:
            return self._on_count(msg, t_us)
        if kind is MissionItemMsg:
            return self._on_item(msg, t_us)
        if kind is MissionRequestItem:
            return self._on_request(msg, t_us)
        if kind is MissionAck:
            tx = self._tx
            if tx is not None and not tx.upload and tx.peer == (msg.sysid, msg.compid):
                self._tx = None          # the client's ACK ends a download
            return []
        if kind is MissionClearAll:
            return self._on_clear(msg)
        if kind is MissionSetCurrent:
            return self._on_set_current(msg)
        return []

    def request_list(self, sysid: int, compid: int, mission_type: int, t_us: int) -> list:
        """MISSION_REQUEST_LIST: MISSION_COUNT, then item requests are served until the client's ACK."""
        peer = (sysid, compid)
        if mission_type not in self._plans:
            return [self._ack(peer, UNSUPPORTED, mission_type)]
        if self._tx is not None and self._tx.upload:
            return [self._ack(peer, DENIED, mission_type)]
        n = len(self._plans[mission_type])
        rec = MissionCount(self.sysid, self.compid, sysid, compid, n, mission_type)
        if n == 0:
            self._tx = None
            return [rec]
        self._tx = _Transfer(False, peer, mission_type, n, t_us)
        return self._send(self._tx, rec, t_us)

    def tick(self, t_us: int) -> list:
        """Timeouts: resend the last request/answer after timeout_us, up to max_retries times; then the transfer
        fails (upload: MISSION_ACK OPERATION_CANCELLED, the stored plan unchanged; download: dropped)."""
        tx = self._tx
        if tx is None or tx.last_sent is None or t_us - tx.sent_us < self.timeout_us:
            return []
        if tx.retries < self.max_retries:
            tx.retries += 1
            tx.sent_us = t_us
            return [tx.last_sent]
        self._tx = None
        return [self._ack(tx.peer, OPERATION_CANCELLED, tx.mission_type)] if tx.upload else []

    # -- upload ------------------------------------------------------------------------------------------------------

    def _on_count(self, msg: MissionCount, t_us: int) -> list:
        peer = (msg.sysid, msg.compid)
        if msg.mission_type not in self._plans:
            return [self._ack(peer, UNSUPPORTED, msg.mission_type)]
        if self._tx is not None and self._tx.peer != peer:
            return [self._ack(peer, DENIED, msg.mission_type)]
        if msg.count > self.capacity:
            self._tx = None
            return [self._ack(peer, NO_SPACE, msg.mission_type)]
        if msg.count <= 0:
            self._tx = None
            self._commit(msg.mission_type, ())
            return [self._ack(peer, ACCEPTED, msg.mission_type)]
        self._tx = tx = _Transfer(True, peer, msg.mission_type, msg.count, t_us)
        return self._send(tx, self._request(tx, 0), t_us)

    def _request(self, tx: _Transfer, seq: int) -> MissionRequestItem:
        return MissionRequestItem(self.sysid, self.compid, tx.peer[0], tx.peer[1], seq, tx.mission_type)

    def _on_item(self, msg: MissionItemMsg, t_us: int) -> list:
        tx, peer, it = self._tx, (msg.sysid, msg.compid), msg.item
        if tx is None or not tx.upload or tx.peer != peer or it.mission_type != tx.mission_type:
            return []        # not in an upload with this peer: nothing to answer
        expected = len(tx.items)
        if it.seq < expected:
            return []        # a duplicate of an item already taken (our request crossed it)
        if it.seq > expected:
            return [self._ack(peer, INVALID_SEQUENCE, tx.mission_type)]   # the transfer goes on; re-requested
        result = _check_item(it)
        if result != ACCEPTED:
            self._tx = None
            return [self._ack(peer, result, tx.mission_type)]
        tx.items.append(it._replace(current=0))
        if len(tx.items) < tx.count:
            return self._send(tx, self._request(tx, len(tx.items)), t_us)
        self._tx = None
        self._commit(tx.mission_type, tuple(tx.items))
        return [self._ack(peer, ACCEPTED, tx.mission_type)]

    def _commit(self, mission_type: int, items: tuple) -> None:
        self._plans[mission_type] = items
        if mission_type == TYPE_MISSION:
            self.current_seq = 0
            self.version += 1

    # -- download, clear, set current ------------------------------------------------------------------------------

    def _on_request(self, msg: MissionRequestItem, t_us: int) -> list:
        peer = (msg.sysid, msg.compid)
        items = self._plans.get(msg.mission_type)
        if items is None:
            return [self._ack(peer, UNSUPPORTED, msg.mission_type)]
        if not 0 <= msg.seq < len(items):
            return [self._ack(peer, INVALID_SEQUENCE, msg.mission_type)]
        it = items[msg.seq]
        if msg.mission_type == TYPE_MISSION:
            it = it._replace(current=1 if msg.seq == self.current_seq else 0)
        rec = MissionItemMsg(self.sysid, self.compid, peer[0], peer[1], it, msg.int_variant)
        tx = self._tx
        if tx is not None and not tx.upload and tx.peer == peer:
            return self._send(tx, rec, t_us)
        return [rec]

    def _on_clear(self, msg: MissionClearAll) -> list:
        types = tuple(self._plans) if msg.mission_type == TYPE_ALL else (msg.mission_type,)
        if any(t not in self._plans for t in types):
            return [self._ack((msg.sysid, msg.compid), UNSUPPORTED, msg.mission_type)]
        if self._tx is not None and self._tx.mission_type in types:
            self._tx = None
        for t in types:
            self._commit(t, ())
        return [self._ack((msg.sysid, msg.compid), ACCEPTED, msg.mission_type)]

    def _on_set_current(self, msg: MissionSetCurrent) -> list:
        n = len(self._plans[TYPE_MISSION])
        if not 0 <= msg.seq < n:
            return [self._ack((msg.sysid, msg.compid), INVALID_SEQUENCE, TYPE_MISSION)]
        self.current_seq = msg.seq
        return [MissionCurrent(msg.seq, n, STATE_NOT_STARTED)]


def _check_item(it: MissionItem) -> int:
    """MAV_MISSION_RESULT for one uploaded item: ACCEPTED, UNSUPPORTED (command), UNSUPPORTED_FRAME, or an
    INVALID_PARAM for a non-finite position."""
    if it.mission_type == TYPE_MISSION:
        if it.command not in SUPPORTED_COMMANDS:
            return UNSUPPORTED
        if it.command in _POSITIONLESS:
            return ACCEPTED
    if it.frame not in POSITION_FRAMES:
        return UNSUPPORTED_FRAME
    if not math.isfinite(it.z):
        return 12            # MAV_MISSION_INVALID_PARAM7
    return ACCEPTED


# ---------------------------------------------------------------------------------------------------------------
# The mission runner (AUTO)
# ---------------------------------------------------------------------------------------------------------------

class LandRequest(NamedTuple):
    """NAV_LAND: land at (n, e) m (None: where the vehicle is); the commander flies the descent."""
    pos_ne_m: tuple | None


class ReturnRequest(NamedTuple):
    """NAV_RETURN_TO_LAUNCH: the commander's RTL takes over."""


class MissionRunner:
    """Flies stored items in order. Legs: the target moves from where the leg started to the item's position at
    `cruise_m_s` (takeoff: straight up at `climb_m_s`), feed-forward the leg's velocity; an item is reached
    within its acceptance radius (NAV_WAYPOINT param2, else `acceptance_m`), 3-D. NAV_WAYPOINT param1 and
    NAV_LOITER_TIME param1: hold (s) after reaching; NAV_LOITER_UNLIM holds for ever; DO_CHANGE_SPEED param2
    (m/s, < 0 unchanged) sets the cruise speed; NAV_LAND / NAV_RETURN_TO_LAUNCH return a request and end the
    run when `landed`. After the last item the target holds the last position (MISSION_STATE complete)."""

    def __init__(self, items, geo: FlatEarth, start_seq: int = 0, acceptance_m: float = 1.0,
                 cruise_m_s: float = 5.0, climb_m_s: float = 1.5):
        self.items, self.geo = tuple(items), geo
        self.acceptance_m, self.cruise_m_s, self.climb_m_s = acceptance_m, cruise_m_s, climb_m_s
        self.seq = start_seq
        self.finished = not self.items
        self._leg = None          # (start_ned, goal_ned, yaw, speed, t0_us) of the active item
        self._reached_us = None
        self._announced = None
        self._hold_ned = None

    def set_current(self, seq: int) -> None:
        """Jump to item `seq` (MISSION_SET_CURRENT while flying)."""
        if 0 <= seq < len(self.items):
            self.seq, self.finished, self._leg, self._reached_us = seq, False, None, None

    def step(self, pos_ned_m, vel_ned_m_s, t_us: int, landed: bool = False) -> tuple:
        """(target, events) for this frame; events MissionCurrent (on each change) and MissionItemReached."""
        events = []
        for _ in range(len(self.items) + 1):          # DO items complete at once: at most every item per frame
            if self.finished:
                return self._hold(pos_ned_m, events)
            self._announce(events)
            it = self.items[self.seq]
            if it.command == DO_CHANGE_SPEED:
                if it.param2 > 0:
                    self.cruise_m_s = float(it.param2)
                self._advance()
                continue
            if it.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
                return self._terminal(it, pos_ned_m, landed, events)
            target, done = self._nav(it, pos_ned_m, t_us, events)
            if not done:
                return target, events
            self._advance()
        return self._hold(pos_ned_m, events)

    def _announce(self, events) -> None:
        if self._announced != self.seq:
            self._announced = self.seq
            events.append(MissionCurrent(self.seq, len(self.items), STATE_ACTIVE))

    def _advance(self) -> None:
        self.seq += 1
        self._leg, self._reached_us = None, None
        if self.seq >= len(self.items):
            self.seq, self.finished = len(self.items) - 1, True

    def _hold(self, pos_ned_m, events) -> tuple:
        if self._announced != "complete":
            self._announced = "complete"
            events.append(MissionCurrent(self.seq, len(self.items), STATE_COMPLETE))
        if self._hold_ned is None:
            self._hold_ned = tuple(pos_ned_m)
        return PositionTarget(self._hold_ned, None), events

    def _terminal(self, it, pos_ned_m, landed, events) -> tuple:
        if landed:
            events.append(MissionItemReached(self.seq))
            self.finished = True
            self._hold_ned = tuple(pos_ned_m)
            return self._hold(pos_ned_m, events)
        if it.command == NAV_RETURN_TO_LAUNCH:
            return ReturnRequest(), events
        n, e, _ = item_position_ned(it, self.geo) if it.frame in POSITION_FRAMES else (None, None, 0.0)
        return LandRequest(None if n is None else (n, e)), events

    def _nav(self, it, pos_ned_m, t_us, events) -> tuple:
        """Target of a positional item and whether it is complete (reached and held)."""
        if self._leg is None:
            start = tuple(float(v) for v in pos_ned_m)
            n, e, d = item_position_ned(it, self.geo)
            goal = (start[0] if n is None else n, start[1] if e is None else e, d)
            yaw = math.radians(it.param4) if it.command == NAV_WAYPOINT and math.isfinite(it.param4) else None
            speed = self.climb_m_s if it.command == NAV_TAKEOFF else self.cruise_m_s
            if it.command == NAV_TAKEOFF:
                goal = (start[0], start[1], d)
            self._leg = (start, goal, yaw, speed, t_us)
        start, goal, yaw, speed, t0 = self._leg
        target = _carrot(start, goal, speed, (t_us - t0) * 1e-6, yaw)
        radius = it.param2 if it.command == NAV_WAYPOINT and it.param2 > 0 else self.acceptance_m
        if self._reached_us is None and math.dist(pos_ned_m, goal) <= radius:
            self._reached_us = t_us
            events.append(MissionItemReached(self.seq))
        if self._reached_us is None or it.command == NAV_LOITER_UNLIM:
            return target, False
        hold_s = it.param1 if it.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
        return target, (t_us - self._reached_us) * 1e-6 >= max(hold_s, 0.0)


def _carrot(start, goal, speed_m_s, t_s, yaw) -> PositionTarget:
    """The point `speed t` along start -> goal (the goal once past it), with the leg's velocity as feed-forward."""
    delta = [g - s for g, s in zip(goal, start)]
    length = math.sqrt(sum(c * c for c in delta))
    s = speed_m_s * t_s
    if length <= 1e-9 or s >= length or speed_m_s <= 0:
        return PositionTarget(tuple(goal), yaw)
    u = [c / length for c in delta]
    return PositionTarget(tuple(st + ui * s for st, ui in zip(start, u)), yaw, tuple(ui * speed_m_s for ui in u))


def items_from_plan(plan, geo: FlatEarth, takeoff: bool = True, frame: int = FRAME_GLOBAL_RELATIVE_ALT_INT) -> list:
    """A waypoints.MissionPlan as MISSION_ITEM_INT items: NAV_TAKEOFF to the start's height (if `takeoff`), a
    NAV_WAYPOINT to the start, then one NAV_WAYPOINT per waypoint (param1 hold s after arrival, param2 the
    plan's acceptance radius, param4 yaw deg NED). frame: GLOBAL_RELATIVE_ALT_INT (around `geo`) or LOCAL_NED."""
    if frame not in (FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_LOCAL_NED):
        raise ValueError(f"frame {frame}: use {FRAME_GLOBAL_RELATIVE_ALT_INT} (GLOBAL_RELATIVE_ALT_INT) or "
                         f"{FRAME_LOCAL_NED} (LOCAL_NED)")

    def xyz(ned):
        n, e, d = (float(v) for v in ned)
        if frame == FRAME_LOCAL_NED:
            return int(round(n * LOCAL_SCALE)), int(round(e * LOCAL_SCALE)), d
        lat, lon, _ = geo.global_from_ned(n, e, d)
        return int(round(lat * GLOBAL_SCALE)), int(round(lon * GLOBAL_SCALE)), -d

    rows = []
    start_ned = ned_from_zup(plan.start_pos_m)
    if takeoff:
        rows.append((NAV_TAKEOFF, 0.0, 0.0, xyz(start_ned)))
    rows.append((NAV_WAYPOINT, 0.0, -math.degrees(plan.start_yaw_rad), xyz(start_ned)))
    rows += [(NAV_WAYPOINT, w.hold_s, -math.degrees(w.yaw_rad), xyz(ned_from_zup(w.pos_m))) for w in plan.waypoints]
    nan = math.nan
    out = []
    for seq, (cmd, hold, yaw_deg, (x, y, z)) in enumerate(rows):
        p2 = plan.acceptance_radius_m if cmd == NAV_WAYPOINT else 0.0
        p4 = yaw_deg + 0.0 if cmd == NAV_WAYPOINT else nan
        out.append(MissionItem(seq, frame, cmd, 1 if seq == 0 else 0, 1, hold, p2, 0.0, p4, x, y, z))
    return out
