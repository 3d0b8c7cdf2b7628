"""The daemon on a real SocketCAN interface (vcan0): daemon in one process, a real-time sender
in another, estimate frames checked from a third bus (rate, content, status as the sender stops,
kernel filters, the interface going down and up).

Runs where vcan0 exists (``ip link add dev vcan0 type vcan && ip link set up vcan0``), e.g. in
``/work/shared/tools/run-in-vcan-vm.sh``; elsewhere it is skipped with the reason. Correctness
only: the VM has one slow CPU and a coarse clock, so nothing here times anything.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from dls_can.core.status import EstimatorStatus, FaultReason
from dls_can.logs.log_reader import read_log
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


def _collect_until(bus: can.BusABC, into: list[can.Message], status: EstimatorStatus | None,
                   *, timeout: float = 120.0, at_least: float = 0.0,
                   fault: FaultReason = FaultReason.NONE) -> None:
    """Collect estimate frames until one has ``status`` (and the ``fault`` bit, if given; None:
    for ``at_least`` seconds). A late tick in the slow VM is DEGRADED with DEADLINE_MISSED
    alone, hence ``fault``."""
    start = time.monotonic()
    end = start + timeout
    while time.monotonic() < end:
        try:
            msg = bus.recv(0.1)
        except can.CanOperationError:
            time.sleep(0.05)  # the interface is down for a moment
            continue
        if msg is None or msg.arbitration_id != 0x2C0:
            continue
        into.append(msg)
        if (status is not None and _status(msg) is status and time.monotonic() - start >= at_least
                and (not fault or _faults(msg) & fault)):
            return
        if status is None and time.monotonic() - start >= at_least:
            return
    raise AssertionError(f"no estimate frame with status {status} within {timeout} s")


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
         "--seconds", "600", "--flood", "2000"],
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
        _ip_link("down")
        time.sleep(1.0)
        _ip_link("up")
        _collect_until(listener, frames, OK, at_least=1.0)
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
    statuses = [EstimatorStatus(int(d["DLS_Status"])) for d in decoded]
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
    assert statuses[marks["ok"] - 1] is OK
    assert int(decoded[marks["degraded"]]["DLS_FaultReason"]) & FaultReason.INPUT_TIMEOUT
    assert statuses[marks["recovered"] - 1] is OK
    assert statuses[-1] is OK  # recovered after the interface came back
    assert -2000.0 < float(decoded[-1]["DLS_LoadTorque"]) < 2000.0
    # Kernel filters: the foreign flood never reached the daemon's socket.
    assert summary["rejected"].get("unknown_id", 0) == 0
    assert summary["bus_losses"] >= 1 and summary["reconnects"] >= 1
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
