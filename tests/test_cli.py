"""The console script's top level: --help, --version, and every subcommand's --help."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dls_can import __version__
from dls_can.cli import command_modules, main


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


@pytest.mark.parametrize("command", list(command_modules()))
def test_subcommand_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "usage: dls-can" in capsys.readouterr().out


def test_top_level_help_lists_every_command() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "dls_can", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for command in ("signals", "decode", "model", "train", "daemon", "replay", "bench",
                    "dyno-sweep", "export-c"):
        assert command in out


def test_a_command_loads_only_its_own_module() -> None:
    code = (
        "import sys\n"
        "from dls_can.cli import build_parser\n"
        "build_parser(['daemon', '--check-config'])\n"
        "print(sorted(m for m in ('matplotlib', 'virtual_bench', 'firmware_model', 'onnx')"
        " if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
