"""Ground contact: the landed state, touchdowns and their crash classification (docs/ground.md). Pure.

The ground is the plane z = 0 (home altitude, world z-up). A model (sitl_plant.models) hands a state whose
height came out <= 0 while moving down to `GroundContact.touch`, which records a `Touchdown` and returns the
landed state: levelled with its heading kept, velocity and body rates zero, on the ground where it touched.
While landed the model pins that state (static friction: the ground carries every horizontal force, so the
vehicle does not slide in any wind, and every torque, so it stays level) as long as the net upward force
    thrust - m g + F_z  <= 0   (N; thrust along body up = world up when level, F_z the wind/aerodynamic z force)
and lifts off from it as soon as that force is positive (`lifts_off`). On the ground F_z is the z of the
configured test forces (constant + sine) plus the drag of the mean wind's vertical component (zero: the mean
wind is horizontal): the air cannot flow through the ground, so the vertical gust is zero there (the Dryden
w gust is a flight model, defined from 10 ft up). A touchdown is a crash when its impact
speed |v| exceeds `GroundConfig.crash_speed_m_s` or its tilt (the angle of body up from world up) exceeds
`GroundConfig.crash_tilt_deg`.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from vehicle_interface.frames import euler_from_unit_quaternion, ned_from_zup, quaternion_from_euler


@dataclass(frozen=True)
class Touchdown:
    """One touchdown: sim time (s, end of the physics step that reached the ground), impact speed |v| (m/s),
    tilt (deg, body up from world up, 0..180), where it came to rest (local NED, m), crash or not and why."""
    t_s: float
    speed_m_s: float
    tilt_deg: float
    pos_ned_m: tuple
    crash: bool
    reason: str

    def describe(self) -> str:
        """One line: "crashed at t=... s: impact ... m/s, tilt ... deg (why)" or "landed at t=... s: ..."."""
        what = "crashed" if self.crash else "landed"
        why = f" ({self.reason})" if self.crash else ""
        return f"{what} at t={self.t_s:.3f} s: impact {self.speed_m_s:.2f} m/s, tilt {self.tilt_deg:.1f} deg{why}"

    def as_dict(self) -> dict:
        d = asdict(self)
        d["pos_ned_m"] = list(self.pos_ned_m)
        return d


def tilt_deg(up_z: float) -> float:
    """Tilt (deg) of a body whose up axis has world z component `up_z` (R[2][2] = cos phi cos theta)."""
    return math.degrees(math.acos(1.0 if up_z > 1.0 else -1.0 if up_z < -1.0 else up_z))


def classify(speed_m_s: float, tilt: float, cfg) -> tuple[bool, str]:
    """(crash, reason) of a touchdown at `speed_m_s` and `tilt` deg against cfg (a GroundConfig)."""
    why = []
    if speed_m_s > cfg.crash_speed_m_s:
        why.append(f"impact speed {speed_m_s:.2f} m/s > {cfg.crash_speed_m_s:g} m/s")
    if tilt > cfg.crash_tilt_deg:
        why.append(f"tilt {tilt:.1f} deg > {cfg.crash_tilt_deg:g} deg")
    if why:
        return True, "; ".join(why)
    return False, f"within limits (speed <= {cfg.crash_speed_m_s:g} m/s, tilt <= {cfg.crash_tilt_deg:g} deg)"


def touchdown(t_s: float, pos_zup_m, vel_zup_m_s, up_z: float, cfg) -> Touchdown:
    """The Touchdown of a vehicle reaching the ground at `pos_zup_m` (its x, y: where it rests) moving at
    `vel_zup_m_s` with body-up z component `up_z`, classified against cfg (a GroundConfig)."""
    vx, vy, vz = vel_zup_m_s
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    tilt = tilt_deg(up_z)
    crash, reason = classify(speed, tilt, cfg)
    north, east, _ = ned_from_zup(pos_zup_m)
    return Touchdown(t_s, speed, tilt, (north, east, 0.0), crash, reason)   # it rests at down = 0


def lifts_off(thrust_n: float, weight_n: float, force_z_n: float) -> bool:
    """A levelled landed vehicle leaves the ground when thrust - weight + F_z > 0 (N)."""
    return thrust_n - weight_n + force_z_n > 0.0


class GroundContact:
    """The landed flag and the touchdowns of one vehicle; `landed` starts True for a start height <= 0."""

    def __init__(self, cfg, start_height_m: float):
        self.cfg = cfg
        self.landed = start_height_m <= 0.0
        self.touchdowns: list[Touchdown] = []

    @property
    def last_touchdown(self) -> Touchdown | None:
        return self.touchdowns[-1] if self.touchdowns else None

    def touch(self, t_s: float, pos_zup_m, vel_zup_m_s, up_z: float) -> Touchdown:
        """Record the touchdown of a vehicle at `pos_zup_m` (its x, y: where it rests) moving at `vel_zup_m_s`
        with body-up z component `up_z`; from now on it is landed."""
        td = touchdown(t_s, pos_zup_m, vel_zup_m_s, up_z, self.cfg)
        self.touchdowns.append(td)
        self.landed = True
        return td


def landed_paper_state(s) -> list:
    """The paper 12-state [x, y, z, v, phi, theta, psi, Euler rates] at rest on the ground: x, y and the yaw
    psi kept (unwrapped, as it was), z = 0, level, velocity and rates zero."""
    return [s[0], s[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s[8], 0.0, 0.0, 0.0]


def landed_body_state(s) -> list:
    """The rigid-body 17-state at rest on the ground: x, y, the heading (Z-Y-X yaw) and the rotor thrusts
    kept; z = 0, q = Rz(yaw), velocity and body rates zero."""
    yaw = euler_from_unit_quaternion(s[6:10])[2]
    q = quaternion_from_euler(0.0, 0.0, yaw)
    return [s[0], s[1], 0.0, 0.0, 0.0, 0.0, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0] + list(s[13:17])


def body_up_z(q_wxyz) -> float:
    """World z component of body up for q_wxyz (body -> world): R[2][2] = 1 - 2 (qx^2 + qy^2)."""
    return 1.0 - 2.0 * (q_wxyz[1] * q_wxyz[1] + q_wxyz[2] * q_wxyz[2])
