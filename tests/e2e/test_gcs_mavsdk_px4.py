"""MAVSDK-Python 4 against the real `sitl-plant --dialect px4` process, as a user scripts a PX4 vehicle (the same
script flies the real PX4 SIH: tests/e2e/gcs_clients.py)."""
import pytest

from gcs_clients import mavsdk_px4_flight, run

pytestmark = pytest.mark.e2e


def test_mavsdk_discovers_arms_takes_off_holds_flies_offboard_rates_and_lands(vehicle, explain):
    v = vehicle("px4")
    try:
        seen = run(mavsdk_px4_flight(v.mavsdk_url, takeoff_alt_m=2.5))
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{explain(v)}") from None
    assert seen["steps"] == {           # (flight_mode, in_air, landed_state) as MAVSDK reports them per step
        "boot": ("HOLD", False, "ON_GROUND"),
        "takeoff": ("TAKEOFF", True, "IN_AIR"),
        "hold": ("HOLD", True, "IN_AIR"),
        "offboard": ("OFFBOARD", True, "IN_AIR"),
        "hold after offboard": ("HOLD", True, "IN_AIR"),
        "land": ("LAND", True, "LANDING"),
    }
    assert seen["gps"].num_satellites >= 6 and seen["gps"].fix_type.name == "FIX_3D"
    assert seen["health"].is_armable
    assert abs(seen["hold_alt_m"] - 2.5) < 0.6
    assert 0.1 < seen["hover_thrust"] < 0.9                 # MPC_THR_HOVER read over the parameter protocol
    assert seen["peak_roll_rate_deg_s"] > 15.0              # the 30 deg/s roll-rate setpoint was flown
    assert v.alive(), explain(v)
