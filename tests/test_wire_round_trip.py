"""The one frame convention: the plant's z-up -> NED/FRD encoding and the controller's decoding invert each other."""
import math

import numpy as np

from mission.inprocess import wire_measurement
from offboard_ctrl.measurement import Measurement, to_paper_frame
from sitl_plant.plant import SensorFrame
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.frames import euler_from_quaternion, quaternion_from_euler


def test_round_trip_through_the_wire_frames():
    rng = np.random.default_rng(0)
    for _ in range(50):
        pos, vel = tuple(rng.normal(size=3)), tuple(rng.normal(size=3))
        eta = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3))
        eta_dot = tuple(rng.normal(size=3))
        from sitl_plant.dynamics import body_rates_from_euler_rates, specific_force_body
        om = body_rates_from_euler_rates(eta[0], eta[1], *eta_dot)
        acc = tuple(rng.normal(size=3))
        s = list(pos) + list(vel) + list(eta) + list(eta_dot)
        f = SensorFrame(123, pos, vel, quaternion_from_euler(*eta), eta, om, specific_force_body(s, acc))
        fields = fields_from_sensors(f)
        m = Measurement(123, fields.pos_ned_m, fields.vel_ned_m_s, fields.q_wxyz, fields.omega_frd_rad_s,
                        fields.specific_force_frd_m_s2)
        st = to_paper_frame(m)
        np.testing.assert_allclose(st.pos_m, pos, atol=1e-12)
        np.testing.assert_allclose(st.vel_m_s, vel, atol=1e-12)
        np.testing.assert_allclose(st.eta_rad[:2], eta[:2], atol=1e-9)
        assert math.cos(st.eta_rad[2] - eta[2]) > 1 - 1e-12
        np.testing.assert_allclose(st.eta_dot_rad_s, eta_dot, atol=1e-9)
        np.testing.assert_allclose(st.accel_nongrav_m_s2, acc, atol=1e-9)


def test_ned_conventions():
    # the paper's y (west) and z (up) flip; a positive z-up yaw (counter-clockwise) is a negative NED yaw
    f = SensorFrame(0, (1.0, 2.0, 3.0), (0, 0, 0), quaternion_from_euler(0.0, 0.0, 0.3), (0.0, 0.0, 0.3), (0, 0, 0),
                    (0, 0, 9.81))
    fields = fields_from_sensors(f)
    assert fields.pos_ned_m == (1.0, -2.0, -3.0)
    assert euler_from_quaternion(fields.q_wxyz)[2] == np.float64(-0.3).item() or \
        abs(euler_from_quaternion(fields.q_wxyz)[2] + 0.3) < 1e-12
    assert fields.specific_force_frd_m_s2[2] == -9.81    # hovering: the accelerometer reads -g on body down


def test_quaternion_convention_is_zyx():
    q = quaternion_from_euler(0.1, 0.2, 0.3)
    assert np.allclose(euler_from_quaternion(q), (0.1, 0.2, 0.3))


def test_wire_measurement_rounds_to_float32():
    f = fields_from_sensors(SensorFrame(5, (0.1, 0.2, 0.3), (0, 0, 0), (1.0, 0.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0),
                                        (0, 0, 9.81)))
    m = wire_measurement(f)
    assert m.pos_ned_m[0] == float(np.float32(0.1)) and m.pos_ned_m[0] != 0.1


def test_paper_model_telemetry_quaternion_keeps_the_bits_of_the_euler_path():
    """The paper model's q_wxyz, flipped to NED, is bit for bit quaternion_from_euler(phi, -theta, wrap(-psi)),
    the formula the telemetry used before SensorFrame carried q (the reference-flight hashes depend on it),
    also for yaw beyond +-pi (wrapped: q keeps one hemisphere)."""
    from sitl_plant.models import PaperModel
    from vehicle_interface.frames import flip_quaternion, wrap_pi
    from vehicle_interface.vehicle import load_vehicle
    model = PaperModel(load_vehicle(), [0.0] * 12, "force", 0.0)
    rng = np.random.default_rng(1)
    for psi in list(rng.uniform(-12, 12, 300)) + [math.pi, -math.pi, 3 * math.pi, 0.0]:
        phi, theta = rng.uniform(-1, 1), rng.uniform(-1, 1)
        model.state[6:9] = [float(phi), float(theta), float(psi)]
        old = quaternion_from_euler(phi, -theta, wrap_pi(-psi))
        assert flip_quaternion(model.q_wxyz) == old
        if abs(wrap_pi(psi)) < math.pi - 1e-9:                     # (-pi and pi: the two signs of one q)
            q = model.q_wxyz
            model.state[8] = float(psi) + 2.0 * math.pi           # one more turn: the same q, not -q
            np.testing.assert_allclose(model.q_wxyz, q, atol=1e-12)
