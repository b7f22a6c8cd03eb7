"""The one CLI convention (vehicle_interface.cli): every option of every parser shows its default in --help."""
import argparse

import pytest

from mission.cli import build_parser as mission_parser
from offboard_ctrl.cli import build_parser as ctrl_parser
from sitl_plant.cli import run_parser, wind_parser
from vehicle_interface.cli import RELATIVE_PATHS, HelpFormatter


def _subparsers(p):
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            yield from a.choices.items()


def all_parsers():
    out = {"sitl-plant": run_parser(), "sitl-plant wind": wind_parser(), "offboard-ctrl": ctrl_parser()}
    m = mission_parser()
    out["sitl-mission"] = m
    out.update({f"sitl-mission {name}": sp for name, sp in _subparsers(m)})
    return out


PARSERS = all_parsers()


def test_every_command_is_walked():
    assert {"sitl-mission fly", "sitl-mission repro", "sitl-mission compare", "sitl-mission plot",
            "sitl-mission report"} <= set(PARSERS)


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_every_option_shows_its_default(name):
    p = PARSERS[name]
    assert p.formatter_class is HelpFormatter and p.epilog == RELATIVE_PATHS
    fmt = p._get_formatter()
    for action in p._actions:
        if not action.option_strings or isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            continue
        text = fmt._expand_help(action) if action.help else fmt._get_help_string(action)
        opt = "/".join(action.option_strings)
        assert "default" in text.lower() or "(required)" in text, f"{name} {opt}: {text!r} states no default"
        assert "default: None" not in text, f"{name} {opt}: say what None means"
    help_text = p.format_help()
    assert "default: None" not in help_text and "current folder" in help_text


def test_output_paths_say_they_are_relative_to_the_current_folder():
    for name, opt in (("sitl-mission report", "--out"), ("sitl-mission report", "--figures"),
                      ("sitl-mission plot", "--out"), ("sitl-mission fly", "--log-dir")):
        action = next(a for a in PARSERS[name]._actions if opt in a.option_strings)
        assert "relative to the current folder" in action.help, (name, opt)


def test_defaults_are_printed_in_help():
    text = " ".join(PARSERS["sitl-mission fly"].format_help().split())
    for shown in ("SF | SF-DOBC | SF-iDOBC or package.module:Class (docs/controllers.md) (default: SF-iDOBC)",
                  "--clock {lockstep,realtime} "
                  "(default: lockstep)", "(default: 1)", "print the IAE as one JSON object (default: off)"):
        assert shown in text
    report = " ".join(PARSERS["sitl-mission report"].format_help().split())
    assert "(default: force,matched)" in report and "(default: docs/results.md)" in report
    wind = " ".join(PARSERS["sitl-plant wind"].format_help().split())
    assert "--seed SEED (required)" in wind and "(required) (required)" not in wind
