"""The console script's top level: --help, --version, and every subcommand's --help."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dls_can import __version__
from dls_can.cli import COMMAND_MODULES, main, plugin_commands


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert __version__ in capsys.readouterr().out


def test_console_script_help_runs() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "dls_can", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "usage: dls-can" in out


@pytest.mark.parametrize(
    "command", [*COMMAND_MODULES, *(c.replace("-", "_") for c in plugin_commands())]
)
def test_subcommand_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command.replace("_", "-"), "--help"])
    assert exc.value.code == 0
    assert "usage: dls-can" in capsys.readouterr().out
