"""BatchSampler (replay's fast path) gives exactly the Samples of the per-frame InputDecoder, for
any mix of good, damaged, stale, missing and foreign frames and any tick times."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from signal_frames import SPEEDS, TEMPS, WHEELS, PowertrainFrames

from dls_can.batch_decoder import BatchDecoder
from dls_can.batch_sampler import BatchSampler
from dls_can.input_decoder import InputDecoder
from dls_can.sample import Sample

_KINDS = ("speeds", "wheels", "temps", "bad_crc", "repeat", "short", "foreign", "error", "skip")
_FRAMES = PowertrainFrames()
_MAP = _FRAMES.signal_map


def _stream(ops: list[tuple[str, float]]) -> list[tuple[float, int, bytes, bool]]:
    """(t, id, payload, is_error_frame) frames from a list of (kind, time step) operations."""
    frames = PowertrainFrames(_MAP)
    out: list[tuple[float, int, bytes, bool]] = []
    t = 0.0
    last = frames.speeds.encode(SPEEDS)
    for kind, dt in ops:
        t += dt
        if kind == "speeds":
            last = frames.speeds.encode(SPEEDS)
            out.append((t, 0x1A0, last, False))
        elif kind == "wheels":
            out.append((t, 0x1B0, frames.wheels.encode(WHEELS), False))
        elif kind == "temps":
            out.append((t, 0x3A0, frames.temps.encode(TEMPS), False))
        elif kind == "bad_crc":
            out.append((t, 0x1B0, bytes([frames.wheels.encode(WHEELS)[0] ^ 0x33])
                        + frames.wheels.encode(WHEELS)[1:], False))
        elif kind == "repeat":
            out.append((t, 0x1A0, last, False))
        elif kind == "short":
            out.append((t, 0x1A0, last[:5], False))
        elif kind == "foreign":
            out.append((t, 0x555, b"\x01\x02", False))
        elif kind == "error":
            out.append((t, 0x1A0, b"\0" * 8, True))
        # "skip": time passes, nothing is sent
    return out


def _per_frame(frames: list[tuple[float, int, bytes, bool]], ticks: list[float]) -> list[Sample]:
    decoder = InputDecoder(_MAP)
    samples = []
    j = 0
    for now in ticks:
        while j < len(frames) and frames[j][0] <= now:
            t, fid, data, error = frames[j]
            decoder.feed(t, fid, data, is_error_frame=error)
            j += 1
        samples.append(decoder.sample(now))
    return samples


def _batch(frames: list[tuple[float, int, bytes, bool]], ticks: list[float]) -> list[Sample]:
    n = len(frames)
    t = np.array([f[0] for f in frames], dtype=float)
    ids = np.array([f[1] for f in frames], dtype=np.int64)
    payloads = np.zeros((n, 8), dtype=np.uint8)
    for i, f in enumerate(frames):
        payloads[i, : len(f[2])] = np.frombuffer(f[2], dtype=np.uint8)
    dlcs = np.array([len(f[2]) for f in frames], dtype=np.int64)
    errors = np.array([f[3] for f in frames], dtype=bool)
    result = BatchDecoder(_MAP).decode(t, ids, payloads, dlcs, error_frames=errors)
    tick_times = np.array(ticks, dtype=float)
    frame_tick = np.searchsorted(tick_times, t, side="left")
    return BatchSampler(_MAP).samples(result, frame_tick, tick_times)


def _same(a: Sample, b: Sample) -> bool:
    for name in a.__slots__:  # type: ignore[attr-defined]
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y:
            return False
    return True


@settings(max_examples=60, deadline=None)
@given(
    ops=st.lists(st.tuples(st.sampled_from(_KINDS),
                           st.sampled_from([0.0, 0.001, 0.004, 0.01, 0.011, 0.03, 0.05, 0.2])),
                 min_size=1, max_size=150),
    tick_step=st.sampled_from([0.01, 0.007, 0.023]),
    offset=st.floats(0.0, 0.01),
)
def test_batch_sampler_equals_per_frame_decoder(ops, tick_step, offset) -> None:
    frames = _stream(ops)
    if not frames:
        return
    end = frames[-1][0] + 0.1
    ticks = [offset + k * tick_step for k in range(int(end / tick_step) + 1)]
    expected = _per_frame(frames, ticks)
    got = _batch(frames, ticks)
    assert len(got) == len(expected)
    for k, (a, b) in enumerate(zip(expected, got, strict=True)):
        assert _same(a, b), (k, a, b)


def test_steady_stream_becomes_valid() -> None:
    ops = [(kind, 0.0 if kind != "speeds" else 0.01)
           for _ in range(20) for kind in ("speeds", "wheels", "temps")]
    frames = _stream(ops)
    ticks = [0.005 + 0.01 * k for k in range(22)]
    got = _batch(frames, ticks)
    assert got[-1].valid and not got[0].valid
    assert all(_same(a, b) for a, b in zip(_per_frame(frames, ticks), got, strict=True))
