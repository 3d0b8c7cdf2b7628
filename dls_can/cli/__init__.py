"""The ``dls-can`` command line: one parser, one module per subcommand.

Each subcommand ``dls-can foo-bar`` lives in ``dls_can/cli/foo_bar.py``, listed in
:data:`COMMAND_MODULES`, and exposes ``register(subparsers)``, which adds its parser and sets
``func`` to a callable taking the parsed namespace and returning an exit code.
Modules are imported only when the CLI starts, so ``import dls_can`` stays light.

Commands that live in the other packages (``bench`` in ``virtual_bench``, ``export-c`` in
``firmware_model``) are plugins: modules named by entry points in the group
:data:`PLUGIN_GROUP` with the same ``register(subparsers)``. So ``dls_can`` never imports the
bench or the firmware model, as python-can never imports a backend it is not asked for.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

from dls_can.errors import DlsCanError
from dls_can.version import __version__

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = ("signals", "decode", "train", "model", "daemon", "replay")

#: Entry-point group of subcommands provided by the other packages.
PLUGIN_GROUP = "dls_can.commands"


def plugin_commands() -> dict[str, str]:
    """Installed plugin subcommands: command name -> module path."""
    return {ep.name: ep.value for ep in entry_points(group=PLUGIN_GROUP)}


def command_modules() -> dict[str, str]:
    """Every subcommand: command name -> module path, built-in ones first."""
    modules = {name.replace("_", "-"): f"dls_can.cli.{name}" for name in COMMAND_MODULES}
    modules.update(plugin_commands())
    return modules


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser; with ``argv`` naming a subcommand, only that one's module is loaded.

    Importing every subcommand would load onnxruntime, matplotlib and the simulator into a
    daemon that needs none of them (~40 MB of RSS); ``--help`` without a command lists them all.
    """
    parser = argparse.ArgumentParser(
        prog="dls-can",
        description="Driving-load torque estimation from CAN bus signals.",
    )
    parser.add_argument("--version", action="version", version=f"dls-can {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = command_modules()
    chosen = next((a for a in (argv or ()) if not a.startswith("-")), None)
    if chosen in modules:
        modules = {chosen: modules[chosen]}
    for name, module in modules.items():
        try:
            command = importlib.import_module(module)
        except ImportError as exc:  # a broken plugin must not take the whole CLI down
            print(f"dls-can: warning: command {name!r} unavailable: {exc}", file=sys.stderr)
            continue
        command.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dls-can`` console script; returns the exit code."""
    if argv is None:
        argv = sys.argv[1:]
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except DlsCanError as exc:
        print(f"dls-can {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return _closed_stdout()


#: Exit code of a command whose standard output was closed (128 + SIGPIPE, as a shell reports).
EXIT_CLOSED_PIPE = 141


def _closed_stdout() -> int:
    """Stop quietly when the reader of stdout went away (``dls-can ... | head``), as Unix tools
    do; every file the command writes was written before its first print."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush does not fail too
    os.close(devnull)
    return EXIT_CLOSED_PIPE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
