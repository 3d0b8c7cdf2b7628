"""FrameRecorder: files read back with python-can, also after the writer process is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import can
import pytest

from dls_can.errors import ConfigError
from dls_can.logs.frame_log import FrameRecorder


def _frames(n: int) -> list[can.Message]:
    return [
        can.Message(
            timestamp=1000.0 + 0.01 * i,
            arbitration_id=0x100 + (i % 3),
            is_extended_id=False,
            data=bytes([(i + k) & 0xFF for k in range(8)]),
        )
        for i in range(n)
    ]


@pytest.mark.parametrize("suffix", [".blf", ".log", ".asc"])
def test_closed_file_reads_back_every_frame(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"frames{suffix}"
    frames = _frames(500)
    with FrameRecorder([path]) as recorder:
        recorder.write_many(frames)
    read = list(can.LogReader(path))
    assert len(read) == len(frames)
    assert [m.arbitration_id for m in read] == [m.arbitration_id for m in frames]
    assert [bytes(m.data) for m in read] == [bytes(m.data) for m in frames]


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_killed_writer_loses_at_most_the_last_flush_interval(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"crash{suffix}"
    script = textwrap.dedent(
        f"""
        import os, signal, can
        from dls_can.logs.frame_log import FrameRecorder
        clock = iter(range(10**9))  # one 'second' per frame: flush after every 100th frame
        rec = FrameRecorder([{str(path)!r}], flush_interval=100, clock=lambda: next(clock))
        for i in range(1050):
            rec.write(can.Message(timestamp=float(i), arbitration_id=0x123,
                                  is_extended_id=False, data=bytes([i & 0xFF] * 8)))
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    read = list(can.LogReader(path))
    # Flushed after frames 100, 200, ..., 1000: the 50 after the last flush may be lost.
    assert 1000 <= len(read) <= 1050
    assert [int(m.timestamp) for m in read] == list(range(len(read)))


def test_rotation_splits_into_readable_files(tmp_path: Path) -> None:
    path = tmp_path / "rot.log"
    with FrameRecorder([path], max_bytes=20_000) as recorder:
        recorder.write_many(_frames(2000))
    files = sorted(tmp_path.glob("*.log"))
    assert len(files) > 1
    assert sum(len(list(can.LogReader(f))) for f in files) == 2000


def test_unknown_suffix_is_refused_with_the_name(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r'"\.db"'):
        FrameRecorder([tmp_path / "x.db"])


def test_sync_flush_reaches_the_file(tmp_path: Path) -> None:
    path = tmp_path / "sync.blf"
    recorder = FrameRecorder([path], flush_interval=1e9)
    recorder.write_many(_frames(10))
    recorder.flush(sync=True)
    assert len(list(can.LogReader(path))) == 10
    recorder.close()
    assert os.path.getsize(path) > 0
