"""A lost ATF temperature message degrades the estimate, never stops it (issue 12).

The oracle for the held temperature is a second run of the same drive in which the temperature
frames keep coming, carrying the last value sent before the loss: the estimator must produce
the same T_L tick for tick (it used the held value), only flagged TEMPERATURE_HELD. With the
static model (no temperature term) the loss must change nothing at all.
"""

from __future__ import annotations

import can
import numpy as np
import pytest

from dls_can.core.parameters import load_parameters
from dls_can.core.status import EstimatorStatus, FaultReason
from dls_can.estimation.estimator import Estimator
from dls_can.runtime.tick import EstimatorTick
from dls_can.signals.batch.decoder import BatchDecoder
from dls_can.signals.batch.sampler import BatchSampler
from dls_can.signals.input_decoder import InputDecoder
from dls_can.signals.output_encoder import MessageEncoder
from dls_can.signals.signal_map import SignalMap, build_signal_map
from dls_can.torque.registry import make_torque_model
from tests.helpers.firmware_support import drive_frames
from tests.helpers.signal_frames import PowertrainFrames

PARAMS = load_parameters()
HELD = FaultReason.TEMPERATURE_HELD
LOSS = (12.0, 16.0)  # the temperature message is lost over this span [s]
SECONDS = 20.0


def _drives(signal_map: SignalMap) -> tuple[list, list]:
    """(tick time, frames) of the scripted drive with the temperature lost over LOSS, and of
    the oracle drive where it keeps coming with the value sent last before the loss."""
    temps_lost = MessageEncoder(signal_map.database, "TCU_Temperatures")
    temps_kept = MessageEncoder(signal_map.database, "TCU_Temperatures")
    lost, kept = [], []
    held = None
    for now, frames in drive_frames(SECONDS, signal_map=signal_map):
        a, b = [], []
        for msg in frames:
            if msg.arbitration_id != 0x3A0:
                a.append(msg)
                b.append(msg)
                continue
            atf = float(signal_map.database.decode_message(0x3A0, msg.data)["TCU_AtfTemperature"])
            in_loss = LOSS[0] <= msg.timestamp < LOSS[1]
            if not in_loss:
                held = atf
                a.append(_temps(temps_lost, msg.timestamp, atf))
            b.append(_temps(temps_kept, msg.timestamp, held if in_loss else atf))
        lost.append((now, a))
        kept.append((now, b))
    return lost, kept


def _temps(encoder: MessageEncoder, t: float, atf: float | None) -> can.Message:
    data = encoder.encode({"TCU_AtfTemperature": atf, "TCU_LinePressure": 6.5})
    return can.Message(timestamp=t, arbitration_id=0x3A0, data=data, is_extended_id=False)


def _run(model: str, drive: list, signal_map: SignalMap) -> list:
    tick = EstimatorTick(signal_map, Estimator(PARAMS, make_torque_model(model, params=PARAMS)))
    return [tick(frames, now).estimate for now, frames in drive]


@pytest.mark.parametrize("model", ["lut", "nn"])
def test_learned_model_holds_the_last_temperature_and_degrades(model: str) -> None:
    signal_map = SignalMap.default()
    lost, kept = _drives(signal_map)
    got, want = _run(model, lost, signal_map), _run(model, kept, signal_map)
    times = np.array([e.t for e in got])
    assert [e.load_torque for e in got] == [e.load_torque for e in want]
    assert [e.shaft_torque for e in got] == [e.shaft_torque for e in want]
    # The message times out 0.3 s after its last frame and needs 3 frames (0.3 s) to recover.
    flagged = np.array([bool(e.faults & HELD) for e in got])
    assert not flagged[times < LOSS[0] + 0.2].any()
    assert flagged[(times > LOSS[0] + 0.31) & (times < LOSS[1] + 0.2)].all()
    assert not flagged[times > LOSS[1] + 0.5].any()
    for g, w in zip(got, want, strict=True):
        # the same status, only DEGRADED for the held bit; never FAULT for the temperature
        assert g.faults & ~HELD == w.faults
        if g.faults & HELD and w.status == EstimatorStatus.OK:
            assert g.status == EstimatorStatus.DEGRADED
        else:
            assert g.status == w.status
    # inside the 30 s hold: no INPUT_TIMEOUT beyond the oracle's own (start-up)
    assert all(bool(g.faults & FaultReason.INPUT_TIMEOUT) == bool(w.faults
               & FaultReason.INPUT_TIMEOUT) for g, w in zip(got, want, strict=True))


def test_past_the_hold_time_input_timeout_joins_but_the_estimate_goes_on() -> None:
    signal_map = build_signal_map({"decoder": {"temperature_hold_s": 1.0}}, base_dir=None,
                                  source="hold 1 s")
    lost, kept = _drives(signal_map)
    got, want = _run("lut", lost, signal_map), _run("lut", kept, signal_map)
    assert [e.load_torque for e in got] == [e.load_torque for e in want]
    newest = []  # time of the newest temperature frame at each tick
    for _, frames in lost:
        stamps = [m.timestamp for m in frames if m.arbitration_id == 0x3A0]
        newest.append(stamps[-1] if stamps else newest[-1])
    for g, w, last_frame in zip(got, want, newest, strict=True):
        beyond = bool(g.faults & HELD) and g.t - last_frame > 1.0
        extra = HELD | (FaultReason.INPUT_TIMEOUT if beyond else FaultReason.NONE)
        assert g.faults & ~extra == w.faults & ~extra
        assert bool(g.faults & FaultReason.INPUT_TIMEOUT) == (
            beyond or bool(w.faults & FaultReason.INPUT_TIMEOUT))
        assert g.status != EstimatorStatus.FAULT or w.status == EstimatorStatus.FAULT
    assert any(e.faults & FaultReason.INPUT_TIMEOUT for e in got)


def test_static_model_does_not_take_the_temperature_at_all() -> None:
    signal_map = SignalMap.default()
    lost, kept = _drives(signal_map)
    assert _run("static", lost, signal_map) == _run("static", kept, signal_map)
    # and with no temperature frame ever, the static model still reaches OK
    none = [(now, [m for m in frames if m.arbitration_id != 0x3A0]) for now, frames in lost]
    alone = _run("static", none, signal_map)
    assert [e.status for e in alone] == [e.status for e in _run("static", kept, signal_map)]
    assert sum(e.status == EstimatorStatus.OK for e in alone) > 1000


def test_never_received_temperature_is_nothing_to_hold() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    for t, fid, data in frames.stream(0.5):
        if fid != 0x3A0:
            decoder.feed(t, fid, data)
    sample = decoder.sample(0.5)
    assert not sample.valid and sample.faults == FaultReason.INPUT_TIMEOUT
    static = InputDecoder(SignalMap.default(), uses_temperature=False)
    for t, fid, data in frames.stream(0.5, start=0.5):
        if fid != 0x3A0:
            static.feed(t, fid, data)
    assert static.sample(1.0).valid and static.sample(1.0).faults == FaultReason.NONE


@pytest.mark.parametrize("uses_temperature", [True, False])
def test_batch_sampler_holds_as_the_per_frame_decoder(uses_temperature: bool) -> None:
    signal_map = build_signal_map({"decoder": {"temperature_hold_s": 1.0}}, base_dir=None,
                                  source="hold 1 s")
    lost, _ = _drives(signal_map)
    decoder = InputDecoder(signal_map, uses_temperature=uses_temperature)
    rows, tick_times, samples = [], [], []
    for k, (now, frames) in enumerate(lost):
        for m in frames:
            decoder.feed(m.timestamp, m.arbitration_id, bytes(m.data))
            rows.append((m.timestamp, m.arbitration_id, bytes(m.data), k))
        samples.append(decoder.sample(now))
        tick_times.append(now)
    t = np.array([r[0] for r in rows])
    ids = np.array([r[1] for r in rows], dtype=np.int64)
    payloads = np.array([np.frombuffer(r[2], dtype=np.uint8) for r in rows])
    dlcs = np.full(len(rows), 8, dtype=np.int64)
    result = BatchDecoder(signal_map).decode(t, ids, payloads, dlcs)
    columns = BatchSampler(signal_map, uses_temperature=uses_temperature).columns(
        result, np.array([r[3] for r in rows]), np.array(tick_times))
    assert columns.faults == [int(s.faults) for s in samples]
    assert columns.valid == [s.valid for s in samples]
    assert columns.atf_temperature == [s.atf_temperature for s in samples]
    bits = {f & int(HELD | FaultReason.INPUT_TIMEOUT) for f in columns.faults}
    if uses_temperature:
        assert int(HELD) in bits and int(HELD | FaultReason.INPUT_TIMEOUT) in bits
    else:
        assert not any(f & HELD for f in columns.faults)
