"""The commander's rules per dialect, flown on a kinematic stand-in for the plant and the inner loops."""
import math
from types import SimpleNamespace

import pytest

from sitl_plant.commander import (MOTORS_OFF, NATIVE, SetAttitudeTarget, ClimbRateAttitudeTarget, Commander,
                                  AttitudeTarget, GeofenceBox, Home, SetPositionTargetLocal, PositionTarget, RateTarget,
                                  VelocityTarget)
from sitl_plant.dialects import Mav, dialect_for

# Firmware defaults of the parameters the commander reads (PX4 commander/mc_pos_control/navigator params,
# ArduCopter Parameters.cpp / AC_WPNav / AP_Arming); the ParamStore ships the same values.
PX4_DEFAULTS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "COM_DISARM_LAND": 2.0, "COM_DISARM_PRFLT": 10.0,
                "MIS_TAKEOFF_ALT": 2.5, "MPC_TKO_SPEED": 1.5, "MPC_LAND_SPEED": 0.7, "MPC_Z_V_AUTO_DN": 1.5,
                "MPC_LAND_ALT1": 10.0, "MPC_LAND_ALT2": 5.0, "MPC_XY_CRUISE": 5.0, "RTL_RETURN_ALT": 60.0,
                "RTL_CONE_ANG": 45.0, "RTL_LAND_DELAY": 0.0, "GF_ACTION": 2}
ARDU_DEFAULTS = {"GUID_OPTIONS": 0, "GUID_TIMEOUT": 3.0, "DISARM_DELAY": 10, "PILOT_SPEED_UP": 250,
                 "LAND_SPEED": 50, "LAND_ALT_LOW": 1000, "WPNAV_SPEED_DN": 150, "WPNAV_SPEED": 1000,
                 "RTL_ALT": 1500, "RTL_LOIT_TIME": 5000, "FENCE_ACTION": 1}
DT_US = 10_000           # 100 Hz frames
LEVEL = (1.0, 0.0, 0.0, 0.0)


class Params(dict):
    pass


def cmd(command, *params):
    p = list(params) + [0.0] * (7 - len(params))
    return SimpleNamespace(command=command, params=tuple(p))


class Sim:
    """Kinematic vehicle: follows position/velocity targets with a speed-limited P law; thrust 0..1 targets climb at
    (thrust - 0.5) * 4 m/s, climb-rate targets at their rate; MOTORS_OFF falls at 3 m/s; the ground is down = 0."""

    def __init__(self, dialect, overrides=None, **kw):
        defaults = PX4_DEFAULTS if dialect == "px4" else ARDU_DEFAULTS
        self.params = Params({**defaults, **(overrides or {})})
        self.c = Commander(dialect_for(dialect), self.params, None, Home(), **kw)
        self.pos = [0.0, 0.0, 0.0]
        self.t_us = 0
        self.texts = []
        self.target = None
        self.log = []           # (t_s, mode, landed_state, armed, pos_ned_m)

    @property
    def est(self):
        return SimpleNamespace(pos_ned_m=tuple(self.pos), vel_ned_m_s=(0.0, 0.0, 0.0), q_wxyz=LEVEL)

    @property
    def landed(self):
        return self.pos[2] >= 0.0

    def step(self, setpoint=None):
        self.t_us += DT_US
        self.target = self.c.update(self.t_us, self.est, self.landed, setpoint)
        self.texts += self.c.take_texts()
        self._move(self.target, DT_US * 1e-6)
        self.log.append((self.t_us * 1e-6, self.c.mode, self.c.landed_state, self.c.armed, tuple(self.pos)))
        return self.target

    def _move(self, target, dt):
        v = [0.0, 0.0, 0.0]
        if isinstance(target, PositionTarget):
            v = [max(-8.0, min(8.0, 2.0 * (s - p) + f)) for s, p, f in zip(target.pos_ned_m, self.pos,
                                                                          target.vel_ff_ned_m_s)]
        elif isinstance(target, VelocityTarget):
            v = list(target.vel_ned_m_s)
        elif isinstance(target, (RateTarget, AttitudeTarget)):
            v = [0.0, 0.0, -(target.thrust_01 - 0.5) * 4.0]
        elif isinstance(target, ClimbRateAttitudeTarget):
            v = [0.0, 0.0, -target.climb_rate_m_s]
        elif target == MOTORS_OFF:
            v = [0.0, 0.0, 3.0]
        for i in range(3):
            self.pos[i] += v[i] * dt
        self.pos[2] = min(self.pos[2], 0.0)

    def run(self, seconds, setpoint=None, until=None):
        for _ in range(int(round(seconds * 1e6 / DT_US))):
            self.step(setpoint() if callable(setpoint) else setpoint)
            if until is not None and until(self):
                return True
        return False

    def command(self, command, *params):
        result, texts = self.c.on_command(cmd(command, *params), self.t_us)
        self.texts += texts
        return result, [t for _, t in texts]


RATES_SP = SetAttitudeTarget(128, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)   # body rates + thrust (type_mask 128)
ARM, DISARM = (Mav.CMD_COMPONENT_ARM_DISARM, 1.0), (Mav.CMD_COMPONENT_ARM_DISARM, 0.0)
PX4_OFFBOARD = (Mav.CMD_DO_SET_MODE, 1.0, 6.0)
PX4_HOLD = (Mav.CMD_DO_SET_MODE, 1.0, 4.0, 3.0)


def streaming(sim, period_s, sp=RATES_SP):
    """A setpoint every period_s (None between)."""
    every = int(round(period_s * 1e6 / DT_US))
    return lambda: sp if (sim.t_us // DT_US) % every == 0 else None


# -- PX4 ---------------------------------------------------------------------------------------------------------
# Texts, results and HEARTBEATs are those of the PX4 SITL snapshot in ../shared/autopilots, read with pymavlink on
# its GCS link (docs/vehicle.md); PX4 ends its STATUSTEXTs with a tab.

def _px4_take_off(s):
    """Arm and take off to MIS_TAKEOFF_ALT; returns once in Hold."""
    s.step()
    s.command(*ARM)
    s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    s.run(10, until=lambda x: x.c.mode == "AUTO.LOITER")


def test_px4_boots_disarmed_in_hold_standby_on_the_ground():
    s = Sim("px4")
    assert s.step() == MOTORS_OFF
    hb = s.c.heartbeat()
    assert (hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status) == (Mav.AUTOPILOT_PX4, 29, 0x03040000,
                                                                               Mav.STATE_STANDBY)
    assert s.c.landed_state == Mav.LANDED_ON_GROUND


def test_px4_arm_and_forced_disarm_rules():
    s = Sim("px4")
    s.step()
    assert s.command(*ARM) == (Mav.RESULT_ACCEPTED, ["Armed by external command\t"])
    assert s.texts[-1][0] == Mav.SEVERITY_INFO
    assert s.c.heartbeat()[2:] == (157, 0x03040000, Mav.STATE_ACTIVE)
    s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    assert s.run(5, until=lambda x: x.pos[2] < -2.0)
    assert s.command(*DISARM) == (Mav.RESULT_TEMPORARILY_REJECTED, ["Disarming denied: not landed\t"])
    assert s.texts[-1][0] == Mav.SEVERITY_CRITICAL and s.c.armed
    assert s.command(Mav.CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == (Mav.RESULT_ACCEPTED,
                                                                    ["Disarmed by external command\t"])
    assert not s.c.armed and s.step() == MOTORS_OFF


def test_px4_offboard_needs_a_stream_of_2_hz_for_more_than_1_s_when_armed():
    s = Sim("px4")
    s.step()
    s.command(*ARM)
    rejected = (Mav.RESULT_TEMPORARILY_REJECTED, [])           # no STATUSTEXT (printRejectMode: Mission Planner only)
    assert s.command(*PX4_OFFBOARD) == rejected
    s.run(0.9, streaming(s, 0.1))
    assert s.command(*PX4_OFFBOARD) == rejected                  # 0.9 s of stream: not yet
    s.run(0.3, streaming(s, 0.1))
    assert s.command(*PX4_OFFBOARD) == (Mav.RESULT_ACCEPTED, [])
    assert s.c.mode == "OFFBOARD"
    assert isinstance(s.step(RATES_SP), RateTarget)
    assert s.c.heartbeat()[2:4] == (129, 0x00060000)              # body rates alone: no attitude control flag


def test_px4_offboard_stream_below_2_hz_never_qualifies():
    s = Sim("px4")
    s.step()
    s.command(*ARM)
    s.run(3.0, streaming(s, 0.6))                                  # 1.7 Hz
    assert s.command(*PX4_OFFBOARD)[0] == Mav.RESULT_TEMPORARILY_REJECTED


def test_px4_disarmed_mode_switch_is_accepted_then_arming_checks_the_mode():
    s = Sim("px4")
    s.step()
    assert s.command(*PX4_OFFBOARD) == (Mav.RESULT_ACCEPTED, [])   # UserModeIntention: any mode while disarmed
    assert s.c.heartbeat()[2:] == (1, 0x00060000, Mav.STATE_UNINIT)           # measured: no flags, UNINIT
    denied = (Mav.RESULT_TEMPORARILY_REJECTED, ["Arming denied: Resolve system health failures first\t"])
    assert s.command(*ARM) == denied
    assert s.command(Mav.CMD_DO_SET_MODE, 1.0, 4.0, 4.0) == (Mav.RESULT_ACCEPTED, [])   # AUTO.MISSION, no mission
    assert s.c.heartbeat()[2:] == (29, 0x04040000, Mav.STATE_UNINIT)
    assert s.command(*ARM) == denied and not s.c.armed
    s.run(1.2, streaming(s, 0.1))
    s.command(*PX4_OFFBOARD)
    assert s.command(*ARM)[0] == Mav.RESULT_ACCEPTED


def test_px4_takeoff_hold_land_sequence_and_auto_disarm():
    s = Sim("px4")
    s.step()
    s.command(*ARM)
    assert s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN) == (
        Mav.RESULT_ACCEPTED, ["Using default takeoff altitude: 2.5 m\t"])
    assert s.c.mode == "AUTO.TAKEOFF" and s.c.heartbeat()[2:4] == (157, 0x02040000)
    s.run(10, until=lambda x: x.c.mode == "AUTO.LOITER")
    assert s.c.mode == "AUTO.LOITER" and s.pos[2] == pytest.approx(-2.5, abs=0.2)      # MIS_TAKEOFF_ALT
    states = [ls for _, _, ls, _, _ in s.log]
    assert states[0] == Mav.LANDED_ON_GROUND and Mav.LANDED_TAKEOFF in states
    s.run(1.0)
    assert s.c.landed_state == Mav.LANDED_IN_AIR and s.pos[2] == pytest.approx(-2.5, abs=0.05)
    assert s.command(Mav.CMD_NAV_LAND) == (Mav.RESULT_ACCEPTED, ["Landing at current position\t"])
    assert s.c.heartbeat()[2:4] == (157, 0x06040000)
    s.run(2.0)
    assert s.c.landed_state == Mav.LANDED_LANDING
    s.run(15, until=lambda x: not x.c.armed)
    assert [t for _, t in s.texts] == ["Armed by external command\t", "Using default takeoff altitude: 2.5 m\t",
                                       "Takeoff detected\t", "Landing at current position\t", "Landing detected\t",
                                       "Disarmed by landing\t"]
    assert s.c.landed_state == Mav.LANDED_ON_GROUND and not s.c.armed
    assert s.c.mode == "AUTO.LOITER"          # back to the user's last lasting mode (Hold) after the disarm


def test_px4_takeoff_to_param7_amsl():
    s = Sim("px4")
    s.c.home = Home((0.0, 0.0, 0.0), origin_alt_amsl_m=488.0)
    s.step()
    s.command(*ARM)
    assert s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 492.0) == (Mav.RESULT_ACCEPTED, [])
    s.run(10, until=lambda x: x.c.mode == "AUTO.LOITER")
    assert s.pos[2] == pytest.approx(-4.0, abs=0.2)


def test_px4_auto_disarm_timing_after_touchdown():
    s = Sim("px4")
    _px4_take_off(s)
    s.command(Mav.CMD_NAV_LAND)
    s.run(20, until=lambda x: x.landed)
    t_touch = s.t_us * 1e-6
    s.run(10, until=lambda x: not x.c.armed)
    # land detector 1 s + COM_DISARM_LAND 2 s (measured: "Landing detected" to "Disarmed by landing" 2.0 s)
    assert s.t_us * 1e-6 - t_touch == pytest.approx(3.0, abs=0.02)


def test_px4_preflight_auto_disarm():
    s = Sim("px4")
    s.step()
    s.command(*ARM)
    s.run(11, until=lambda x: not x.c.armed)
    assert s.t_us * 1e-6 == pytest.approx(10.02, abs=0.02)                        # COM_DISARM_PRFLT
    assert s.texts[-1] == (Mav.SEVERITY_INFO, "Disarmed by auto preflight disarming\t")


def _px4_in_offboard(overrides=None):
    s = Sim("px4", overrides)
    _px4_take_off(s)
    hover = SetAttitudeTarget(0, LEVEL, (0.0, 0.0, 0.0), 0.5)
    s.run(1.5, streaming(s, 0.05, hover))
    assert s.command(*PX4_OFFBOARD)[0] == Mav.RESULT_ACCEPTED
    s.run(1.0, streaming(s, 0.05, hover))
    return s, hover


def test_px4_offboard_loss_goes_to_position_mode_after_com_of_loss_t():
    s, hover = _px4_in_offboard()
    assert s.c.heartbeat()[2:] == (145, 0x00060000, Mav.STATE_ACTIVE)     # attitude setpoints: + STABILIZE
    s.step(hover)
    t_last = s.t_us
    s.run(3.0, until=lambda x: x.c.mode != "OFFBOARD")
    assert s.c.mode == "POSCTL"
    assert 1.0 < (s.t_us - t_last) * 1e-6 <= 1.0 + DT_US * 1e-6 + 1e-9             # COM_OF_LOSS_T = 1 s
    assert s.texts[-1] == (Mav.SEVERITY_CRITICAL, "Failsafe activated\t")
    assert s.c.heartbeat()[2:] == (209, 0x00030000, Mav.STATE_CRITICAL)             # measured after 1.07 s
    z = s.pos[2]
    s.run(2.0)
    assert isinstance(s.target, PositionTarget) and s.pos[2] == pytest.approx(z, abs=0.05)  # position hold
    s.run(1.5, streaming(s, 0.05, hover))            # the fallback clears with its cause: back to the user's mode
    assert s.c.mode == "OFFBOARD" and s.c.failsafe is None


def test_px4_after_a_failsafe_landing_the_vehicle_returns_to_the_users_mode():
    s, hover = _px4_in_offboard()
    s.run(2.0)                                        # stream stopped: POSCTL
    s.command(Mav.CMD_NAV_LAND)
    s.run(20, until=lambda x: not x.c.armed)
    assert not s.c.armed and s.c.mode == "OFFBOARD"   # measured: HEARTBEAT OFFBOARD, base_mode 17, UNINIT
    assert s.c.heartbeat()[2:] == (17, 0x00060000, Mav.STATE_UNINIT)


@pytest.mark.parametrize("action, mode", [(3, "AUTO.RTL"), (4, "AUTO.LAND"), (5, "AUTO.LOITER")])
def test_px4_offboard_loss_actions(action, mode):
    s, hover = _px4_in_offboard({"COM_OBL_RC_ACT": action, "COM_OF_LOSS_T": 0.5})
    s.step(hover)
    t_last = s.t_us
    s.run(2.0, until=lambda x: x.c.mode != "OFFBOARD")
    assert s.c.mode == mode and 0.5 < (s.t_us - t_last) * 1e-6 <= 0.51 + 1e-9


def test_px4_offboard_targets_follow_the_setpoint_kind():
    s, hover = _px4_in_offboard()
    assert isinstance(s.step(hover), AttitudeTarget)                  # attitude wins when both are given
    both = SetAttitudeTarget(0, (0.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0), 0.6)   # q with norm < 0.001 ignored
    assert s.step(both) == RateTarget((0.1, 0.0, 0.0), 0.6)
    vel = SetPositionTargetLocal(0b110111000111, (NAN,) * 3, (1.0, 0.0, 0.0), NAN, NAN)
    assert s.step(vel) == VelocityTarget((1.0, 0.0, 0.0), None)
    pos = SetPositionTargetLocal(0b100111111000, (5.0, 0.0, -3.0), (NAN,) * 3, 0.5, NAN)
    assert s.step(pos) == PositionTarget((5.0, 0.0, -3.0), 0.5, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("return_alt_m, climb_to_m", [(5.0, 5.0), (60.0, 13.0)])
def test_px4_rtl_returns_home_and_lands(return_alt_m, climb_to_m):
    """Return at RTL_RETURN_ALT, lower inside the 45 deg cone (13 m away: 13 m); texts as PX4 SITL gave them."""
    s, hover = _px4_in_offboard({"RTL_RETURN_ALT": return_alt_m})
    s.c.home = Home((0.0, 0.0, 0.0), origin_alt_amsl_m=490.0)
    go = SetPositionTargetLocal(0b110111111000, (12.0, -5.0, -3.0), (NAN,) * 3, NAN, NAN)
    s.run(8.0, streaming(s, 0.05, go))
    assert math.dist(s.pos[:2], (12.0, -5.0)) < 0.2
    assert s.command(Mav.CMD_NAV_RETURN_TO_LAUNCH) == (Mav.RESULT_ACCEPTED, ["Returning to launch\t"])
    s.run(60, until=lambda x: not x.c.armed)
    assert not s.c.armed and math.dist(s.pos[:2], (0.0, 0.0)) < 0.3 and s.pos[2] == 0.0
    rtl = [(ls, pos) for _, m, ls, _, pos in s.log if m == "AUTO.RTL"]
    assert min(pos[2] for _, pos in rtl) == pytest.approx(-climb_to_m, abs=0.35)   # climbed first
    assert max(ls for ls, _ in rtl) == Mav.LANDED_LANDING
    texts = [t for _, t in s.texts]
    start = f"RTL: start return at {490 + climb_to_m:.0f} m ({climb_to_m:.0f} m above destination)\t"
    assert texts[texts.index("Returning to launch\t"):] == [
        "Returning to launch\t", start, "RTL: land at destination\t", "Landing detected\t", "Disarmed by landing\t"]


def test_px4_takeoff_in_the_air_is_a_new_climb():
    s = Sim("px4")
    _px4_take_off(s)
    assert s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN) == (
        Mav.RESULT_ACCEPTED, ["Using default takeoff altitude: 2.5 m\t"])     # measured: accepted in the air
    assert s.c.mode == "AUTO.TAKEOFF"


def test_px4_hold_by_do_set_mode_and_reposition():
    s = Sim("px4")
    s.step()
    s.command(Mav.CMD_DO_SET_MODE, 1.0, 3.0)
    assert s.command(*PX4_HOLD) == (Mav.RESULT_ACCEPTED, [])
    assert s.c.mode == "AUTO.LOITER" and s.c.heartbeat().custom_mode == 0x03040000
    assert s.command(Mav.CMD_DO_REPOSITION, -1.0, 0.0)[0] == Mav.RESULT_UNSUPPORTED
    assert s.command(Mav.CMD_DO_REPOSITION, -1.0, 1.0) == (Mav.RESULT_ACCEPTED, [])


def test_px4_auto_sub_modes_as_measured():
    s = Sim("px4")
    assert s.command(Mav.CMD_DO_SET_MODE, 1.0, 4.0, 7.0) == (Mav.RESULT_TEMPORARILY_REJECTED,
                                                             ["Unsupported auto mode\t"])
    assert s.command(Mav.CMD_DO_SET_MODE, 1.0, 4.0, 9.0) == (Mav.RESULT_ACCEPTED, [])     # precision landing
    assert s.c.heartbeat().custom_mode == 0x09040000


def test_px4_mission_start_without_mission_is_denied():
    s = Sim("px4")
    assert s.command(Mav.CMD_MISSION_START) == (Mav.RESULT_DENIED, ["Mission start denied! No valid mission\t"])


class StubMission:
    """MissionRunner stand-in: one waypoint, then done."""

    def __init__(self):
        self.available = True
        self.started = []

    def start(self, t_us):
        self.started.append(t_us)

    def step(self, est, t_us):
        return PositionTarget((3.0, 4.0, -2.0)), [("MISSION_CURRENT", 0)]


def test_px4_mission_start_arms_and_flies_the_runner():
    mission = StubMission()
    s = Sim("px4", mission=mission)
    s.step()
    assert s.command(Mav.CMD_MISSION_START) == (Mav.RESULT_ACCEPTED, ["Armed by external command\t"])
    assert s.c.mode == "AUTO.MISSION" and s.c.armed and mission.started == [s.t_us]
    s.run(6.0)
    assert math.dist(s.pos, (3.0, 4.0, -2.0)) < 0.05
    assert s.c.take_events() == [("MISSION_CURRENT", 0)] * 600 and s.c.take_events() == []


def test_arming_only_on_the_ground():
    for dialect, text in (("px4", "Arming denied: Resolve system health failures first\t"),
                          ("ardupilot", "Arm: Vehicle not landed")):
        s = Sim(dialect)
        s.pos = [0.0, 0.0, -10.0]
        s.step()
        result, texts = s.command(*ARM)
        assert result != Mav.RESULT_ACCEPTED and texts[0] == text and not s.c.armed


def test_px4_geofence_breach_holds():
    s, hover = _px4_in_offboard()
    s.c.fence = GeofenceBox(north_m=(-5.0, 5.0), east_m=(-5.0, 5.0), max_height_m=10.0)
    go = SetPositionTargetLocal(0b110111000111, (NAN,) * 3, (2.0, 0.0, 0.0), NAN, NAN)
    s.run(5.0, streaming(s, 0.05, go), until=lambda x: x.c.mode != "OFFBOARD")
    assert s.c.mode == "AUTO.LOITER" and 5.0 < s.pos[0] < 5.1
    assert s.texts[-2:] == [(Mav.SEVERITY_CRITICAL, "Geofence: exceeding maximum distance to Home"),
                            (Mav.SEVERITY_CRITICAL, "Failsafe activated\t")]              # as PX4 SITL said
    assert s.c.heartbeat()[2:] == (157, 0x03040000, Mav.STATE_CRITICAL)


# -- ArduCopter --------------------------------------------------------------------------------------------------

ARDU_MODE = Mav.CMD_DO_SET_MODE


def test_ardupilot_boots_stabilize_standby():
    s = Sim("ardupilot")
    assert s.step() == MOTORS_OFF
    hb = s.c.heartbeat()
    assert (hb.autopilot, hb.custom_mode, hb.base_mode, hb.system_status) == (
        Mav.AUTOPILOT_ARDUPILOTMEGA, 0, 1 | 16 | 64, Mav.STATE_STANDBY)


@pytest.mark.parametrize("mode, number", [("LAND", 9), ("RTL", 6), ("CIRCLE", 7), ("BRAKE", 17)])
def test_ardupilot_arming_refused_in_modes_that_do_not_allow_it(mode, number):
    s = Sim("ardupilot")
    s.step()
    assert s.command(ARDU_MODE, 1.0, float(number)) == (Mav.RESULT_ACCEPTED, [])
    assert s.command(*ARM) == (Mav.RESULT_FAILED, [f"Arm: {mode} mode not armable"])
    assert not s.c.armed


def test_ardupilot_arms_in_guided_nogps_and_stays_standby_on_the_ground():
    s = Sim("ardupilot")
    s.step()
    s.command(ARDU_MODE, 1.0, 20.0)
    assert s.command(*ARM) == (Mav.RESULT_ACCEPTED, ["Arming motors"])
    s.step()
    assert s.c.armed and s.c.system_status == Mav.STATE_STANDBY          # land_complete: STANDBY though armed
    assert s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)[0] == Mav.RESULT_FAILED   # no user takeoff


def test_ardupilot_auto_without_mission_as_measured():
    s = Sim("ardupilot")
    s.step()
    assert s.command(ARDU_MODE, 1.0, 3.0) == (Mav.RESULT_ACCEPTED, [])             # disarmed: any mode
    assert s.command(*ARM) == (Mav.RESULT_FAILED, ["Arm: Mode requires mission", "PreArm: Mode requires mission"])
    s.command(ARDU_MODE, 1.0, 4.0)
    s.command(*ARM)
    s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
    s.run(3.0)
    assert s.command(ARDU_MODE, 1.0, 3.0) == (Mav.RESULT_FAILED, ["Mode change to AUTO failed: init failed"])
    assert s.texts[-1] == (Mav.SEVERITY_WARNING, "Mode change to AUTO failed: init failed")
    assert s.c.mode == "GUIDED"


def test_ardupilot_unknown_mode_number():
    s = Sim("ardupilot")
    assert s.command(ARDU_MODE, 1.0, 8.0) == (Mav.RESULT_FAILED, ["No such mode 8"])


def test_ardupilot_guided_takeoff_climbs_to_param7_then_land_disarms_at_land_complete():
    s = Sim("ardupilot")
    s.step()
    s.command(ARDU_MODE, 1.0, 4.0)
    assert s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)[0] == Mav.RESULT_FAILED      # disarmed
    s.command(*ARM)
    assert s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == (Mav.RESULT_ACCEPTED, [])
    s.run(1.0)
    assert s.c.landed_state == Mav.LANDED_TAKEOFF and s.c.system_status == Mav.STATE_ACTIVE
    assert s.c.heartbeat().base_mode & Mav.GUIDED_ENABLED
    s.run(6.0)
    assert s.pos[2] == pytest.approx(-5.0, abs=0.1) and s.c.landed_state == Mav.LANDED_IN_AIR
    assert s.command(*DISARM) == (Mav.RESULT_FAILED, [])                 # in the air, not forced
    assert s.command(Mav.CMD_NAV_LAND) == (Mav.RESULT_ACCEPTED, [])
    assert s.c.heartbeat().custom_mode == 9
    s.run(30, until=lambda x: x.landed)
    t_touch = s.t_us
    s.run(5, until=lambda x: not x.c.armed)
    assert (s.t_us - t_touch) * 1e-6 == pytest.approx(1.0, abs=0.02)     # ModeLand disarms at land_complete


def test_ardupilot_disarm_delay_after_arming_on_the_ground():
    s = Sim("ardupilot")
    s.step()
    s.command(*ARM)
    s.run(11, until=lambda x: not x.c.armed)
    assert s.t_us * 1e-6 == pytest.approx(10.01, abs=0.02)              # DISARM_DELAY 10 s
    assert s.texts[-1] == (Mav.SEVERITY_INFO, "Disarming motors")


def test_ardupilot_forced_disarm_in_the_air():
    s = Sim("ardupilot")
    s.step()
    s.command(ARDU_MODE, 1.0, 4.0)
    s.command(*ARM)
    s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    s.run(3.0)
    assert s.command(Mav.CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == (Mav.RESULT_ACCEPTED, ["Disarming motors"])
    assert s.step() == MOTORS_OFF


def _ardu_nogps_flying(overrides=None):
    s = Sim("ardupilot", overrides)
    s.step()
    s.command(ARDU_MODE, 1.0, 20.0)
    s.command(*ARM)
    climb = SetAttitudeTarget(0, LEVEL, (0.0, 0.0, 0.0), 0.75)
    s.run(2.0, streaming(s, 0.05, climb))
    return s


def test_ardupilot_guided_nogps_thrust_is_a_climb_rate_by_default():
    s = _ardu_nogps_flying()
    assert s.pos[2] < -1.0
    hold = SetAttitudeTarget(0, (0.9962, 0.0872, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)
    target = s.step(hold)
    assert target == ClimbRateAttitudeTarget((0.9962, 0.0872, 0.0, 0.0), 0.0)       # 0.5 = hold altitude
    assert s.step(SetAttitudeTarget(0, LEVEL, (0.0,) * 3, 1.0)).climb_rate_m_s == pytest.approx(2.5)  # PILOT_SPEED_UP
    assert s.step(SetAttitudeTarget(0, LEVEL, (0.0,) * 3, 0.0)).climb_rate_m_s == pytest.approx(-1.5)


def test_ardupilot_guided_nogps_thrust_is_thrust_with_guid_options_bit_3():
    s = _ardu_nogps_flying({"GUID_OPTIONS": 8})
    assert s.step(SetAttitudeTarget(0, LEVEL, (0.0,) * 3, 0.62)) == AttitudeTarget(LEVEL, 0.62)


def test_ardupilot_guid_timeout_levels_and_holds_height_in_mode_and_armed():
    s = _ardu_nogps_flying()
    tilted = SetAttitudeTarget(0, (0.9962, 0.0872, 0.0, 0.0), (0.0, 0.0, 0.0), 0.7)
    s.step(tilted)
    t_last = s.t_us
    s.run(5.0, until=lambda x: isinstance(x.target, ClimbRateAttitudeTarget) and x.target.q_wxyz == LEVEL)
    assert (s.t_us - t_last) * 1e-6 == pytest.approx(3.01, abs=0.011)            # GUID_TIMEOUT 3 s
    assert s.target == ClimbRateAttitudeTarget(LEVEL, 0.0)
    assert s.c.mode == "GUIDED_NOGPS" and s.c.armed and s.c.failsafe is None


def test_ardupilot_attitude_setpoints_are_ignored_outside_guided():
    s = Sim("ardupilot")
    s.step()
    s.command(*ARM)                                                      # STABILIZE
    target = s.step(SetAttitudeTarget(0, LEVEL, (0.0,) * 3, 0.9))
    assert isinstance(target, PositionTarget)


def test_ardupilot_rtl_returns_loiters_and_lands():
    s = Sim("ardupilot", {"RTL_ALT": 400, "RTL_LOIT_TIME": 2000})
    s.step()
    s.command(ARDU_MODE, 1.0, 4.0)
    s.command(*ARM)
    s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    s.run(3.0)
    go = SetPositionTargetLocal(0b110111111000, (8.0, 6.0, -2.0), (NAN,) * 3, NAN, NAN)
    s.run(6.0, streaming(s, 0.05, go))
    assert math.dist(s.pos[:2], (8.0, 6.0)) < 0.2
    s.command(Mav.CMD_NAV_RETURN_TO_LAUNCH)
    assert s.c.heartbeat().custom_mode == 6
    s.run(60, until=lambda x: not x.c.armed)
    assert not s.c.armed and math.dist(s.pos[:2], (0.0, 0.0)) < 0.3
    rtl = [(t, pos) for t, m, _, _, pos in s.log if m == "RTL"]
    assert min(pos[2] for _, pos in rtl) == pytest.approx(-4.0, abs=0.35)     # climbed to RTL_ALT 4 m
    home_t = next(t for t, pos in rtl if math.dist(pos[:2], (0.0, 0.0)) < 0.5)
    descent_t = next(t for t, pos in rtl if t > home_t and pos[2] > -3.5)
    assert descent_t - home_t >= 2.0                                         # RTL_LOIT_TIME 2 s over home


def test_ardupilot_geofence_breach_returns():
    s = _ardu_nogps_flying()
    s.c.fence = GeofenceBox(north_m=(-50.0, 50.0), east_m=(-50.0, 50.0), max_height_m=3.0)
    climb = SetAttitudeTarget(0, LEVEL, (0.0, 0.0, 0.0), 0.9)
    s.run(5.0, streaming(s, 0.05, climb), until=lambda x: x.c.mode != "GUIDED_NOGPS")
    assert s.c.mode == "RTL" and s.pos[2] == pytest.approx(-3.0, abs=0.05)
    assert (Mav.SEVERITY_CRITICAL, "Fence Breached") in s.texts
    assert s.c.system_status == Mav.STATE_ACTIVE                     # not one of ArduCopter's failsafes


# -- generic -----------------------------------------------------------------------------------------------------

def test_generic_is_todays_native_path():
    s = Sim("generic", armed=True)
    s.pos = [0.0, 0.0, -5.0]                                         # the paper's runs start hovering, armed
    assert s.step() == NATIVE
    assert s.c.on_command(cmd(Mav.CMD_DO_SET_MODE, 1.0, 4.0), s.t_us) is None     # the link answers UNSUPPORTED
    assert s.c.on_command(cmd(Mav.CMD_NAV_TAKEOFF), s.t_us) is None
    assert s.command(*DISARM) == (Mav.RESULT_ACCEPTED, [])            # no checks, as before dialects
    assert s.step() == MOTORS_OFF
    assert s.c.heartbeat() == dialect_for("generic").heartbeat("NATIVE", False, Mav.STATE_STANDBY)
    assert s.command(*ARM) == (Mav.RESULT_ACCEPTED, []) and s.step() == NATIVE


NAN = float("nan")


# -- battery -----------------------------------------------------------------------------------------------------

def test_battery_model_drains_at_its_current():
    from sitl_plant.battery import Battery, BatteryConfig
    b = Battery(BatteryConfig(capacity_mah=1000.0, cells=4, armed_current_a=36.0, idle_current_a=0.0))
    assert b.voltage_v == pytest.approx(16.8)
    b.step(10.0, armed=True)                                         # 36 A for 10 s = 100 mAh
    assert b.consumed_mah == pytest.approx(100.0) and b.remaining_01 == pytest.approx(0.9)
    assert b.voltage_v == pytest.approx(4 * (3.5 + 0.7 * 0.9))
    b.step(10.0, armed=False)
    assert b.consumed_mah == pytest.approx(100.0)


PX4_BAT = {"BAT_LOW_THR": 0.15, "BAT_CRIT_THR": 0.07, "BAT_EMERGEN_THR": 0.05}


def _battery(start, armed_current_a=36.0):
    from sitl_plant.battery import Battery, BatteryConfig
    return Battery(BatteryConfig(capacity_mah=1000.0, armed_current_a=armed_current_a, idle_current_a=0.0,
                                 start_remaining_01=start))


@pytest.mark.parametrize("act, mode", [(0, "AUTO.LOITER"), (1, "AUTO.RTL"), (2, "AUTO.LAND"), (3, "AUTO.RTL")])
def test_px4_low_battery_actions(act, mode):
    s = Sim("px4", {**PX4_BAT, "COM_LOW_BAT_ACT": act}, battery=_battery(0.2))
    _px4_take_off(s)
    assert s.run(30, until=lambda x: x.c.battery.remaining_01 < 0.069)
    texts = [t for _, t in s.texts]
    assert "Low battery level, return advised\t" in texts
    assert s.c.mode == mode
    if act == 0:
        assert "Critical battery level, land now\t" in texts and s.c.failsafe is None
    else:
        assert "Failsafe activated\t" in texts and s.c.system_status == Mav.STATE_CRITICAL


ARDU_BAT = {"BATT_LOW_VOLT": 14.5, "BATT_CRT_VOLT": 0.0, "BATT_LOW_TIMER": 10.0, "BATT_FS_CRT_ACT": 0}


def test_ardupilot_low_battery_rtl_after_batt_low_timer():
    s = Sim("ardupilot", {**ARDU_BAT, "BATT_FS_LOW_ACT": 2}, battery=_battery(0.185, armed_current_a=3.6))
    s.step()
    s.command(ARDU_MODE, 1.0, 4.0)
    s.command(*ARM)
    s.command(Mav.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    assert s.run(30, until=lambda x: x.c.battery.voltage_v < 14.5)
    assert s.pos[2] == pytest.approx(-3.0, abs=0.1)
    t_below = s.t_us
    s.run(15, until=lambda x: x.c.mode == "RTL")
    assert (s.t_us - t_below) * 1e-6 == pytest.approx(10.0, abs=0.02)       # BATT_LOW_TIMER
    assert s.texts[-1][0] == Mav.SEVERITY_CRITICAL and s.texts[-1][1].startswith("Battery 1 is low 14.")
    assert s.c.system_status == Mav.STATE_CRITICAL
