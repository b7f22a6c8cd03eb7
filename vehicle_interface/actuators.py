"""The actuator setpoint both processes agree on: SET_ACTUATOR_CONTROL_TARGET group 0, normalised.

thrust_01: total thrust / max_thrust_n (nominal 0..1); torque_frd_norm: roll, pitch, yaw torque about body FRD
/ the vehicle file's max_torque_nm (nominal -1..1). The sender does not clip (it refuses non-finite values);
the plant clips to the nominal ranges and flags `saturated`. On the wire: controls[0:3] = torque_frd_norm,
controls[3] = thrust_01, controls[4:8] = 0; `from_controls` and `controls` are the one place for that layout.
Fields may be python floats or numpy arrays of one shape (a batch of vehicles, (B,) and (3, B)).
"""
from __future__ import annotations

from typing import NamedTuple


class ActuatorSetpoint(NamedTuple):
    thrust_01: float
    torque_frd_norm: tuple

    @classmethod
    def from_controls(cls, controls) -> "ActuatorSetpoint":
        """The setpoint in a group-0 control vector (at least 4 entries; a (>=4, B) array for a batch)."""
        return cls(controls[3], controls[0:3])

    def controls(self) -> tuple:
        """The 8 group-0 controls of this setpoint (python floats)."""
        r, p, y = self.torque_frd_norm
        return (r, p, y, self.thrust_01, 0.0, 0.0, 0.0, 0.0)
