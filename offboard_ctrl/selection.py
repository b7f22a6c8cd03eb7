"""Choosing a controller, written once for `offboard-ctrl` and every `sitl-mission` command.

A controller is named by a built-in kind (SF, SF-DOBC, SF-iDOBC: offboard_ctrl.kinds) or by
`package.module:Class`, a user's class implementing offboard_ctrl.controllers.Controller (docs/controllers.md).
The adaptation law and the RBF activation of SF-iDOBC are chosen by `--adaptation` / `--activation`, applied to
the controller config once (config.with_rbf_law). `make_controller` builds either kind of controller.
"""
from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

from vehicle_interface.vehicle import VehicleParams

from .config import ACTIVATIONS, ADAPTATIONS, ControllerConfig
from .controllers import Controller, FeedbackLinearizingController, RbfCentres
from .kinds import ControllerKind

# The adaptation law `sitl-mission fly` uses when neither --adaptation nor --controller-config is given: the
# documented robust choice of docs/adaptation.md (bounded weights in every measured case, worst IAE +10 % against
# SF-DOBC). The packaged controller.yaml keeps the paper's law, so `repro` reproduces the paper.
RECOMMENDED_ADAPTATION = "sigma"

_SPEC = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")
_REQUIRED = ("step", "reset", "hover_setpoint", "log_values")


def is_builtin(name) -> bool:
    return str(name) in ControllerKind.names()


def controller_arg(text: str) -> str:
    """argparse type of --controller: a built-in kind or package.module:Class (checked for form only)."""
    if is_builtin(text) or _SPEC.match(text):
        return text
    raise argparse.ArgumentTypeError(f"unknown controller {text!r}: choose from {', '.join(ControllerKind.names())}"
                                     f" or give package.module:Class")


def check_controller(name: str) -> None:
    """ValueError (one line) unless `name` is a built-in kind or an importable package.module:Class."""
    if not is_builtin(name):
        load_controller_class(name)


def load_controller_class(spec: str) -> type:
    """The class named by `package.module:Class` (importable, or relative to the current folder)."""
    if not _SPEC.match(spec):
        raise ValueError(f"unknown controller {spec!r}: choose from {', '.join(ControllerKind.names())} "
                         f"or give package.module:Class")
    module_name, cls_name = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if os.getcwd() in sys.path or "" in sys.path:
            raise ValueError(f"controller {spec!r}: cannot import {exc.name!r}") from None
        sys.path.append(os.getcwd())          # a console script does not search the current folder
        return load_controller_class(spec)
    except Exception as exc:                  # the user's module failed to import: one line, not a traceback
        raise ValueError(f"controller {spec!r}: importing {module_name} failed: {type(exc).__name__}: {exc}") from None
    cls = getattr(module, cls_name, None)
    if not isinstance(cls, type):
        raise ValueError(f"controller {spec!r}: {module_name} has no class {cls_name!r}")
    missing = [m for m in _REQUIRED if not callable(getattr(cls, m, None))]
    if missing:
        raise ValueError(f"controller {spec!r}: missing {', '.join(missing)} (subclass "
                         f"offboard_ctrl.controllers.Controller; see docs/controllers.md)")
    return cls


def make_controller(name, cfg: ControllerConfig, vehicle: VehicleParams, centres: RbfCentres | None = None,
                    nominal_rate_hz: float = 500.0, track_error: bool = False) -> Controller:
    """The controller `name`: a FeedbackLinearizingController for a built-in kind, else the user's class built as
    cls(vehicle=vehicle, nominal_rate_hz=nominal_rate_hz). ValueError (one line) if it cannot be built."""
    if name is None or is_builtin(name):
        return FeedbackLinearizingController(cfg, vehicle, name, centres, nominal_rate_hz, track_error=track_error)
    cls = load_controller_class(name)
    try:
        ctrl = cls(vehicle=vehicle, nominal_rate_hz=nominal_rate_hz)
    except Exception as exc:
        raise ValueError(f"controller {name!r}: {cls.__name__}(vehicle=..., nominal_rate_hz=...) failed: "
                         f"{type(exc).__name__}: {exc}") from None
    if getattr(ctrl, "kind", "custom") == "custom":
        ctrl.kind = name
    return ctrl


def add_rbf_arguments(p: argparse.ArgumentParser, adaptation_default_help: str = "the controller config's") -> None:
    """--adaptation and --activation (SF-iDOBC's adaptation law and RBF activation; default None = as stated)."""
    p.add_argument("--adaptation", choices=ADAPTATIONS, default=None,
                   help=f"SF-iDOBC's weight adaptation law (docs/adaptation.md); default: {adaptation_default_help}")
    p.add_argument("--activation", choices=ACTIVATIONS, default=None,
                   help="SF-iDOBC's RBF activation: paper = exp(-|e-mu|/eta), gaussian; default: the controller "
                        "config's")


__all__ = ["RECOMMENDED_ADAPTATION", "add_rbf_arguments", "check_controller", "controller_arg", "is_builtin",
           "load_controller_class", "make_controller"]
