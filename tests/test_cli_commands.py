"""The CLI's command table agrees with its modules, and every command explains itself."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import subprocess
import sys

import pytest

from srarm_twin import cli


def test_every_command_module_is_listed_with_its_own_help():
    modules = sorted(m.name[4:] for m in pkgutil.iter_modules(cli.__path__) if m.name.startswith("cmd_"))
    assert modules == sorted(cli.COMMANDS)
    for name, help_text in cli.COMMANDS.items():
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(f"srarm_twin.cli.cmd_{name}").register(sub)
        assert list(sub.choices) == [name]
        assert sub._choices_actions[0].help == help_text


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_help_of_every_command(name, capsys):
    """In process (what `srarm-twin NAME --help` runs: `main`); the console entry itself is run
    in a fresh interpreter below and by the CLI tests of each part."""
    with pytest.raises(SystemExit) as done:
        cli.main([name, "--help"])
    assert done.value.code == 0, capsys.readouterr().err
    assert capsys.readouterr().out.startswith("usage: srarm-twin " + name)


def test_help_through_the_console_entry():
    proc = subprocess.run([sys.executable, "-m", "srarm_twin", "run", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: srarm-twin run")


def test_listing_commands_imports_none_of_them():
    code = ("import sys; from srarm_twin.cli import build_parser; build_parser(['presets']); "
            "print(sorted(m for m in sys.modules if m.startswith('srarm_twin.cli.cmd_')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['srarm_twin.cli.cmd_presets']"
