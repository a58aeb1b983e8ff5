"""Every console script's --help: each option has a help line and shows its default at most
once (walks the parsers of pyproject's [project.scripts])."""

import argparse
import re

import pytest

from ._console_scripts import SCRIPTS, parser_of


def help_lines(parser: argparse.ArgumentParser):
    """(option, its help as --help prints it) for every option but -h."""
    formatter = parser._get_formatter()
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = "/".join(action.option_strings) or action.dest
        yield name, (formatter._expand_help(action) if action.help else "")


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_every_option_has_a_help_line_with_its_default_at_most_once(script):
    """No option without help, none whose help says 'default' twice (the text's own and the
    formatter's) or shows a meaningless '(default: None)'."""
    bad = []
    for name, text in help_lines(parser_of(script)):
        if not text.strip() or text == argparse.SUPPRESS:
            bad.append(f"{name}: no help")
        elif len(re.findall(r"\(default\b", text)) > 1:
            bad.append(f"{name}: default shown twice: {text!r}")
        elif "(default: None)" in text:
            bad.append(f"{name}: {text!r}")
    assert not bad, "\n".join(bad)


def test_every_console_script_is_walked():
    """The six console scripts of pyproject (a new one is walked as soon as it is listed)."""
    assert set(SCRIPTS) >= {"irtrack-synth", "irtrack-track", "irtrack-calibrate",
                            "irtrack-run", "irtrack-serve", "irtrack-sweep"}
    for script in SCRIPTS:
        assert isinstance(parser_of(script), argparse.ArgumentParser)
