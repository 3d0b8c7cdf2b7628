"""Replay speed: one hour of 100 Hz bench traffic (about 2 M frames, BLF) through ``dls-can
replay``'s code path, against a straightforward per-frame python-can + cantools + estimator loop
over the same file, in the same run. Goals: at most 10 s, and at least 5x the straightforward loop.

The log is a bench recording (``virtual_bench.bench_runner.run_in_process`` of the 300 s real
trip: input frames, bench truth frames and the estimator's frames, about 610 frames/s) tiled to
the requested length, written to a fresh temporary directory (or ``--cache``).

Run: ``/tmp/venv/bin/python benchmarks/bench_replay.py [--minutes 60]``. Prints
figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from dls_can.blf_columns import read_columns
from dls_can.estimator import Estimator
from dls_can.log_reader import LogColumns
from dls_can.parameters import load_parameters
from dls_can.replay import replay_file
from dls_can.sample import Sample
from dls_can.signal_map import SignalMap
from dls_can.static_converter import StaticConverterModel

GOAL_SECONDS_PER_HOUR = 10.0
GOAL_RATIO = 5.0
TRIP_S = 300.0


def make_log(cache: Path, minutes: float) -> Path:
    """The tiled bench recording of ``minutes`` length, made afresh with the current estimator
    (so the first tile's recorded estimate frames are what this code computes)."""
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"bench-{minutes:g}min.blf"
    trip = cache / "real-trip-300s.blf"
    from virtual_bench.bench_runner import run_in_process
    from virtual_bench.scenario import Scenario

    print("simulating the 300 s real trip on the bench ...")
    run_in_process(Scenario.load("real-trip"), record=[trip])
    columns = read_columns(trip)
    if columns.error is not None:
        raise SystemExit(f"the bench recording is damaged: {columns.error}")
    tiles = math.ceil(minutes * 60.0 / TRIP_S)
    print(f"writing {tiles} x {len(columns)} frames to {path} ...")
    start = float(columns.timestamps[0])
    with can.BLFWriter(str(path)) as writer:
        for k in range(tiles):
            shift = k * TRIP_S
            for t, fid, data, dlc in zip(columns.timestamps.tolist(), columns.ids.tolist(),
                                         columns.payloads, columns.dlcs.tolist(), strict=True):
                if t - start + shift >= minutes * 60.0:
                    break
                writer.on_message_received(can.Message(
                    timestamp=t + shift, arbitration_id=fid, is_extended_id=fid > 0x7FF,
                    data=bytes(data[:dlc])))
    return path


def _recorded(columns: LogColumns) -> list[bytes]:
    rows = np.flatnonzero(columns.ids == SignalMap.default().output_message.frame_id)
    return [bytes(columns.payloads[i, : columns.dlcs[i]]) for i in rows.tolist()]


def straightforward_loop(path: Path) -> tuple[int, int, float]:
    """python-can reader, cantools decode per frame, estimator step per 10 ms tick."""
    signal_map = SignalMap.default()
    db = signal_map.database
    params = load_parameters()
    estimator = Estimator(params, StaticConverterModel(params.converter))
    by_signal = {b.signal: b for b in signal_map.inputs.values()}
    inputs = set(signal_map.input_frame_ids)
    latest: dict[str, float] = {}
    left, right = signal_map.vehicle.driven_wheels
    needed = {"engine_speed", "turbine_speed", "output_speed", left, right, "atf_temperature",
              "gear", "shift_active"}
    next_tick = None
    ticks = frames = 0
    last_torque = math.nan
    for msg in can.BLFReader(str(path)):
        frames += 1
        if next_tick is None:
            next_tick = msg.timestamp
        while msg.timestamp > next_tick:
            if needed.issubset(latest):
                sample = Sample(next_tick, latest["engine_speed"], latest["turbine_speed"],
                                latest["output_speed"], 0.5 * (latest[left] + latest[right]),
                                latest["atf_temperature"], int(latest["gear"]),
                                latest["shift_active"] != 0.0, latest.get("throttle", math.nan))
                last_torque = estimator.step(sample).load_torque
            ticks += 1
            next_tick += params.observer.dt
        if msg.arbitration_id not in inputs:
            continue
        decoded = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
        for name, value in decoded.items():
            binding = by_signal.get(name)
            if binding is None:
                continue
            if binding.gear_values is not None:
                latest[binding.logical] = float(binding.gear_values.get(int(value), 0))
            else:
                latest[binding.logical] = binding.conversion.to_si(float(value))
    return frames, ticks, last_torque


def main() -> None:
    """Build (or reuse) the log, time both, print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--cache", type=Path, default=None,
                        help="where to write the logs (default: a fresh temporary directory, "
                             "removed at the end; two runs never share files)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="dls-can-bench-replay-") as tmp:
        run(args, args.cache or Path(tmp))


def run(args: argparse.Namespace, cache: Path) -> None:
    """Make the log in ``cache``, time replay and the straightforward loop, print figures."""
    path = make_log(cache, args.minutes)
    size_mb = path.stat().st_size / 1e6

    t0 = time.perf_counter()
    columns = read_columns(path)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = replay_file(path)
    t_replay = time.perf_counter() - t0
    frames = result.frames
    print(f"log: {path} ({size_mb:.1f} MB), {frames:,} frames, {args.minutes:g} min, "
          f"{result.ticks:,} ticks ({result.tick_source})")
    print(f"replay (dls_can.replay.replay_file): {t_replay:.2f} s = "
          f"{frames / t_replay / 1e6:.2f} M frames/s; reading the BLF into columns alone "
          f"{t_read:.2f} s")
    first_tile = min(result.ticks, round(TRIP_S / 0.01))
    same = sum(a == b for a, b in zip(result.payloads[:first_tile], _recorded(columns),
                                      strict=False))
    print(f"  estimate frames equal to the recorded ones: {same:,} of the first tile's "
          f"{first_tile:,} (later tiles restart the trip with the estimator running on, so "
          f"they differ: {result.matching_frames:,} of {result.recorded_frames:,} in all)")
    if result.accuracy:
        print(f"  accuracy vs truth frames: rms {result.accuracy['tl_rms_error_nm']:.1f} N m")
    per_hour = t_replay * 60.0 / args.minutes
    print(f"  per hour of traffic: {per_hour:.2f} s (goal <= {GOAL_SECONDS_PER_HOUR:g} s)")
    t0 = time.perf_counter()
    base_frames, base_ticks, _ = straightforward_loop(path)
    t_base = time.perf_counter() - t0
    assert base_frames == len(columns)
    print(f"straightforward loop (python-can BLFReader + cantools decode_message + "
          f"Estimator.step): {t_base:.2f} s = {base_frames / t_base / 1e6:.2f} M frames/s, "
          f"{base_ticks:,} ticks")
    print(f"ratio: replay is {t_base / t_replay:.1f}x faster (goal >= {GOAL_RATIO:g}x)")
    status = np.bincount(result.columns["status"], minlength=4).tolist()
    print(f"replay status ticks INIT/OK/DEGRADED/FAULT: {status}")


if __name__ == "__main__":
    main()
