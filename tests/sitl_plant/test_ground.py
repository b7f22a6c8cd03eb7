"""Ground contact (sitl_plant.ground) in both fidelities, in-process: a landed vehicle is pinned in severe wind,
lifts off when thrust - weight + F_z > 0, is levelled with its rates zeroed; touchdowns are classified as
crashes or landings with their speed and tilt; the realtime failsafe says which on disarming."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sitl_plant.clock import PlantClock
from sitl_plant.config import ConfigError, GroundConfig, default_path, load_plant_config
from sitl_plant.ground import Touchdown, classify, tilt_deg
from sitl_plant.plant import PlantSim
from vehicle_interface.frames import euler_from_unit_quaternion
from vehicle_interface.vehicle import load_vehicle

VEHICLE = load_vehicle()
WEIGHT_N = VEHICLE.mass_kg * VEHICLE.gravity_m_s2
FIDELITIES = ("paper", "rigid_body")
STEPS_PER_S = 1000                                   # the packaged physics_rate_hz


def make_plant(fidelity, z_m=0.3, vz_m_s=-0.5, roll_rad=0.0, yaw_rad=0.7, roll_rate=0.0, wind=None, **ground):
    cfg = load_plant_config()
    assert cfg.physics_rate_hz == STEPS_PER_S
    cfg = replace(cfg, fidelity=fidelity, wind=replace(cfg.wind, **(wind or {})),
                  ground=replace(cfg.ground, **ground))
    start = [1.0, -2.0, z_m, 0.0, 0.0, vz_m_s, roll_rad, 0.0, yaw_rad, roll_rate, 0.0, 0.0]
    return PlantSim(cfg, VEHICLE, start, seed=4)


def fly_to_ground(plant, thrust_n=WEIGHT_N, max_s=5.0):
    """Step with `thrust_n` (no torque) until landed; the 12-state of the step before the touchdown."""
    before = list(plant.state)
    for _ in range(int(max_s * STEPS_PER_S)):
        plant.apply_physical((thrust_n, 0.0, 0.0, 0.0))
        before = list(plant.state)
        plant.step_physics()
        if plant.landed:
            return before
    raise AssertionError("no touchdown")


SEVERE = {"turbulence": "severe", "mean_speed_m_s": 10.0, "mean_from_deg": 30.0}


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("thrust_n", [0.0, WEIGHT_N * (1.0 - 1e-3)], ids=["zero-thrust", "just-below-weight"])
def test_a_landed_vehicle_stays_at_its_touchdown_point_in_severe_wind(fidelity, thrust_n):
    plant = make_plant(fidelity, wind=SEVERE)
    fly_to_ground(plant, thrust_n=0.9 * WEIGHT_N)
    td = plant.touchdowns[0]
    x0, y0 = plant.state[0], plant.state[1]
    assert (td.pos_ned_m[0], -td.pos_ned_m[1], td.pos_ned_m[2]) == (x0, y0, 0.0)
    worst_m, strongest_n = 0.0, 0.0
    for _ in range(60 * STEPS_PER_S):
        plant.apply_physical((thrust_n, 0.0, 0.0, 0.0))
        plant.step_physics()
        s = plant.state
        worst_m = max(worst_m, math.hypot(s[0] - x0, s[1] - y0, s[2]))
        f = plant.wind.state.force_zup_n
        strongest_n = max(strongest_n, math.hypot(f[0], f[1]))
        assert plant.landed
    assert worst_m <= 0.1
    assert strongest_n > 2.0                         # the wind did push: 10 m/s mean at 0.25 N s/m, plus gusts
    assert len(plant.touchdowns) == 1
    assert plant.sensors().specific_force_flu_m_s2 == (0.0, 0.0, VEHICLE.gravity_m_s2)   # at rest: reads +g


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_lifts_off_when_thrust_exceeds_weight(fidelity):
    plant = make_plant(fidelity, z_m=0.0, vz_m_s=0.0)
    assert plant.landed and plant.touchdowns == []          # started on the ground: no touchdown
    for _ in range(STEPS_PER_S):
        plant.apply_physical((WEIGHT_N, 0.0, 0.0, 0.0))     # net upward force 0: stays
        plant.step_physics()
    assert plant.landed and plant.state[2] == 0.0
    for _ in range(STEPS_PER_S):
        plant.apply_physical((1.1 * WEIGHT_N, 0.0, 0.0, 0.0))
        plant.step_physics()
    assert not plant.landed
    if fidelity == "paper":                                 # from the first step: 1 s at 0.1 g
        assert plant.state[2] == pytest.approx(0.5 * 0.1 * VEHICLE.gravity_m_s2, rel=1e-9)
    else:                                                   # the rotors' 30 ms lag and the body drag slow it
        assert 0.3 < plant.state[2] < 0.49 and plant.state[5] > 0.5


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("up_force_n, lifts", [(1.0, True), (0.4, False)])
def test_an_upward_test_force_counts_in_the_net_upward_force(fidelity, up_force_n, lifts):
    """thrust weight - 0.5 N plus an upward constant force: lifts off when the force exceeds 0.5 N."""
    plant = make_plant(fidelity, z_m=0.0, vz_m_s=0.0, wind={"constant_force_ned_n": (0.0, 0.0, -up_force_n)})
    for _ in range(STEPS_PER_S // 2):
        plant.apply_physical((WEIGHT_N - 0.5, 0.0, 0.0, 0.0))
        plant.step_physics()
    assert plant.landed is not lifts
    assert (plant.state[2] > 0.01) is lifts


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("vz_m_s, roll_deg, crash, why", [
    (-0.5, 0.0, False, "within limits"),
    (-5.0, 0.0, True, "impact speed 5.00 m/s > 3 m/s"),
    (-0.5, 70.0, True, "tilt 70.0 deg > 60 deg"),
    (-5.0, 127.0, True, "impact speed 5.01 m/s > 3 m/s; tilt 127.0 deg > 60 deg"),   # + g 1 ms of fall
])
def test_touchdowns_are_classified_with_their_speed_and_tilt(fidelity, vz_m_s, roll_deg, crash, why):
    """From 2 mm (at most 4 ms of fall): level with thrust = weight the speed holds; tilted with no thrust
    (no torque: the tilt holds) it gains at most g 4 ms = 0.04 m/s."""
    plant = make_plant(fidelity, z_m=0.002, vz_m_s=vz_m_s, roll_rad=math.radians(roll_deg))
    fly_to_ground(plant, thrust_n=WEIGHT_N if roll_deg == 0.0 else 0.0)
    [td] = plant.touchdowns
    assert isinstance(td, Touchdown) and td.crash is crash and why in td.reason, td
    assert td.speed_m_s == pytest.approx(abs(vz_m_s), abs=0.045)
    assert td.tilt_deg == pytest.approx(roll_deg, abs=0.5)
    assert td.t_s == pytest.approx(plant.time_s) and td.pos_ned_m[2] == 0.0
    assert td.describe().startswith("crashed at t=" if crash else "landed at t=")
    assert f"impact {td.speed_m_s:.2f} m/s, tilt {td.tilt_deg:.1f} deg" in td.describe()


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_touchdown_levels_the_vehicle_keeps_its_heading_and_zeroes_rates(fidelity):
    plant = make_plant(fidelity, z_m=0.1, vz_m_s=-1.0, roll_rad=0.35, roll_rate=1.0, yaw_rad=2.5)
    before = fly_to_ground(plant)
    s = plant.state
    assert s[2:8] == [0.0] * 6 and s[9:12] == [0.0] * 3
    assert s[8] == pytest.approx(before[8], abs=0.01)            # heading kept (one step of yaw rate at most)
    assert plant.sensors().omega_flu_rad_s == (0.0, 0.0, 0.0)
    roll, pitch, yaw = euler_from_unit_quaternion(plant.sensors().q_wxyz)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12) and yaw == pytest.approx(s[8], abs=1e-9)
    if fidelity == "rigid_body":
        assert plant.model.body_state[10:13] == [0.0, 0.0, 0.0]
    for _ in range(200):                                          # torques do not tip a landed vehicle
        plant.apply_physical((0.5 * WEIGHT_N, 0.3, -0.3, 0.05))
        plant.step_physics()
    assert plant.landed and plant.state[6:12] == [0.0, 0.0, s[8], 0.0, 0.0, 0.0]


def test_classify_and_tilt_at_the_limits():
    cfg = GroundConfig(crash_speed_m_s=3.0, crash_tilt_deg=60.0)
    assert classify(3.0, 60.0, cfg)[0] is False                   # at the limit: still a landing
    assert classify(3.01, 0.0, cfg) == (True, "impact speed 3.01 m/s > 3 m/s")
    assert classify(0.0, 60.5, cfg) == (True, "tilt 60.5 deg > 60 deg")
    assert tilt_deg(1.0) == 0.0 and tilt_deg(-1.0) == 180.0 and tilt_deg(0.5) == pytest.approx(60.0)
    assert tilt_deg(1.0 + 1e-15) == 0.0                            # rounding past 1 does not raise


def test_ground_limits_come_from_the_config_and_bad_values_are_named(tmp_path):
    plant = make_plant("paper", z_m=0.05, vz_m_s=-1.0, crash_speed_m_s=0.8)
    fly_to_ground(plant)
    assert plant.touchdowns[0].crash and "> 0.8 m/s" in plant.touchdowns[0].reason
    text = default_path("plant.yaml").read_text()
    bad = tmp_path / "plant.yaml"
    bad.write_text(text.replace("crash_tilt_deg: 60.0", "crash_tilt_deg: 0.0"))
    with pytest.raises(ConfigError, match="crash_tilt_deg"):
        load_plant_config(bad)
    bad.write_text(text.replace("crash_speed_m_s: 3.0", "crash_speed_m_s: 3.0\n  friction: 1.0"))
    with pytest.raises(ConfigError, match="friction"):
        load_plant_config(bad)


# -- the realtime failsafe's touchdown ----------------------------------------------------------------------------

def failsafe_run(plant, frames=2000):
    """PlantClock.realtime_inputs with no setpoint ever (failsafe from the first frame): its messages."""
    said = []

    def set_armed(armed):
        plant.armed = armed
        plant.apply_physical((0.0, 0.0, 0.0, 0.0))

    clock = PlantClock(plant.cfg.clock, None, plant, VEHICLE, 2000, said.append, lambda: False, set_armed)
    for _ in range(frames):
        clock.realtime_inputs(timeout_us=-1)
        plant.step_frame()
    return clock, said


def test_failsafe_says_landed_for_a_gentle_touchdown():
    plant = make_plant("paper", z_m=0.3, vz_m_s=0.0)
    clock, said = failsafe_run(plant)
    [td] = plant.touchdowns
    assert not td.crash and 0.3 < td.speed_m_s < 0.6 and td.tilt_deg < 1.0      # the hold's 0.5 m/s down
    assert said[-1] == f"failsafe: {td.describe()}: disarmed" and said[-1].startswith("failsafe: landed at t=")
    assert clock.failsafe["touchdown_crash"] is False and not plant.armed and plant.landed


@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_failsafe_says_crashed_for_a_hard_tilted_impact(fidelity):
    """The issue's case: 5 m/s down after a 127-degree roll. The hold's thrust, still at its maximum from the
    fall, hops the vehicle off the ground after the crash; the message names the crash all the same."""
    plant = make_plant(fidelity, z_m=0.2, vz_m_s=-5.0, roll_rad=math.radians(127.0))
    clock, said = failsafe_run(plant)
    td = plant.touchdowns[0]
    assert td.crash and td.speed_m_s > 4.9 and td.tilt_deg > 100.0
    assert said[-1].startswith("failsafe: crashed at t=") and f"impact {td.speed_m_s:.2f} m/s" in said[-1]
    assert "impact speed" in said[-1] and "tilt" in said[-1] and said[-1].endswith(": disarmed")
    assert clock.failsafe["touchdown_crash"] is True and not plant.armed


def test_failsafe_on_the_ground_already_disarms_without_a_touchdown():
    plant = make_plant("paper", z_m=0.0, vz_m_s=0.0)
    clock, said = failsafe_run(plant, frames=3)
    assert said[-1] == "failsafe: on the ground at t=0.000 s: disarmed" and clock.failsafe["touchdown_crash"] is None
