"""The setpoint path (offboard_ctrl.setpoint_path): torque -> body rates / attitude on a known rigid body, the
thrust curve against the targets' curves and hover calibration, and the assembled SET_ATTITUDE_TARGET."""
import math

import pytest

from offboard_ctrl.measurement import Measurement
from offboard_ctrl.setpoint_path import (TYPE_MASK_ATTITUDE, TYPE_MASK_RATES, SetpointPath, ThrustCurve,
                                         attitude_from_torque, cos_tilt, matched_horizon_s, normalised_thrust,
                                         rates_from_torque)
from offboard_ctrl.targets import ThrustCurveConfig, load_target
from sitl_plant.rigid_body import RigidBody
from vehicle_interface.frames import flip_quaternion, frd_from_flu, quaternion_from_euler
from vehicle_interface.vehicle import load_vehicle

OMEGA0_FLU = (1.5, -0.8, 2.0)          # rad/s: large enough that omega x J omega matters
TORQUE_FLU = (0.05, -0.03, 0.02)       # N m


def _fly_rigid_body(horizon_s, steps=200):
    """The plant's rigid body (paper vehicle) from OMEGA0 with rotors steady at the thrusts giving m g and
    TORQUE_FLU, integrated over horizon_s: (body, final 17-state)."""
    v = load_vehicle("default")
    body = RigidBody(v)
    cmd, clipped = body.mix((v.mass_kg * v.gravity_m_s2, *TORQUE_FLU))
    assert not clipped
    s = [0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, *OMEGA0_FLU, *cmd]
    for _ in range(steps):
        s = body.rk4_step(s, cmd, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), horizon_s / steps)
    return body, s


def _inertia():
    j = load_vehicle("default").inertia_kg_m2
    return (j.x, j.y, j.z)


@pytest.mark.parametrize("horizon_s", [0.02, 0.01, 0.005])
def test_rates_from_torque_reproduce_the_rigid_bodys_rate_change_over_t(horizon_s):
    _, s = _fly_rigid_body(horizon_s)
    reached_frd = frd_from_flu(s[10:13])
    sp = rates_from_torque(frd_from_flu(OMEGA0_FLU), frd_from_flu(TORQUE_FLU), _inertia(), horizon_s)
    change = [r - w for r, w in zip(reached_frd, frd_from_flu(OMEGA0_FLU))]
    err = max(abs(a - b) for a, b in zip(sp, reached_frd))
    # first order in T: the rate change (here 0.05-0.2 rad/s at T = 0.02 s) is matched to O(T^2)
    assert max(abs(c) for c in change) > 0.5 * horizon_s
    assert err < 30.0 * horizon_s ** 2


def test_rates_from_torque_error_is_second_order_in_t():
    def err(t):
        _, s = _fly_rigid_body(t)
        sp = rates_from_torque(frd_from_flu(OMEGA0_FLU), frd_from_flu(TORQUE_FLU), _inertia(), t)
        return max(abs(a - b) for a, b in zip(sp, frd_from_flu(s[10:13])))
    ratio = err(0.02) / err(0.01)
    assert 3.5 < ratio < 4.5


def test_rates_without_rotation_are_exact_and_linear_in_the_torque():
    j = (0.025, 0.025, 0.03)
    assert rates_from_torque((0, 0, 0), (0.5, -0.25, 0.03), j, 0.1) == pytest.approx((2.0, -1.0, 0.1), abs=1e-12)
    # one horizon per axis
    assert rates_from_torque((0, 0, 0), (0.5, -0.25, 0.03), j, (0.1, 0.2, 0.4)) == pytest.approx((2.0, -2.0, 0.4),
                                                                                                 abs=1e-12)
    # a body spinning about a principal axis needs no torque to keep spinning
    assert rates_from_torque((0, 0, 3.0), (0, 0, 0), j, 0.1) == (0.0, 0.0, 3.0)


def test_attitude_from_torque_reaches_the_rigid_bodys_attitude_over_t():
    t = 0.02
    _, s = _fly_rigid_body(t)
    q_frd = attitude_from_torque((1.0, 0.0, 0.0, 0.0), frd_from_flu(OMEGA0_FLU), frd_from_flu(TORQUE_FLU),
                                 _inertia(), t)
    q_flu = flip_quaternion(q_frd)
    dot = abs(sum(a * b for a, b in zip(q_flu, s[6:10])))
    angle_err = 2.0 * math.acos(min(dot, 1.0))
    turned = 2.0 * math.acos(s[6])                  # about 0.05 rad
    assert turned > 0.04 and angle_err < 2e-3 * turned


def test_attitude_from_torque_of_a_still_body_under_no_torque_is_its_attitude():
    q = quaternion_from_euler(0.2, -0.1, 1.0)
    assert attitude_from_torque(q, (0, 0, 0), (0, 0, 0), (1, 1, 1), 0.2) == pytest.approx(q, abs=1e-15)


# -- thrust --------------------------------------------------------------------------------------------------------

def _curve_config(**kw):
    base = dict(hover_thrust_01=0.4, firmware_expo=0.65, spin_min_01=0.15, spin_max_01=0.95, motor_expo=0.65,
                motor_actuator_range_01=(0.15, 0.95), angle_boost=False)
    base.update(kw)
    return ThrustCurveConfig(**base)


@pytest.mark.parametrize("name", ["px4_sih", "ardupilot_json"])
def test_the_hover_weight_maps_to_the_targets_hover_thrust_and_full_thrust_to_the_vehicles_max(name):
    target = load_target(name)
    v = target.vehicle
    path = SetpointPath.for_target(target)
    weight = v.mass_kg * v.gravity_m_s2
    assert path.curve.thrust_01(weight) == (pytest.approx(target.config.setpoint.thrust_curve.hover_thrust_01,
                                                          abs=1e-12), False)
    # the calibration and the vehicle file agree: the curve's full thrust is the vehicle's max_thrust_n
    assert path.curve.max_thrust_n == pytest.approx(v.max_thrust_n, rel=1e-9)
    assert path.curve.newtons(1.0) == pytest.approx(v.max_thrust_n, rel=1e-9)


def test_a_nonlinear_chain_is_inverted_exactly():
    cfg = _curve_config(motor_expo=0.3, motor_actuator_range_01=(0.1, 1.0))
    curve = ThrustCurve.calibrated(cfg, 6.0)
    assert curve.newtons(0.4) == pytest.approx(6.0, rel=1e-12)
    for t in (0.05, 0.2, 0.4, 0.7, 0.99):
        assert curve.thrust_01(curve.newtons(t)) == (pytest.approx(t, abs=1e-12), False)


def test_the_firmware_expo_against_a_hand_computed_value():
    # firmware expo 0.65 on 0.15..0.95, a linear motor over the whole actuator range: t = 0.5 ->
    # u = (-0.35 + sqrt(0.35^2 + 4 0.65 0.5)) / 1.3 = 0.6482200, a = 0.15 + 0.8 u = 0.6685760 = F / F_max
    curve = ThrustCurve(_curve_config(motor_expo=0.0, motor_actuator_range_01=(0.0, 1.0)), 10.0)
    assert curve.newtons(0.5) == pytest.approx(6.685760, abs=1e-6)
    assert normalised_thrust(6.685760, curve)[0] == pytest.approx(0.5, abs=1e-6)
    # below MOT_SPIN_MIN the motor still spins: no t gives less than 1.5 N
    assert normalised_thrust(1.0, curve) == (0.0, True)
    assert normalised_thrust(1.5, curve) == (pytest.approx(0.0, abs=1e-12), False)


def test_thrust_outside_the_curve_is_clipped_and_flagged():
    curve = ThrustCurve.calibrated(_curve_config(), 5.886)
    assert normalised_thrust(curve.max_thrust_n * 1.2, curve) == (1.0, True)
    assert normalised_thrust(-1.0, curve) == (0.0, True)
    assert normalised_thrust(0.0, curve) == (0.0, False)


def test_a_hover_thrust_below_the_motors_range_is_an_error():
    with pytest.raises(ValueError, match="gives no thrust"):
        ThrustCurve.calibrated(_curve_config(hover_thrust_01=0.01, motor_actuator_range_01=(0.5, 1.0)), 5.0)


# -- the assembled setpoint --------------------------------------------------------------------------------------

def _meas(q=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)):
    return Measurement(1000, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), q, omega, (0.0, 0.0, -9.81))


def test_the_matched_horizon_hands_the_torque_through_a_rate_p_loop():
    # a P loop of gain K_P (normalised per rad/s) and unit torque tau_unit answers omega_sp - omega = T alpha with
    # K_P tau_unit T alpha = J alpha: the demanded torque
    j, kp, unit, tau = 0.025, 0.15, 2.83, 0.4
    t = matched_horizon_s(j, kp, unit)
    omega_sp = rates_from_torque((0.0, 0.0, 0.0), (tau, 0.0, 0.0), (j, j, 0.03), t)
    assert kp * unit * omega_sp[0] == pytest.approx(tau, rel=1e-12) and t == pytest.approx(0.0589, abs=1e-4)


def test_convert_rates_px4():
    target = load_target("px4_sih")
    path = SetpointPath.for_target(target, kind="rates", horizon_s=0.1)
    sp = path.convert(_meas(omega=(0.1, 0.0, 0.0)), 9.80665, (0.25, 0.25, 0.03))   # FLU torque
    assert sp.type_mask == TYPE_MASK_RATES == 128
    # FRD: roll same sign, pitch and yaw flipped; 0.1 s x tau / J
    assert sp.body_rates_frd_rad_s == pytest.approx((0.1 + 1.0, -1.0, -0.1), abs=1e-12)
    assert sp.thrust_01 == pytest.approx(0.4903325, abs=1e-12) and not sp.thrust_clipped


def test_convert_attitude_uses_the_controllers_demand_when_given():
    path = SetpointPath.for_target(load_target("px4_sih"), kind="attitude")
    q_demand = quaternion_from_euler(0.1, 0.0, 0.0)
    sp = path.convert(_meas(), 9.80665, (0.0, 0.0, 0.0), q_demand_wxyz=q_demand)
    assert sp.type_mask == TYPE_MASK_ATTITUDE == 7 and sp.q_wxyz == q_demand
    sp = path.convert(_meas(), 9.80665, (0.1, 0.0, 0.0))
    roll = 2.0 * math.atan2(sp.q_wxyz[1], sp.q_wxyz[0])
    assert roll == pytest.approx(0.5 * 0.1 / 0.025 * path.horizon_s[0] ** 2, rel=1e-9)


def test_ardupilot_angle_boost_is_compensated():
    target = load_target("ardupilot_json")
    v = target.vehicle
    path = SetpointPath.for_target(target)
    q = quaternion_from_euler(math.radians(30.0), 0.0, 0.0)
    assert cos_tilt(q) == pytest.approx(math.cos(math.radians(30.0)), abs=1e-12)
    sp = path.convert(_meas(q=q), v.mass_kg * v.gravity_m_s2, (0.0, 0.0, 0.0))
    # the firmware divides by cos(30 deg): what reaches the motors is the hover thrust
    assert sp.thrust_01 / math.cos(math.radians(30.0)) == pytest.approx(0.4, rel=1e-9)
