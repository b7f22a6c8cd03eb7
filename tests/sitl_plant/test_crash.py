"""sitl_plant.crash: the batched mask is the scalar rule's state part, on a table of states."""
from __future__ import annotations

import math

import numpy as np

from sitl_plant.crash import crash_mask, crash_reason
from vehicle_interface.waypoints import FlightBox

BOX = FlightBox(horizontal_m=100.0, up_m=50.0)
TILT = 60.0


def state(x=0.0, y=0.0, z=5.0, phi=0.0, theta=0.0, **extra):
    s = [x, y, z, 0.0, 0.0, 0.0, phi, theta, 0.3, 0.0, 0.0, 0.0]
    for i, v in extra.items():
        s[int(i[1:])] = v
    return s


def tilted(deg, axis=6):
    s = state()
    s[axis] = math.radians(deg)
    return s


TABLE = [
    (state(), None),
    (state(i5=math.nan), "non-finite"), (state(i11=math.inf), "non-finite"), (state(x=-math.inf), "non-finite"),
    (state(i8=1e300), None),                            # a large but finite yaw is no crash
    (tilted(59.99), None), (tilted(60.01), "tilt"), (tilted(59.99, 7), None), (tilted(60.01, 7), "tilt"),
    (tilted(-60.01), "tilt"), (tilted(179.0), "tilt"), (tilted(-120.0, 7), "tilt"),
    # roll and pitch together: acos(cos 45 cos 44) = 59.4 deg, acos(cos 45 cos 46) = 60.6 deg
    (state(phi=math.radians(45.0), theta=math.radians(44.0)), None),
    (state(phi=math.radians(45.0), theta=math.radians(46.0)), "tilt"),
    (state(z=0.0), None), (state(z=-0.001), "box"), (state(z=49.999), None), (state(z=50.001), "box"),
    (state(x=99.999), None), (state(x=100.001), "box"), (state(x=-100.001), "box"), (state(y=100.001), "box"),
    (state(y=-99.999), None), (state(x=70.8, y=70.8), "box"), (state(x=70.7, y=70.7), None),
]


def test_the_mask_agrees_with_the_scalar_rule_on_a_table_of_states():
    states = np.array([s for s, _ in TABLE]).T
    mask = crash_mask(states, BOX, TILT)
    for j, (s, what) in enumerate(TABLE):
        reason = crash_reason(s, [], BOX, TILT)
        assert bool(mask[j]) == (reason is not None), (s, reason)
        if what is None:
            assert reason is None, (s, reason)
        else:
            assert reason is not None and {"non-finite": "non-finite", "tilt": "tilt", "box": "flight box"}[what] \
                in reason, (s, reason)
    assert mask.sum() == sum(w is not None for _, w in TABLE) > 10
