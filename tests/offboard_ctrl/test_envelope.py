"""The controller's safety envelope (offboard_ctrl.envelope): each breach returns its reason, inside returns None."""
import math

import pytest

from offboard_ctrl.envelope import SafetyEnvelope
from offboard_ctrl.measurement import Measurement
from offboard_ctrl.setpoint_path import TYPE_MASK_ATTITUDE, TYPE_MASK_RATES, AutopilotSetpoint
from offboard_ctrl.targets import EnvelopeLimits
from vehicle_interface.frames import quaternion_from_euler

LIMITS = EnvelopeLimits(max_tilt_deg=45.0, max_body_rate_deg_s=200.0, max_thrust_01=0.9,
                        geofence_half_width_m=10.0, geofence_max_up_m=8.0, geofence_max_down_m=1.0)
HOME = (2.0, -3.0, -0.5)
ENV = SafetyEnvelope(LIMITS).with_home(HOME)


def _meas(pos=(2.0, -3.0, -5.5), q=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), sf=(0.0, 0.0, -9.81)):
    return Measurement(0, pos, (0.0, 0.0, 0.0), q, omega, sf)


def _rates(rates=(0.0, 0.0, 0.0), thrust=0.5):
    return AutopilotSetpoint(TYPE_MASK_RATES, (1.0, 0.0, 0.0, 0.0), rates, thrust, False)


def _att(q, thrust=0.5):
    return AutopilotSetpoint(TYPE_MASK_ATTITUDE, q, (0.0, 0.0, 0.0), thrust, False)


def test_inside_the_envelope_is_none():
    q = quaternion_from_euler(math.radians(44.0), 0.0, 2.0)
    assert ENV.check(_meas(q=q, omega=(math.radians(199.0), 0, 0)), _rates((math.radians(199.0), 0, 0), 0.89)) is None
    assert ENV.check(_meas(pos=(11.9, 6.9, -8.4)), _att(q)) is None      # corners of the box, 7.9 m up
    assert ENV.check(_meas()) is None                                    # no setpoint yet


@pytest.mark.parametrize("meas,setpoint,reason", [
    (_meas(pos=(float("nan"), 0.0, 0.0)), None, "measurement not finite (NaN or inf)"),
    (_meas(sf=(0.0, float("inf"), 0.0)), None, "measurement not finite (NaN or inf)"),
    (_meas(), _rates((0.0, float("nan"), 0.0)), "setpoint not finite (NaN or inf)"),
    (_meas(), _rates(thrust=float("nan")), "setpoint not finite (NaN or inf)"),
    (_meas(q=quaternion_from_euler(0.0, math.radians(50.0), 0.0)), None, "tilt 50.0 deg above the limit 45 deg"),
    (_meas(), _att(quaternion_from_euler(math.radians(-46.0), 0.0, 0.0)),
     "commanded tilt 46.0 deg above the limit 45 deg"),
    (_meas(omega=(0.0, 0.0, math.radians(-250.0))), None, "body rate 250 deg/s above the limit 200 deg/s"),
    (_meas(), _rates((math.radians(300.0), 0.0, 0.0)), "commanded body rate 300 deg/s above the limit 200 deg/s"),
    (_meas(), _rates(thrust=0.95), "thrust 0.950 above the limit 0.900"),
    (_meas(pos=(12.5, -3.0, -5.5)), None, "geofence: +10.5 m north, +0.0 m east of the takeoff point (box +-10 m)"),
    (_meas(pos=(2.0, -14.0, -5.5)), None, "geofence: +0.0 m north, -11.0 m east of the takeoff point (box +-10 m)"),
    (_meas(pos=(2.0, -3.0, -9.0)), None, "geofence: 8.5 m above the takeoff point (limit 8 m)"),
    (_meas(pos=(2.0, -3.0, 1.0)), None, "geofence: 1.5 m below the takeoff point (limit 1 m)"),
])
def test_each_breach_returns_its_reason(meas, setpoint, reason):
    assert ENV.check(meas, setpoint) == reason


def test_a_rate_setpoint_ignores_its_placeholder_attitude_and_an_attitude_setpoint_its_rates():
    far = quaternion_from_euler(math.radians(80.0), 0.0, 0.0)
    rates = AutopilotSetpoint(TYPE_MASK_RATES, far, (0.0, 0.0, 0.0), 0.5, False)
    att = AutopilotSetpoint(TYPE_MASK_ATTITUDE, (1.0, 0.0, 0.0, 0.0), (10.0, 0.0, 0.0), 0.5, False)
    assert ENV.check(_meas(), rates) is None and ENV.check(_meas(), att) is None


def test_nan_wins_over_every_other_breach():
    meas = _meas(pos=(100.0, 0.0, float("nan")), q=quaternion_from_euler(1.2, 0.0, 0.0))
    assert ENV.check(meas, _rates(thrust=1.0)) == "measurement not finite (NaN or inf)"
