"""Reading a whole BLF log straight into numpy columns, ten times faster than message by message.

python-can's :class:`can.BLFReader` builds one :class:`can.Message` per frame (about 5 us each):
an hour of 100 Hz traffic, 2 M frames, takes 10 s before any decoding. The frames of a BLF file
are fixed-size ``CAN_MESSAGE`` objects inside zlib containers, so after decompressing the
containers (zlib, in C) a uniform run of them is one strided numpy view. This module does that
and nothing else: any other object in the stream (error frames, CAN FD, markers, object header
version 2) sends the whole file to :func:`dls_can.logs.log_reader.read_log_columns`, which is
python-can's reader with its corruption checks, so the result is always the same columns
(a test holds the two to equality). Timestamps are computed exactly as python-can computes them
(``start + ticks / 1e9`` or ``/ 1e5``, both correctly rounded). The python-can internals this
needs (the header layout, its start-time conversion) are read only in
:mod:`dls_can.logs.python_can_blf`, which names the python-can versions checked; with any other
version the whole file goes through python-can's reader. A truncated file or a damaged
container stops the read there: the frames before it are kept and ``error`` says where.
"""

from __future__ import annotations

import os
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from dls_can.errors import LogFormatError
from dls_can.logs.log_reader import LogColumns, read_log_columns
from dls_can.logs.mf4 import MF4_SUFFIX
from dls_can.logs.mf4_columns import read_mf4_columns
from dls_can.logs.python_can_blf import HeaderReader, fast_blf_header

_BASE = struct.Struct("<4sHHLL")  # signature, header size, header version, object size, type
_CONTAINER = struct.Struct("<H6xL4x")  # compression method, uncompressed size
_LOG_CONTAINER = 10
_CAN_MESSAGE = 1
_OBJECT_SIZE = 48  # base header 16 + v1 header 16 + channel/flags/dlc/id 8 + data 8

#: One CAN_MESSAGE object with a version-1 header, as stored in a container.
CAN_MESSAGE_DTYPE = np.dtype([
    ("signature", "S4"), ("header_size", "<u2"), ("header_version", "<u2"),
    ("object_size", "<u4"), ("object_type", "<u4"), ("flags", "<u4"), ("client", "<u2"),
    ("version", "<u2"), ("timestamp", "<u8"), ("channel", "<u2"), ("msg_flags", "u1"),
    ("dlc", "u1"), ("can_id", "<u4"), ("data", "u1", (8,)),
])
_REMOTE_FLAG = 0x80
_EXTENDED_FLAG = 0x80000000  # bit 31 of the stored ID, as python-can's reader reads it


class _NotUniform(Exception):
    """The stream holds objects the fast path does not read."""


def read_columns(path: str | Path) -> LogColumns:
    """A log as columns: the fast path for plain BLF CAN frames, python-can's reader otherwise."""
    file = Path(path)
    if file.suffix.lower() == MF4_SUFFIX:
        return read_mf4_columns(file)
    if file.suffix.lower() != ".blf":
        return read_log_columns(file)
    header = fast_blf_header()
    if header is None or not _signed(file):  # unchecked python-can, or no BLF: the reader path
        return read_log_columns(file)  # (which names the problem from the first bytes)
    try:
        return _read_blf(file, header)
    except _NotUniform:
        return read_log_columns(file)


#: Added to a container's compression method when the file ends inside it (truncated).
_PARTIAL = 16


def _signed(file: Path) -> bool:
    """Whether the file starts with the BLF signature (else it is not read whole into memory)."""
    try:
        with file.open("rb") as handle:
            return handle.read(4) == b"LOGG"
    except OSError:
        return False


def _inflate(container: tuple[int, int, memoryview]) -> bytes | zlib.error:
    """A container's objects (method 2: zlib, 0: stored); the zlib error rather than raising.

    A container the file ends in (method + :data:`_PARTIAL`) gives what its bytes hold, as
    python-can's reader does (``zlib.decompressobj``), so every complete frame is recovered.
    """
    _, method, body = container
    partial = method >= _PARTIAL
    method -= _PARTIAL if partial else 0
    if method == 0:
        return bytes(body)
    try:
        return zlib.decompressobj().decompress(body) if partial else zlib.decompress(body)
    except zlib.error as exc:
        return exc


def _read_blf(file: Path, read_header: HeaderReader) -> LogColumns:
    try:
        raw = file.read_bytes()
    except OSError as exc:
        raise LogFormatError(
            f"{file}: Expected a readable log, but got: {exc.strerror or exc}"
        ) from exc
    header = read_header(raw)
    if header is None:
        raise _NotUniform  # too short or not LOGG: let python-can's reader word the error
    declared_size = header.file_size
    start = header.start
    pos = header.header_size
    view = memoryview(raw)
    containers: list[tuple[int, int, memoryview]] = []  # (byte position, compression, body)
    error: str | None = None
    while pos + _BASE.size <= len(raw):
        signature, _, _, size, kind = _BASE.unpack_from(raw, pos)
        if signature != b"LOBJ" or size < _BASE.size:
            error = (f"corrupt BLF log at byte {pos}: Expected an object (LOBJ), "
                     f"but got {signature!r}")
            break
        if kind != _LOG_CONTAINER:
            raise _NotUniform
        end = pos + size
        if end > len(raw):
            error = (f"truncated BLF log at byte {pos}: a container of {size} bytes, but only "
                     f"{len(raw) - pos} are left")
            body_at = pos + _BASE.size + _CONTAINER.size
            if body_at < len(raw):
                method, _ = _CONTAINER.unpack_from(raw, pos + _BASE.size)
                if method in (0, 2):
                    containers.append((pos, method + _PARTIAL, view[body_at:]))
            break
        method, _ = _CONTAINER.unpack_from(raw, pos + _BASE.size)
        if method not in (0, 2):
            raise _NotUniform
        containers.append((pos, method, view[pos + _BASE.size + _CONTAINER.size: end]))
        pos = end + size % 4
    # Containers are inflated (in parallel threads: zlib releases the GIL) and parsed a group at
    # a time, so the temporaries stay a few MB (fresh memory costs page faults, ~3 ms/MB on a VM)
    # instead of the whole uncompressed stream; an object may straddle two containers.
    # The next group is already inflating while this one is parsed.
    parts: list[_Columns] = []
    carry = b""
    damaged: str | None = None  # a container that does not inflate: the read stops there
    groups = [containers[first: first + _GROUP] for first in range(0, len(containers), _GROUP)]
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
        ahead = [pool.submit(_inflate, c) for c in groups[0]] if groups else []
        for index, group in enumerate(groups):
            pending = ahead
            if index + 1 < len(groups):
                ahead = [pool.submit(_inflate, c) for c in groups[index + 1]]
            chunks = [carry]
            for (at, _, _), future in zip(group, pending, strict=True):
                inflated = future.result()
                if isinstance(inflated, zlib.error):
                    damaged = (f"corrupt BLF log at byte {at}: container does not decompress: "
                               f"{inflated}")
                    break
                chunks.append(inflated)
            stream = b"".join(chunks)
            whole = len(stream) // _OBJECT_SIZE
            carry = stream[whole * _OBJECT_SIZE:]
            parts.append(_parse(np.frombuffer(stream, dtype=CAN_MESSAGE_DTYPE, count=whole),
                                start))
            if damaged is not None:
                break
    error = damaged or error  # the first damage in file order
    if carry and error is None:
        raise _NotUniform  # a partial object at the end: let python-can's reader say so
    if error is None and not any(part[0].size for part in parts):
        raise _NotUniform  # no frame at all: python-can's reader path says so
    if error is None and declared_size and len(raw) < declared_size:
        error = (f"truncated BLF log: Expected {declared_size} bytes (header), but got {len(raw)}")
    timestamps, ids, payloads, dlcs, remote, extended = (
        np.concatenate([part[k] for part in parts]) if parts else empty
        for k, empty in enumerate(_parse(np.zeros(0, dtype=CAN_MESSAGE_DTYPE), start)))
    failure = None
    if error is not None:
        last = f", after t={timestamps[-1]:.6f} s" if timestamps.size else ""
        failure = LogFormatError(f"{file}: {error} (after {timestamps.size} frames{last})")
    return LogColumns(
        path=file, timestamps=timestamps, ids=ids, payloads=payloads, dlcs=dlcs,
        error_frames=np.zeros(timestamps.size, dtype=bool), remote_frames=remote,
        extended_frames=extended, error=failure)


#: Containers inflated and parsed together (python-can writes ~130 kB ones: ~8 MB a group).
_GROUP = 64

#: One group's columns: timestamps, ids, payloads, dlcs, remote flags, extended flags.
_Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _parse(objects: np.ndarray, start: float) -> _Columns:
    """The columns of a run of CAN_MESSAGE objects, as python-can's reader gives them."""
    if objects.size and not (np.all(objects["signature"] == b"LOBJ")
                             and np.all(objects["object_type"] == _CAN_MESSAGE)
                             and np.all(objects["object_size"] == _OBJECT_SIZE)
                             and np.all(objects["header_version"] == 1)):
        raise _NotUniform
    if objects.size and int(objects["dlc"].max()) > 8:
        raise _NotUniform  # python-can's reader reports the short payload
    timestamps = objects["timestamp"].astype(np.float64)
    ten_us = objects["flags"] == 1  # timestamp unit 10 us, else 1 ns
    if ten_us.any():
        timestamps /= np.where(ten_us, 1e5, 1e9)
    else:  # the common case, without building a divisor per frame
        timestamps /= 1e9
    timestamps += start  # ticks / unit + start, as python-can computes it
    remote = (objects["msg_flags"] & _REMOTE_FLAG) != 0
    dlc = objects["dlc"].astype(np.int64)
    payloads = objects["data"].copy()
    lengths = np.minimum(dlc, 8)
    # python-can keeps data[:dlc]; bytes beyond the DLC are not part of the frame
    short = np.flatnonzero(lengths < 8)
    if short.size:
        payloads[short] *= np.arange(8)[None, :] < lengths[short, None]
    ids = (objects["can_id"] & np.uint32(0x1FFFFFFF)).astype(np.int64)
    extended = (objects["can_id"] & np.uint32(_EXTENDED_FLAG)) != 0
    return timestamps, ids, payloads, np.where(remote, dlc, lengths), remote, extended
