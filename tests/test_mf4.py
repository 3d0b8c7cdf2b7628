"""ASAM MDF 4 (.mf4) logs: a file written by asammdf itself (the ASAM bus-logging layout, not
through dls-can or python-can) from a bench run replays to the same estimate frames as the
run's BLF; ``bench --record x.mf4`` writes one; a missing asammdf is a named error."""

from __future__ import annotations

import dataclasses
from datetime import UTC, datetime
from pathlib import Path

import can
import numpy as np
import pytest

from dls_can.cli import main
from dls_can.errors import LogFormatError, MissingDependencyError
from dls_can.logs import mf4
from dls_can.logs.log_reader import read_log, read_log_columns
from dls_can.logs.mf4_columns import read_mf4_columns
from dls_can.replay.log_replay import replay_file

asammdf = pytest.importorskip("asammdf", reason="asammdf (pip install dls-can[mdf]) is absent")


def write_with_asammdf(path: Path, times: np.ndarray, ids: np.ndarray, payloads: np.ndarray,
                       dlcs: np.ndarray) -> None:
    """A CAN bus log as CANape or asammdf write it: one CAN_DataFrame channel group flagged as
    a bus event with a CAN bus source, timestamps relative to the header's start time."""
    from asammdf import MDF, Signal, Source

    dtype = np.dtype([("CAN_DataFrame.BusChannel", "<u1"), ("CAN_DataFrame.ID", "<u4"),
                      ("CAN_DataFrame.IDE", "<u1"), ("CAN_DataFrame.DLC", "<u1"),
                      ("CAN_DataFrame.DataLength", "<u1"), ("CAN_DataFrame.DataBytes", "(8,)u1"),
                      ("CAN_DataFrame.Dir", "<u1")])
    samples = np.zeros(times.size, dtype=dtype)
    samples["CAN_DataFrame.BusChannel"] = 1
    samples["CAN_DataFrame.ID"] = ids
    samples["CAN_DataFrame.DLC"] = dlcs
    samples["CAN_DataFrame.DataLength"] = dlcs
    samples["CAN_DataFrame.DataBytes"] = payloads
    start = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    mdf = MDF(version="4.10")
    mdf.header.start_time = start
    source = Source("CAN1", "CAN1", "", Source.SOURCE_BUS, Source.BUS_TYPE_CAN)
    mdf.append(Signal(samples=samples, timestamps=times - times[0], name="CAN_DataFrame",
                      source=source))
    mdf.save(path, overwrite=True)
    mdf.close()


@pytest.fixture(scope="module")
def bench_logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, object]:
    bench_runner = pytest.importorskip("virtual_bench.bench_runner")
    from virtual_bench.scenario import Scenario

    folder = tmp_path_factory.mktemp("mf4")
    scenario = dataclasses.replace(Scenario.load("grade-step"), duration=6.0)
    blf, recorded = folder / "bench.blf", folder / "bench.mf4"
    bench = bench_runner.run_in_process(scenario, record=[blf, recorded])
    return blf, recorded, bench


def test_asammdf_written_log_replays_like_its_blf(bench_logs, tmp_path: Path) -> None:
    blf, _, bench = bench_logs
    columns = read_log_columns(blf)
    assert columns.error is None and not columns.error_frames.any()
    path = tmp_path / "asammdf.mf4"
    write_with_asammdf(path, columns.timestamps, columns.ids, columns.payloads, columns.dlcs)
    from_mf4 = replay_file(path)
    from_blf = replay_file(blf)
    assert from_mf4.error is None and from_mf4.tick_source == "log"
    assert from_mf4.ticks == from_blf.ticks == bench.ticks
    assert from_mf4.payloads == from_blf.payloads  # the same estimate frames, bit for bit
    assert from_mf4.matching_frames == from_blf.matching_frames == bench.ticks
    again = read_log_columns(path)
    assert again.ids.tolist() == columns.ids.tolist()
    assert (again.payloads == columns.payloads).all()
    assert np.allclose(again.timestamps - again.timestamps[0],
                       columns.timestamps - columns.timestamps[0], atol=1e-6)


def test_mf4_columns_equal_python_cans_reader(bench_logs, tmp_path: Path) -> None:
    """The asammdf column path against python-can's MF4Reader, frame by frame."""
    _, recorded, _ = bench_logs
    path = tmp_path / "with_errors.mf4"
    frames = [can.Message(timestamp=1.0 + k * 0.001, arbitration_id=0x100 + k % 3,
                          data=bytes(range(k % 9)), is_extended_id=k % 5 == 0)
              for k in range(50)]
    frames.insert(10, can.Message(timestamp=1.0095, is_error_frame=True, arbitration_id=0))
    frames.insert(20, can.Message(timestamp=1.0195, arbitration_id=0x7FF, is_remote_frame=True,
                                  dlc=4))
    writer = can.MF4Writer(str(path))
    for frame in frames:
        writer.on_message_received(frame)
    writer.stop()
    for log in (recorded, path):
        fast = read_mf4_columns(log)
        slow = read_log_columns(log)  # python-can's MF4Reader, one Message at a time
        assert slow.error is None and len(fast) == len(slow) > 0
        assert np.array_equal(fast.timestamps, slow.timestamps)
        for name in ("ids", "payloads", "dlcs", "error_frames", "remote_frames"):
            assert np.array_equal(getattr(fast, name), getattr(slow, name)), (log.name, name)


def test_bench_records_mf4_that_replays_to_its_frames(bench_logs) -> None:
    _, recorded, bench = bench_logs
    result = replay_file(recorded)
    assert result.error is None
    assert result.recorded_frames == bench.ticks
    assert result.matching_frames == bench.ticks


def test_decode_reads_mf4(bench_logs, tmp_path: Path) -> None:
    blf, recorded, _ = bench_logs
    out_blf, out_mf4 = tmp_path / "blf.csv", tmp_path / "mf4.csv"
    assert main(["decode", str(blf), "--out", str(out_blf)]) == 0
    assert main(["decode", str(recorded), "--out", str(out_mf4)]) == 0
    rows_blf = out_blf.read_text().splitlines()
    rows_mf4 = out_mf4.read_text().splitlines()
    assert len(rows_mf4) == len(rows_blf) > 100
    assert [r.split(",")[1:] for r in rows_mf4] == [r.split(",")[1:] for r in rows_blf]


# asammdf's MDF4.__del__ fails on a file it could not open (its own bug, not ours)
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_damaged_mf4_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(b"MDF     4.10    " + b"\x00" * 200)
    with pytest.raises(LogFormatError, match="bad.mf4"):
        list(read_log(bad))
    text = tmp_path / "text.mf4"
    text.write_text("(0.0) can0 1A0#00\n")
    with pytest.raises(LogFormatError, match=r"text.mf4: Expected an MF4 log \(signature MDF\)"):
        list(read_log(text))


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_cut_mf4_is_refused_naming_the_file(bench_logs, tmp_path: Path) -> None:
    _, recorded, _ = bench_logs
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(recorded.read_bytes()[: recorded.stat().st_size // 2])
    for read in (lambda p: list(read_log(p)), read_mf4_columns):
        with pytest.raises(LogFormatError, match=r"cut.mf4: Expected a complete, valid MF4"):
            read(cut)


def test_missing_asammdf_names_the_extra(monkeypatch: pytest.MonkeyPatch,
                                         tmp_path: Path) -> None:
    monkeypatch.setattr(mf4, "asammdf_available", lambda: False)
    path = tmp_path / "x.mf4"
    path.write_bytes(b"MDF     4.10    " + bytes(48))
    with pytest.raises(MissingDependencyError,
                       match=r"x.mf4: Expected asammdf .*pip install 'dls-can\[mdf\]'"):
        list(read_log(path))
