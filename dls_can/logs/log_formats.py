"""The log formats dls-can reads, and the look at a file's first bytes that refuses a non-log.

The light part of the log layer: it imports neither python-can nor numpy, so ``dls-can decode``
(and anything else) can refuse a file that cannot be a log of its suffix (an empty file, a BLF
without its signature, a 2 GB file of zeros named ``.asc``) before it pays for importing them.
:mod:`dls_can.logs.log_reader` runs the same check before every read.
"""

from __future__ import annotations

from pathlib import Path

from dls_can.errors import LogFormatError

#: File suffix of ASAM MDF 4 logs.
MF4_SUFFIX = ".mf4"
#: Readable log suffixes -> the format's name.
SUPPORTED_SUFFIXES = {".blf": "BLF", ".asc": "ASC", ".log": "candump", ".csv": "CSV",
                      ".trc": "TRC", MF4_SUFFIX: "MF4"}
#: Log formats a recorder may write, by suffix (every readable one).
RECORDABLE_SUFFIXES = (".blf", ".log", ".asc", ".csv", ".trc", MF4_SUFFIX)
#: The path that means standard input.
STDIN = "-"
#: ``--format`` names of a log on standard input: text formats first, then binary ones.
STDIN_TEXT_FORMATS = ("candump", "asc", "csv", "trc")
STDIN_BINARY_FORMATS = {"blf": ".blf", "mf4": MF4_SUFFIX}
STDIN_FORMATS = (*STDIN_TEXT_FORMATS, *STDIN_BINARY_FORMATS)
#: Bytes of a text log looked at before parsing: a real log has many lines in them.
SNIFF_BYTES = 64 * 1024


def log_suffix(file: Path) -> str:
    """``file``'s suffix (lower case), or LogFormatError when no reader takes it."""
    suffix = file.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise LogFormatError(f"{file}: Expected a log file with suffix one of "
                             f"{sorted(SUPPORTED_SUFFIXES)}, but got {suffix or 'none'!r}")
    return suffix


def sniff(file: Path, suffix: str, size: int) -> None:
    """Refuse at once what cannot be a log of its suffix, from its first bytes: an empty file,
    a BLF or MF4 without its signature, a text log with NUL bytes or without a line end (a 2 GB
    file of zeros would otherwise be read whole, as one line, before python-can gives up)."""
    kind = SUPPORTED_SUFFIXES[suffix]
    if size == 0:
        raise LogFormatError(f"{file}: Expected {kind} log data, but the file is empty")
    with file.open("rb") as handle:
        head = handle.read(SNIFF_BYTES)
    if suffix == ".blf":
        if not head.startswith(b"LOGG"):
            raise LogFormatError(f"{file}: Expected a BLF log (signature LOGG), but got "
                                 f"{head[:4]!r}")
        return
    if suffix == MF4_SUFFIX:  # ASAM MDF: the identification block opens with "MDF     "
        if not head.startswith(b"MDF "):
            raise LogFormatError(f"{file}: Expected an MF4 log (signature MDF), but got "
                                 f"{head[:8]!r}")
        return
    problem = text_problem(head, size, f"{kind} text")
    if problem is not None:
        raise LogFormatError(f"{file}: {problem}")


def text_problem(head: bytes, size: int, expected: str) -> str | None:
    """Why a file of ``size`` bytes opening with ``head`` cannot be ``expected`` (e.g. "ASC
    text"): a NUL byte, or no line end in a head shorter than the file; None if it can be.
    Text of any kind this package reads (logs, CSV, TOML, DBC) has many lines in 64 KiB."""
    nul = head.find(b"\x00")
    if nul >= 0:
        return f"Expected {expected}, but got a NUL byte at byte {nul} (a binary file?)"
    if b"\n" not in head and size > len(head):
        return f"Expected {expected}, but its first {len(head)} bytes hold no line end"
    return None


def sniff_file(path: str | Path) -> None:
    """:func:`sniff` a log file by its path (suffix, size, first bytes); LogFormatError naming
    the file if it cannot be a log, or cannot be opened."""
    file = Path(path)
    suffix = log_suffix(file)
    try:
        sniff(file, suffix, file.stat().st_size)
    except OSError as exc:
        raise LogFormatError(
            f"{file}: Expected a readable log, but got: {exc.strerror or exc}") from exc
