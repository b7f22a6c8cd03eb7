"""The controller flown through the plant's px4 / ardupilot inner loops by the setpoint path
(mission.setpoint_flight): at the matched horizon the rate loop hands the demanded torque through, and the
flight stays within a few per cent of the native thrust/torque flight."""
from dataclasses import replace

import pytest

from mission.inprocess import fly
from mission.metrics import iae_per_axis
from mission.setpoint_flight import dialect_path, fly_through_loops, matched_horizons
from offboard_ctrl.config import load_controller_config
from sitl_plant.config import load_plant_config
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.vehicle import load_vehicle

SECONDS = 2.0


def _setup():
    plant_cfg = replace(load_plant_config().with_wind("light"), fidelity="rigid_body")
    return plant_cfg, load_vehicle(plant_cfg.vehicle), load_controller_config(), resolve_mission("hover")


def _fly(dialect, kind, scale):
    plant_cfg, vehicle, ctrl_cfg, plan = _setup()
    return fly_through_loops(plant_cfg, vehicle, ctrl_cfg, "SF-DOBC", plan, 1,
                             dialect_path(dialect, vehicle, kind, scale), dialect, duration_s=SECONDS)


@pytest.fixture(scope="module")
def native_iae():
    plant_cfg, vehicle, ctrl_cfg, plan = _setup()
    return iae_per_axis(fly(plant_cfg, vehicle, ctrl_cfg, vehicle, "SF-DOBC", plan, 1, duration_s=SECONDS).log, plan)


def test_matched_horizons_follow_from_the_gains_and_the_torque_scale():
    v = load_vehicle("default")
    # PX4 MC_ROLLRATE_P 0.15 and the vehicle's 0.5 N m: 0.005796 / 0.075; ATC_ANG_RLL_P 4.5: 1 / 4.5
    assert matched_horizons("px4", v)["rates"][0] == pytest.approx(0.005796 / (0.15 * 0.5), rel=1e-12)
    assert matched_horizons("ardupilot", v)["attitude"][0] == pytest.approx(1 / 4.5, rel=1e-12)


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_rates_at_the_matched_horizon_realise_the_demanded_torque_and_fly_like_native(dialect, native_iae):
    f = _fly(dialect, "rates", 1.0)
    assert f.crash is None and f.thrust_clipped_frames == 0
    assert max(f.torque_error_rel[:2]) < 0.3
    for axis in "xyz":
        assert f.iae[axis] == pytest.approx(native_iae[axis], rel=0.1)


def test_a_quarter_of_the_matched_horizon_loses_most_of_the_torque():
    matched, short = _fly("px4", "rates", 1.0), _fly("px4", "rates", 0.25)
    # the rate loop is asked for a quarter of the torque (minus what its integrator makes up)
    assert min(short.torque_error_rel[:2]) > 2.0 * max(matched.torque_error_rel[:2])


def test_attitude_at_the_matched_horizon_flies_like_native(native_iae):
    f = _fly("px4", "attitude", 1.0)
    assert f.crash is None and max(f.torque_error_rel[:2]) < 0.3
    for axis in "xyz":
        assert f.iae[axis] == pytest.approx(native_iae[axis], rel=0.1)
