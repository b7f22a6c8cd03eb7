"""pymavlink's mavutil, the way MAVProxy drives ArduCopter, against the real `sitl-plant --dialect ardupilot`
(the same script flies the real ArduCopter SITL: tests/e2e/gcs_clients.py)."""
import pytest

from gcs_clients import ardupilot_guided_nogps_flight

pytestmark = pytest.mark.e2e


def test_mavutil_guided_nogps_attitude_thrust_climb_roll_and_land(vehicle, explain):
    v = vehicle("ardupilot")
    try:
        seen = ardupilot_guided_nogps_flight(v.mavutil_url, climb_m=3.0)
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{explain(v)}") from None
    assert (seen["mav_type"], seen["autopilot"]) == (2, 3)       # MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA
    assert seen["boot_mode"] == "STABILIZE" and seen["armed_mode"] == "GUIDED_NOGPS"
    assert seen["modes"] == ["STABILIZE", "GUIDED_NOGPS", "LAND"]
    assert seen["climb_alt_m"] > 3.0
    assert abs(seen["roll_deg"] - 10.0) < 1.0
    assert abs(seen["landed_alt_m"]) < 0.5
    assert v.alive(), explain(v)
