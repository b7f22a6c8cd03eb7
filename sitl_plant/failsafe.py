"""The plant's own loss-of-setpoints holds, flown by the autopilot's inner loops (sitl_plant.inner_loops, PX4
defaults), used by the real-time clock when the controller's setpoints stop (sitl_plant.clock). Pure.

What the vehicle does when it loses its offboard controller (realtime clock only), as PX4 (Hold, then Land) and
ArduCopter (LAND with position control) do:
- the hold: a PositionTarget at the position and heading where the hold began (altitude kept);
- the failsafe descent: that horizontal position and heading held, down at `descend_m_s` (a PositionTarget
  at the current depth with the descent as its velocity feed-forward); the clock disarms once the ground model
  has it landed (sitl_plant.ground).

The estimate is the plant's TRUE state in NED / FRD (PlantSim.true_frame through
sitl_plant.telemetry.fields_from_sensors: an autopilot's own estimate, in a real vehicle). Returns thrust (N,
body up) and torques (N m, body forward-left-up) for PlantSim.apply_physical.
"""
from __future__ import annotations

from dataclasses import dataclass

from vehicle_interface.frames import flu_from_frd
from vehicle_interface.vehicle import VehicleParams

from .inner_loops import InnerLoops, PositionTarget, default_params, gains_for

FAILSAFE_DIALECT = "px4"          # whose default inner-loop gains fly the holds


@dataclass(frozen=True)
class FailsafeGains:
    descend_m_s: float = 0.5          # vertical speed down during the failsafe descent


class PositionHold:
    """`begin(est)` fixes the hold point (position NED, heading) and resets the loops (`hold` / `descend`
    begin at `est` when no hold point is set; `end` forgets it); `hold(est, dt_s)` and `descend(est, dt_s)` give (thrust N, torque roll, pitch, yaw N m, FLU) for this frame."""

    def __init__(self, vehicle: VehicleParams, g: FailsafeGains = FailsafeGains()):
        self.g = g
        self.loops = InnerLoops(gains_for(FAILSAFE_DIALECT, default_params(FAILSAFE_DIALECT)), vehicle)
        self.target: PositionTarget | None = None

    def begin(self, est):
        self.loops.reset()
        self.target = PositionTarget(tuple(est.pos_ned_m), est.euler_ned_rad[2])

    def end(self):
        """The controller is back: the next hold starts from where it begins."""
        self.target = None

    def hold(self, est, dt_s: float) -> tuple:
        if self.target is None:
            self.begin(est)
        return self._fly(self.target, est, dt_s)

    def descend(self, est, dt_s: float) -> tuple:
        if self.target is None:
            self.begin(est)
        n, e, _ = self.target.pos_ned_m
        return self._fly(PositionTarget((n, e, est.pos_ned_m[2]), self.target.yaw_rad,
                                        (0.0, 0.0, self.g.descend_m_s)), est, dt_s)

    def _fly(self, target, est, dt_s):
        thrust_n, torque_frd_nm = self.loops.step(target, est, dt_s)
        return (thrust_n, *flu_from_frd(torque_frd_nm))
