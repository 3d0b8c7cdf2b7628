"""Decode and encode speed of the signal layer, beside cantools on the same frames, same run.

Prints per-frame decode (InputDecoder.feed: DLC, CRC, counter, SNA/range checks, SI values) and
per-frame encode (OutputEncoder.encode with counter and CRC) in microseconds, and BatchDecoder
throughput in frames/s, each with cantools' ``decode_message`` / ``encode_message`` on the same
frames as the baseline and the ratio. Goal: batch decode >= 10 M frames/s. Last, the estimate
frames of one hour of ticks (``--ticks``) through BatchOutputEncoder beside OutputEncoder.encode
tick by tick (replay's encode cost). Goal: batch encode < 0.2 us a frame.

    python benchmarks/bench_decode.py [--frames 1000000] [--repeat 5] [--ticks 360000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# the test helpers are the package ``tests.helpers`` at the repository root
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dls_can.core.sample import Estimate  # noqa: E402
from dls_can.core.status import EstimatorStatus, FaultReason  # noqa: E402
from dls_can.signals.batch.decoder import BatchDecoder  # noqa: E402
from dls_can.signals.batch.encoder import BatchOutputEncoder  # noqa: E402
from dls_can.signals.input_decoder import InputDecoder  # noqa: E402
from dls_can.signals.output_encoder import OutputEncoder  # noqa: E402
from dls_can.signals.signal_map import SignalMap  # noqa: E402
from tests.helpers.signal_frames import PowertrainFrames  # noqa: E402


def _best(function, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    """Run the measurements and print them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000, help="frames for batch decode")
    parser.add_argument("--per-frame", type=int, default=20_000, help="frames for per-frame runs")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--ticks", type=int, default=360_000, help="estimate frames, batch encode")
    args = parser.parse_args()

    frames = PowertrainFrames()
    signal_map = frames.signal_map
    db = signal_map.database
    seconds = args.frames / 210 + 1.0  # 210 input frames per second
    stream = []
    for item in frames.stream(seconds):
        stream.append(item)
        if len(stream) >= args.frames:
            break
    n = len(stream)
    times = np.array([s[0] for s in stream])
    ids = np.array([s[1] for s in stream], dtype=np.int64)
    payloads = np.frombuffer(b"".join(s[2] for s in stream), dtype=np.uint8).reshape(n, 8)
    dlcs = np.full(n, 8, dtype=np.int64)
    few = stream[: args.per_frame]

    def cantools_decode() -> None:
        decode = db.decode_message
        for _, fid, data in few:
            decode(fid, data, decode_choices=False)

    def our_decode() -> None:
        decoder = InputDecoder(signal_map)
        feed = decoder.feed
        for t, fid, data in few:
            feed(t, fid, data)
        assert decoder.accepted == len(few), decoder.rejected

    t_cantools = _best(cantools_decode, args.repeat) / len(few) * 1e6
    t_ours = _best(our_decode, args.repeat) / len(few) * 1e6
    print(f"per-frame decode: dls-can InputDecoder.feed {t_ours:.2f} us/frame (with CRC, counter, "
          f"range, SI); cantools decode_message {t_cantools:.2f} us/frame; "
          f"ratio cantools/dls-can {t_cantools / t_ours:.2f}")

    encoder = OutputEncoder(signal_map)
    estimate = Estimate(1.0, 123.4, -456.7, 88.0, 100.0, 30.0, 5.0, EstimatorStatus.OK,
                        FaultReason.NONE)
    count = args.per_frame
    message = db.get_message_by_name("DLS_Estimate")
    values = {"DLS_Estimate_Crc": 0, "DLS_Estimate_Counter": 3, "DLS_Status": 1,
              "DLS_FaultReason": 0, "DLS_LoadTorque": 123.4, "DLS_ShaftTorque": -456.7,
              "DLS_TurbineTorque": 88}

    def our_encode() -> None:
        for _ in range(count):
            encoder.encode(estimate)

    def cantools_encode(strict: bool) -> None:
        for _ in range(count):
            message.encode(values, strict=strict)

    e_ours = _best(our_encode, args.repeat) / count * 1e6
    e_strict = _best(lambda: cantools_encode(True), args.repeat) / count * 1e6
    e_loose = _best(lambda: cantools_encode(False), args.repeat) / count * 1e6
    print(f"per-frame encode: dls-can OutputEncoder.encode {e_ours:.2f} us/frame (with counter "
          f"and CRC); cantools encode_message strict {e_strict:.2f} us, non-strict {e_loose:.2f} "
          f"us (no E2E); ratio cantools-non-strict/dls-can {e_loose / e_ours:.2f}")

    batch = BatchDecoder(signal_map)
    result = batch.decode(times, ids, payloads, dlcs)
    assert int(result.accepted.sum()) == n
    runs = [_best(lambda: batch.decode(times, ids, payloads, dlcs), 1) for _ in range(args.repeat)]
    rate = n / min(runs)
    cantools_rate = 1e6 / t_cantools
    print(f"batch decode: dls-can BatchDecoder {rate / 1e6:.2f} M frames/s over {n} frames "
          f"(best of {args.repeat}, median {n / statistics.median(runs) / 1e6:.2f} M/s); cantools "
          f"decode_message {cantools_rate / 1e6:.3f} M frames/s; ratio {rate / cantools_rate:.1f}x"
          f"; goal >= 10 M frames/s: {'met' if rate >= 10e6 else 'NOT met'}")
    batch_encode(signal_map, args.ticks, args.repeat)


def batch_encode(signal_map: SignalMap, ticks: int, repeat: int) -> None:
    """Estimate frames of ``ticks`` ticks: per-frame OutputEncoder.encode vs BatchOutputEncoder."""
    rng = np.random.default_rng(0)
    load = rng.normal(0.0, 300.0, ticks)
    shaft = rng.normal(0.0, 800.0, ticks)
    turbine = rng.uniform(-50.0, 250.0, ticks)
    load[::97] = np.nan  # a few "not available"
    status = rng.integers(0, 4, ticks)
    faults = rng.integers(0, 256, ticks)
    per_frame = OutputEncoder(signal_map)
    estimates = [Estimate(0.0, tl, ts, tt, 0.0, 0.0, 0.0, EstimatorStatus(st), FaultReason(fr))
                 for tl, ts, tt, st, fr in zip(load.tolist(), shaft.tolist(), turbine.tolist(),
                                               status.tolist(), faults.tolist(), strict=True)]

    def encode_each() -> list[bytes]:
        encode = per_frame.encode
        return [encode(estimate)[1] for estimate in estimates]

    batch = BatchOutputEncoder(OutputEncoder(signal_map))

    def encode_all() -> list[bytes]:
        return batch.encode(load, shaft, turbine, status, faults)

    per_frame.message_encoder.counter = batch.encoder.message_encoder.counter = 0
    assert encode_each() == encode_all(), "batch and per-frame payloads differ"
    t_each = _best(encode_each, repeat) / ticks * 1e6
    t_all = _best(encode_all, repeat) / ticks * 1e6
    print(f"estimate frames, {ticks} ticks: dls-can OutputEncoder.encode per tick {t_each:.3f} "
          f"us/frame; BatchOutputEncoder {t_all:.3f} us/frame (payloads equal); ratio "
          f"{t_each / t_all:.1f}x; goal < 0.2 us/frame: {'met' if t_all < 0.2 else 'NOT met'}")


if __name__ == "__main__":
    main()
