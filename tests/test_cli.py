"""The console script's top level: --help, --version, and every subcommand's --help."""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dls_can import __version__
from dls_can.cli import build_parser, command_modules, main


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


def _broken_plugin(tmp_path: Path) -> dict[str, str]:
    """A distribution on PYTHONPATH whose ``dls_can.commands`` entry point fails to import."""
    info = tmp_path / "broken_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        "[dls_can.commands]\nbroken-cmd = broken_plugin_cli\n")
    (tmp_path / "broken_plugin_cli.py").write_text("import a_module_that_is_not_installed\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (
        str(tmp_path), os.environ.get("PYTHONPATH"))))}


def test_a_broken_plugin_stays_listed_and_says_why_it_cannot_run(tmp_path: Path) -> None:
    """cantools' ``_ErrorSubparser``: listed in --help, and running it names the import error
    (exit 1, no traceback), instead of being dropped and then an "invalid choice"."""
    env = _broken_plugin(tmp_path)
    run = functools.partial(subprocess.run, capture_output=True, text=True, env=env)
    listing = run([sys.executable, "-m", "dls_can", "--help"])
    assert listing.returncode == 0
    assert "broken-cmd" in listing.stdout and "(unavailable)" in listing.stdout
    assert "bench" in listing.stdout  # the healthy commands are still there
    for argv in (["broken-cmd"], ["broken-cmd", "--any", "option"]):
        result = run([sys.executable, "-m", "dls_can", *argv])
        assert result.returncode == 1, result.stderr
        assert "invalid choice" not in result.stderr and "Traceback" not in result.stderr
        assert result.stderr.strip() == (
            "dls-can broken-cmd: error: Expected the command's module broken_plugin_cli to "
            "import, but got ModuleNotFoundError: No module named "
            "'a_module_that_is_not_installed'")
    helped = run([sys.executable, "-m", "dls_can", "broken-cmd", "--help"])
    assert helped.returncode == 0 and "This command cannot run" in helped.stdout


def test_unknown_options_of_a_working_command_are_still_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["model", "--no-such-option"])
    assert exc.value.code == 2
    assert "unrecognized arguments: --no-such-option" in capsys.readouterr().err


@pytest.mark.parametrize("command", list(command_modules()))
def test_an_option_means_the_same_in_every_command(command: str) -> None:
    """``--config`` is the signal map, ``--params`` the estimator parameters and ``--model`` the
    torque-model folder wherever a command has them (issue 11: one option, one meaning)."""
    meanings = {"--config": ("F", "signal-map TOML"), "--params": ("F", "estimator-parameter TOML"),
                "--model": ("DIR", "torque-model folder")}
    subparsers = next(a for a in build_parser([command])._actions
                      if isinstance(a, argparse._SubParsersAction))
    for action in subparsers.choices[command]._actions:
        for flag in set(action.option_strings) & set(meanings):
            metavar, meaning = meanings[flag]
            assert action.metavar == metavar, (command, flag, action.metavar)
            assert (action.help or "").startswith(meaning), (command, flag, action.help)
