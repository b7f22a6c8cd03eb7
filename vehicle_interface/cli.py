"""The one command-line convention of the console scripts (sitl-plant, offboard-ctrl, sitl-mission).

Every parser is built with `formatter_class=HelpFormatter, epilog=RELATIVE_PATHS`. HelpFormatter shows each
option's default after its help, unless the help already says it (an option whose default is None must say in
its help what None means: the formatter does not print "default: None"); required options say "required"; flags
say "default: off". Descriptions are wrapped per paragraph, keeping paragraphs that have their own line breaks.
Parsers are `Parser`s: a bad flag is ONE line on stderr ('<prog>: error: argument --x: ...; see --help') and exit
2. A flag's value is checked by `flag_type(T)` with the same field types (and so the same rules) as the config
files (vehicle_interface.yamlconfig: Port, MavId, Seed, Positive, ...).
"""
from __future__ import annotations

import argparse
import copy
import sys
import textwrap
import typing

from .yamlconfig import ConfigError, check_value

RELATIVE_PATHS = "Relative paths (mission and config files, --out, --log-dir and other outputs) are taken from the " \
                 "current folder."


def help_with_default(action: argparse.Action) -> str:
    """The help text of `action` with its default stated (argparse %-expands it afterwards)."""
    text = action.help or ""
    if text is argparse.SUPPRESS or not action.option_strings or "default" in text.lower():
        return text
    sep = " " if text else ""
    if action.required:
        return text if "(required)" in text else text + sep + "(required)"
    default = action.default
    if default is argparse.SUPPRESS or default is None:
        return text
    if action.nargs == 0 and default is False:
        return text + sep + "(default: off)"
    if isinstance(default, (list, tuple)):
        shown = ",".join(str(v) for v in default) or "none"
        return text + sep + "(default: " + shown.replace("%", "%%") + ")"
    return text + sep + "(default: %(default)s)"


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """argparse formatter of every parser of this project: defaults shown (help_with_default)."""

    def _get_help_string(self, action):
        return help_with_default(action)

    def _format_action(self, action):
        if not action.help and action.option_strings:      # argparse prints no help line for help=None
            action = copy.copy(action)
            action.help = help_with_default(action)
        return super()._format_action(action)

    def _fill_text(self, text, width, indent):
        paragraphs = []
        for para in text.strip("\n").split("\n\n"):
            if "\n" in para.strip():
                paragraphs.append(textwrap.indent(para, indent))
            else:
                paragraphs.append(textwrap.fill(" ".join(para.split()), width, initial_indent=indent,
                                                subsequent_indent=indent))
        return "\n\n".join(paragraphs)


class Parser(argparse.ArgumentParser):
    """argparse.ArgumentParser whose usage errors are one line (no usage block) and exit 2; its subparsers too."""

    def error(self, message):
        text = " ".join(str(message).split())
        sys.stderr.write(f"{self.prog}: error: {text}; see {self.prog} --help\n")
        sys.exit(2)


def flag_type(tp, name: str | None = None):
    """An argparse `type=` for field type `tp` (yamlconfig: Port, Seed, Positive, RateOrOffHz, Vec3, ...): the text
    parsed as the type's number (Vec3: 'a,b,c'), then checked by yamlconfig.check_value, the rule the files use."""
    base = tp
    while typing.get_origin(base) is typing.Annotated:
        base = typing.get_args(base)[0]
    is_tuple = typing.get_origin(base) is tuple
    scalar = typing.get_args(base)[0] if is_tuple else base
    while typing.get_origin(scalar) is typing.Annotated:
        scalar = typing.get_args(scalar)[0]

    def number(text):
        try:
            return int(text) if scalar is int else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if scalar is int else 'a number'}, "
                                             f"got {text!r}") from None

    def parse(text: str):
        value = [number(t) for t in text.split(",")] if is_tuple else number(text)
        try:
            return check_value(tp, value, "value")
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix("value: ")) from None

    parse.__name__ = name or getattr(tp, "__name__", "value")      # argparse names it in "invalid <name> value"
    return parse


__all__ = ["HelpFormatter", "Parser", "RELATIVE_PATHS", "flag_type", "help_with_default"]
