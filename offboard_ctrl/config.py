"""Typed controller configuration (`controller.yaml`), read once by the shared strict loader.

The default ships as package data; a user's file replaces it whole. Its `vehicle:` key names the shared
vehicle file (vehicle_interface.vehicle), resolved by the one path rule relative to the file naming it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal, get_args, get_type_hints

from vehicle_interface.vehicle import packaged_vehicle_path
from vehicle_interface.yamlconfig import (Count, ConfigError, Length, NonNegative, NonNegativeInt, Positive, Range,
                                         load_config, resolve_named_file)

from .kinds import ControllerKind

CONTROLLER_NAMES = ControllerKind.names()     # the Literal of ControllerConfig.controller


@dataclass(frozen=True)
class Gains:
    """v_o = -K w + G R (Eq. 16) per channel. K = [k0 .. k_{n-1}] must place the poles of s^n + k_{n-1} s^(n-1)
    + .. + k0 in the open left half-plane (the packaged (s + 2)^4 and (s + 1)^2): Eq. (30)'s P > 0, on which the
    stability proof of Section 3 rests, exists only then; its coefficients are then all positive. G > 0: the
    reference enters with the sign that makes the output follow it (G = k0 gives a unit steady-state gain)."""
    k_xyz: Annotated[tuple[Positive, ...], Length(4)]
    g_xyz: Positive
    k_psi: Annotated[tuple[Positive, ...], Length(2)]
    g_psi: Positive

    def validate(self):
        from .rbf import closed_loop_poles
        for name in ("k_xyz", "k_psi"):
            poles = closed_loop_poles(getattr(self, name))
            if max(poles.real) >= 0:
                raise ValueError(f"{name}: {list(getattr(self, name))} leaves a closed-loop pole at "
                                 f"{complex(poles[poles.real.argmax()]):.3g} (the poles must have negative real parts: "
                                 "e.g. the coefficients of (s + 2)^4)")


@dataclass(frozen=True)
class ObserverConfig:
    """Eqs. (18)-(22) with L = L_d B^+; the jerk row of w uses a dirty derivative of the accel residual."""
    l_d_xyz: Positive            # observer gain L_d > 0: the error dynamics e' = -L_d e decay
    l_d_psi: Positive
    jerk_filter_time_constant_s: Positive


@dataclass(frozen=True)
class RbfConfig:
    """RBF compensator, Eqs. (27)-(36); robust adaptation laws in offboard_ctrl/rbf.py and docs/adaptation.md.

    The parameters of the robust laws are optional keys, required only by the law that uses them.
    """
    activation: Literal["paper", "gaussian"]   # paper: exp(-|e-mu|/eta) as printed; gaussian: exp(-|e-mu|^2/(2 eta^2))
    adaptation: Literal["paper", "sigma", "emod", "projection", "deadzone"]   # paper: Eq. (36) as printed
    lambda_xyz: Positive                       # learning rates > 0: Eq. (36) descends the Lyapunov function
    lambda_psi: Positive
    q_diag_xyz: Annotated[tuple[Positive, ...], Length(4)]    # Q > 0 of Eq. (30)
    q_diag_psi: Annotated[tuple[Positive, ...], Length(2)]
    neurons: Count
    kmeans_seed_offset: NonNegativeInt         # the k-means RNG is seeded with seed + this
    width_floor: Positive                      # widths of degenerate clusters are raised to this
    sigma: NonNegative | None = None                 # sigma:      Theta' = lambda (S eP - sigma Theta)
    emod_gain: NonNegative | None = None             # emod:       Theta' = lambda (S eP - emod_gain |eP| Theta)
    theta_max: Positive | None = None              # projection: ||Theta|| <= theta_max
    deadzone_e: NonNegative | None = None            # deadzone:   adapt only while sqrt(e^T P e) > deadzone_e
    step_normalization: NonNegative | None = None    # robust laws: step / (1 + c h lambda ||S||^2), c = this / g_crit

    LAW_PARAMETER = {"sigma": "sigma", "emod": "emod_gain", "projection": "theta_max", "deadzone": "deadzone_e"}

    def law_parameter(self) -> float:
        """The selected robust law's parameter (sigma, emod_gain, theta_max or deadzone_e)."""
        return getattr(self, self.LAW_PARAMETER[self.adaptation])

    def validate(self):
        if self.adaptation != "paper":
            for name in (self.LAW_PARAMETER[self.adaptation], "step_normalization"):
                if getattr(self, name) is None:
                    raise ValueError(f"adaptation '{self.adaptation}' needs the parameter 'rbf.{name}' "
                                     f"(missing key 'rbf.{name}')")


@dataclass(frozen=True)
class GuardConfig:
    min_thrust_n: Positive       # Delta is singular at zero thrust
    max_tilt_deg: Annotated[float, Range(gt=0, lt=90, why="Delta is singular at 90 degrees of roll")]
    stale_after_s: Positive         # telemetry older than this (in its own time stamps): hold a safe setpoint


@dataclass(frozen=True)
class ControllerConfig:
    vehicle: str                      # "default" (the packaged file) or a vehicle YAML, relative to this file
    controller: Literal[CONTROLLER_NAMES]
    gains: Gains
    observer: ObserverConfig
    rbf: RbfConfig
    guard: GuardConfig


def default_path(name: str) -> Path:
    return Path(str(resources.files("offboard_ctrl") / "data" / name))


def load_controller_config(path: str | Path | None = None) -> ControllerConfig:
    """The controller config of `path` (None: the packaged default), its `vehicle` resolved like the plant's."""
    cfg = load_config(ControllerConfig, path, default_path("controller.yaml"))
    if cfg.vehicle != "default":
        cfg = replace(cfg, vehicle=str(resolve_named_file(cfg.vehicle, path, packaged_vehicle_path())))
    return cfg


ADAPTATIONS = get_args(get_type_hints(RbfConfig)["adaptation"])    # paper, sigma, emod, projection, deadzone
ACTIVATIONS = get_args(get_type_hints(RbfConfig)["activation"])    # paper, gaussian


def with_rbf_law(cfg: ControllerConfig, adaptation: str | None = None, activation: str | None = None,
                 source: str = "the controller config") -> ControllerConfig:
    """`cfg` with rbf.adaptation / rbf.activation replaced (None: kept); ConfigError if the chosen law's
    parameter is missing from `source`."""
    rb = cfg.rbf
    if adaptation is not None and adaptation not in ADAPTATIONS:
        raise ConfigError(f"unknown adaptation {adaptation!r}: choose from {', '.join(ADAPTATIONS)}")
    if activation is not None and activation not in ACTIVATIONS:
        raise ConfigError(f"unknown activation {activation!r}: choose from {', '.join(ACTIVATIONS)}")
    rb = replace(rb, adaptation=adaptation or rb.adaptation, activation=activation or rb.activation)
    if rb == cfg.rbf:
        return cfg
    try:
        rb.validate()
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return replace(cfg, rbf=rb)


__all__ = ["ADAPTATIONS", "ACTIVATIONS", "ConfigError", "ControllerConfig", "load_controller_config",
           "default_path", "with_rbf_law"]
