"""Ctrl-C during ``dls-can bench --record``: the complete recording already there stays.

Before, the partial recording was renamed over it while KeyboardInterrupt unwound (exit 130,
317 KB -> 124 KB), with ``--jobs 2`` too. The bench runs in a subprocess and gets a real SIGINT
once its recording is under way (its temporary file has grown).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from virtual_bench.bench_runner import run_realtime
from virtual_bench.scenario import Scenario

LONG = """
name = "long-grade-step"
description = "10 minutes at 60 km/h in 3rd, a 5 % grade step at 4 s: interrupted long before."
duration = 600.0
seed = 3

[initial]
speed_kph = 60.0
gear = 3

[driver]
speed_kph = 60.0

[road]
grade_pct = { steps = [[0.0, 0.0], [4.0, 5.0]], transition = 0.2 }
"""


def _complete_recording(path: Path) -> bytes:
    """An existing recording (python-can's own writer): what must survive."""
    with can.Logger(path) as writer:
        for i in range(200):
            writer.on_message_received(can.Message(timestamp=1.7e9 + 0.01 * i,
                                                   arbitration_id=0x1A0, data=bytes(8)))
    return path.read_bytes()


def _sigint_as_a_terminal_gives_it() -> None:
    """In the child before it runs: SIGINT at its default. A shell starts a background job
    with SIGINT ignored (`.ci/run &`), Python keeps an ignored SIGINT ignored, and the
    benches below then never see the Ctrl-C these tests send."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt_when_recording(args: list[str], folder: Path, temporaries: int,
                              *, group: bool) -> subprocess.CompletedProcess[str]:
    """Start ``dls-can ARGS`` in ``folder``; SIGINT it once ``temporaries`` temporary recordings
    hold 40 kB each (to the process group, as a terminal's Ctrl-C, or to the main process)."""
    proc = subprocess.Popen([sys.executable, "-m", "dls_can", *args], cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_sigint_as_a_terminal_gives_it)
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            growing = [p for p in folder.glob(".*.tmp*") if p.stat().st_size > 40_000]
            if len(growing) >= temporaries:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the bench ended before it was interrupted"
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # a test that failed: no bench left running
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.mark.parametrize("group", [False, True], ids=["kill -INT", "terminal Ctrl-C"])
def test_ctrl_c_keeps_the_complete_recording(tmp_path: Path, group: bool) -> None:
    (tmp_path / "long.toml").write_text(LONG, encoding="utf-8")
    old = _complete_recording(tmp_path / "rec.blf")
    done = _interrupt_when_recording(
        ["bench", "--scenario-file", "long.toml", "--record", "rec.blf", "--quiet"],
        tmp_path, 1, group=group)
    assert done.returncode == 130, done.stderr
    assert (tmp_path / "rec.blf").read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml", "rec.blf"]
    assert "Traceback" not in done.stderr


@pytest.mark.slow
@pytest.mark.parametrize("group", [False, True], ids=["kill -INT", "terminal Ctrl-C"])
def test_ctrl_c_with_jobs_2_keeps_every_complete_recording(tmp_path: Path, group: bool) -> None:
    """Both runs interrupted in their worker processes, also when only the main process gets
    the signal (it sends it on), promptly: not after the ten simulated minutes."""
    (tmp_path / "long.toml").write_text(LONG, encoding="utf-8")
    names = ["rec-long-grade-step-static.blf", "rec-long-grade-step-lut.blf"]
    old = {name: _complete_recording(tmp_path / name) for name in names}
    started = time.monotonic()
    done = _interrupt_when_recording(
        ["bench", "--scenario-file", "long.toml", "--torque-model", "static",
         "--torque-model", "lut", "--record", "rec.blf", "--jobs", "2", "--quiet"],
        tmp_path, 2, group=group)
    assert done.returncode == 130, done.stderr
    assert time.monotonic() - started < 30  # the whole runs take over a minute here
    assert {name: (tmp_path / name).read_bytes() for name in names} == old
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["long.toml", *names])
    assert "Traceback" not in done.stderr


def test_an_interrupted_realtime_run_keeps_its_partial_recording_apart(tmp_path: Path) -> None:
    """A real-time run cannot be run again alike: what it recorded before Ctrl-C is kept as
    rec.partial.blf (readable), rec.blf stays, and the exception says where the frames are."""
    (tmp_path / "long.toml").write_text(LONG, encoding="utf-8")
    old = _complete_recording(tmp_path / "rec.blf")
    calls = [0]

    def ctrl_c_after_30_ticks() -> bool:
        calls[0] += 1
        if calls[0] > 30:
            raise KeyboardInterrupt
        return False

    with can.Bus(interface="virtual", channel=f"rt-{os.getpid()}") as bus, \
            pytest.raises(KeyboardInterrupt) as interrupted:
        run_realtime(Scenario.load(tmp_path / "long.toml"), bus, record=[tmp_path / "rec.blf"],
                     should_stop=ctrl_c_after_30_ticks)
    partial = tmp_path / "rec.partial.blf"
    assert (tmp_path / "rec.blf").read_bytes() == old
    assert sorted(tmp_path.iterdir()) == [tmp_path / "long.toml", tmp_path / "rec.blf", partial]
    frames = list(can.LogReader(partial))  # python-can as the oracle
    # 30 ticks of 10 ms: the car's frames of 0.3 s (5 messages every 10 ms, more at 100 ms)
    assert 150 <= len(frames) <= 200
    assert interrupted.value.__notes__ == [
        f"the recording so far is in {partial}; {tmp_path / 'rec.blf'} was not changed"]


@pytest.mark.slow
def test_ctrl_c_on_the_realtime_bench_says_where_the_partial_recording_is(
        tmp_path: Path) -> None:
    (tmp_path / "long.toml").write_text(LONG, encoding="utf-8")
    old = _complete_recording(tmp_path / "rec.blf")
    done = _interrupt_when_recording(
        ["bench", "--scenario-file", "long.toml", "--realtime", "-i", "virtual", "-c",
         f"rt-{os.getpid()}", "--record", "rec.blf", "--quiet"], tmp_path, 1, group=True)
    assert done.returncode == 130, done.stderr
    assert (tmp_path / "rec.blf").read_bytes() == old
    assert done.stderr == ("dls-can bench: note: the recording so far is in rec.partial.blf; "
                           "rec.blf was not changed\n")
    assert len(list(can.LogReader(tmp_path / "rec.partial.blf"))) > 1000
