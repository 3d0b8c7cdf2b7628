"""Fuzz (slow lane): a million random frames through both decoders and the estimator (issue 12).

Frames of random IDs (the inputs' own, the estimate frame's and any 11- or 29-bit one, each with
a random extended flag), DLC 0-64, random payloads (half of the input-ID ones with a right CRC
and a running alive counter, so they reach the signal checks), 2 % error and 2 % remote frames,
and timestamps that are NaN, infinite or step backwards now and then. The running estimator
gets 1.5 s of clean driving before each 100,000 random frames, so it reaches OK and then meets
the garbage from a converged state.

Contract: nothing raises; every frame is counted once, accepted or under one reject reason;
the batch decoder (replay's) gives every frame the per-frame decoder's verdict (a second
implementation as the oracle); every tick's estimate is finite and its frame decodes with
cantools to finite values; the inputs are not changed. The estimator alone is then fed a
million random samples (NaN, inf, huge, negative speeds, any gear, any flag): its outputs stay
finite.
"""

from __future__ import annotations

import inspect
import math
import time

import can
import numpy as np
import pytest

from dls_can.core.parameters import load_parameters
from dls_can.core.status import ALL_FAULT_BITS, EstimatorStatus
from dls_can.estimation.estimator import Estimator
from dls_can.runtime.tick import EstimatorTick
from dls_can.signals.batch.decoder import REASONS, BatchDecoder
from dls_can.signals.output_encoder import MessageEncoder
from dls_can.signals.signal_map import SignalMap
from dls_can.torque.registry import make_torque_model
from tests.helpers.signal_frames import PowertrainFrames

pytestmark = pytest.mark.slow

FRAMES = 1_000_000
CHUNK = 100_000
SAMPLES = 1_000_000
PARAMS = load_parameters()
MAP = SignalMap.default()
_DECODE_FLAGS = set(inspect.signature(BatchDecoder.decode).parameters)


def _chunk(rng: np.random.Generator, n: int, t0: float,
           encoders: dict[int, MessageEncoder]) -> list[can.Message]:
    """``n`` random frames starting near ``t0`` (see module doc)."""
    inputs = sorted({spec.frame_id for spec in MAP.input_messages.values()})
    known = np.array([*inputs, MAP.output_message.frame_id])
    kind = rng.random(n)
    ids = np.where(kind < 0.45, rng.choice(known, n),
                   np.where(kind < 0.75, rng.integers(0, 0x800, n), rng.integers(0, 1 << 29, n)))
    extended = np.where(ids > 0x7FF, True, rng.random(n) < 0.1)
    lengths = np.where(rng.random(n) < 0.6, 8, rng.integers(0, 65, n))
    error = rng.random(n) < 0.02
    remote = ~error & (rng.random(n) < 0.02)
    steps = rng.exponential(0.0005, n)
    steps[rng.random(n) < 0.001] *= -50.0  # the clock steps back now and then
    t = t0 + np.cumsum(steps)
    odd = rng.random(n)
    t = np.where(odd < 0.005, np.nan, np.where(odd < 0.0075, np.inf,
                                                np.where(odd < 0.01, -np.inf, t)))
    payload = rng.integers(0, 256, (n, 64), dtype=np.uint8)
    good_e2e = rng.random(n) < 0.5
    frames = []
    for i in range(n):
        fid = int(ids[i])
        data = payload[i, : lengths[i]].tobytes()
        encoder = encoders.get(fid)
        if encoder is not None and good_e2e[i] and len(data) == 8 and not extended[i]:
            e2e = encoder.e2e
            assert e2e is not None
            buffer = bytearray(data)
            e2e.fill(buffer, encoder.counter)
            encoder.counter = (encoder.counter + 1) % 16
            data = bytes(buffer)
        frames.append(can.Message(timestamp=float(t[i]), arbitration_id=fid,
                                  is_extended_id=bool(extended[i]), data=data,
                                  is_error_frame=bool(error[i]), is_remote_frame=bool(remote[i]),
                                  check=False))
    return frames


def _batch(frames: list[can.Message]) -> np.ndarray:
    """The batch decoder's reason code of every frame."""
    n = len(frames)
    payloads = np.zeros((n, 8), dtype=np.uint8)
    for i, m in enumerate(frames):
        head = bytes(m.data[:8])
        payloads[i, : len(head)] = np.frombuffer(head, dtype=np.uint8)
    columns = {
        "timestamps": np.array([m.timestamp for m in frames]),
        "ids": np.array([m.arbitration_id for m in frames], dtype=np.int64),
        "payloads": payloads,
        "dlcs": np.array([len(m.data) for m in frames], dtype=np.int64),
    }
    flags = {"error_frames": np.array([m.is_error_frame for m in frames]),
             "remote_frames": np.array([m.is_remote_frame for m in frames]),
             "extended_frames": np.array([m.is_extended_id for m in frames])}
    copies = {k: v.copy() for k, v in (columns | flags).items()}
    result = BatchDecoder(MAP).decode(*columns.values(),
                                      **{k: v for k, v in flags.items() if k in _DECODE_FLAGS})
    for k, v in (columns | flags).items():  # the inputs are not changed
        assert np.array_equal(v, copies[k], equal_nan=v.dtype.kind == "f"), k
    return result.reason


def test_a_million_random_frames_through_both_decoders_and_the_estimator() -> None:
    rng = np.random.default_rng(12)
    encoders = {spec.frame_id: MessageEncoder(MAP.database, spec.name)
                for spec in MAP.input_messages.values()}
    tick = EstimatorTick(MAP, Estimator(PARAMS, make_torque_model("lut", params=PARAMS)))
    db = MAP.database
    statuses: set[EstimatorStatus] = set()
    fed = ticks = clean_fed = 0
    started = time.perf_counter()
    now = 0.0
    while fed < FRAMES:
        frames = _chunk(rng, CHUNK, now, encoders)
        snapshot = [(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in frames]
        reasons = _batch(frames)
        # the per-frame decoder, fresh for the chunk as the batch decoder is
        single = EstimatorTick(MAP, Estimator(PARAMS, make_torque_model("static", params=PARAMS)))
        verdicts = np.array([single.receive(m) for m in frames])
        assert np.array_equal(verdicts, reasons == 0)
        counts = np.bincount(reasons.astype(np.int64), minlength=len(REASONS))
        assert dict(single.decoder.rejected) == {REASONS[c]: int(k)
                                                 for c, k in enumerate(counts) if c and k}
        assert single.decoder.frames == len(frames)
        # the running estimator: 1.5 s of clean driving (so it reaches OK and the observer's
        # paths run), then the random frames in arrival order; a tick every 10 ms of frame time
        clean = [can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False)
                 for t, fid, data in PowertrainFrames(MAP).stream(1.5, start=now + 0.01)]
        clean_fed += len(clean)
        for m in [*clean, *frames]:
            tick.receive(m)
            if math.isfinite(m.timestamp) and m.timestamp >= now + 0.01:
                now = m.timestamp
                result = tick.step(now)
                e = result.estimate
                assert math.isfinite(e.load_torque) and math.isfinite(e.shaft_torque)
                assert 0 <= int(e.faults) <= ALL_FAULT_BITS
                values = db.decode_message(result.frame_id, result.payload, decode_choices=False)
                assert all(math.isfinite(float(v)) for v in values.values())
                statuses.add(e.status)
                ticks += 1
        assert snapshot == [(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in frames]
        fed += len(frames)
    assert tick.decoder.frames == fed + clean_fed
    assert sum(tick.decoder.rejected.values()) > 0.5 * fed
    assert ticks > 1000 and tick.decoder.accepted > 10_000  # the signal checks were reached
    assert {EstimatorStatus.OK, EstimatorStatus.FAULT} <= statuses
    print(f"{fed:,} frames, {ticks:,} ticks, statuses {sorted(s.name for s in statuses)}, "
          f"rejected {dict(tick.decoder.rejected)}, {time.perf_counter() - started:.1f} s")


def _random_samples(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Columns of plausible driving mixed with garbage (NaN, inf, huge, negative)."""
    def speed(typical: float) -> np.ndarray:
        x = typical * (1.0 + 0.3 * rng.standard_normal(n))
        odd = rng.random(n)
        garbage = rng.choice([np.nan, np.inf, -np.inf, 1e300, -1e300, 1e5, -50.0, 0.0], n)
        return np.where(odd < 0.05, garbage, x)
    gear = np.where(rng.random(n) < 0.9, rng.integers(1, 5, n), rng.integers(-3, 12, n))
    return [speed(220.0), speed(200.0), speed(120.0), speed(36.0), speed(70.0), gear,
            rng.random(n) < 0.05, rng.random(n) < 0.97,
            np.where(rng.random(n) < 0.9, 0, rng.integers(0, 1 << 12, n))]


@pytest.mark.parametrize("model", ["static", "lut"])
def test_a_million_random_samples_keep_the_estimator_finite(model: str) -> None:
    rng = np.random.default_rng(13)
    estimator = Estimator(PARAMS, make_torque_model(model, params=PARAMS))
    step = estimator.step_values
    done = 0
    while done < SAMPLES // 2:
        cols = _random_samples(rng, 100_000)
        for we, wt, wcr, ww, atf, gear, shift, valid, faults in zip(
                *(c.tolist() for c in cols), strict=True):
            out = step(we, wt, wcr, ww, atf, gear, shift, valid, faults)
            assert all(math.isfinite(v) for v in out[:6]), (out, we, wt, wcr, ww, atf, gear)
            assert out[6] in (0, 1, 2, 3)
        done += 100_000
