"""The python-can internals the fast BLF reader relies on, in one place, with their versions.

:mod:`dls_can.logs.blf_columns` reads a BLF file's header with python-can's own
``can.io.blf.FILE_HEADER_STRUCT`` and ``systemtime_to_timestamp`` (not part of python-can's public
API) and computes each frame's timestamp as python-can's ``BLFReader`` does
(``start + ticks * 1e-9`` or ``* 1e-5``, exact in ``Decimal`` then rounded once, which equals the
correctly rounded float ``ticks / 1e9``). Both were read in ``can/io/blf.py`` of every python-can
release dls-can allows (``python-can>=4.5``):

- 4.6.0 and 4.6.1: as above (the fast path gives the reader's columns bit for bit; a test holds
  the two equal on the installed version);
- 4.5.0: the frame timestamp is ``ticks * 1e-9 + start`` in floats (off by an ulp at times) and
  the start time is read as local time, so that version reads through ``BLFReader``.

:func:`fast_blf_header` is None, and :func:`~dls_can.logs.blf_columns.read_columns` falls back
to python-can's own reader (through :func:`~dls_can.logs.log_reader.read_log_columns`), when the
installed python-can is outside :data:`CHECKED_SERIES`, lacks those names, or its header layout
is not :data:`HEADER_FORMAT`. A new python-can release is added here after reading its
``can/io/blf.py`` the same way.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

import can

#: Release series (major, minor) whose ``can/io/blf.py`` was read as described above.
CHECKED_SERIES: frozenset[tuple[int, int]] = frozenset({(4, 6)})
#: The exact releases read.
CHECKED_VERSIONS: tuple[str, ...] = ("4.6.0", "4.6.1")
#: ``can.io.blf.FILE_HEADER_STRUCT.format`` in those releases (the 144-byte ``LOGG`` header's
#: first 72 bytes: signature, header size, application and API versions, file size,
#: uncompressed size, object count, objects read, start and stop SYSTEMTIME).
HEADER_FORMAT = "<4sLBBBBBBBBQQLL8H8H"


@dataclass(frozen=True)
class BlfHeader:
    """What the fast reader needs of a BLF file header."""

    header_size: int  # bytes before the first object
    file_size: int  # the size the writer declared (0: not declared)
    start: float  # the file's start time [s since the epoch], as python-can computes it


#: Parses a file's first bytes into a :class:`BlfHeader` (None: not a ``LOGG`` header).
HeaderReader = Callable[[bytes], "BlfHeader | None"]


def _series(version: str) -> tuple[int, int] | None:
    parts = version.split(".")
    try:
        return int(parts[0]), int(parts[1])
    except (IndexError, ValueError):
        return None


def fast_blf_header(version: str | None = None) -> HeaderReader | None:
    """The header reader for the installed python-can (or ``version``), None to fall back.

    None when the release series is not in :data:`CHECKED_SERIES`, or ``can.io.blf`` lacks
    ``FILE_HEADER_STRUCT`` or ``systemtime_to_timestamp``, or the header layout changed.
    """
    series = _series(version if version is not None else can.__version__)
    if series not in CHECKED_SERIES:
        return None
    try:
        from can.io.blf import FILE_HEADER_STRUCT, systemtime_to_timestamp
    except ImportError:
        return None
    if not isinstance(FILE_HEADER_STRUCT, struct.Struct) or \
            FILE_HEADER_STRUCT.format != HEADER_FORMAT:
        return None
    header_struct = FILE_HEADER_STRUCT
    to_timestamp = systemtime_to_timestamp

    def read(raw: bytes) -> BlfHeader | None:
        if len(raw) < header_struct.size:
            return None
        fields = header_struct.unpack_from(raw)
        if fields[0] != b"LOGG":
            return None
        return BlfHeader(header_size=int(fields[1]), file_size=int(fields[10]),
                         start=float(to_timestamp(fields[14:22])))

    return read
