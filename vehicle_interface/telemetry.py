"""One telemetry frame as it travels between the processes: ODOMETRY (pose, velocity, body rates) +
HIGHRES_IMU (specific force), MAVLink-native local NED / body FRD, SI units, stamped in simulated (or
autopilot) microseconds. The plant fills it from its sensors; the controller decodes it from the wire.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class TelemetryFrame:
    time_usec: int
    pos_ned_m: tuple
    vel_ned_m_s: tuple
    q_wxyz: tuple
    omega_frd_rad_s: tuple
    specific_force_frd_m_s2: tuple

    def is_finite(self) -> bool:
        groups = (self.pos_ned_m, self.vel_ned_m_s, self.q_wxyz, self.omega_frd_rad_s, self.specific_force_frd_m_s2)
        if math.isfinite(sum(map(sum, groups))):     # NaN and inf propagate through the sum: the fast path
            return True
        return all(math.isfinite(x) for group in groups for x in group)
