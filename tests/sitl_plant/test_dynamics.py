"""The plant core: the paper's model, RK4, IMU, frames, matched injection."""
import math

import numpy as np
import pytest

from sitl_plant.config import load_plant_config
from sitl_plant.dynamics import (body_rates_from_euler_rates, derivative, hover_state, rk4_step,
                                 specific_force_body)
from sitl_plant.models import matched_input_disturbance
from sitl_plant.plant import PlantSim
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.vehicle import load_vehicle

VEH = load_vehicle()
CFG = load_plant_config()


def test_hover_thrust_is_an_equilibrium():
    s = hover_state((1.0, -1.0, 2.0), 0.7)
    u = (VEH.mass_kg * VEH.gravity_m_s2, 0.0, 0.0, 0.0)
    for _ in range(1000):
        s = rk4_step(s, u, (0.0, 0.0, 0.0), VEH, 0.001)
    np.testing.assert_allclose(s, hover_state((1.0, -1.0, 2.0), 0.7), atol=1e-12)


def test_model_equations_1_to_7():
    s = [0, 0, 0, 0, 0, 0, 0.1, -0.2, 0.3, 0.4, -0.5, 0.6]
    u = (7.0, 0.01, -0.02, 0.003)
    f = (0.3, -0.2, 0.1)
    d = derivative(s, u, f, VEH)
    phi, th, psi = 0.1, -0.2, 0.3
    alpha = math.cos(phi) * math.sin(th) * math.cos(psi) + math.sin(phi) * math.sin(psi)
    gamma = math.cos(phi) * math.cos(th)
    m, i = VEH.mass_kg, VEH.inertia_kg_m2
    assert d[3] == pytest.approx(alpha * 7.0 / m + 0.3 / m)
    assert d[5] == pytest.approx(-VEH.gravity_m_s2 + gamma * 7.0 / m + 0.1 / m)
    assert d[9] == pytest.approx(-0.5 * 0.6 * (i.y - i.z) / i.x + 0.01 / i.x)     # (Iy - Iz)/Ix, not (Iy - Ix)
    assert d[11] == pytest.approx(0.4 * -0.5 * (i.x - i.y) / i.z + 0.003 / i.z)  # phi' theta'


def test_rk4_is_fourth_order_and_scalar_equals_batch():
    s0 = [0.0, 0.0, 0.0, 1.0, -1.0, 0.5, 0.2, -0.1, 0.3, 1.0, -2.0, 0.5]
    u = (6.5, 0.003, -0.002, 0.001)

    def run(dt, steps):
        s = s0
        for _ in range(steps):
            s = rk4_step(s, u, (0.1, 0.2, -0.1), VEH, dt)
        return np.array(s)

    ref = run(0.0005, 800)
    e1 = np.abs(run(0.004, 100) - ref).max()
    e2 = np.abs(run(0.002, 200) - ref).max()
    assert 12.0 < e1 / e2 < 20.0      # 2^4 = 16
    batch = rk4_step([np.array([x, x]) for x in s0], u, (0.1, 0.2, -0.1), VEH, 0.01)
    np.testing.assert_allclose(np.array(batch)[:, 0], rk4_step(s0, u, (0.1, 0.2, -0.1), VEH, 0.01), rtol=1e-14)


def test_imu_at_hover_reads_g_up_and_no_rates():
    sim = PlantSim(CFG, VEH, hover_state((0, 0, 2), 0.5), seed=1)
    f = sim.sensors()
    np.testing.assert_allclose(f.specific_force_flu_m_s2, (0, 0, VEH.gravity_m_s2), atol=1e-12)
    np.testing.assert_allclose(f.omega_flu_rad_s, (0, 0, 0), atol=1e-15)


def test_specific_force_is_rotated_into_body_frame():
    s = hover_state((0, 0, 0), 0.0)
    s[7] = 0.3   # pitched: world x acceleration appears on body x and z
    f = specific_force_body(s, (1.0, 0.0, 0.0))
    assert f[0] == pytest.approx(math.cos(0.3))
    assert f[2] == pytest.approx(math.sin(0.3))


def test_body_rates_of_pure_yaw_rate_when_level():
    assert body_rates_from_euler_rates(0.0, 0.0, 0.0, 0.0, 0.7) == pytest.approx((0.0, 0.0, 0.7))


def test_matched_injection_solves_delta():
    from offboard_ctrl.linearization import Airframe, decoupling, thrust_axis_terms
    air = Airframe(VEH.mass_kg, VEH.inertia_kg_m2.x, VEH.inertia_kg_m2.y, VEH.inertia_kg_m2.z, VEH.gravity_m_s2)
    s = [0, 0, 0, 0, 0, 0, 0.2, -0.1, 0.4, 0, 0, 0]
    d = (0.5, -0.3, 0.2, 0.1)
    du = matched_input_disturbance(s, 6.0, d, VEH)
    delta, _ = decoupling(thrust_axis_terms(0.2, -0.1, 0.4, 0, 0, 0), (0, 0, 0), 6.0, 0.0, air)
    np.testing.assert_allclose(np.array(delta) @ np.array(du), d, rtol=1e-12, atol=1e-14)


def test_disarmed_means_zero_thrust_and_the_ground_stops_a_fall():
    sim = PlantSim(CFG, VEH, hover_state((0, 0, 0.05), 0.0), seed=1)
    sim.armed = False
    sim.apply_setpoint(ActuatorSetpoint(0.8, (0.0, 0.0, 0.0)))
    assert sim.u_applied[0] == 0.0
    for _ in range(500):
        sim.step_frame()
    assert sim.state[2] == 0.0 and sim.state[5] >= 0.0


def test_setpoint_scaling_and_saturation_flag():
    sim = PlantSim(CFG, VEH, hover_state((0, 0, 2), 0.0), seed=1)
    sim.apply_setpoint(ActuatorSetpoint(0.5, (0.5, -0.5, 1.5)))
    assert sim.u_applied[0] == pytest.approx(0.5 * VEH.max_thrust_n)
    # FRD -> forward-left-up: pitch and yaw change sign; yaw clipped to 1
    assert sim.u_applied[1:] == pytest.approx((0.5 * VEH.max_torque_nm.roll, 0.5 * VEH.max_torque_nm.pitch,
                                               -VEH.max_torque_nm.yaw))
    assert sim.saturated


def test_imu_noise_and_bias_are_seeded_and_have_the_configured_statistics():
    from dataclasses import replace
    imu = replace(CFG.imu, accel_noise_std_m_s2=0.05, gyro_noise_std_rad_s=0.01,
                  accel_bias_frd_m_s2=(0.1, 0.0, 0.0), gyro_bias_frd_rad_s=(0.0, 0.02, 0.0))
    cfg = replace(CFG, imu=imu)

    def samples(seed):
        sim = PlantSim(cfg, VEH, hover_state((0, 0, 2), 0.0), seed=seed)
        return np.array([list(sim.sensors().specific_force_flu_m_s2) + list(sim.sensors().omega_flu_rad_s)
                         for _ in range(4000)])

    a = samples(3)
    np.testing.assert_array_equal(a, samples(3))                 # seeded
    assert not np.array_equal(a, samples(4))
    # means: gravity + bias (FRD bias -> forward-left-up: x stays, y and z flip), std: the configured noise
    np.testing.assert_allclose(a[:, :3].mean(axis=0), (0.1, 0.0, VEH.gravity_m_s2), atol=5 * 0.05 / 60)
    np.testing.assert_allclose(a[:, 3:].mean(axis=0), (0.0, -0.02, 0.0), atol=5 * 0.01 / 60)
    np.testing.assert_allclose(a[:, :3].std(axis=0), 0.05, rtol=0.06)
    np.testing.assert_allclose(a[:, 3:].std(axis=0), 0.01, rtol=0.06)


def test_custom_turbulence_and_presets():
    from dataclasses import replace
    from sitl_plant.plant import dryden_params_for
    from sitl_plant.wind import KNOT_M_S, mil_f_8785c_low_altitude
    w = replace(CFG.wind, turbulence="custom", sigma_uvw_m_s=(1.0, 2.0, 3.0), length_uvw_m=(10.0, 20.0, 30.0))
    p = dryden_params_for(w, 2.0)
    assert (p.sigma_u_m_s, p.sigma_w_m_s, p.length_v_m) == (1.0, 3.0, 20.0)
    assert dryden_params_for(replace(CFG.wind, turbulence="none"), 2.0) is None
    assert dryden_params_for(replace(CFG.wind, turbulence="severe"), 2.0) == mil_f_8785c_low_altitude(2.0,
                                                                                                   45 * KNOT_M_S)
