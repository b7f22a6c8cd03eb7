"""vehicle_interface.frames: the one NED/FRD <-> z-up/FLU rotation, its Euler and quaternion forms, round trips."""
import math

import numpy as np
import pytest

from vehicle_interface.frames import (euler_from_quaternion, euler_from_unit_quaternion, flip_euler, flip_quaternion,
                                      flip_yz, ned_from_zup, quaternion_from_euler, wrap_pi, zup_from_ned)

RX_PI = np.diag([1.0, -1.0, -1.0])          # the rotation by 180 degrees about x


def rotation(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def random_euler(rng):
    return rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)


def test_vector_flip_is_the_x_rotation_and_its_own_inverse():
    rng = np.random.default_rng(1)
    for _ in range(20):
        v = tuple(rng.normal(size=3))
        assert flip_yz(flip_yz(v)) == v
        np.testing.assert_array_equal(zup_from_ned(v), RX_PI @ np.array(v))
        assert ned_from_zup(zup_from_ned(v)) == v
    assert zup_from_ned((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)     # north stays, east -> west, down -> up


def test_vector_flip_works_on_arrays():
    rows = np.arange(12.0).reshape(3, 4)
    out = flip_yz(rows)
    np.testing.assert_array_equal(np.vstack(out), RX_PI @ rows)


def test_euler_and_quaternion_flips_are_the_same_rotation():
    """R_ned = Rx(pi) R_zup Rx(pi): the flipped Euler angles and the flipped quaternion give that matrix."""
    rng = np.random.default_rng(2)
    for _ in range(50):
        e = random_euler(rng)
        r_zup = rotation(quaternion_from_euler(*e))
        expected = RX_PI @ r_zup @ RX_PI
        np.testing.assert_allclose(rotation(quaternion_from_euler(*flip_euler(*e))), expected, atol=1e-14)
        np.testing.assert_allclose(rotation(flip_quaternion(quaternion_from_euler(*e))), expected, atol=1e-14)
        assert flip_quaternion(flip_quaternion((0.5, 0.1, 0.2, 0.3))) == (0.5, 0.1, 0.2, 0.3)


def test_quaternion_euler_round_trip_zyx():
    rng = np.random.default_rng(3)
    for _ in range(50):
        e = random_euler(rng)
        np.testing.assert_allclose(euler_from_unit_quaternion(quaternion_from_euler(*e)), e, atol=1e-12)
    q = quaternion_from_euler(0.1, 0.2, 0.3)
    np.testing.assert_allclose(rotation(q), (np.array([[math.cos(0.3), -math.sin(0.3), 0], [math.sin(0.3),
                               math.cos(0.3), 0], [0, 0, 1]]) @ np.array([[math.cos(0.2), 0, math.sin(0.2)], [0, 1, 0],
                               [-math.sin(0.2), 0, math.cos(0.2)]]) @ np.array([[1, 0, 0], [0, math.cos(0.1),
                               -math.sin(0.1)], [0, math.sin(0.1), math.cos(0.1)]])), atol=1e-15)


def test_measured_quaternions_are_normalised_and_gimbal_lock_is_clamped():
    q = quaternion_from_euler(0.2, -0.4, 1.0)
    np.testing.assert_allclose(euler_from_quaternion(tuple(2.0 * c for c in q)), (0.2, -0.4, 1.0), atol=1e-12)
    s = math.sqrt(0.5)
    assert euler_from_unit_quaternion((s, 0.0, s * (1 + 1e-12), 0.0))[1] == pytest.approx(math.pi / 2)


def test_wrap_pi():
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(0.25) == 0.25
