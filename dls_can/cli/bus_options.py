"""Bus options shared by every subcommand that opens a CAN bus.

These are python-can's own (``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``,
``--bus-kwargs key=value ...``) from :mod:`can.cli`, so a user who knows ``can.logger`` or
``can.player`` already knows them.
"""

from __future__ import annotations

import argparse
from typing import Any

import can
import can.cli

from dls_can.errors import BusError, require_extra


def add_bus_options(parser: argparse.ArgumentParser, *, prefix: str | None = None) -> None:
    """Add python-can's bus arguments (optionally ``--PREFIX-channel`` style) to ``parser``."""
    can.cli.add_bus_arguments(parser, prefix=prefix)


def open_bus(args: argparse.Namespace, *, prefix: str | None = None, **kwargs: Any) -> can.BusABC:
    """Open the bus the options name; a failure raises :class:`BusError` saying which bus."""
    if getattr(args, _key(prefix, "interface"), None) == "udp_multicast":
        require_extra("multicast")
    try:
        return can.cli.create_bus_from_namespace(args, prefix=prefix, **kwargs)
    except (argparse.ArgumentError, can.CanError, OSError, ValueError) as exc:
        cause = exc.__cause__ or exc
        described = {k: v for k, v in vars(args).items() if k in _BUS_KEYS}
        raise BusError(f"Expected a CAN bus that opens ({described}), but got: {cause}") from exc


_BUS_KEYS = ("interface", "channel", "bitrate", "bus_kwargs")


def _key(prefix: str | None, name: str) -> str:
    """The namespace attribute of bus option ``name`` (``prefix_name`` with a prefix)."""
    return f"{prefix}_{name}" if prefix else name
