"""Find and load DBC files: the ones shipped with dls-can and a user's own.

The shipped DBCs live in the package ``dls_can.dbc`` (the top-level ``dbc/`` directory of the
source tree) and are found through :mod:`importlib.resources`, so they work from a wheel and from
an editable install alike. Loading goes through cantools; a malformed file raises
:class:`~dls_can.errors.DbcError` naming the file and, where cantools reports it, the line.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import cantools
import cantools.database
from cantools.database.can import Database

from dls_can.errors import DbcError

#: Package that holds the shipped DBC files.
DBC_PACKAGE = "dls_can.dbc"
#: The vehicle-side DBC: estimator inputs and the DLS estimate frame.
POWERTRAIN_DBC = "powertrain.dbc"
#: The test-bench DBC: ground-truth frames on IDs the estimator ignores.
BENCH_DBC = "bench.dbc"


def shipped_dbc_names() -> list[str]:
    """Names of every DBC file shipped with dls-can, sorted."""
    root = resources.files(DBC_PACKAGE)
    return sorted(entry.name for entry in root.iterdir()
                  if entry.name.endswith((".dbc", ".arxml")))


def shipped_dbc_text(name: str) -> str:
    """The text of the shipped DBC ``name`` (e.g. ``"powertrain.dbc"``)."""
    names = shipped_dbc_names()
    if name not in names:
        raise DbcError(f'Expected a shipped DBC file, one of {names}, but got "{name}"')
    return resources.files(DBC_PACKAGE).joinpath(name).read_text(encoding="utf-8")


def load_shipped_dbc(name: str = POWERTRAIN_DBC) -> Database:
    """Load a shipped DBC by file name; the default is the powertrain DBC."""
    if name.endswith(".arxml"):
        db = cantools.database.load_string(shipped_dbc_text(name), database_format="arxml")
        assert isinstance(db, Database)
        return db
    return load_dbc_string(shipped_dbc_text(name), source=f"{DBC_PACKAGE}/{name}")


def load_dbc(path: str | Path) -> Database:
    """Load a DBC file from disk; DbcError names the file (and line) when it cannot be read."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DbcError(
            f"{file}: Expected a readable DBC file, but got: {exc.strerror or exc}"
        ) from exc
    return load_dbc_string(text, source=str(file))


def load_dbc_string(text: str, *, source: str = "<string>") -> Database:
    """Parse DBC text with cantools (strict: overlapping signals are an error)."""
    try:
        db = cantools.database.load_string(text, database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises several unrelated types; wrap them all
        raise DbcError(f"{source}{_line_suffix(exc)}: invalid DBC: {_reason(exc)}") from exc
    if not isinstance(db, Database):  # pragma: no cover - database_format="dbc" gives CAN
        raise DbcError(f"{source}: Expected a CAN database, but got {type(db).__name__}")
    if not db.messages:
        raise DbcError(f"{source}: Expected at least one message (BO_), but got none")
    return db


_LINE = re.compile(r"line (\d+)")


def _line_suffix(exc: BaseException) -> str:
    match = _LINE.search(str(exc))
    return f":{match.group(1)}" if match else ""


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.removeprefix("DBC: ").strip('"')
