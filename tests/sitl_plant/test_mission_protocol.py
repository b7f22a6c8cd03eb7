"""The mission protocol server through the real codec bytes (a pymavlink GCS), and the AUTO mission runner."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_plant import codec as mc
from sitl_plant import mission_protocol as mp
from sitl_plant.config import MavlinkConfig
from vehicle_interface.geo import FlatEarth
from vehicle_interface.mission_files import resolve_mission

GEO = FlatEarth(47.397742, 8.545594, 488.0)
MS = 1000


class Link:
    """A pymavlink GCS (255/190) talking to a MissionServer through PlantCodec bytes."""

    def __init__(self, server=None):
        self.codec = mc.PlantCodec(MavlinkConfig())
        self.server = server or mp.MissionServer(1, 1)
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def _out(self, records):
        msgs = []
        for r in records:
            msgs += self.rx.parse_buffer(mc.encode_mission(self.codec, r)) or []
        return msgs

    def send(self, msg, t_us=0):
        evs = self.codec.decode(msg.pack(self.gcs))
        assert evs is not None and len(evs) == 1
        ev = evs[0]
        if isinstance(ev, mc.MissionRequest):
            return self._out(self.server.request_list(ev.sysid, ev.compid, ev.mission_type, t_us))
        return self._out(self.server.handle(ev, t_us))

    def tick(self, t_us):
        return self._out(self.server.tick(t_us))


def _item_msg(it: mp.MissionItem):
    return mavlink.MAVLink_mission_item_int_message(1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                                    it.mission_type)


def _same(a, b) -> bool:
    """Items equal field by field, floats at float32 precision (the wire's), NaN equal to NaN."""
    return all((x != x and y != y) or x == pytest.approx(y, rel=1e-6, abs=1e-9) for x, y in zip(a, b))


def _square_items():
    return mp.items_from_plan(resolve_mission("square"), GEO)


def _upload(link, items, mission_type=0):
    out = link.send(mavlink.MAVLink_mission_count_message(1, 1, len(items), mission_type))
    for it in items:
        assert [m.get_type() for m in out] == ["MISSION_REQUEST_INT"] and out[0].seq == it.seq
        assert (out[0].target_system, out[0].target_component) == (255, 190)
        out = link.send(_item_msg(it))
    return out


def _download(link, mission_type=0, int_variant=True):
    (cnt,) = link.send(mavlink.MAVLink_mission_request_list_message(1, 1, mission_type))
    assert cnt.get_type() == "MISSION_COUNT"
    got = []
    for seq in range(cnt.count):
        cls = mavlink.MAVLink_mission_request_int_message if int_variant else mavlink.MAVLink_mission_request_message
        (m,) = link.send(cls(1, 1, seq, mission_type))
        got.append(m)
    link.send(mavlink.MAVLink_mission_ack_message(1, 1, 0, mission_type))
    assert not link.server.busy
    return got


def test_constants_are_common_xml():
    assert (mp.FRAME_GLOBAL_RELATIVE_ALT_INT, mp.FRAME_LOCAL_NED, mp.NAV_TAKEOFF, mp.NAV_LAND, mp.NAV_LOITER_TIME,
            mp.NAV_RETURN_TO_LAUNCH, mp.DO_CHANGE_SPEED, mp.NO_SPACE, mp.INVALID_SEQUENCE, mp.UNSUPPORTED_FRAME,
            mp.OPERATION_CANCELLED, mp.DENIED, mp.STATE_COMPLETE) == (
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_TAKEOFF,
        mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_INVALID_SEQUENCE,
        mavlink.MAV_MISSION_UNSUPPORTED_FRAME, mavlink.MAV_MISSION_OPERATION_CANCELLED, mavlink.MAV_MISSION_DENIED,
        mavlink.MISSION_STATE_COMPLETE)


def test_square_converts_to_items_at_its_waypoints():
    plan = resolve_mission("square")
    items = _square_items()
    assert [it.command for it in items] == [mp.NAV_TAKEOFF] + [mp.NAV_WAYPOINT] * (1 + len(plan.waypoints))
    for it, w in zip(items[2:], plan.waypoints):
        n, e, d = mp.item_position_ned(it, GEO)
        assert (n, e, d) == pytest.approx((w.pos_m[0], -w.pos_m[1], -w.pos_m[2]), abs=0.02)   # z-up -> NED
        assert it.param1 == w.hold_s and it.param2 == plan.acceptance_radius_m
    local = mp.items_from_plan(plan, GEO, frame=mp.FRAME_LOCAL_NED)
    assert mp.item_position_ned(local[3], GEO) == pytest.approx((-3.0, 0.0, -5.0))


def test_upload_then_download_gives_the_same_items():
    link = Link()
    items = _square_items()
    out = _upload(link, items)
    assert [(m.get_type(), m.type) for m in out] == [("MISSION_ACK", mavlink.MAV_MISSION_ACCEPTED)]
    stored = link.server.items()
    assert len(stored) == len(items) and all(_same(a, b._replace(current=0)) for a, b in zip(stored, items))
    got = _download(link)
    fields = mp.MissionItem._fields
    assert len(got) == len(items)
    for m, it in zip(got, items):
        assert _same([getattr(m, f) for f in fields], it)
    assert [m.current for m in got] == [1] + [0] * (len(items) - 1)


def test_float_mission_item_upload_and_download():
    link = Link()
    link.send(mavlink.MAVLink_mission_count_message(1, 1, 1, 0))
    (ack,) = link.send(mavlink.MAVLink_mission_item_message(1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 0,
                                                            1, 2.0, 0.5, 0, 0, 47.3978, 8.5457, 10.0, 0))
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    it = link.server.items()[0]        # float32 degrees: ~1e-6 deg (0.1 m), why MISSION_ITEM_INT exists
    assert it.x == pytest.approx(473978000, abs=10) and it.y == pytest.approx(85457000, abs=10)
    (m,) = _download(link, int_variant=False)
    assert m.get_type() == "MISSION_ITEM" and m.x == pytest.approx(47.3978) and m.y == pytest.approx(8.5457)


def test_pymavlink_mavwp_items_upload(tmp_path):
    from pymavlink import mavwp
    path = tmp_path / "m.waypoints"
    path.write_text("QGC WPL 110\n"
                    "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1\n"
                    "1\t0\t3\t22\t0\t0\t0\t0\t47.397742\t8.545594\t5.0\t1\n"
                    "2\t0\t3\t16\t1.0\t0\t0\t0\t47.39780\t8.54560\t5.0\t1\n"
                    "3\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1\n")
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))
    link = Link()
    out = link.send(mavlink.MAVLink_mission_count_message(1, 1, loader.count(), 0))
    while out[0].get_type() == "MISSION_REQUEST_INT":
        wp = loader.wp(out[0].seq)        # mavwp gives MISSION_ITEM (float) messages
        out = link.send(mavlink.MAVLink_mission_item_message(1, 1, wp.seq, wp.frame, wp.command, wp.current,
                                                             wp.autocontinue, wp.param1, wp.param2, wp.param3,
                                                             wp.param4, wp.x, wp.y, wp.z, 0))
    assert out[0].type == mavlink.MAV_MISSION_ACCEPTED
    items = link.server.items()
    assert [it.command for it in items] == [16, 22, 16, 21]
    assert mp.item_position_ned(items[2], GEO)[2] == pytest.approx(-5.0)


def test_partial_upload_re_requests_then_cancels_and_keeps_the_old_plan():
    link = Link(mp.MissionServer(1, 1, timeout_us=1500 * MS, max_retries=2))
    old = _square_items()[:2]
    _upload(link, old)
    new = _square_items()
    link.send(mavlink.MAVLink_mission_count_message(1, 1, len(new), 0), 0)
    (req,) = link.send(_item_msg(new[0]), 100 * MS)
    assert req.seq == 1
    assert link.tick(1000 * MS) == []                                  # before the timeout: nothing
    (again,) = link.tick(1600 * MS)
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 1  # re-request of the missing item
    (again,) = link.tick(3100 * MS)
    assert again.seq == 1
    (ack,) = link.tick(4600 * MS)                                      # retries spent
    assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert not link.server.busy and len(link.server.items()) == 2
    # a re-request answered in time continues the upload
    link.send(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), 5000 * MS)
    link.tick(6600 * MS)
    (req,) = link.send(_item_msg(new[0]), 6700 * MS)
    (ack,) = link.send(_item_msg(new[1]), 6800 * MS)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED


def test_wrong_sequence_answered_and_transfer_goes_on():
    link = Link()
    items = _square_items()
    link.send(mavlink.MAVLink_mission_count_message(1, 1, 2, 0))
    (ack,) = link.send(_item_msg(items[1]))
    assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    (req,) = link.send(_item_msg(items[0]))
    assert req.seq == 1
    assert link.send(_item_msg(items[0])) == []           # a duplicate: ignored
    (ack,) = link.send(_item_msg(items[1]))
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    (ack,) = link.send(mavlink.MAVLink_mission_request_int_message(1, 1, 7, 0))
    assert ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE


@pytest.mark.parametrize("change,result", [
    (dict(frame=mavlink.MAV_FRAME_LOCAL_ENU), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(command=mavlink.MAV_CMD_DO_JUMP), mavlink.MAV_MISSION_UNSUPPORTED),
    (dict(z=math.nan), mavlink.MAV_MISSION_INVALID_PARAM7)])
def test_bad_items_rejected_with_their_result(change, result):
    link = Link()
    link.send(mavlink.MAVLink_mission_count_message(1, 1, 1, 0))
    (ack,) = link.send(_item_msg(_square_items()[1]._replace(seq=0, **change)))
    assert ack.type == result and not link.server.busy and link.server.items() == ()


def test_no_space_denied_and_other_targets():
    link = Link(mp.MissionServer(1, 1, capacity=3))
    (ack,) = link.send(mavlink.MAVLink_mission_count_message(1, 1, 4, 0))
    assert ack.type == mavlink.MAV_MISSION_NO_SPACE
    assert link.send(mavlink.MAVLink_mission_count_message(9, 1, 2, 0)) == []      # not for this vehicle
    link.send(mavlink.MAVLink_mission_count_message(1, 1, 2, 0))
    other = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    (ack,) = link.server.handle(link.codec.decode(mavlink.MAVLink_mission_count_message(1, 1, 2, 0).pack(other))[0], 0)
    assert ack.result == mp.DENIED and ack.target_system == 245


def test_fence_and_rally_stored_separately_and_clear_all():
    link = Link()
    _upload(link, _square_items())
    (cnt,) = link.send(mavlink.MAVLink_mission_request_list_message(1, 1, mavlink.MAV_MISSION_TYPE_FENCE))
    assert cnt.count == 0 and cnt.mission_type == mavlink.MAV_MISSION_TYPE_FENCE
    rally = [mp.MissionItem(0, mp.FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0,
                            473977000, 85455000, 10.0, mavlink.MAV_MISSION_TYPE_RALLY)]
    (ack,) = _upload(link, rally, mavlink.MAV_MISSION_TYPE_RALLY)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and len(link.server.items(mp.TYPE_RALLY)) == 1
    assert len(link.server.items()) == 7
    version = link.server.version
    (ack,) = link.send(mavlink.MAVLink_mission_clear_all_message(1, 1, 0))
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and link.server.items() == () and link.server.version > version
    assert len(link.server.items(mp.TYPE_RALLY)) == 1
    link.send(mavlink.MAVLink_mission_clear_all_message(1, 1, mavlink.MAV_MISSION_TYPE_ALL))
    assert link.server.items(mp.TYPE_RALLY) == ()


def test_set_current():
    link = Link()
    _upload(link, _square_items())
    (cur,) = link.send(mavlink.MAVLink_mission_set_current_message(1, 1, 3))
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 3 and cur.total == 7
    assert link.server.current_seq == 3
    (ack,) = link.send(mavlink.MAVLink_mission_set_current_message(1, 1, 9))
    assert ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE and link.server.current_seq == 3


def test_download_times_out_resending_the_count():
    link = Link(mp.MissionServer(1, 1, max_retries=1))
    _upload(link, _square_items()[:2])
    link.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0), 0)
    (cnt,) = link.tick(1600 * MS)
    assert cnt.get_type() == "MISSION_COUNT" and cnt.count == 2
    assert link.tick(3200 * MS) == [] and not link.server.busy


# -- runner ------------------------------------------------------------------------------------------------------

def _fly(runner, pos, t_us=0, dt_us=20 * MS, speed=3.0, steps=20000):
    """A point that moves at `speed` toward each PositionTarget: returns (events with times, last target)."""
    log, target = [], None
    pos = list(pos)
    for _ in range(steps):
        target, events = runner.step(tuple(pos), (0.0, 0.0, 0.0), t_us)
        log += [(t_us, e) for e in events]
        if runner.finished or not isinstance(target, mp.PositionTarget):
            break
        delta = [g - p for g, p in zip(target.pos_ned_m, pos)]
        dist = math.sqrt(sum(c * c for c in delta))
        step = min(dist, speed * dt_us * 1e-6)
        if dist > 0:
            pos = [p + c / dist * step for p, c in zip(pos, delta)]
        t_us += dt_us
    return log, target, pos, t_us


def test_runner_flies_the_square_in_order_with_holds():
    items = _square_items()
    runner = mp.MissionRunner(items, GEO, cruise_m_s=2.0)
    log, target, pos, t_end = _fly(runner, (0.0, 0.0, 0.0))
    reached = [(t, e.seq) for t, e in log if isinstance(e, mp.MissionItemReached)]
    current = [e.seq for _, e in log if isinstance(e, mp.MissionCurrent) and e.mission_state == mp.STATE_ACTIVE]
    assert [s for _, s in reached] == list(range(len(items)))
    assert current == list(range(len(items)))
    assert isinstance(log[-1][1], mp.MissionCurrent) and log[-1][1].mission_state == mp.STATE_COMPLETE
    # each hold is respected: the next item starts >= param1 after the previous was reached
    starts = {e.seq: t for t, e in log if isinstance(e, mp.MissionCurrent) and e.mission_state == mp.STATE_ACTIVE}
    done = [t for t, e in log if isinstance(e, mp.MissionCurrent) and e.mission_state == mp.STATE_COMPLETE]
    starts[len(items)] = done[0]
    for (t_r, seq) in reached:
        assert starts[seq + 1] - t_r >= items[seq].param1 * 1e6 - 1
        assert starts[seq + 1] - t_r < items[seq].param1 * 1e6 + 40 * MS
    # reached only within the acceptance radius of the waypoint
    assert math.dist(pos, mp.item_position_ned(items[-1], GEO)) <= items[-1].param2 + 1e-9


def test_runner_carrot_and_speed_change():
    items = [mp.MissionItem(0, mp.FRAME_MISSION, mp.DO_CHANGE_SPEED, 1, 1, 1.0, 4.0, -1, 0, 0, 0, 0.0),
             mp.MissionItem(1, mp.FRAME_LOCAL_NED, mp.NAV_WAYPOINT, 0, 1, 0.0, 0.5, 0, math.nan, 200000, 0, -5.0)]
    runner = mp.MissionRunner(items, GEO)
    target, events = runner.step((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), 0)
    assert runner.seq == 1 and [e.seq for e in events] == [0, 1]
    assert target.pos_ned_m == pytest.approx((0.0, 0.0, -5.0)) and target.vel_ff_ned_m_s == pytest.approx((4, 0, 0))
    target, _ = runner.step((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), 1_000_000)
    assert target.pos_ned_m == pytest.approx((4.0, 0.0, -5.0)) and target.yaw_rad is None
    target, _ = runner.step((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), 9_000_000)
    assert target.pos_ned_m == pytest.approx((20.0, 0.0, -5.0)) and target.vel_ff_ned_m_s == (0.0, 0.0, 0.0)


def test_runner_loiter_unlimited_never_ends_and_land_waits_for_touchdown():
    loiter = [mp.MissionItem(0, mp.FRAME_LOCAL_NED, mp.NAV_LOITER_UNLIM, 1, 1, 0, 0, 0, 0, 10000, 0, -3.0)]
    runner = mp.MissionRunner(loiter, GEO)
    log, target, _, _ = _fly(runner, (1.0, 0.0, -3.0), steps=500)
    assert not runner.finished and [type(e).__name__ for _, e in log] == ["MissionCurrent", "MissionItemReached"]
    land = [mp.MissionItem(0, mp.FRAME_GLOBAL_RELATIVE_ALT_INT, mp.NAV_LAND, 1, 1, 0, 0, 0, 0, 0, 0, 0.0),
            mp.MissionItem(1, mp.FRAME_MISSION, mp.NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)]
    runner = mp.MissionRunner(land, GEO)
    target, _ = runner.step((2.0, 1.0, -3.0), (0.0, 0.0, 0.0), 0)
    assert target == mp.LandRequest(None)
    target, events = runner.step((2.0, 1.0, 0.0), (0.0, 0.0, 0.0), 10 * MS, landed=True)
    assert runner.finished and isinstance(target, mp.PositionTarget)
    assert mp.MissionItemReached(0) in events
    rtl = mp.MissionRunner(land[1:], GEO)
    assert rtl.step((0.0, 0.0, -3.0), (0.0, 0.0, 0.0), 0)[0] == mp.ReturnRequest()


def test_runner_events_encode_to_mission_current_and_reached():
    codec = mc.PlantCodec(MavlinkConfig())
    rx = mavlink.MAVLink(None)
    (cur,) = rx.parse_buffer(mc.encode_mission(codec, mp.MissionCurrent(2, 7, mp.STATE_ACTIVE)))
    assert (cur.get_type(), cur.seq, cur.total, cur.mission_state) == ("MISSION_CURRENT", 2, 7, 3)
    (r,) = rx.parse_buffer(mc.encode_mission(codec, mp.MissionItemReached(2)))
    assert (r.get_type(), r.seq) == ("MISSION_ITEM_REACHED", 2)
