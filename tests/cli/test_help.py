"""`topomerge --help` lists the six commands, and every command's help has an example."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from topomerge.cli.main import app

COMMANDS = ("serve", "robot", "demo", "bench", "schema", "export")


def _listed_commands() -> set[str]:
    result = CliRunner().invoke(app, ["--help"], terminal_width=120)
    assert result.exit_code == 0, result.output
    return set(re.findall(r"^│ (\w[\w-]*)\s", result.output, flags=re.MULTILINE))


def test_help_lists_the_six_commands() -> None:
    listed = _listed_commands()
    missing = [name for name in COMMANDS if name not in listed]
    assert not missing, f"topomerge --help does not list {missing}; it lists {sorted(listed)}"


def _leaf_commands() -> list[list[str]]:
    """Every command path with its own help: top-level commands and bench's subcommands."""
    paths = [[name] for name in sorted(_listed_commands()) if name != "bench"]
    bench = CliRunner().invoke(app, ["bench", "--help"], terminal_width=120)
    paths += [["bench", name] for name in re.findall(r"^│ (\w[\w-]*)\s", bench.output, re.M)]
    return paths


@pytest.mark.parametrize("path", _leaf_commands(), ids=" ".join)
def test_every_command_help_has_an_example(path: list[str]) -> None:
    result = CliRunner().invoke(app, [*path, "--help"], terminal_width=120)
    assert result.exit_code == 0, result.output
    assert "Example: topomerge " in " ".join(result.output.split()), result.output
