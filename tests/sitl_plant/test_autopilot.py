"""The Autopilot glue (sitl_plant.autopilot) flown in-process on PlantSim, the way PlantProcess._run_vehicle
wires it: arm -> takeoff -> hold -> offboard rates -> hold -> land -> disarmed by landing (px4), mode and
landed_state checked at each step; a parameter change reaching the inner loops; a mission uploaded over the
mission protocol flown in AUTO with every item reached; the ground acceptance (pinned in severe wind, a hard
landing a crash)."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sitl_plant import codec as mc
from sitl_plant import mission_protocol as mp
from sitl_plant.autopilot import Ack, Autopilot
from sitl_plant.commander import SetAttitudeTarget
from sitl_plant.config import load_plant_config
from sitl_plant.dialects import Mav
from sitl_plant.plant import PlantSim
from sitl_plant.process import start_state
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.frames import flu_from_frd
from vehicle_interface.geo import FlatEarth
from vehicle_interface.vehicle import load_vehicle

VEHICLE = load_vehicle()
GCS = 245


class Flight:
    """One Autopilot on one PlantSim, stepped per frame like the process loop."""

    def __init__(self, dialect, wind=None, start_ned=(0.0, 0.0, 0.0)):
        cfg = load_plant_config()
        if wind:
            cfg = replace(cfg, wind=replace(cfg.wind, **wind))
        self.cfg = cfg
        self.plant = PlantSim(cfg, VEHICLE, start_state(start_ned, 0.0), cfg.seed)
        self.ap = Autopilot(dialect, cfg, VEHICLE)
        self.dt_s = 1.0 / cfg.frame_rate_hz
        self.out = []
        self.est = fields_from_sensors(self.plant.sensors())

    @property
    def c(self):
        return self.ap.commander

    def frame(self, sp=None):
        if sp is not None:
            self.ap.on_event(sp, self.plant.time_us)
        self.est = fields_from_sensors(self.plant.sensors())
        (thrust_n, torque), out = self.ap.actuate(self.est, self.plant.time_us, self.plant.landed, self.dt_s)
        self.out += out
        self.plant.armed = self.c.armed
        self.plant.apply_physical((thrust_n, *flu_from_frd(torque)))
        self.plant.step_frame()

    def run(self, seconds, until=None, sp=None):
        for _ in range(int(seconds / self.dt_s)):
            self.frame(sp() if callable(sp) else sp)
            if until is not None and until():
                return True
        return until is None

    def command(self, command, *params):
        p = tuple(params) + (0.0,) * (7 - len(params))
        out = self.ap.on_event(mc.Command(GCS, 190, command, p, 1, 1, b""), self.plant.time_us)
        return out[0].result if out else None

    @property
    def height_m(self):
        return -self.est.pos_ned_m[2]


def test_px4_arm_takeoff_hold_offboard_rates_hold_land_disarmed_by_landing():
    f = Flight("px4")
    f.run(0.5)
    assert (f.c.mode, f.c.landed_state, f.c.armed) == ("AUTO.LOITER", Mav.LANDED_ON_GROUND, False)
    assert f.command(Mav.CMD_COMPONENT_ARM_DISARM, 1.0) == Mav.RESULT_ACCEPTED
    f.run(0.5)
    assert f.plant.landed and f.height_m < 0.01              # armed in Hold on the ground: idle, stays put
    assert f.command(Mav.CMD_NAV_TAKEOFF, *([math.nan] * 7)) == Mav.RESULT_ACCEPTED
    f.run(1.0)
    assert (f.c.mode, f.c.landed_state) == ("AUTO.TAKEOFF", Mav.LANDED_TAKEOFF)
    assert f.run(15.0, until=lambda: f.c.mode == "AUTO.LOITER")           # takeoff done -> Hold
    f.run(3.0)
    assert f.c.landed_state == Mav.LANDED_IN_AIR and abs(f.height_m - 2.5) < 0.3     # MIS_TAKEOFF_ALT
    hover = f.ap.loops.hover_thrust_01
    level = SetAttitudeTarget(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hover, sysid=GCS)
    f.run(1.5, sp=level)                                       # > 1 s of setpoints before OFFBOARD is taken
    result = f.ap.on_event(mc.SetMode(GCS, 190, 1, 1, 6 << 16, b""), f.plant.time_us)   # PX4 main mode 6
    assert result[0] == Ack(Mav.CMD_DO_SET_MODE, Mav.RESULT_ACCEPTED, GCS, 190)
    roll = SetAttitudeTarget(128, (1.0, 0.0, 0.0, 0.0), (math.radians(30), 0.0, 0.0), hover, sysid=GCS)
    f.run(0.2, sp=roll)
    assert f.c.mode == "OFFBOARD" and math.degrees(f.est.omega_frd_rad_s[0]) > 15.0    # the rate is flown
    f.run(0.2, sp=roll._replace(body_rate_frd_rad_s=(-math.radians(30), 0.0, 0.0)))
    f.run(0.5, sp=level)
    assert f.command(Mav.CMD_DO_SET_MODE, 1.0, 4.0, 3.0) == Mav.RESULT_ACCEPTED        # AUTO.LOITER
    f.run(3.0)
    assert (f.c.mode, f.c.landed_state) == ("AUTO.LOITER", Mav.LANDED_IN_AIR) and f.height_m > 1.0
    assert f.command(Mav.CMD_NAV_LAND) == Mav.RESULT_ACCEPTED
    f.run(1.0)
    assert (f.c.mode, f.c.landed_state) == ("AUTO.LAND", Mav.LANDED_LANDING)
    assert f.run(30.0, until=lambda: not f.c.armed)
    assert f.c.landed_state == Mav.LANDED_ON_GROUND and f.height_m < 0.01
    texts = [r.text for r in f.out if type(r).__name__ == "Text"]
    assert "Disarmed by landing\t" in texts and "Takeoff detected\t" in texts
    assert not any(td.crash for td in f.plant.touchdowns)
    assert [m for m, _ in f.ap.modes] == ["AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LOITER", "OFFBOARD", "AUTO.LOITER",
                                          "AUTO.LAND", "AUTO.LOITER"]   # disarmed: back to the user's mode
    assert [a for a, _ in f.ap.arming] == [True, False]


def test_a_gain_parameter_rebuilds_the_inner_loops_and_a_bad_value_is_refused():
    f = Flight("px4")
    before = f.ap.loops
    ev = mc.ParamRequest("set", GCS, 190, 1, "MC_ROLLRATE_P", -1, b"", 0.2, 9)
    out = f.ap.on_event(ev, 0)
    assert out[0].param_id == "MC_ROLLRATE_P" and out[0].value == pytest.approx(0.2)
    assert f.ap.loops is not before and f.ap.loops.g.rate[0].p == pytest.approx(0.2)
    out = f.ap.on_event(ev._replace(param_id="MPC_THR_HOVER", param_value=5.0), 0)   # outside 0.1..0.8
    assert out[0].value == pytest.approx(f.ap.params.get("MPC_THR_HOVER")) and "outside" in out[1].text


def _upload(ap, items, t_us=0):
    out = ap.on_event(mp.MissionCount(GCS, 190, 1, 1, len(items), 0), t_us)
    while out and type(out[0]) is mp.MissionRequestItem:
        out = ap.on_event(mp.MissionItemMsg(GCS, 190, 1, 1, items[out[0].seq]), t_us)
    return out


def test_px4_mission_uploaded_then_flown_in_auto_mission_with_every_item_reached():
    f = Flight("px4")
    geo = FlatEarth(f.cfg.mavlink.home_lat_deg, f.cfg.mavlink.home_lon_deg, f.cfg.mavlink.home_alt_m)
    L = mp.LOCAL_SCALE
    items = [mp.MissionItem(0, mp.FRAME_LOCAL_NED, mp.NAV_TAKEOFF, 1, 1, 0, 0, 0, math.nan, 0, 0, -3.0),
             mp.MissionItem(1, mp.FRAME_LOCAL_NED, mp.NAV_WAYPOINT, 0, 1, 0.5, 0.5, 0, math.nan, int(4 * L), 0, -3.0),
             mp.MissionItem(2, mp.FRAME_LOCAL_NED, mp.NAV_LAND, 0, 1, 0, 0, 0, math.nan, int(4 * L), 0, 0.0)]
    assert _upload(f.ap, items)[0].result == mp.ACCEPTED
    assert geo is not None and len(f.ap.mission_server.items()) == 3
    assert f.command(Mav.CMD_DO_SET_MODE, 1.0, 4.0, 4.0) == Mav.RESULT_ACCEPTED        # AUTO.MISSION
    assert f.command(Mav.CMD_COMPONENT_ARM_DISARM, 1.0) == Mav.RESULT_ACCEPTED
    assert f.run(60.0, until=lambda: not f.c.armed)
    reached = [r.seq for r in f.out if type(r) is mp.MissionItemReached]
    assert reached == [0, 1, 2]
    assert abs(f.est.pos_ned_m[0] - 4.0) < 0.3 and f.height_m < 0.01


def test_after_touchdown_in_severe_wind_the_vehicle_stays_within_10_cm_for_60_s():
    f = Flight("px4", wind={"turbulence": "severe", "mean_speed_m_s": 10.0, "mean_from_deg": 30.0})
    f.command(Mav.CMD_COMPONENT_ARM_DISARM, 1.0)
    f.command(Mav.CMD_NAV_TAKEOFF, *([math.nan] * 7))
    assert f.run(20.0, until=lambda: f.c.mode == "AUTO.LOITER")
    f.command(Mav.CMD_NAV_LAND)
    assert f.run(40.0, until=lambda: not f.c.armed)
    td = f.plant.touchdowns[-1]
    assert not td.crash
    worst = 0.0
    for _ in range(int(60.0 / f.dt_s)):
        f.frame()
        worst = max(worst, math.dist(f.est.pos_ned_m[:2], td.pos_ned_m[:2]))
    assert worst < 0.1 and f.plant.landed


def test_a_hard_landing_is_reported_as_a_crash():
    f = Flight("px4", start_ned=(0.0, 0.0, -5.0))          # a forced disarm at 5 m: free fall
    f.c.armed = True
    f.run(0.2)
    assert f.command(Mav.CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == Mav.RESULT_ACCEPTED
    assert f.run(3.0, until=lambda: f.plant.landed)
    td = f.plant.touchdowns[-1]
    assert td.crash and td.speed_m_s > f.cfg.ground.crash_speed_m_s
