"""The fast BLF reader's python-can internals: checked versions only, else python-can's reader."""

from __future__ import annotations

import struct
from pathlib import Path

import can
import numpy as np
import pytest

from dls_can.logs import blf_columns, python_can_blf
from dls_can.logs.blf_columns import read_columns
from dls_can.logs.log_reader import read_log_columns
from dls_can.logs.python_can_blf import CHECKED_VERSIONS, fast_blf_header

DATA = Path(__file__).resolve().parent / "data"
COLUMNS = ("timestamps", "ids", "payloads", "dlcs", "error_frames", "remote_frames")


def _equal(a: object, b: object) -> bool:
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in COLUMNS)


def test_header_matches_python_can_reader() -> None:
    """Oracle: python-can's BLFReader's own start time and declared size."""
    read = fast_blf_header()
    if read is None:
        pytest.skip(f"python-can {can.__version__} is not a checked release {CHECKED_VERSIONS}")
    path = DATA / "powertrain_1s.blf"
    header = read(path.read_bytes())
    reader = can.BLFReader(str(path))
    try:
        assert header is not None
        assert header.start == reader.start_timestamp
        assert header.file_size == reader.file_size
    finally:
        reader.stop()
    assert read(b"LOGG") is None and read(bytes(200)) is None


@pytest.mark.parametrize("version", ["4.5.0", "4.4.2", "5.0.0", "4", "dev"])
def test_unchecked_python_can_versions_get_no_fast_path(version: str) -> None:
    assert fast_blf_header(version) is None


def test_a_changed_header_layout_gets_no_fast_path(monkeypatch: pytest.MonkeyPatch) -> None:
    import can.io.blf

    monkeypatch.setattr(can.io.blf, "FILE_HEADER_STRUCT", struct.Struct("<4sLBBBBBBBBQQLL8H"))
    assert fast_blf_header("4.6.1") is None
    monkeypatch.delattr(can.io.blf, "systemtime_to_timestamp")
    assert fast_blf_header("4.6.1") is None


def test_fallback_reads_the_same_columns_through_python_can(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    path = tmp_path / "frames.blf"
    with can.BLFWriter(str(path)) as writer:
        for i in range(3000):
            writer.on_message_received(can.Message(
                timestamp=1.5 + 1e-3 * i, arbitration_id=0x100 + i % 7, is_extended_id=False,
                data=(i * 2654435761 % 2**64).to_bytes(8, "little")[: i % 9]))
    fast = read_columns(path)
    used: list[bool] = []

    def no_fast_path(_file: Path, _header: object) -> None:
        used.append(True)
        raise AssertionError("the fast path must not run without a checked python-can")

    monkeypatch.setattr(blf_columns, "fast_blf_header", lambda: None)
    monkeypatch.setattr(blf_columns, "_read_blf", no_fast_path)
    slow = read_columns(path)
    assert not used and len(slow) == 3000
    assert _equal(slow, read_log_columns(path))
    assert _equal(fast, slow)  # and the fast path (when the installed version has one) agrees
    assert python_can_blf.CHECKED_SERIES  # the module names what it was checked against
