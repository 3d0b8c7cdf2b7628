"""Reading a TOML configuration file (signal map, parameters, scenario) with one set of errors.

TOML is UTF-8 by definition; a file that is not (saved as Latin-1, a binary picked by mistake)
is a :class:`~dls_can.errors.ConfigError` naming the file and the byte, as are a file that
cannot be read and a syntax error, never a ``UnicodeDecodeError``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from dls_can.errors import ConfigError


def load_toml(path: Path | str, what: str) -> dict[str, Any]:
    """The parsed document at ``path``; ``what`` names it in errors (e.g. "parameter file")."""
    file = Path(path)
    try:
        raw = file.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{file}: Expected a readable {what}, but got: "
                          f"{exc.strerror or exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{file}: Expected a UTF-8 {what} (TOML), but got byte "
                          f"0x{raw[exc.start]:02X} at line {line} (byte {exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{file}: Expected valid TOML in the {what}, but got: {exc}") from exc
