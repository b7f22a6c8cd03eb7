"""The autopilot inner loops (sitl_plant.inner_loops) flying the plant's own models in-process, no IO."""
import math
from dataclasses import replace

import numpy as np
import pytest

from sitl_plant import inner_loops as il
from sitl_plant.config import load_plant_config
from sitl_plant.dynamics import hover_state
from sitl_plant.plant import PlantSim
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.frames import euler_from_quaternion, flu_from_frd, quaternion_from_euler
from vehicle_interface.vehicle import load_vehicle

VEH = load_vehicle()
MG = VEH.mass_kg * VEH.gravity_m_s2
PLANT = load_plant_config()
DIALECTS = ("px4", "ardupilot")
FIDELITIES = ("paper", "rigid_body")


def _fly(dialect, fidelity, target, duration_s, wind=None, alt_m=10.0):
    """Fly `target` (a target or a function of t) for duration_s; rows t, pos_ned, vel_ned, euler, omega_frd,
    thrust_n, |wind force xy| (N)."""
    cfg = replace(PLANT, fidelity=fidelity)
    if wind:
        cfg = replace(cfg, wind=replace(cfg.wind, **wind))
    sim = PlantSim(cfg, VEH, hover_state((0.0, 0.0, alt_m)), 1)
    loops = il.InnerLoops(il.gains_for(dialect), VEH)
    dt = cfg.physics_steps_per_frame / cfg.physics_rate_hz
    rows = []
    for k in range(int(round(duration_s / dt))):
        est = fields_from_sensors(sim.sensors())
        tgt = target(k * dt) if callable(target) else target
        thrust_n, torque_frd = loops.step(tgt, est, dt)
        sim.apply_physical((thrust_n, *flu_from_frd(torque_frd)))
        sim.step_frame()
        f = sim.wind.state.force_zup_n
        rows.append((k * dt, *est.pos_ned_m, *est.vel_ned_m_s, *euler_from_quaternion(est.q_wxyz),
                     *est.omega_frd_rad_s, thrust_n, math.hypot(f[0], f[1])))
    return np.array(rows)


# -- parameters, thrust curve, pure pieces ----------------------------------------------------------------------

def test_default_params_carry_the_firmware_names_and_values():
    px4, ap = il.default_params("px4"), il.default_params("ardupilot")
    assert (px4["MC_ROLLRATE_P"], px4["MC_ROLL_P"], px4["MPC_XY_VEL_P_ACC"], px4["MPC_Z_VEL_MAX_UP"]) == \
        (0.15, 6.5, 1.8, 3.0)
    assert (ap["ATC_RAT_RLL_P"], ap["ATC_ANG_RLL_P"], ap["PSC_VELXY_P"], ap["WPNAV_SPEED_UP"]) == \
        (0.135, 4.5, 2.0, 250.0)
    assert all(len(name) <= 16 for name in (*px4, *ap))         # PARAM_VALUE param_id is 16 chars
    g = il.gains_for("ardupilot", {"ATC_RAT_RLL_P": 0.2, "WPNAV_SPEED_UP": 300})
    assert g.rate[0].p == 0.2 and g.vel_max_up_m_s == pytest.approx(3.0)
    assert il.gains_for("px4").tilt_max_rad == pytest.approx(math.radians(45.0))


@pytest.mark.parametrize("dialect, params, match", [
    ("px4", {"MC_ROLLRATE_Q": 1.0}, "unknown px4 parameter.*MC_ROLLRATE_Q"),
    ("betaflight", {}, "unknown dialect 'betaflight'"),
    ("ardupilot", {"MOT_SPIN_MIN": 0.96}, "MOT_SPIN_MAX must exceed MOT_SPIN_MIN"),
])
def test_bad_parameters_are_one_line_errors(dialect, params, match):
    with pytest.raises(ValueError, match=match):
        il.gains_for(dialect, params)


@pytest.mark.parametrize("expo", [0.0, 0.3, 0.65])
def test_thrust_curve_round_trip_and_hover_thrust_gives_the_weight(expo):
    curve = il.ThrustCurve(VEH.max_thrust_n, expo)
    for t in np.linspace(0.0, 1.0, 11):
        assert curve.thrust_from_motor_command(curve.motor_command(t)) == pytest.approx(t, abs=1e-12)
        assert curve.thrust_01(curve.newtons(t)) == pytest.approx(t, abs=1e-12)
    if expo:                                      # the expo needs more command than thrust at part throttle
        assert curve.motor_command(0.4) > 0.4
    assert curve.newtons(1.0) == VEH.max_thrust_n and curve.newtons(1.7) == VEH.max_thrust_n
    for dialect in DIALECTS:
        g = il.gains_for(dialect)
        assert curve.newtons(il.hover_thrust_01(g, VEH)) == pytest.approx(MG, rel=1e-12)
    g = il.gains_for("px4", {"MPC_USE_HTE": 0})    # learning off: the parameter is the hover thrust
    assert il.hover_thrust_01(g, VEH) == 0.5


def test_thrust_as_climb_rate_follows_arducopter():
    g = il.gains_for("ardupilot")
    assert [il.climb_rate_from_thrust(t, g) for t in (0.5, 1.0, 0.75, 0.0, 0.25, 1.3)] == \
        pytest.approx([0.0, 2.5, 1.25, -1.5, -0.75, 2.5])


@pytest.mark.parametrize("dialect", DIALECTS)
def test_rate_integrator_holds_while_saturated_and_stays_within_its_limit(dialect):
    loops = il.InnerLoops(il.gains_for(dialect), VEH)
    ax = loops.g.rate[0]
    big = 2.0 / ax.p                                # P alone saturates the output
    for _ in range(500):
        u = loops.rate_control((big, 0.0, 0.0), (0.0, 0.0, 0.0), 0.002)
    assert u[0] == 1.0
    assert abs(loops.s.rate_int[0]) <= ax.i * big * 0.002 + 1e-12    # one step at most, then held
    small = 0.5 * 0.2 / ax.p                       # unsaturated: integrates up to the limit, no further
    for _ in range(20000):
        loops.rate_control((small, 0.0, 0.0), (0.0, 0.0, 0.0), 0.002)
    assert loops.s.rate_int[0] == pytest.approx(min(ax.i_lim, ax.i * small * 40.0))
    loops.reset()
    assert not loops.s.rate_int.any()


# -- closed loop on the plant -----------------------------------------------------------------------------------

@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("dialect", DIALECTS)
def test_roll_attitude_target_of_10_degrees(dialect, fidelity):
    g = il.gains_for(dialect)
    r = _fly(dialect, fidelity, il.AttitudeTarget(quaternion_from_euler(math.radians(10.0), 0.0, 0.0),
                                                  il.hover_thrust_01(g, VEH)), 3.0)
    roll_deg = np.degrees(r[-500:, 7])
    # the real firmware gives 9.97-10.06 deg (../shared/autopilots/README.md)
    assert np.all(np.abs(roll_deg - 10.0) < 0.1), (roll_deg.min(), roll_deg.max())
    assert np.all(np.abs(np.degrees(r[-500:, 8])) < 0.1)
    assert np.all(np.abs(r[:, 10]) <= g.rate_max_rad_s[0])          # MC_ROLLRATE_MAX (ArduCopter: none)


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("dialect", DIALECTS)
def test_body_rate_target_is_tracked(dialect, fidelity):
    g = il.gains_for(dialect)
    thrust = il.hover_thrust_01(g, VEH)
    r = _fly(dialect, fidelity, il.RateTarget((0.0, 0.0, 1.0), thrust), 6.0)       # yaw 1 rad/s
    # the yaw P loop alone is first order with tau = Iz / (P max_torque_yaw) (0.5 s: the vehicle's yaw
    # authority is low, docs/autopilot.md); the integrator adds a slow overshoot
    tau = VEH.inertia_kg_m2.z / (g.rate[2].p * VEH.max_torque_nm.yaw)
    assert r[int(tau / 0.002) - 1, 12] == pytest.approx(1.0 - math.exp(-1.0), abs=0.1)
    assert r[-1, 12] == pytest.approx(1.0, abs=0.05)
    r = _fly(dialect, fidelity, lambda t: il.RateTarget((1.0 if t < 0.3 else 0.0, 0.0, 0.0), thrust), 0.6)
    assert r[int(0.3 / 0.002) - 1, 10] == pytest.approx(1.0, abs=0.1)               # roll 1 rad/s by 0.3 s
    assert np.degrees(r[int(0.3 / 0.002), 7]) == pytest.approx(math.degrees(0.3) - 4.0, abs=4.0)
    assert abs(r[-1, 10]) < 0.1                                                    # and stops


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("dialect", DIALECTS)
def test_climb_and_descent_saturate_at_the_speed_limits(dialect, fidelity):
    g = il.gains_for(dialect)
    up = _fly(dialect, fidelity, il.VelocityTarget((0.0, 0.0, -10.0)), 6.0)
    down = _fly(dialect, fidelity, il.VelocityTarget((0.0, 0.0, 10.0)), 6.0, alt_m=50.0)
    assert -up[-500:, 6] == pytest.approx(g.vel_max_up_m_s, rel=0.02)     # MPC_Z_VEL_MAX_UP / WPNAV_SPEED_UP
    assert down[-500:, 6] == pytest.approx(g.vel_max_down_m_s, rel=0.02)  # MPC_Z_VEL_MAX_DN / WPNAV_SPEED_DN
    assert np.max(-up[:, 6]) < g.vel_max_up_m_s * 1.1 and np.max(down[:, 6]) < g.vel_max_down_m_s * 1.1


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("dialect", DIALECTS)
def test_position_step_settles_with_bounded_overshoot(dialect, fidelity):
    r = _fly(dialect, fidelity, il.PositionTarget((1.0, 0.0, -10.0), yaw_rad=0.5), 8.0)
    assert r[-1, 1] == pytest.approx(1.0, abs=0.02) and abs(r[-1, 2]) < 0.02 and r[-1, 3] == pytest.approx(-10, abs=0.02)
    assert r[:, 1].max() < 1.25                    # measured 8-18 % (docs/autopilot.md)
    assert np.all(np.abs(r[:, 3] + 10.0) < 0.1)    # the altitude holds through the manoeuvre
    assert r[-1, 9] == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize("dialect", DIALECTS)
def test_climb_rate_attitude_target_holds_and_climbs(dialect):
    level = quaternion_from_euler(0.0, 0.0, 0.0)
    r = _fly(dialect, "rigid_body", lambda t: il.ClimbRateAttitudeTarget(level, 0.0 if t < 2.0 else 1.0), 5.0)
    assert np.all(np.abs(r[:1000, 3] + 10.0) < 0.01)
    assert -r[-500:, 6] == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize("fidelity, turbulence, mean_m_s", [
    ("paper", "light", 3.0), ("rigid_body", "light", 3.0), ("rigid_body", "moderate", 6.0)])
@pytest.mark.parametrize("dialect", DIALECTS)
def test_position_hold_in_wind_is_within_the_static_deflection_bound(dialect, fidelity, turbulence, mean_m_s):
    """The position loop is a spring of stiffness m Kp_pos Kp_vel (N/m) held at the target: the largest
    horizontal air force seen, over that stiffness, bounds the horizontal error (the integrator only helps)."""
    g = il.gains_for(dialect)
    r = _fly(dialect, fidelity, il.PositionTarget((0.0, 0.0, -10.0)), 12.0,
             wind={"turbulence": turbulence, "mean_speed_m_s": mean_m_s})
    err = np.hypot(r[:, 1], r[:, 2])
    bound = r[:, 14].max() / (VEH.mass_kg * g.pos_p_xy * g.vel_pid_xy[0])
    assert err.max() < bound, (err.max(), bound)
    assert np.all(np.abs(r[:, 3] + 10.0) < 0.25)
    if turbulence == "light":
        assert err.max() < 0.6                     # measured 0.33-0.58 m


@pytest.mark.parametrize("dialect", DIALECTS)
def test_yaw_target_is_reached_within_the_yaw_rate_limit(dialect):
    g = il.gains_for(dialect)
    r = _fly(dialect, "rigid_body", il.PositionTarget((0.0, 0.0, -10.0), yaw_rad=1.5), 8.0)
    assert r[-1, 9] == pytest.approx(1.5, abs=0.01)
    assert np.hypot(r[:, 1], r[:, 2]).max() < 0.01 and np.abs(r[:, 3] + 10.0).max() < 0.01
    # yaw: a first-order rate loop (tau) under the attitude P: damping 1 / (2 sqrt(P tau)); the step's overshoot
    # stays under the linear second-order value (the rate limit only removes speed); measured 11-15 %
    tau = VEH.inertia_kg_m2.z / (g.rate[2].p * VEH.max_torque_nm.yaw)
    zeta = 1.0 / (2.0 * math.sqrt(g.att_p[2] * tau))
    assert r[:, 9].max() < 1.5 * (1.0 + math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta)))
    # MPC_YAWRAUTO_MAX 45 deg/s / ATC_SLEW_YAW 60 deg/s, and the rate loop's overshoot
    assert np.abs(r[:, 12]).max() < g.yaw_rate_auto_max_rad_s * 1.15


def _est(vel_ned=(0.0, 0.0, 0.0)):
    from sitl_plant.telemetry import TelemetryFields
    return TelemetryFields(0, (0.0, 0.0, -10.0), vel_ned, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                           (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))


@pytest.mark.parametrize("dialect", DIALECTS)
def test_velocity_integrator_holds_while_tilt_or_thrust_is_limited(dialect):
    loops = il.InnerLoops(il.gains_for(dialect), VEH)
    g, dt = loops.g, 0.002
    for _ in range(1000):                          # 20 m/s north demanded: the tilt limit binds, no wind-up
        loops.step(il.VelocityTarget((20.0, 0.0, 0.0)), _est(), dt)
    assert loops.s.tilt_saturated
    assert abs(loops.s.vel_int[0]) <= g.vel_pid_xy[1] * g.vel_max_xy_m_s * dt + 1e-12     # the first step only
    loops.reset()
    for _ in range(1000):                          # falling at 20 m/s with a climb demanded: thrust clips at max
        loops.step(il.VelocityTarget((0.0, 0.0, -20.0)), _est((0.0, 0.0, 20.0)), dt)
    assert loops.s.thrust_saturated
    assert abs(loops.s.vel_int[2]) <= g.vel_pid_z[1] * (20.0 + g.vel_max_up_m_s) * dt + 1e-12


def test_an_unknown_target_is_a_one_line_error():
    loops = il.InnerLoops(il.gains_for("px4"), VEH)
    with pytest.raises(TypeError, match="unknown target tuple"):
        loops.step((0.0, 0.0, 0.0), _est(), 0.002)


@pytest.mark.parametrize("dialect", DIALECTS)
def test_every_parameter_reaches_the_gains(dialect):
    base = il.gains_for(dialect)
    only_validated = {"MOT_SPIN_MIN", "MOT_SPIN_MAX"}      # motor-command space: checked, not used by the loops
    flags = {"MPC_USE_HTE", "MOT_HOVER_LEARN"}              # on / off
    for name, value in il.default_params(dialect).items():
        changed = il.gains_for(dialect, {name: 0.0 if name in flags else value + 0.01 + 0.1 * abs(value)})
        assert (changed == base) == (name in only_validated), name
