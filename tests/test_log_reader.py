"""Log files: every python-can format reads back; damage is reported with file and position."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from dls_can.errors import LogFormatError
from dls_can.logs.log_reader import SUPPORTED_SUFFIXES, read_log, read_log_columns
from tests.helpers import make_logs


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("logs")
    written = {}
    for suffix in SUPPORTED_SUFFIXES:
        path = folder / f"sample{suffix}"
        make_logs.write(path)
        written[suffix] = path
    return written


@pytest.mark.parametrize("suffix", sorted(SUPPORTED_SUFFIXES))
def test_every_format_reads_back_every_frame(logs: dict[str, Path], suffix: str) -> None:
    expected = make_logs.messages()
    got = list(read_log(logs[suffix]))
    assert len(got) == len(expected)
    for a, b in zip(got, expected, strict=True):
        assert a.arbitration_id == b.arbitration_id and bytes(a.data) == bytes(b.data)
    deltas = [g.timestamp - got[0].timestamp for g in got]
    assert deltas[-1] == pytest.approx(expected[-1].timestamp - expected[0].timestamp, abs=2e-4)


@pytest.mark.parametrize("name", ["powertrain_1s.blf", "powertrain_1s.asc", "powertrain_1s.log"])
def test_committed_logs_read(recorded_logs: Path, name: str) -> None:
    columns = read_log_columns(recorded_logs / name)
    assert columns.error is None and len(columns) == make_logs.EXPECTED["frames"]
    assert columns.payloads.shape == (len(columns), 8)
    assert set(columns.ids.tolist()) == {0x1A0, 0x1B0, 0x3A0, 0x555}
    assert sorted(columns.dlcs.tolist())[:2] == [2, 5]


# An MF4 is read whole (asammdf needs its blocks): a cut one is refused, see test_mf4.py.
@pytest.mark.parametrize("suffix", sorted(set(SUPPORTED_SUFFIXES) - {".mf4"}))
def test_truncated_log_yields_what_it_can_then_names_file_and_position(
        logs: dict[str, Path], suffix: str, tmp_path: Path) -> None:
    content = logs[suffix].read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(content[: len(content) // 2 + 3])
    got = []
    with pytest.raises(LogFormatError) as info:
        for message in read_log(cut):
            got.append(message)
    assert str(cut) in str(info.value)
    assert "frame" in str(info.value) or "frames" in str(info.value)
    assert 20 < len(got) < len(make_logs.messages())


@pytest.mark.parametrize("suffix", [".asc", ".log", ".csv", ".trc"])
def test_damaged_bytes_in_a_text_log_name_the_line(logs: dict[str, Path], suffix: str,
                                                   tmp_path: Path) -> None:
    lines = logs[suffix].read_bytes().split(b"\n")
    lines[60] = lines[60][:10] + b"\xff\xfe" + lines[60][12:]
    damaged = tmp_path / f"damaged{suffix}"
    damaged.write_bytes(b"\n".join(lines))
    columns = read_log_columns(damaged)
    assert columns.error is not None
    assert str(damaged) in str(columns.error) and "line 61" in str(columns.error)
    assert 30 < len(columns) < 61


def test_garbage_line_in_candump_log(logs: dict[str, Path], tmp_path: Path) -> None:
    lines = logs[".log"].read_text().splitlines(keepends=True)
    lines[100] = "this is not a frame\n"
    damaged = tmp_path / "garbage.log"
    damaged.write_text("".join(lines))
    columns = read_log_columns(damaged)
    assert columns.error is not None and "line 101, frame 101" in str(columns.error)
    assert len(columns) == 100


def test_corrupt_blf_object(logs: dict[str, Path], tmp_path: Path) -> None:
    content = bytearray(logs[".blf"].read_bytes())
    content[200:216] = b"\xff" * 16
    damaged = tmp_path / "damaged.blf"
    damaged.write_bytes(bytes(content))
    with pytest.raises(LogFormatError, match=r"damaged\.blf"):
        list(read_log(damaged))


def test_unknown_suffix_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match=r"suffix one of .*'\.xyz'"):
        list(read_log(tmp_path / "trace.xyz"))
    with pytest.raises(LogFormatError, match=r"missing\.blf: Expected a readable log, but got"):
        list(read_log(tmp_path / "missing.blf"))


def test_error_and_remote_frames_are_kept(tmp_path: Path) -> None:
    path = tmp_path / "flags.asc"
    with can.Logger(str(path)) as logger:
        logger.on_message_received(can.Message(timestamp=1.0, arbitration_id=0x1A0,
                                               is_error_frame=True))
        logger.on_message_received(can.Message(timestamp=1.1, arbitration_id=0x1A0,
                                               is_remote_frame=True, dlc=8, is_extended_id=False))
    columns = read_log_columns(path)
    assert columns.error is None
    assert columns.error_frames.tolist() == [True, False]
    assert columns.remote_frames.tolist() == [False, True]
