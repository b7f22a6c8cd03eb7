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

from .yamlconfig import NonNegativeVec3, Positive, build, load_yaml

# Thrust-to-weight bound: the most agile racing quadrotors reach about 10-15; 100 leaves room for any real vehicle
# and still catches a unit slip (grams as kg, mN as N) or a number like 1e300 that would overflow the dynamics.
MAX_THRUST_TO_WEIGHT = 100.0


@dataclass(frozen=True)
class InertiaKgM2:
    x: Positive
    y: Positive
    z: Positive


@dataclass(frozen=True)
class TorqueLimitsNm:
    roll: Positive
    pitch: Positive
    yaw: Positive


@dataclass(frozen=True)
class RotorParams:
    """The optional `rotors:` section of the vehicle file: what the `rigid_body` fidelity needs (see
    sitl_plant.rigid_body). Four rotors in X configuration at +-45 degrees from body forward, each giving a
    thrust T_i in [0, max_rotor_thrust_n] along body up and a drag torque c_q T_i about it (c_q =
    torque_to_thrust_m = k_m / k_f); the rotor thrust follows its command with a first-order lag
    (motor_time_constant_s); linear drag F = -D (v - v_wind) with D diagonal in the body frame."""
    arm_length_m: Positive                    # centre to rotor axis
    max_rotor_thrust_n: Positive
    torque_to_thrust_m: Positive              # c_q = k_m / k_f: yaw drag torque per newton of rotor thrust
    motor_time_constant_s: Positive           # first-order lag on each rotor's thrust
    body_drag_n_s_m: NonNegativeVec3          # diagonal of D, body forward, left, up (N per m/s)


@dataclass(frozen=True)
class VehicleParams:
    """The vehicle description file shared by plant and controller (mass, inertia, actuator limits)."""
    name: str
    mass_kg: Positive
    inertia_kg_m2: InertiaKgM2
    gravity_m_s2: Positive
    max_thrust_n: Positive
    max_torque_nm: TorqueLimitsNm
    rotors: RotorParams | None = None         # only the rigid_body fidelity reads it

    def validate(self):
        weight = self.mass_kg * self.gravity_m_s2
        checks = [("max_thrust_n", self.max_thrust_n, f"{self.max_thrust_n:g} N")]
        if self.rotors is not None:
            rotor = self.rotors.max_rotor_thrust_n
            checks.append(("rotors.max_rotor_thrust_n", 4.0 * rotor, f"4 x {rotor:g} N = {4.0 * rotor:g} N"))
        for key, thrust, shown in checks:
            if thrust <= weight:
                raise ValueError(f"{key}: {shown} must exceed the weight m g = {weight:g} N, or the vehicle cannot "
                                 "hover")
            if thrust >= MAX_THRUST_TO_WEIGHT * weight:
                raise ValueError(f"{key}: {shown} must be < {MAX_THRUST_TO_WEIGHT:g} x the weight m g "
                                 f"({MAX_THRUST_TO_WEIGHT * weight:g} N): no real vehicle has that thrust-to-weight "
                                 "ratio (a unit slip?)")


def packaged_vehicle_path() -> Path:
    """The packaged default vehicle file (the paper's quadrotor)."""
    return Path(str(resources.files("vehicle_interface") / "data" / "vehicle.yaml"))


def load_vehicle(path: str | Path = "default") -> VehicleParams:
    """VehicleParams from a file; 'default' is the packaged one. ConfigError names the key and the file."""
    path = packaged_vehicle_path() if str(path) == "default" else Path(path)
    return build(VehicleParams, load_yaml(path), str(path))
