"""Outputs never destroy inputs, are never half-written, are checked first, hold no NaN."""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from dls_can.cli import main
from dls_can.core.output_files import atomic_open, check_outputs, json_text

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture()
def log(tmp_path: Path) -> Path:
    """A copy of the 1 s powertrain BLF in a temporary folder."""
    path = tmp_path / "d.blf"
    shutil.copy(DATA / "powertrain_1s.blf", path)
    return path


def _fails_unchanged(argv: list[str], path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    before = path.read_bytes()
    assert main(argv) == 1
    assert path.read_bytes() == before
    return capsys.readouterr().err


def test_decode_refuses_its_input_as_output(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    csv_log = tmp_path / "x.csv"
    shutil.copy(DATA / "powertrain_1s.asc", tmp_path / "x.asc")
    assert main(["decode", str(tmp_path / "x.asc"), "--out", str(csv_log)]) == 0
    # the decoded CSV is not a python-can CSV log, so write one to have a CSV input
    import can

    with can.Logger(str(csv_log)) as writer:
        for message in can.LogReader(str(tmp_path / "x.asc")):
            writer.on_message_received(message)
    err = _fails_unchanged(["decode", str(csv_log), "--out", str(csv_log)], csv_log, capsys)
    assert "x.csv" in err and "input" in err


def test_decode_and_replay_refuse_an_input_through_links(
        log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    symlink = tmp_path / "link.blf"
    symlink.symlink_to(log)
    hardlink = tmp_path / "hard.blf"
    os.link(log, hardlink)
    for alias in (log, symlink, hardlink):
        _fails_unchanged(["decode", str(log), "--out", str(alias)], log, capsys)
        _fails_unchanged(["replay", str(log), "--json", str(alias)], log, capsys)
        _fails_unchanged(["replay", str(log), "--out", str(alias.with_suffix(".csv")),
                          "--json", str(alias)], log, capsys)
        _fails_unchanged(["decode", str(log), "--out", str(tmp_path / "o.csv"),
                          "--stats-json", str(alias)], log, capsys)


def test_missing_output_folder_fails_before_the_work(
        log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import dls_can.replay.log_replay as log_replay

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("replayed although the output cannot be written")

    monkeypatch.setattr(log_replay, "replay_file", never)
    for option, name in (("--out", "x.csv"), ("--json", "x.json")):
        assert main(["replay", str(log), option, str(tmp_path / "missing" / name)]) == 1
        err = capsys.readouterr().err
        assert "missing" in err and "does not exist" in err
    assert main(["replay", str(log), "--out", str(tmp_path)]) == 1  # a folder, not a file


def test_two_options_naming_one_file_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="different files"):
        check_outputs({"--out": tmp_path / "a.csv", "--stats-json": tmp_path / "a.csv"})


def test_a_failed_write_leaves_the_previous_file(tmp_path: Path) -> None:
    target = tmp_path / "out.csv"
    target.write_text("previous\n")
    with pytest.raises(RuntimeError), atomic_open(target, "w") as handle:
        handle.write("half of the new")
        raise RuntimeError("killed midway")
    assert target.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]  # no temporary left
    with atomic_open(target, "w") as handle:
        handle.write("new\n")
    assert target.read_text() == "new\n"
    assert (target.stat().st_mode & 0o777) == (0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_decode_interrupted_keeps_the_old_csv(log: Path, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    import dls_can.cli.decode_logs as decode

    out = tmp_path / "out.csv"
    out.write_text("old\n")

    def broken(*args: object) -> int:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(decode, "write_rows", broken)  # the Parquet path's rows
    monkeypatch.setattr(decode, "csv_text", broken)  # the CSV path's text
    assert main(["decode", str(log), "--out", str(out)]) == 1  # an OutputError, no traceback
    assert out.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.blf", "out.csv"]


def test_json_text_has_no_nan() -> None:
    text = json_text({"a": math.nan, "b": [1.0, math.inf, -math.inf], "c": {"d": 2.5}})
    strict = json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in JSON"))
    assert strict == {"a": None, "b": [1.0, None, None], "c": {"d": 2.5}}


def test_closed_stdout_exits_quietly_after_writing_files(log: Path, tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    read, write = os.pipe()
    os.close(read)  # nobody reads: the first print gets EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "dls_can", "replay", str(log), "--json",
                               str(out)], stdout=write, stderr=subprocess.PIPE, text=True,
                              timeout=120, check=False)
    finally:
        os.close(write)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 141
    assert json.loads(out.read_text())["logs"][0]["ticks"] > 0


def test_daemon_start_checks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a_file = tmp_path / "afile"
    a_file.write_text("")
    bus = ["-i", "virtual", "-c", "safety-checks", "--duration", "0.05", "--no-fast-exit",
           "--priority", "0"]
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    cases = {
        "--log": ["--log", str(a_file)],
        "parent": ["--log", str(tmp_path / "no" / "such")],
        "--stats-json": ["--stats-json", str(tmp_path / "missing" / "s.json")],
        "--metrics-port": ["--metrics-port", str(port)],
        "--summary-interval": ["--summary-interval", "0"],
        "--priority": ["--priority", "500"],
        "--duration": ["--duration", "nan"],
    }
    try:
        for key, extra in cases.items():
            assert main(["daemon", *bus, *extra]) == 1, key
            err = capsys.readouterr().err
            assert "error:" in err and "Expected" in err, (key, err)
    finally:
        busy.close()
    assert not (tmp_path / "no").exists()
