"""Help, version and completion of the ``motorlab`` command, read as a new user reads them."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from importlib.metadata import version

import pytest
import typer
from _cli import ROOT, motorlab, motorlab_here

from motorlab.cli._common import Command
from motorlab.cli.main import app


def _commands(group, path=()):
    """Every (path, click command) of the app, groups included."""
    yield path, group
    for name, command in getattr(group, "commands", {}).items():
        yield from _commands(command, (*path, name))


COMMANDS = [path for path, _ in _commands(typer.main.get_command(app))]
ENV = {**os.environ, "COLUMNS": "100"}


def test_version_is_the_installed_distribution_version():
    out = motorlab("--version")
    assert out.returncode == 0, out.stderr
    # The reference is the installed package's metadata (pyproject.toml), not motorlab's code.
    assert out.stdout.strip() == f"motorlab {version('motorlab')}"


def test_power_help_shows_participant_syntax_literally():
    out = motorlab("power", "--help", env=ENV)
    assert out.returncode == 0, out.stderr
    # Console markup once turned ":B:" into an emoji; the help must show the text as written.
    assert "A:B:STEP" in out.stdout


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "motorlab")
def test_help_names_values_by_words_not_python_types(path, capsys, monkeypatch):
    # main() in this process: the help is drawn by the same code as in the two tests around
    # this one, which run the command as a process, without an interpreter start-up a command.
    monkeypatch.setenv("COLUMNS", ENV["COLUMNS"])
    code, out, err = motorlab_here(*path, "--help", capsys=capsys)
    assert code == 0, err
    assert out.startswith("Usage: "), out  # the help, drawn
    # typer's defaults: `<path>`, `<list[Path]>`, `<bool>` for types, `{protocol}` in usage.
    assert not re.search(r"<\w+(\[\w+\])?>", out), out
    assert not re.search(r"\{\w+\}", out), out
    assert not any(ord(c) > 0x2000 and c not in "—–" for c in out), out


def test_every_command_uses_the_one_command_style():
    leaves = [
        (path, command)
        for path, command in _commands(typer.main.get_command(app))
        if not hasattr(command, "commands")
    ]
    assert len(leaves) >= 12
    assert all(isinstance(command, Command) for _, command in leaves), [
        " ".join(path) for path, command in leaves if not isinstance(command, Command)
    ]


def test_shell_completion_is_available(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", ENV["COLUMNS"])
    code, out, _ = motorlab_here("--help", capsys=capsys)
    assert code == 0 and "--install-completion" in out
    # typer finds the shell among the command's ancestors, so run it from bash as a user
    # would (under a test runner started in the background there may be no shell at all).
    script = subprocess.run(
        ["bash", "-c", '"$0" -m motorlab.cli.main --show-completion; exit $?', sys.executable],
        capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert script.returncode == 0, script.stderr
    assert "complete" in script.stdout and "motorlab" in script.stdout
