"""A small fleet of real logs for the fleet tests: windows of two bench recordings, in several
folders and formats, plus damaged ones."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import can

from dls_can.logs.blf_columns import read_columns


def bench_recordings(folder: Path, seconds: float = 12.0) -> list[Path]:
    """Two in-process bench runs (grade step, upshift), recorded to BLF."""
    from virtual_bench.bench_runner import run_in_process
    from virtual_bench.scenario import Scenario

    paths = []
    for seed, name in enumerate(("grade-step", "upshift-1-2")):
        path = folder / f"{name}.blf"
        scenario = dataclasses.replace(Scenario.load(name), duration=seconds)
        run_in_process(scenario, seed=seed, record=[path])
        paths.append(path)
    return paths


def write_window(source: Path, target: Path, start_s: float, length_s: float) -> None:
    """The frames of ``source`` in [start, start + length) seconds from its first frame."""
    columns = read_columns(source)
    t0 = float(columns.timestamps[0])
    target.parent.mkdir(parents=True, exist_ok=True)
    writer = can.Logger(str(target))
    try:
        for t, fid, data, dlc in zip(columns.timestamps.tolist(), columns.ids.tolist(),
                                     columns.payloads, columns.dlcs.tolist(), strict=True):
            if start_s <= t - t0 < start_s + length_s:
                writer.on_message_received(can.Message(
                    timestamp=t, arbitration_id=fid, is_extended_id=fid > 0x7FF,
                    data=bytes(data[:dlc])))
    finally:
        writer.stop()


def make_fleet(folder: Path, sources: list[Path], count: int) -> list[Path]:
    """``count`` logs under ``folder``/carNN/, each a different window of a source; every
    seventh one is a candump ``.log``, the rest BLF."""
    paths = []
    for k in range(count):
        suffix = ".log" if k % 7 == 3 else ".blf"
        path = folder / f"car{k % 3}" / f"trip-{k:03d}{suffix}"
        write_window(sources[k % len(sources)], path, start_s=0.15 * (k // 2),
                     length_s=3.0 + 0.05 * k)
        paths.append(path)
    return paths


def damage(folder: Path, good: Path) -> tuple[Path, Path]:
    """A BLF cut in the middle of its data, and a file of garbage named .blf."""
    truncated = folder / "car9" / "truncated.blf"
    truncated.parent.mkdir(parents=True, exist_ok=True)
    data = good.read_bytes()
    truncated.write_bytes(data[: len(data) * 2 // 3])
    garbage = folder / "car9" / "garbage.blf"
    garbage.write_bytes(b"this is not a BLF file at all\n" * 40)
    return truncated, garbage
