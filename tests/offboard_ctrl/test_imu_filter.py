"""The accelerometer filter of the autopilot links (offboard_ctrl.imu_filter): its response and noise statistics
against closed forms, the complementary path's undelayed thrust, and the target's imu section."""
from __future__ import annotations

import math
import random

import pytest

from offboard_ctrl.imu_filter import AccelFilter, AccelFilterState, amplitude_response, section_time_constant_s
from offboard_ctrl.targets import load_target
from vehicle_interface.yamlconfig import ConfigError

H_US = 4000                      # PX4 SIH's 250 Hz


def run(filt, samples, thrusts=None, h_us=H_US):
    st, out = AccelFilterState(), []
    for i, f in enumerate(samples):
        st, y = filt.step(st, f, i * h_us, None if thrusts is None else thrusts[i])
        out.append(y)
    return out


def test_section_time_constant_puts_the_cascade_at_minus_3_db():
    for order in (1, 2, 3):
        assert amplitude_response(10.0, 10.0, order) == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    assert section_time_constant_s(10.0, 1) == pytest.approx(1 / (2 * math.pi * 10.0))
    assert section_time_constant_s(10.0, 2) == pytest.approx(0.643594 / (2 * math.pi * 10.0), rel=1e-5)


def test_sine_at_the_cutoff_comes_out_at_minus_3_db_when_sampled_fast():
    filt = AccelFilter("lowpass", 5.0, 2, 1.0, 9.81)
    h_us = 100                                        # 10 kHz: the discrete filter is the continuous one
    n = 40000                                         # 4 s, 20 periods
    out = run(filt, [(math.sin(2 * math.pi * 5.0 * i * h_us * 1e-6), 0.0, 0.0) for i in range(n)], h_us=h_us)
    peak = max(abs(y[0]) for y in out[n // 2:])
    assert peak == pytest.approx(1 / math.sqrt(2), rel=0.01)


def test_step_response_has_unit_gain_no_overshoot_and_the_critically_damped_delay():
    filt = AccelFilter("lowpass", 10.0, 2, 1.0, 9.81)
    out = [y[2] for y in run(filt, [(0.0, 0.0, 0.0)] + [(0.0, 0.0, 1.0)] * 200)]
    assert all(b >= a for a, b in zip(out, out[1:])) and max(out) <= 1.0
    assert out[-1] == pytest.approx(1.0, abs=1e-9)
    tau = section_time_constant_s(10.0, 2)
    half = next(i for i, y in enumerate(out) if y >= 0.5) * H_US * 1e-6
    # continuous 1 - (1 + t/tau) exp(-t/tau) crosses 0.5 at 1.678 tau; the held samples shift it by < one step
    assert abs(half - 1.678 * tau) <= H_US * 1e-6


def test_white_noise_std_is_the_discrete_cascades_closed_form():
    """Two sections, a = 1 - exp(-h/tau), b = 1 - a: impulse response a^2 (k + 1) b^k, so the variance ratio is
    a^4 (1 + b^2) / (1 - b^2)^3."""
    rng = random.Random(7)
    sigma, n = 0.97, 60000
    filt = AccelFilter("lowpass", 10.0, 2, 1.0, 9.81)
    out = run(filt, [(rng.gauss(0, sigma), rng.gauss(0, sigma), rng.gauss(0, sigma)) for _ in range(n)])
    a = 1 - math.exp(-H_US * 1e-6 / filt.tau_s)
    b2 = (1 - a) ** 2
    expect = sigma * math.sqrt(a ** 4 * (1 + b2) / (1 - b2) ** 3)
    assert expect == pytest.approx(0.30, abs=0.01)                     # 0.97 m/s^2 -> 0.30 at 10 Hz
    for axis in range(3):
        xs = [y[axis] for y in out[100:]]
        mean = sum(xs) / len(xs)
        std = math.sqrt(sum((x - mean) ** 2 for x in xs) / len(xs))
        assert std == pytest.approx(expect, rel=0.04) and abs(mean) < 0.02


def test_complementary_passes_the_thrust_step_undelayed_and_lowpass_delays_it():
    m, g = 1.0, 9.80665
    thrusts = [m * g] * 50 + [1.5 * m * g] * 50                       # the thrust the controller commanded
    samples = [(0.0, 0.0, -t / m) for t in thrusts]                   # what the vehicle's IMU measures, noise-free
    comp = run(AccelFilter("complementary", 3.0, 2, m, g), samples, thrusts)
    low = run(AccelFilter("lowpass", 3.0, 2, m, g), samples, thrusts)
    assert all(y[2] == pytest.approx(s[2], abs=1e-12) for y, s in zip(comp, samples))
    assert low[50][2] > -1.05 * m * g                                  # still near hover one sample after
    # a model that is wrong by a constant (the autopilot's thrust calibration) is unbiased at DC
    biased = run(AccelFilter("complementary", 3.0, 2, m, g), [(0.0, 0.0, -1.1 * g)] * 300, [m * g] * 300)
    assert biased[-1][2] == pytest.approx(-1.1 * g, abs=1e-9)


def test_off_is_the_identity_and_an_old_sample_changes_nothing():
    off = AccelFilter("off", 10.0, 2, 1.0, 9.81)
    st, y = off.step(AccelFilterState(), (1.0, 2.0, 3.0), 0, None)
    assert y == (1.0, 2.0, 3.0) and st == AccelFilterState()
    filt = AccelFilter("lowpass", 10.0, 2, 1.0, 9.81)
    st, _ = filt.step(AccelFilterState(), (0.0, 0.0, 0.0), 1000, None)
    st2, y = filt.step(st, (5.0, 5.0, 5.0), 1000, None)               # a repeat stamp: ignored
    assert st2 == st and y == (0.0, 0.0, 0.0)


def test_bad_filter_settings_are_one_line_errors():
    with pytest.raises(ValueError, match="mode must be one of off, lowpass, complementary"):
        AccelFilter("median", 10.0, 2, 1.0, 9.81)
    with pytest.raises(ValueError, match="cutoff_hz > 0"):
        AccelFilter("lowpass", 0.0, 2, 1.0, 9.81)


def test_packaged_targets_have_an_imu_section_and_a_bad_one_names_key_and_file(tmp_path):
    for name in ("px4_sih", "ardupilot_json"):
        imu = load_target(name).config.imu
        assert imu.accel_filter in ("off", "lowpass", "complementary") and imu.accel_cutoff_hz > 0
    src = load_target("px4_sih")
    text = open(src.source).read().replace("px4_sih_vehicle.yaml", src.config.vehicle)
    bad = tmp_path / "t.yaml"
    bad.write_text(text.replace("accel_filter: complementary", "accel_filter: kalman"))
    with pytest.raises(ConfigError, match=r"imu\.accel_filter.*t\.yaml|t\.yaml.*imu\.accel_filter"):
        load_target(bad)
    bad.write_text(text.replace("  accel_filter_order: 2\n", ""))
    with pytest.raises(ConfigError, match="accel_filter_order"):
        load_target(bad)
