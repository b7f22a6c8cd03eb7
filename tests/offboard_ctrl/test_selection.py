"""Choosing a controller: --adaptation/--activation applied to the config once, the Controller interface, the
package.module:Class loader, offboard-ctrl's one-line errors."""
import argparse
import math

import pytest

from mission.experiments import growth_remedy, growth_warnings
from mission.inprocess import fly
from offboard_ctrl import cli
from offboard_ctrl.config import ConfigError, load_controller_config, with_rbf_law
from offboard_ctrl.controllers import Controller, FeedbackLinearizingController, Reference
from offboard_ctrl.selection import (RECOMMENDED_ADAPTATION, controller_arg, load_controller_class,
                                     make_controller)
from vehicle_interface.waypoints import MissionPlan, Waypoint
from vehicle_interface.telemetry import TelemetryFrame
from vehicle_interface.vehicle import load_vehicle

CFG = load_controller_config()
VEH = load_vehicle()
PD = "examples.pd_controller:PDController"


def test_with_rbf_law_replaces_only_what_is_asked():
    assert with_rbf_law(CFG) is CFG
    cfg = with_rbf_law(CFG, "sigma", "gaussian")
    assert (cfg.rbf.adaptation, cfg.rbf.activation) == ("sigma", "gaussian")
    assert cfg.gains == CFG.gains and cfg.rbf.sigma == CFG.rbf.sigma == 0.01
    assert with_rbf_law(CFG, activation="gaussian").rbf.adaptation == "paper"


def test_with_rbf_law_names_a_missing_parameter_and_unknown_laws():
    from dataclasses import replace
    bare = replace(CFG, rbf=replace(CFG.rbf, emod_gain=None))
    with pytest.raises(ConfigError, match=r"my.yaml: adaptation 'emod' needs the parameter 'rbf.emod_gain'"):
        with_rbf_law(bare, "emod", source="my.yaml")
    with pytest.raises(ConfigError, match="unknown adaptation 'leaky'"):
        with_rbf_law(CFG, "leaky")


def test_controller_arg_takes_built_ins_and_module_class_only():
    assert controller_arg("SF-DOBC") == "SF-DOBC"
    assert controller_arg(PD) == PD
    for bad in ("PID", "examples.pd_controller", "a b:C", ":C"):
        with pytest.raises(argparse.ArgumentTypeError, match="unknown controller"):
            controller_arg(bad)


@pytest.mark.parametrize("spec, message", [
    ("no_such_pkg.mod:C", "cannot import 'no_such_pkg'"),
    ("examples.pd_controller:Nope", "has no class 'Nope'"),
    ("math:Nope", "has no class 'Nope'"),
    ("argparse:Namespace", "missing step, reset, hover_setpoint, log_values"),
])
def test_loader_errors_are_one_line(spec, message):
    with pytest.raises(ValueError, match=message) as exc:
        load_controller_class(spec)
    assert "\n" not in str(exc.value)


def test_make_controller_builds_a_users_class_and_the_built_ins():
    pd = make_controller(PD, CFG, VEH, nominal_rate_hz=250.0)
    assert isinstance(pd, Controller) and pd.kind == PD and pd.log_values() == []
    hold = pd.hover_setpoint("test")
    assert hold.held and hold.thrust_n == pytest.approx(0.6 * 9.81)
    sf = make_controller("SF", CFG, VEH)
    assert isinstance(sf, FeedbackLinearizingController) and sf.kind == "SF"


def _frames(n):
    for k in range(n):      # hovering 2 m up (NED D = -2), level, the accelerometer reading -g along body z
        yield TelemetryFrame(k * 2000, (0.0, 0.0, -2.0 - 1e-3 * k), (0.0, 0.0, -0.5), (1.0, 0.0, 0.0, 0.0),
                             (0.0, 0.0, 0.01), (0.0, 0.0, -9.81))


def test_reset_makes_the_next_step_a_first_step():
    ctrl = FeedbackLinearizingController(CFG, VEH, "SF-DOBC")
    ref = Reference((0.0, 0.0, 2.5), 0.0)
    first = [ctrl.step(m, ref) for m in _frames(20)]
    ctrl.reset()
    assert ctrl.log_values() == []
    again = [ctrl.step(m, ref) for m in _frames(20)]
    assert [(s.thrust_n, s.torque_nm) for s in again] == [(s.thrust_n, s.torque_nm) for s in first]


def test_the_example_pd_controller_climbs_to_its_reference(packaged_configs):
    plant_cfg, veh, ctrl_cfg, cveh = packaged_configs
    plan = MissionPlan("climb", (0.0, 0.0, 2.0), 0.0, (Waypoint((0.5, -0.5, 3.0), 0.0, 6.0),), 0.2)
    flight = fly(plant_cfg.with_wind("none"), veh, ctrl_cfg, cveh, PD, plan, 1)
    end = [flight.log[c][-1] for c in ("pos_n_m", "pos_e_m", "pos_d_m")]     # NED
    assert end == pytest.approx([0.5, 0.5, -3.0], abs=0.05)
    assert all(math.isfinite(v) for v in end)


def test_growth_warning_names_the_flag_and_the_baseline():
    weights = {"x": {"final": 300.0, "max": 310.0, "growing": True}, "y": {"final": 1.0, "max": 2.0, "growing": False}}
    lines = growth_warnings(weights, "paper", "SF-DOBC on the same mission and seed: IAE x 0.2")
    assert len(lines) == 2 and "channel x" in lines[0] and "(paper)" in lines[0]
    assert f"--adaptation {RECOMMENDED_ADAPTATION}" in lines[1] and "SF-DOBC on the same mission" in lines[1]
    assert f"--adaptation {RECOMMENDED_ADAPTATION}" in growth_remedy("deadzone")
    assert growth_warnings({"x": {"final": 1.0, "max": 1.0, "growing": False}}, "paper") == []


@pytest.mark.parametrize("argv, message", [
    (["--controller", "no_such_pkg.mod:C"], "cannot import 'no_such_pkg'"),
    (["--centres", "/nonexistent/c.yaml"], "/nonexistent/c.yaml: cannot read: No such file"),
])
def test_offboard_ctrl_bad_controller_choice_is_one_line(argv, message, capsys, tmp_path):
    assert cli.main(["--mission", "hover", "--log-dir", str(tmp_path / "log"), "--listen-port", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_offboard_ctrl_takes_the_adaptation_flag(tmp_path):
    args = cli.build_parser().parse_args(["--mission", "hover", "--controller", "SF-DOBC", "--adaptation", "emod",
                                          "--activation", "gaussian", "--listen-port", "0",
                                          "--log-dir", str(tmp_path / "log")])
    proc = cli.setup(args)
    try:
        assert proc.controller.cfg.rbf.adaptation == "emod" and proc.controller.cfg.rbf.activation == "gaussian"
    finally:
        proc.link.close()
