"""On udp_multicast and any bus: a frame the interface cannot parse is a rejected frame
(``malformed``), not a lost bus; the daemon's own frames handed back are not received frames."""

from __future__ import annotations

import os
import random
import socket
import threading
import time
from pathlib import Path

import can
import pytest

from dls_can.core.status import EstimatorStatus, FaultReason
from dls_can.logs.frame_log import FrameRecorder
from dls_can.replay.log_replay import replay_file
from dls_can.runtime.daemon import UNREADABLE_LIMIT, DaemonSettings
from tests.helpers.daemon_harness import Running, Sender, make_daemon


class _Scripted(can.BusABC):
    """A bus whose receives follow a script: a message, None, or an exception to raise."""

    channel_info = "scripted"

    def __init__(self, script: list[object]) -> None:
        super().__init__(channel="scripted")
        self.script = script

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self.script:
            return None, False
        item = self.script.pop(0)
        if isinstance(item, BaseException):
            raise item
        return item, False  # type: ignore[return-value]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


def _unpack_error() -> can.CanOperationError:
    """What python-can's udp_multicast raises for a datagram msgpack cannot read."""
    try:
        try:
            raise ValueError("Unpack failed: incomplete input")
        except ValueError as exc:
            raise can.CanOperationError("could not unpack received message") from exc
    except can.CanOperationError as wrapped:
        return wrapped


def _gone_error() -> can.CanOperationError:
    try:
        try:
            raise OSError(19, "No such device")
        except OSError as exc:
            raise can.CanOperationError("Failed to wait for IP/UDP socket") from exc
    except can.CanOperationError as wrapped:
        return wrapped


def test_unparsable_frames_are_counted_and_the_bus_kept() -> None:
    frame = can.Message(arbitration_id=0x123, data=b"\0" * 8, is_extended_id=False)
    script: list[object] = [frame, _unpack_error(), frame, _unpack_error(), _unpack_error(), None]
    daemon, _ = make_daemon(lambda: _Scripted(script))
    daemon._connect(time.monotonic(), raise_errors=True)
    daemon._drain()
    assert daemon.bus is not None and daemon.metrics.bus_losses == 0
    assert daemon.tick_rejected() == {"unknown_id": 2, "malformed": 3}


def test_an_os_error_in_the_chain_is_a_lost_bus() -> None:
    daemon, _ = make_daemon(lambda: _Scripted([_gone_error()]))
    daemon._connect(time.monotonic(), raise_errors=True)
    daemon._drain()
    assert daemon.bus is None and daemon.metrics.bus_losses == 1
    assert "malformed" not in daemon.tick_rejected()


def test_a_backend_failing_every_call_is_a_lost_bus() -> None:
    daemon, _ = make_daemon(lambda: _Scripted([can.CanOperationError("device error")] * 500))
    daemon._connect(time.monotonic(), raise_errors=True)
    daemon._drain()
    assert daemon.bus is None and daemon.metrics.bus_losses == 1
    assert daemon.malformed == UNREADABLE_LIMIT - 1


def _spray(group: str, port: int, stop: threading.Event, sent: list[int]) -> None:
    """Random datagrams to the group at ~1 kHz (what the issue sent)."""
    rnd = random.Random(3)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP) as out:
        out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        while not stop.is_set():
            out.sendto(os.urandom(rnd.randrange(1, 40)), (group, port))
            sent[0] += 1
            time.sleep(0.001)


def test_random_datagrams_on_udp_multicast_keep_the_estimator_ok() -> None:
    pytest.importorskip("msgpack")
    group, port = "239.74.163.2", 43000 + os.getpid() % 2000
    try:
        daemon, log = make_daemon(lambda: can.Bus(interface="udp_multicast", channel=group,
                                                  port=port),
                                  settings=DaemonSettings(realtime_priority=None,
                                                          kernel_filters=False))
        sender = Sender(can.Bus(interface="udp_multicast", channel=group, port=port))
    except (OSError, can.CanError) as exc:
        pytest.skip(f"no IPv4 multicast here: {exc}")
    stop, sent = threading.Event(), [0]
    spray = threading.Thread(target=_spray, args=(group, port, stop, sent), daemon=True)
    sender.start()
    try:
        with Running(daemon):
            time.sleep(1.5)  # converge
            spray.start()
            start = time.monotonic()
            time.sleep(2.0)
            end = time.monotonic()
            stop.set()
            spray.join(2.0)
    finally:
        sender.stop()
        sender.bus.shutdown()
    assert sent[0] > 200
    assert daemon.metrics.bus_losses == 0
    assert daemon.malformed > 0.5 * sent[0]  # the rest: unknown_id frames msgpack could read
    during = [r.estimate for r, t in zip(log.results, log.times, strict=True)
              if start <= t < end]
    assert len(during) > 100
    # Before: 8 x "bus lost: could not unpack received message", FAULT with BUS_OFF, 7 estimate
    # frames in 4 s. Now never BUS_OFF or FAULT (how many ticks are OK rather than DEGRADED by
    # DEADLINE_MISSED depends on the host: three threads of this test share one GIL).
    assert not any(e.faults & FaultReason.BUS_OFF for e in during)
    assert not any(e.status is EstimatorStatus.FAULT for e in during)
    assert any(e.status is EstimatorStatus.OK for e in during)


def test_own_frames_handed_back_are_not_received_and_replay_matches(tmp_path: Path) -> None:
    """udp_multicast hands a sender its own frames back; the daemon's log must hold each of its
    estimate frames once (as sent), so replay runs one tick per frame and matches every one."""
    pytest.importorskip("msgpack")
    group, port = "239.74.163.2", 45000 + os.getpid() % 2000
    path = tmp_path / "udp.blf"
    try:
        daemon, log = make_daemon(lambda: can.Bus(interface="udp_multicast", channel=group,
                                                  port=port),
                                  recorder=FrameRecorder([path]),
                                  settings=DaemonSettings(realtime_priority=None,
                                                          kernel_filters=False))
        sender = Sender(can.Bus(interface="udp_multicast", channel=group, port=port))
    except (OSError, can.CanError) as exc:
        pytest.skip(f"no IPv4 multicast here: {exc}")
    sender.start()
    try:
        with Running(daemon):
            time.sleep(2.5)
    finally:
        sender.stop()
        sender.bus.shutdown()
    assert daemon.metrics.own_frames_received > 0.8 * daemon.metrics.frames_sent
    assert "unknown_id" not in daemon.tick_rejected()
    result = replay_file(path)
    assert result.tick_source == "log"
    assert result.recorded_frames == daemon.metrics.ticks
    assert result.matching_frames == result.recorded_frames == result.ticks
