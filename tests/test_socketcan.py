"""The daemon on a real SocketCAN interface (vcan0): daemon in one process, a real-time sender
in another, estimate frames checked from a third bus (rate, content, status as the sender stops,
kernel filters); faults injected: the link set down and up while it runs (FAULT with BUS_OFF,
then recovery without a restart), and the daemon killed with SIGKILL while its log rotates
(every part on disk readable by dls-can's reader).

Runs where vcan0 exists (``ip link add dev vcan0 type vcan && ip link set up vcan0``), e.g. in
``/work/shared/tools/run-in-vcan-vm.sh``; elsewhere it is skipped with the reason. Correctness
only: the VM has one slow CPU and a coarse clock, so nothing here times anything.
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from dls_can.core.status import EstimatorStatus, FaultReason
from dls_can.errors import LogFormatError
from dls_can.logs.log_reader import read_log, read_log_columns
from dls_can.replay.log_replay import replay_file
from dls_can.signals.signal_map import SignalMap

HERE = Path(__file__).resolve().parent
CHANNEL = os.environ.get("DLS_CAN_TEST_CHANNEL", "vcan0")
DB = SignalMap.default().database


def _vcan_reason() -> str | None:
    if not hasattr(__import__("socket"), "AF_CAN"):
        return "this Python has no AF_CAN sockets"
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        return (f"no SocketCAN interface {CHANNEL} (this kernel has none; run inside "
                "run-in-vcan-vm.sh or create it with `ip link add dev vcan0 type vcan`)")
    return None


pytestmark = [pytest.mark.socketcan,
              pytest.mark.skipif(_vcan_reason() is not None, reason=_vcan_reason() or "")]


def _ip_link(state: str) -> None:
    subprocess.run(["ip", "link", "set", CHANNEL, state], check=True)


def _status(msg: can.Message) -> EstimatorStatus:
    return EstimatorStatus(int(DB.decode_message(0x2C0, bytes(msg.data),
                                                 decode_choices=False)["DLS_Status"]))


def _faults(msg: can.Message) -> FaultReason:
    return FaultReason(int(DB.decode_message(0x2C0, bytes(msg.data),
                                             decode_choices=False)["DLS_FaultReason"]))


def _healthy(msg: can.Message) -> bool:
    """OK, or DEGRADED for DEADLINE_MISSED alone: the VM's one slow CPU makes some ticks late
    (a CI run saw every tick late for minutes), and the daemon says so honestly; the tests
    here are about the inputs and the link, not the timing."""
    status, faults = _status(msg), _faults(msg)
    return status is EstimatorStatus.OK or (status is EstimatorStatus.DEGRADED
                                            and faults == FaultReason.DEADLINE_MISSED)


def _collect_until(bus: can.BusABC, into: list[can.Message], status: EstimatorStatus | None,
                   *, timeout: float = 120.0, at_least: float = 0.0,
                   fault: FaultReason = FaultReason.NONE, since: float = 0.0) -> None:
    """Collect estimate frames until one has ``status`` (OK: :func:`_healthy`; and the
    ``fault`` bit, if given; None: for ``at_least`` seconds). A late tick in the slow VM is
    DEGRADED with DEADLINE_MISSED alone, hence ``fault``. Frames stamped before ``since``
    (wall clock: still queued from earlier) are skipped. On a timeout the error lists the
    last frames' status and faults."""
    start = time.monotonic()
    end = start + timeout
    while time.monotonic() < end:
        try:
            msg = bus.recv(0.1)
        except can.CanOperationError:
            time.sleep(0.05)  # the interface is down for a moment
            continue
        if msg is None or msg.arbitration_id != 0x2C0 or msg.timestamp < since:
            continue
        into.append(msg)
        matches = _healthy(msg) if status is EstimatorStatus.OK else _status(msg) is status
        if (status is not None and matches and time.monotonic() - start >= at_least
                and (not fault or _faults(msg) & fault)):
            return
        if status is None and time.monotonic() - start >= at_least:
            return
    last = [f"{_status(m).name}/{_faults(m)!r}" for m in into[-5:]]
    raise AssertionError(f"no estimate frame with status {status} within {timeout} s; "
                         f"last frames: {last}")


def test_daemon_on_vcan0_with_a_sender_in_another_process(tmp_path: Path) -> None:
    log_dir, stats = tmp_path / "logs", tmp_path / "stats.json"
    listener = can.Bus(interface="socketcan", channel=CHANNEL,
                       can_filters=[{"can_id": 0x2C0, "can_mask": 0x7FF}])
    daemon = subprocess.Popen(
        [sys.executable, "-m", "dls_can", "daemon", "-i", "socketcan", "-c", CHANNEL,
         "--log", str(log_dir), "--stats-json", str(stats), "--priority", "0",
         "--summary-interval", "2"], stderr=subprocess.PIPE, text=True)
    sender = subprocess.Popen(
        [sys.executable, "-m", "tests.helpers.daemon_harness", "-i", "socketcan", "-c", CHANNEL,
         "--seconds", "600", "--flood", "500"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=HERE.parent)
    frames: list[can.Message] = []
    marks = {}
    OK, DEGRADED = EstimatorStatus.OK, EstimatorStatus.DEGRADED
    try:
        _collect_until(listener, frames, OK)  # converged with the sender running
        marks["ok"] = len(frames)
        sender.send_signal(signal.SIGUSR1)  # pause the inputs
        _collect_until(listener, frames, DEGRADED, fault=FaultReason.INPUT_TIMEOUT)
        marks["degraded"] = len(frames) - 1
        sender.send_signal(signal.SIGUSR1)  # resume
        _collect_until(listener, frames, OK)
        marks["recovered"] = len(frames)
        _collect_until(listener, frames, None, at_least=1.0)
        daemon.send_signal(signal.SIGTERM)
        daemon.wait(30)
        sender.terminate()
        sender.wait(30)
    finally:
        for proc in (daemon, sender):
            if proc.poll() is None:
                proc.kill()
        _ip_link("up")
        listener.shutdown()
    err = daemon.stderr.read() if daemon.stderr else ""
    assert daemon.returncode == 0, err
    summary = json.loads(stats.read_text())
    print(json.dumps(summary, indent=1))

    decoded = [DB.decode_message(0x2C0, bytes(m.data), decode_choices=False) for m in frames]
    assert all(math.isfinite(float(v)) for d in decoded for v in d.values())
    # Rate: one frame per tick; every frame the daemon sent reached the other socket (the
    # listener stops a few frames before the daemon does; sends while the link was down failed
    # and were counted).
    assert summary["frames_sent"] - 20 <= len(frames) <= summary["frames_sent"]
    assert summary["frames_sent"] + summary["send_errors"] + summary["status_ticks"].get(
        "FAULT", 0) >= summary["ticks"]
    span = frames[-1].timestamp - frames[0].timestamp
    print(f"{len(frames)} estimate frames in {span:.1f} s: {len(frames) / span:.1f} per s")
    # Content and status: OK with the sender running, DEGRADED (timeout) when it pauses, OK again.
    assert _healthy(frames[marks["ok"] - 1])
    assert int(decoded[marks["degraded"]]["DLS_FaultReason"]) & FaultReason.INPUT_TIMEOUT
    assert _healthy(frames[marks["recovered"] - 1])
    assert -2000.0 < float(decoded[-1]["DLS_LoadTorque"]) < 2000.0
    # Kernel filters: the foreign flood never reached the daemon's socket.
    assert summary["rejected"].get("unknown_id", 0) == 0
    # The recording replays to the same frames.
    logs = sorted(log_dir.iterdir())
    assert logs and all(list(read_log(p)) for p in logs)
    result = replay_file(logs[0])
    assert result.matching_frames == result.recorded_frames == result.ticks


@pytest.mark.skipif(shutil.which("candump") is None, reason="can-utils (candump) not installed")
def test_candump_sees_the_estimate_frame() -> None:
    daemon = subprocess.Popen(
        [sys.executable, "-m", "dls_can", "daemon", "-i", "socketcan", "-c", CHANNEL,
         "--priority", "0", "--duration", "3"], stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run(["candump", "-n", "20", f"{CHANNEL},2C0:7FF"], capture_output=True,
                             text=True, timeout=30).stdout
    finally:
        daemon.wait(30)
    lines = [line for line in out.splitlines() if "2C0" in line]
    assert len(lines) == 20


def _start(log_dir: Path, *args: str, stats: Path | None = None,
           stderr: int | None = subprocess.PIPE) -> tuple[subprocess.Popen, subprocess.Popen]:
    """The daemon recording to ``log_dir`` and the harness's sender, each in its process."""
    daemon = subprocess.Popen(
        [sys.executable, "-m", "dls_can", "daemon", "-i", "socketcan", "-c", CHANNEL,
         "--log", str(log_dir), "--priority", "0", "--summary-interval", "2",
         *(["--stats-json", str(stats)] if stats else []), *args], stderr=stderr, text=True)
    sender = subprocess.Popen(
        [sys.executable, "-m", "tests.helpers.daemon_harness", "-i", "socketcan", "-c", CHANNEL,
         "--seconds", "600"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        cwd=HERE.parent)
    return daemon, sender


def test_link_down_and_up_is_fault_with_bus_off_then_recovery_without_a_restart(
        tmp_path: Path) -> None:
    """``ip link set vcan0 down`` / ``up`` while the daemon runs: its socket fails (ENETDOWN),
    it reports FAULT and BUS_OFF on every tick of the outage (stats, its recording: nothing can
    be sent), reopens the interface by itself and sends estimate frames again, OK once its
    inputs are back. One outage is one loss and one reconnect: the socket also opens while the
    link is down and fails at once, which before counted a loss (and a warning) every 0.5 s."""
    log_dir, stats = tmp_path / "logs", tmp_path / "stats.json"
    listener = can.Bus(interface="socketcan", channel=CHANNEL,
                       can_filters=[{"can_id": 0x2C0, "can_mask": 0x7FF}])
    daemon, sender = _start(log_dir, stats=stats)
    before: list[can.Message] = []
    after: list[can.Message] = []
    try:
        _collect_until(listener, before, EstimatorStatus.OK)
        _ip_link("down")
        time.sleep(2.0)
        _ip_link("up")
        up = time.time()  # frames queued here before the link went down do not count
        _collect_until(listener, after, EstimatorStatus.OK, since=up)  # back, no restart
        _collect_until(listener, after, None, at_least=1.0, since=up)
        daemon.send_signal(signal.SIGTERM)
        daemon.wait(60)
    finally:
        for proc in (daemon, sender):
            if proc.poll() is None:
                proc.kill()
        _ip_link("up")
        listener.shutdown()
    err = daemon.stderr.read() if daemon.stderr else ""
    assert daemon.returncode == 0, err
    summary = json.loads(stats.read_text())
    print(json.dumps({k: summary[k] for k in ("ticks", "bus_losses", "reconnects",
                                              "status_ticks", "fault_ticks")}))
    assert summary["bus_losses"] == 1 and summary["reconnects"] == 1
    assert err.count("bus lost") == 1 and err.count("bus back after") == 1
    assert summary["fault_ticks"]["BUS_OFF"] >= 50  # 2 s down: ~200 ticks
    assert len(after) >= 100 and any(map(_healthy, after))
    # The recording has every tick's frame, the outage's too: OK, then FAULT with BUS_OFF, then
    # frames without BUS_OFF again (the same process: no restart).
    recorded = [m for f in sorted(log_dir.iterdir()) for m in read_log(f)
                if m.arbitration_id == 0x2C0]
    assert len(recorded) == summary["ticks"]
    bus_off = [k for k, m in enumerate(recorded) if _faults(m) & FaultReason.BUS_OFF]
    # (the stats count one tick more when the loss came with that tick's send: its frame was
    # encoded, and recorded, before the send failed)
    assert summary["fault_ticks"]["BUS_OFF"] - len(bus_off) in (0, 1)
    assert bus_off == list(range(bus_off[0], bus_off[-1] + 1))  # one outage
    # The daemon's own status is FAULT all along; the frames (encoded by the estimator, which
    # takes BUS_OFF as a fault bit) say DEGRADED, then FAULT once the inputs have been missing
    # for observer.max_hold_time (1 s) of the 2 s.
    assert summary["status_ticks"]["FAULT"] >= len(bus_off)
    statuses = [_status(recorded[k]) for k in bus_off]
    assert set(statuses) == {EstimatorStatus.DEGRADED, EstimatorStatus.FAULT}
    assert statuses == sorted(statuses)  # DEGRADED first, then FAULT
    assert any(map(_healthy, recorded[:bus_off[0]]))
    assert any(map(_healthy, recorded[bus_off[-1] + 1:]))


def _part_number(path: Path, stem: str) -> int:
    match = re.fullmatch(re.escape(stem) + r"(?:_(\d{4}))?" + re.escape(path.suffix), path.name)
    assert match, path.name
    return int(match.group(1) or 0)


@pytest.mark.parametrize(("fmt", "max_bytes", "runs"), [("blf", 6000, 2), ("log", 6000, 1)])
def test_sigkill_while_the_log_rotates_leaves_every_part_readable(
        tmp_path: Path, fmt: str, max_bytes: int, runs: int) -> None:
    """The daemon killed (SIGKILL) at random moments while its log rotates (a part every
    second or less): every file in the folder, hidden temporary ones too, reads with dls-can's
    reader (frame by frame and as columns) or is refused with a LogFormatError naming it,
    never another exception; the named parts follow each other, every finished one complete,
    and the estimate frames in them run on without a gap (alive counter, +1 a tick)."""
    rng = random.Random(23)
    for run in range(runs):
        log_dir = tmp_path / f"logs-{run}"
        daemon, sender = _start(log_dir, "--log-format", fmt, "--log-max-bytes",
                                str(max_bytes), stderr=subprocess.DEVNULL)
        try:
            end = time.monotonic() + 180
            while len([p for p in log_dir.glob(f"*.{fmt}") if not p.name.startswith(".")]) < 4:
                assert daemon.poll() is None and time.monotonic() < end
                time.sleep(0.05)
            time.sleep(rng.uniform(0.0, 1.0))
            daemon.send_signal(signal.SIGKILL)
            daemon.wait(60)
        finally:
            for proc in (daemon, sender):
                if proc.poll() is None:
                    proc.kill()
        assert daemon.returncode == -signal.SIGKILL
        named = sorted(p for p in log_dir.iterdir() if not p.name.startswith("."))
        stem = named[0].stem
        assert [_part_number(p, stem) for p in named] == list(range(len(named)))
        counters = []
        for path in sorted(log_dir.iterdir()):
            frames: list[can.Message] = []
            try:
                frames.extend(read_log(path))
            except LogFormatError as exc:  # a clear refusal names the file
                assert str(path) in str(exc)
                assert path not in named[:-1], f"a finished part is damaged: {exc}"
                assert path != named[-1] or frames, f"the current part reads nothing: {exc}"
            columns = read_log_columns(path)  # replay's reader: the same frames, or the error
            assert columns.error is None or isinstance(columns.error, LogFormatError)
            assert len(columns) == len(frames)
            if path in named:
                counters += [int(DB.decode_message(0x2C0, bytes(m.data), decode_choices=False)[
                    "DLS_Estimate_Counter"]) for m in frames if m.arbitration_id == 0x2C0]
        assert len(counters) > 100
        assert all((b - a) % 16 == 1 for a, b in zip(counters, counters[1:], strict=False))
        print(f"{fmt} run {run}: {len(named)} parts, {len(counters)} estimate frames, "
              f"{len(list(log_dir.iterdir())) - len(named)} hidden temporary files")
