"""The `rigid_body` plant fidelity: quaternion Newton-Euler, X mixer with clipping, motor lag, body drag."""
import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from mission.inprocess import fly
from mission.metrics import iae_per_axis
from offboard_ctrl.config import load_controller_config
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import load_mission
from sitl_plant.config import ConfigError, default_path, load_plant_config
from sitl_plant.dynamics import body_rates_from_euler_rates, hover_state
from vehicle_interface.vehicle import InertiaKgM2
from sitl_plant.groundtruth import COLUMNS, groundtruth_row
from sitl_plant.plant import PlantSim
from sitl_plant.rigid_body import RigidBody, rotation_matrix
from vehicle_interface.frames import euler_from_unit_quaternion as euler_from_quaternion
from vehicle_interface.frames import quaternion_from_euler
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.vehicle import load_vehicle

VEH = load_vehicle()
PAPER = load_plant_config()
RB = replace(PAPER, fidelity="rigid_body")
CTRL = load_controller_config()
CVEH = load_vehicle()
MG = VEH.mass_kg * VEH.gravity_m_s2


def _model(**rotors):
    return RigidBody(replace(VEH, rotors=replace(VEH.rotors, **rotors)))


# -- parameters and configuration -----------------------------------------------------------------------------

def test_packaged_rotor_parameters_are_consistent_with_the_vehicle_file():
    r = VEH.rotors
    assert 4 * r.max_rotor_thrust_n == pytest.approx(VEH.max_thrust_n, rel=1e-12)
    assert r.arm_length_m == 0.2 and r.motor_time_constant_s == 0.03 and r.body_drag_n_s_m == (0.25, 0.25, 0.25)
    # point-mass rotors at the arm's end: Iz = 4 m_r L^2 gives 64 g per rotor, their Ix share is under Ix
    m_r = VEH.inertia_kg_m2.z / (4 * r.arm_length_m ** 2)
    assert 0.05 < m_r < 0.08 and 2 * m_r * r.arm_length_m ** 2 < VEH.inertia_kg_m2.x
    # the file's torque limits are reachable at hover without clipping any rotor
    rb = RigidBody(VEH)
    lim = VEH.max_torque_nm
    for u in ((MG, lim.roll, 0, 0), (MG, 0, lim.pitch, 0), (MG, 0, 0, lim.yaw)):
        assert not rb.mix(u)[1], u
    assert CVEH.rotors.torque_to_thrust_m == r.torque_to_thrust_m   # the controller parses the same section


def test_rigid_body_with_matched_coupling_is_a_config_error(tmp_path):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    data.update(fidelity="rigid_body", coupling="matched")
    p = tmp_path / "plant.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="matched is defined only for fidelity: paper"):
        load_plant_config(p)
    with pytest.raises(ValueError, match="matched is defined only for fidelity: paper"):   # built with replace
        PlantSim(replace(RB, coupling="matched"), VEH, hover_state((0, 0, 2)), 1)


def test_rigid_body_needs_the_rotors_section():
    with pytest.raises(ValueError, match="rotors:"):
        PlantSim(RB, replace(VEH, rotors=None), hover_state((0, 0, 2)), 1)


# -- hover ----------------------------------------------------------------------------------------------------

def test_hovers_at_the_computed_hover_thrust():
    rb = RigidBody(VEH)
    cmd, sat = rb.mix((MG, 0.0, 0.0, 0.0))
    assert cmd == pytest.approx((MG / 4,) * 4, rel=1e-15) and not sat      # 1.4715 N per rotor
    start = hover_state((1.0, -1.0, 2.0), 0.7)
    s = rb.state_from_paper(start, cmd)                                      # motors started at hover
    for _ in range(5000):                                                    # 5 s at 1 kHz
        s = rb.rk4_step(s, cmd, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001)
    np.testing.assert_allclose(s[0:6], start[0:6], atol=1e-12)
    np.testing.assert_allclose(euler_from_quaternion(s[6:10]), (0.0, 0.0, 0.7), atol=1e-14)
    np.testing.assert_allclose(s[10:17], (0, 0, 0) + (MG / 4,) * 4, atol=1e-14)


def test_plant_hover_sensors_state_view_and_log_row():
    sim = PlantSim(RB, VEH, hover_state((1.0, -1.0, 2.0), 0.7), seed=1)
    sim.apply_physical((MG, 0.0, 0.0, 0.0))
    for _ in range(1000):
        sim.step_physics()
    f = sim.sensors()
    np.testing.assert_allclose(f.specific_force_flu_m_s2, (0, 0, VEH.gravity_m_s2), atol=1e-12)
    np.testing.assert_allclose(f.omega_flu_rad_s, (0, 0, 0), atol=1e-15)
    np.testing.assert_allclose(f.pos_zup_m, (1.0, -1.0, 2.0), atol=1e-12)
    np.testing.assert_allclose(f.euler_rad, (0, 0, 0.7), atol=1e-14)
    np.testing.assert_allclose(sim.state, hover_state((1.0, -1.0, 2.0), 0.7), atol=1e-12)
    assert sim.u_applied == pytest.approx((MG, 0, 0, 0), abs=1e-12) and not sim.saturated
    row = dict(zip(COLUMNS, groundtruth_row(sim)))
    assert row["time_s"] == pytest.approx(1.0) and row["pos_d_m"] == pytest.approx(-2.0, abs=1e-12)
    assert row["thrust_n"] == pytest.approx(MG, abs=1e-12) and row["wind_force_n_n"] == 0.0


# -- invariants of free flight ---------------------------------------------------------------------------------

@pytest.mark.parametrize("inertia", [VEH.inertia_kg_m2, InertiaKgM2(0.004, 0.007, 0.010)])
@pytest.mark.parametrize("gravity", [9.81, 0.0])
def test_free_flight_conserves_energy_and_world_angular_momentum(inertia, gravity):
    # rotors off, no drag, spin (1, 2, 0.5) rad/s about no principal axis (y is the intermediate axis of the
    # asymmetric body: it tumbles), 10 s at 1 kHz RK4. Measured drift: |dE| 4e-10 J of 593 J (0 without
    # gravity), rotational energy 2e-14 relative, |dL|/|L| 1e-13.
    rb = RigidBody(replace(VEH, gravity_m_s2=gravity, inertia_kg_m2=inertia,
                           rotors=replace(VEH.rotors, body_drag_n_s_m=(0.0, 0.0, 0.0))))
    s = rb.state_from_paper([0.0, 0.0, 100.0, 1.0, -2.0, 3.0, 0.3, -0.2, 0.5, 0.0, 0.0, 0.0], (0.0,) * 4)
    s[10:13] = [1.0, 2.0, 0.5]

    def e_rot(s):
        return 0.5 * (rb.ix * s[10] ** 2 + rb.iy * s[11] ** 2 + rb.iz * s[12] ** 2)

    e0, r0, l0 = rb.energy_j(s), e_rot(s), np.array(rb.angular_momentum_world(s))
    worst = np.zeros(4)
    p_seen = []
    for _ in range(10_000):
        s = rb.rk4_step(s, (0.0,) * 4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001)
        worst = np.maximum(worst, (abs(rb.energy_j(s) - e0), abs(e_rot(s) - r0) / r0,
                                   np.abs(np.array(rb.angular_momentum_world(s)) - l0).max() / np.linalg.norm(l0),
                                   abs(math.sqrt(sum(x * x for x in s[6:10])) - 1.0)))
        p_seen.append(s[10])
    assert worst[0] < 1e-8          # J (total, E0 = 593 J with gravity)
    assert worst[1] < 1e-10
    assert worst[2] < 1e-10
    assert worst[3] < 1e-14         # the quaternion stays unit (renormalised every step)
    assert max(p_seen) - min(p_seen) > 1.0     # the body rates did move (precession, tumbling): not a trivial test


# -- mixer and motors ------------------------------------------------------------------------------------------

def test_allocation_matches_the_rotor_geometry_and_the_mixer_inverts_it():
    rb = RigidBody(VEH)
    arm, c_q = VEH.rotors.arm_length_m, VEH.rotors.torque_to_thrust_m
    thrusts = (1.1, 1.7, 0.4, 2.9)
    tau = np.zeros(3)
    for i, (deg, spin_torque) in enumerate(((45, 1), (135, -1), (225, 1), (315, -1))):
        r = arm * np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg)), 0.0])
        tau += np.cross(r, (0.0, 0.0, thrusts[i])) + (0.0, 0.0, spin_torque * c_q * thrusts[i])
    np.testing.assert_allclose(rb.totals(thrusts), (sum(thrusts), *tau), rtol=1e-14, atol=1e-15)
    for u in ((MG, 0.0, 0.0, 0.0), (MG, 0.3, -0.2, 0.04), (9.0, -0.3, 0.3, -0.05), (12.0, 0.1, 0.1, 0.02)):
        cmd, sat = rb.mix(u)
        assert not sat
        np.testing.assert_allclose(rb.totals(cmd), u, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("u", [(MG, 0.5, 0.5, 0.1), (1.0, 0.3, 0.0, 0.0), (14.7, 0.0, 0.0, 0.1), (20.0, 0, 0, 0)])
def test_commands_beyond_the_rotor_limits_saturate_and_are_flagged(u):
    rb = RigidBody(VEH)
    cmd, sat = rb.mix(u)
    assert sat
    assert all(0.0 <= t <= VEH.rotors.max_rotor_thrust_n for t in cmd)
    assert min(cmd) == 0.0 or max(cmd) == VEH.rotors.max_rotor_thrust_n
    assert not np.allclose(rb.totals(cmd), u)


def test_plant_saturation_flag_and_rotor_thrusts_stay_in_bounds():
    sim = PlantSim(RB, VEH, hover_state((0, 0, 50)), seed=1)
    sim.apply_setpoint(ActuatorSetpoint(0.3, (1.0, -1.0, 1.0)))          # full roll, pitch and yaw at low thrust
    assert sim.saturated and sim.model.mixer_saturated
    tmax = VEH.rotors.max_rotor_thrust_n
    for _ in range(500):
        sim.step_physics()
        assert all(0.0 <= t <= tmax for t in sim.model.rotor_thrust_n)
    assert sim.model.rotor_thrust_n == pytest.approx(sim.model.rotor_thrust_cmd_n, abs=1e-6)    # 17 tau_m: settled
    assert sim.u_applied == pytest.approx(RigidBody(VEH).totals(sim.model.rotor_thrust_cmd_n), abs=1e-6)
    sim.apply_setpoint(ActuatorSetpoint(MG / VEH.max_thrust_n, (0.0, 0.0, 0.0)))
    assert not sim.saturated


def test_motor_lag_reaches_63_percent_after_tau_m():
    # RK4 on the lag ODE at dt = tau_m / 30 is 4e-9 off the exact 1 - exp(-t / tau_m): tolerance 1e-8
    tau = VEH.rotors.motor_time_constant_s
    sim = PlantSim(RB, VEH, hover_state((0, 0, 50)), seed=1)
    sim.apply_physical((MG + 2.0, 0.0, 0.0, 0.0))
    assert sim.u_applied[0] == pytest.approx(MG, abs=1e-12)      # the actual thrust has not moved yet
    steps = int(round(tau * RB.physics_rate_hz))
    for _ in range(steps):
        sim.step_physics()
    assert (sim.u_applied[0] - MG) / 2.0 == pytest.approx(1.0 - math.exp(-1.0), abs=1e-8)
    for _ in range(2 * steps):
        sim.step_physics()
    assert (sim.u_applied[0] - MG) / 2.0 == pytest.approx(1.0 - math.exp(-3.0), abs=1e-8)
    # a quicker motor gets there sooner: the constant is read from the file
    quick = replace(VEH, rotors=replace(VEH.rotors, motor_time_constant_s=0.01))
    sim = PlantSim(RB, quick, hover_state((0, 0, 50)), seed=1)
    sim.apply_physical((MG + 2.0, 0.0, 0.0, 0.0))
    for _ in range(10):
        sim.step_physics()
    assert (sim.u_applied[0] - MG) / 2.0 == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6)   # dt = tau/10: 3e-7


# -- sensors and the state view --------------------------------------------------------------------------------

def test_sensors_and_state_view_agree_with_the_rigid_body_state():
    cfg = replace(RB.with_wind("light"), wind=replace(RB.wind, turbulence="light", mean_speed_m_s=3.0,
                                                      constant_force_ned_n=(0.1, -0.2, 0.05)))
    sim = PlantSim(cfg, VEH, hover_state((0, 0, 20), 3.0), seed=3)
    sim.apply_physical((MG + 0.5, 0.01, -0.02, 0.05))
    for k in range(4000):     # 4 s: rolls, pitches and yaws through +-pi
        sim.step_physics()
        if k % 500 == 0:
            s = sim.model.body_state
            f = sim.sensors()
            assert abs(math.sqrt(sum(x * x for x in s[6:10])) - 1.0) < 1e-14
            assert f.omega_flu_rad_s == tuple(s[10:13])
            phi, theta, psi = euler_from_quaternion(s[6:10])
            assert f.euler_rad[0:2] == pytest.approx((phi, theta), abs=1e-15)
            assert math.remainder(f.euler_rad[2] - psi, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
            q = quaternion_from_euler(*f.euler_rad)
            assert abs(abs(np.dot(q, s[6:10])) - 1.0) < 1e-12
            # Euler rates of the view map back onto the body rates
            v = sim.state
            np.testing.assert_allclose(body_rates_from_euler_rates(v[6], v[7], v[9], v[10], v[11]), s[10:13],
                                       atol=1e-12)
            # accelerometer = (actual thrust along body up + the logged force, rotated into the body) / m
            r = np.array(rotation_matrix(s[6:10]))
            expect = (np.array([0.0, 0.0, sim.u_applied[0]]) + r.T @ np.array(sim.wind.state.force_zup_n)) / VEH.mass_kg
            np.testing.assert_allclose(f.specific_force_flu_m_s2, expect, atol=1e-12)
            np.testing.assert_allclose(sim.accel_nongrav_zup(), r @ expect, atol=1e-12)
    assert sim.state[8] > 3.0 + 2.0       # yaw went past pi and the view kept it continuous (unwrapped)


def test_logged_force_is_the_drag_on_the_air_relative_velocity():
    # isotropic body drag: R D R^T = 0.25 I whatever the attitude; in still air it damps the own motion
    sim = PlantSim(RB, VEH, hover_state((0, 0, 20), 0.0), seed=1)
    sim.apply_physical((MG * 1.05, 0.002, 0.003, 0.0))
    for _ in range(1500):
        sim.step_physics()
    v = np.array(sim.state[3:6])
    assert np.linalg.norm(v) > 0.3
    np.testing.assert_allclose(sim.wind.state.force_zup_n, -0.25 * v, atol=1e-14)


def test_body_drag_is_diagonal_in_the_body_frame():
    # anisotropic D: the force depends on the attitude. Body axes from the paper model's Euler formulas
    # (dynamics.specific_force_body rotates world vectors onto them): an independent R.
    from sitl_plant.dynamics import specific_force_body
    rb = _model(body_drag_n_s_m=(0.1, 0.2, 0.4))
    euler = (0.5, -0.3, 2.0)
    s = rb.state_from_paper([0, 0, 0, 1.0, 0.5, -0.3, *euler, 0, 0, 0], (0.0,) * 4)
    wind = (2.0, -1.0, 0.5)
    rel = np.subtract(s[3:6], wind)
    rel_body = np.array(specific_force_body([0] * 6 + list(euler), tuple(rel)))
    force_body = -np.array([0.1, 0.2, 0.4]) * rel_body
    back = np.array(rotation_matrix(s[6:10])) @ force_body
    np.testing.assert_allclose(rb.aero_force_zup(s, wind), back, atol=1e-14)
    np.testing.assert_allclose(specific_force_body([0] * 6 + list(euler), rb.aero_force_zup(s, wind)),
                               force_body, atol=1e-14)
    assert np.linalg.norm(back + 0.2 * rel) > 0.1       # not the same as one isotropic coefficient


# -- flights with the controllers designed on the paper's model -------------------------------------------------

def _iae(kind, mission, cfg=RB, plan=None, seed=1):
    plan = plan or resolve_mission(mission)
    f = fly(cfg, VEH, CTRL, CVEH, kind, plan, seed)
    return f, iae_per_axis(f.log, plan, include_psi=mission == "hover")


@pytest.fixture(scope="module")
def square_no_wind():
    return {k: _iae(k, "square") for k in ("SF", "SF-DOBC")}


@pytest.mark.e2e
def test_square_without_wind_flies_at_the_papers_floor(square_no_wind):
    # paper fidelity, no wind: x 13.979, y 12.822 (the (s + 2)^4 chain); rigid_body measured SF 13.9731 /
    # 12.8363 / z 0.0074, SF-DOBC 13.9785 / 12.8249 / z 0.0015 (the observer sees the drag and the lag
    # through the accelerometer jerk row and cuts their z error five-fold)
    want = {"SF": (13.9731, 12.8363, 0.0074), "SF-DOBC": (13.9785, 12.8249, 0.0015)}
    for kind, (f, iae) in square_no_wind.items():
        assert abs(iae["x"] - 13.979) < 0.02 and abs(iae["y"] - 12.822) < 0.03, kind
        assert iae["z"] < 0.01, kind
        assert (iae["x"], iae["y"], iae["z"]) == pytest.approx(want[kind], abs=2e-4), kind
        assert f.log["saturated"].sum() == 0 and f.held_steps == 0 and f.guarded_steps == 0
    assert square_no_wind["SF-DOBC"][1]["z"] < 0.5 * square_no_wind["SF"][1]["z"]
    # the logged wind force is the drag of the vehicle's own motion: -0.25 v in still air
    log = square_no_wind["SF"][0].log
    np.testing.assert_allclose(log["wind_force_n_n"], -0.25 * log["vel_n_m_s"], atol=1e-12)
    assert np.abs(log["wind_force_n_n"]).max() > 0.2


@pytest.mark.e2e
def test_hover_without_wind():
    f, iae = _iae("SF-DOBC", "hover")
    assert iae["x"] < 1e-6 and iae["y"] < 1e-6 and iae["z"] < 1e-4
    assert iae["psi"] == pytest.approx(math.pi / 2, abs=0.001)


@pytest.mark.e2e
def test_light_wind_hover_dobc_beats_sf_on_rigid_body():
    # measured (seed 1): SF x 0.3361, y 0.2563, z 0.5092; SF-DOBC 0.2358, 0.0944, 0.3421
    cfg = RB.with_wind("light")
    (fa, a), (fb, b) = _iae("SF", "hover", cfg), _iae("SF-DOBC", "hover", cfg)
    np.testing.assert_array_equal(fa.log["gust_u_m_s"], fb.log["gust_u_m_s"])     # the same wind
    assert b["x"] < 0.8 * a["x"] and b["y"] < 0.5 * a["y"] and b["z"] < 0.8 * a["z"]
    assert (a["x"], a["z"], b["x"], b["z"]) == pytest.approx((0.3361, 0.5092, 0.2358, 0.3421), abs=2e-3)


def test_an_aggressive_step_saturates_the_rotors_and_recovers(tmp_path):
    # an 18 m drop with a 170 degree turn: the commanded thrust falls to the controller's guard (0.3 N), where
    # any torque needs a negative rotor thrust; the rigid body clips, flags it, and still arrives
    p = tmp_path / "drop.yaml"
    p.write_text("name: drop\nframe: zup\nstart: {position_m: [0.0, 0.0, 30.0], yaw_deg: 0.0}\n"
                 "acceptance_radius_m: 0.1\nwaypoints:\n"
                 "  - {position_m: [0.0, 0.0, 30.0], hold_s: 1.0}\n"
                 "  - {position_m: [0.0, 0.0, 12.0], hold_s: 9.0, yaw_deg: 170.0}\n")
    plan = load_mission(p)
    f = fly(RB, VEH, CTRL, CVEH, "SF", plan, 1)
    sat = f.log["saturated"]
    assert sat.sum() > 100                                # measured 471 frames of 5001
    assert sat[: int(1.0 * RB.frame_rate_hz)].sum() == 0  # not before the step
    assert f.log["thrust_n"].min() >= 0.0 and f.log["thrust_n"].max() <= VEH.max_thrust_n
    assert f.log["pos_d_m"][-1] == pytest.approx(-12.0, abs=0.01)
    assert -f.log["yaw_rad"][-1] == pytest.approx(math.radians(170.0), abs=0.01)
