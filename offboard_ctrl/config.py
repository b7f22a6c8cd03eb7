"""Typed controller configuration (`controller.yaml`) and the vehicle file as the controller reads it.

The vehicle file has the same schema as the plant's (the two packages do not import each other; a test
checks the packaged copies are identical). Defaults ship as package data; a user's file replaces one whole.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

from .kinds import ControllerKind
from .yamlconfig import ConfigError, build, load_yaml

CONTROLLER_NAMES = ControllerKind.names()     # the Literal of ControllerConfig.controller


@dataclass(frozen=True)
class Inertia:
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class TorqueLimits:
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class Rotors:
    """The vehicle file's optional `rotors:` section (the plant's rigid_body fidelity). The controller, designed
    on the paper's model, parses it (the schema is strict and shared) and does not use it."""
    arm_length_m: float
    max_rotor_thrust_n: float
    torque_to_thrust_m: float
    motor_time_constant_s: float
    body_drag_n_s_m: tuple[float, ...]


@dataclass(frozen=True)
class VehicleModel:
    name: str
    mass_kg: float
    inertia_kg_m2: Inertia
    gravity_m_s2: float
    max_thrust_n: float
    max_torque_nm: TorqueLimits
    rotors: Rotors | None = None      # parsed and ignored

    def validate(self):
        if self.mass_kg <= 0 or min(self.inertia_kg_m2.x, self.inertia_kg_m2.y, self.inertia_kg_m2.z) <= 0:
            raise ValueError("mass and inertia must be positive")


@dataclass(frozen=True)
class Gains:
    """v_o = -K w + G R (Eq. 16) per channel."""
    k_xyz: tuple[float, ...]
    g_xyz: float
    k_psi: tuple[float, ...]
    g_psi: float

    def validate(self):
        if len(self.k_xyz) != 4 or len(self.k_psi) != 2:
            raise ValueError("k_xyz needs 4 gains and k_psi 2")


@dataclass(frozen=True)
class ObserverConfig:
    """Eqs. (18)-(22) with L = L_d B^+; the jerk row of w uses a dirty derivative of the accel residual."""
    l_d_xyz: float
    l_d_psi: float
    jerk_filter_time_constant_s: float

    def validate(self):
        if self.l_d_xyz <= 0 or self.l_d_psi <= 0 or self.jerk_filter_time_constant_s <= 0:
            raise ValueError("observer gains and the filter time constant must be positive")


@dataclass(frozen=True)
class RbfConfig:
    """RBF compensator, Eqs. (27)-(36); robust adaptation laws in offboard_ctrl/rbf.py and docs/adaptation.md.

    The parameters of the robust laws are optional keys, required only by the law that uses them.
    """
    activation: Literal["paper", "gaussian"]   # paper: exp(-|e-mu|/eta) as printed; gaussian: exp(-|e-mu|^2/(2 eta^2))
    adaptation: Literal["paper", "sigma", "emod", "projection", "deadzone"]   # paper: Eq. (36) as printed
    lambda_xyz: float
    lambda_psi: float
    q_diag_xyz: tuple[float, ...]
    q_diag_psi: tuple[float, ...]
    neurons: int
    kmeans_seed_offset: int                    # the k-means RNG is seeded with seed + this
    width_floor: float                          # widths of degenerate clusters are raised to this
    sigma: float | None = None                 # sigma:      Theta' = lambda (S eP - sigma Theta)
    emod_gain: float | None = None             # emod:       Theta' = lambda (S eP - emod_gain |eP| Theta)
    theta_max: float | None = None             # projection: ||Theta|| <= theta_max
    deadzone_e: float | None = None            # deadzone:   adapt only while sqrt(e^T P e) > deadzone_e
    step_normalization: float | None = None    # robust laws: step / (1 + c h lambda ||S||^2), c = this / g_crit

    LAW_PARAMETER = {"sigma": "sigma", "emod": "emod_gain", "projection": "theta_max", "deadzone": "deadzone_e"}

    def law_parameter(self) -> float:
        """The selected robust law's parameter (sigma, emod_gain, theta_max or deadzone_e)."""
        return getattr(self, self.LAW_PARAMETER[self.adaptation])

    def validate(self):
        if len(self.q_diag_xyz) != 4 or len(self.q_diag_psi) != 2 or min(self.q_diag_xyz + self.q_diag_psi) <= 0:
            raise ValueError("q_diag_xyz needs 4 and q_diag_psi 2 positive numbers")
        if self.neurons < 1 or self.width_floor <= 0:
            raise ValueError("neurons >= 1 and width_floor > 0")
        for name in ("sigma", "emod_gain", "deadzone_e", "step_normalization"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.theta_max is not None and self.theta_max <= 0:
            raise ValueError(f"theta_max must be > 0, got {self.theta_max}")
        if self.adaptation != "paper":
            for name in (self.LAW_PARAMETER[self.adaptation], "step_normalization"):
                if getattr(self, name) is None:
                    raise ValueError(f"adaptation '{self.adaptation}' needs the parameter 'rbf.{name}' "
                                     f"(missing key 'rbf.{name}')")


@dataclass(frozen=True)
class GuardConfig:
    min_thrust_n: float          # Delta is singular at zero thrust
    max_tilt_deg: float          # ... and at 90 degrees of roll
    stale_after_s: float         # telemetry older than this (in its own time stamps): hold a safe setpoint


@dataclass(frozen=True)
class ControllerConfig:
    vehicle: str
    controller: Literal[CONTROLLER_NAMES]
    gains: Gains
    observer: ObserverConfig
    rbf: RbfConfig
    guard: GuardConfig


def default_path(name: str) -> Path:
    return Path(str(resources.files("offboard_ctrl") / "data" / name))


def load_vehicle_model(path: str | Path = "default") -> VehicleModel:
    path = default_path("vehicle.yaml") if str(path) == "default" else Path(path)
    return build(VehicleModel, load_yaml(path), str(path))


def load_controller_config(path: str | Path | None = None) -> ControllerConfig:
    path = default_path("controller.yaml") if path is None else Path(path)
    return build(ControllerConfig, load_yaml(path), str(path))


__all__ = ["ConfigError", "ControllerConfig", "VehicleModel", "load_controller_config",
           "load_vehicle_model", "default_path"]
