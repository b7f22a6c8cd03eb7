"""The vehicle description file (`vehicle.yaml`): ONE schema for the plant and the controller.

Mass, inertia, gravity and actuator limits (the scale of SET_ACTUATOR_CONTROL_TARGET: thrust 0..1 of
max_thrust_n, torques -1..1 of max_torque_nm); the optional `rotors:` section is read by the plant's rigid_body
fidelity only. `load_vehicle('default')` reads the packaged file; a relative path in a config is resolved by
vehicle_interface.yamlconfig.resolve_named_file.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .yamlconfig import build, load_yaml

@dataclass(frozen=True)
class InertiaKgM2:
    x: float
    y: float
    z: float

    def validate(self):
        if min(self.x, self.y, self.z) <= 0:
            raise ValueError("inertia must be positive")


@dataclass(frozen=True)
class TorqueLimitsNm:
    roll: float
    pitch: float
    yaw: float

    def validate(self):
        if min(self.roll, self.pitch, self.yaw) <= 0:
            raise ValueError("torque limits must be positive")


@dataclass(frozen=True)
class RotorParams:
    """The optional `rotors:` section of the vehicle file: what the `rigid_body` fidelity needs (see
    sitl_plant.rigid_body). Four rotors in X configuration at +-45 degrees from body forward, each giving a
    thrust T_i in [0, max_rotor_thrust_n] along body up and a drag torque c_q T_i about it (c_q =
    torque_to_thrust_m = k_m / k_f); the rotor thrust follows its command with a first-order lag
    (motor_time_constant_s); linear drag F = -D (v - v_wind) with D diagonal in the body frame."""
    arm_length_m: float                       # centre to rotor axis
    max_rotor_thrust_n: float
    torque_to_thrust_m: float                 # c_q = k_m / k_f: yaw drag torque per newton of rotor thrust
    motor_time_constant_s: float              # first-order lag on each rotor's thrust
    body_drag_n_s_m: tuple[float, ...]        # diagonal of D, body forward, left, up (N per m/s)

    def validate(self):
        if min(self.arm_length_m, self.max_rotor_thrust_n, self.torque_to_thrust_m,
               self.motor_time_constant_s) <= 0:
            raise ValueError("rotors: arm_length_m, max_rotor_thrust_n, torque_to_thrust_m and "
                             "motor_time_constant_s must be positive")
        if len(self.body_drag_n_s_m) != 3 or min(self.body_drag_n_s_m) < 0:
            raise ValueError("rotors: body_drag_n_s_m needs 3 numbers >= 0")


@dataclass(frozen=True)
class VehicleParams:
    """The vehicle description file shared by plant and controller (mass, inertia, actuator limits)."""
    name: str
    mass_kg: float
    inertia_kg_m2: InertiaKgM2
    gravity_m_s2: float
    max_thrust_n: float
    max_torque_nm: TorqueLimitsNm
    rotors: RotorParams | None = None         # only the rigid_body fidelity reads it

    def validate(self):
        if self.mass_kg <= 0 or self.gravity_m_s2 <= 0:
            raise ValueError("mass_kg and gravity_m_s2 must be positive")
        if self.max_thrust_n <= self.mass_kg * self.gravity_m_s2:
            raise ValueError("max_thrust_n must exceed the weight m g, or the vehicle cannot hover")
        if self.rotors is not None and 4.0 * self.rotors.max_rotor_thrust_n <= self.mass_kg * self.gravity_m_s2:
            raise ValueError("rotors: 4 max_rotor_thrust_n must exceed the weight m g, or the vehicle cannot hover")


def packaged_vehicle_path() -> Path:
    """The packaged default vehicle file (the paper's quadrotor)."""
    return Path(str(resources.files("vehicle_interface") / "data" / "vehicle.yaml"))


def load_vehicle(path: str | Path = "default") -> VehicleParams:
    """VehicleParams from a file; 'default' is the packaged one. ConfigError names the key and the file."""
    path = packaged_vehicle_path() if str(path) == "default" else Path(path)
    return build(VehicleParams, load_yaml(path), str(path))
