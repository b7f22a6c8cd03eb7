"""A noisy IMU through an autopilot link (docs/real_autopilot.md, "Noisy IMUs on real autopilots"): the plant's
px4 dialect in memory with PX4 SIH's accelerometer noise (0.97 m/s^2 per axis at 250 Hz, measured on the shipped
build). Unfiltered, the jerk estimate and the observer turn it into body-rate setpoints beyond the envelope within
a second (what the real SIH showed); through the packaged px4_sih target's accelerometer path SF, SF-DOBC and
SF-iDOBC fly a hover and a 1 m leg inside the envelope."""
from __future__ import annotations

import csv
import gzip
import math

import pytest

from offboard_ctrl.autopilot_links import EXIT_ENVELOPE
from offboard_ctrl.cli import accel_filter_for
from offboard_ctrl.controllers import CHANNELS, RbfCentres
from offboard_ctrl.targets import load_target
from test_autopilot_links import ALT_M, VEHICLE, Flight
from vehicle_interface.waypoints import MissionPlan, Waypoint

SIH_ACCEL_NOISE_M_S2 = 0.97
LEG = MissionPlan("hover-leg", (0.0, 0.0, ALT_M), 0.0, (Waypoint((0.0, 0.0, ALT_M), 0.0, 2.0),
                                                       Waypoint((1.0, 0.0, ALT_M), 0.0, 2.0)))
LIMIT_DEG_S = load_target("px4_sih").config.envelope.max_body_rate_deg_s
# shaped like the k-means centres of a hover-and-leg training flight: spread along the jerk error (-2.5..1.7 m/s^3),
# widths 0.2-0.5; yaw's collapse onto one point (width floor)
CENTRES = RbfCentres({**{ch: [[0.0, 0.0, 0.0, j] for j in (-2.0, -1.0, 0.0, 1.0, 2.0)] for ch in CHANNELS[:3]},
                      "psi": [[0.0, 0.0]] * 5},
                     {**{ch: [0.3] * 5 for ch in CHANNELS[:3]}, "psi": [1e-6] * 5})


def packaged_filter():
    """The packaged px4_sih target's accelerometer path, with the plant's vehicle mass."""
    t = load_target("px4_sih")
    return accel_filter_for(type(t)(t.config, VEHICLE, t.source))


def noisy_flight(tmp_path, controller, accel_filter):
    f = Flight("px4", tmp_path, plan=LEG, accel_filter=accel_filter, controller=controller,
               centres=CENTRES if controller == "SF-iDOBC" else None)
    f.world.proc.plant.set_imu_noise(SIH_ACCEL_NOISE_M_S2, 0.0)
    return f


def max_rate_setpoint_deg_s(f) -> float:
    with gzip.open(f.tmp / "ctrl" / "controller.csv.gz", "rt") as fh:
        rows = list(csv.DictReader(fh))
    rates = [max(abs(float(r[k])) for k in ("u_roll", "u_pitch", "u_yaw")) for r in rows]
    return math.degrees(max(r for r in rates if math.isfinite(r)))


@pytest.mark.parametrize("controller", ["SF", "SF-DOBC", "SF-iDOBC"])
def test_the_packaged_accelerometer_path_keeps_every_controller_inside_the_envelope(tmp_path, controller):
    f = noisy_flight(tmp_path, controller, packaged_filter())
    assert f.run() == 0, f.text
    assert f.reason == "mission complete"
    peak = max_rate_setpoint_deg_s(f)
    assert peak < 0.5 * LIMIT_DEG_S, peak
    # the leg as the (s + 2)^4 loop flies it: 2 s after the 1 m step the ideal x is 1 - e^-4 (1 + 4 + 8 + 32/3)
    # = 0.567 m; y and z stay at the hover point
    ideal_x = 1 - math.exp(-4) * (1 + 4 + 8 + 32 / 3)
    t_end, (x, y, z) = f.flown[-1]
    assert abs(x - ideal_x) < 0.15 and abs(y) < 0.1 and abs(z + ALT_M) < 0.1, (x, y, z)


def test_unfiltered_the_noise_breaches_the_envelope_within_a_second(tmp_path):
    f = noisy_flight(tmp_path, "SF-DOBC", None)
    assert f.run() == EXIT_ENVELOPE
    assert "body rate" in f.reason
    assert f.flown[-1][0] < 1.0
