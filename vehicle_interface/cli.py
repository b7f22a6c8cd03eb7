"""The one command-line convention of the console scripts (sitl-plant, offboard-ctrl, sitl-mission).

Every parser is built with `formatter_class=HelpFormatter, epilog=RELATIVE_PATHS`. HelpFormatter shows each
option's default after its help, unless the help already says it (an option whose default is None must say in
its help what None means: the formatter does not print "default: None"); required options say "required"; flags
say "default: off". Descriptions are wrapped per paragraph, keeping paragraphs that have their own line breaks.
"""
from __future__ import annotations

import argparse
import copy
import textwrap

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


__all__ = ["HelpFormatter", "RELATIVE_PATHS", "help_with_default"]
