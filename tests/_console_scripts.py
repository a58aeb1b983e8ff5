"""The console scripts of pyproject's [project.scripts] and their argparse parsers, for the
tests that walk them (test_cli_help, test_readme_commands)."""

import argparse
import importlib
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def parser_of(script: str) -> argparse.ArgumentParser:
    """The argparse parser of a console script: build_parser() of its module."""
    return importlib.import_module(SCRIPTS[script].split(":")[0]).build_parser()


def main_of(script: str):
    """The console script's entry point, main(argv) -> exit status."""
    module, _, function = SCRIPTS[script].partition(":")
    return getattr(importlib.import_module(module), function)
