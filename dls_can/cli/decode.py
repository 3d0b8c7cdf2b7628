"""``dls-can decode``: decode recorded CAN logs through the signal layer into CSV.

One row per accepted frame (the input messages and the estimate frame): timestamp [s], frame
ID, message, and the logical signals that frame carries, in SI units (empty where the frame does
not carry a signal, ``nan`` where an optional or output signal was "not available" or out of
range); frame IDs as ``0x1A0`` (11-bit) or ``0x000001A0`` (29-bit). ``--stats-json`` writes
``frames``, ``accepted`` and ``rejected`` (counts by reason) in total and per file. Frames are
decoded in time order, as replay takes them (a log out of order gets a warning); a frame with a
NaN or infinite timestamp is rejected (``bad_timestamp``). A damaged log is decoded up to the
damage, the CSV and stats are still written, and the command fails naming the file and
position.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from dls_can.cli.signals import load_signal_map
from dls_can.core.output_files import atomic_open, check_outputs, write_json
from dls_can.errors import LogFormatError
from dls_can.logs.log_reader import read_log_columns, time_order
from dls_can.signals.batch.decoder import BatchDecoder, BatchResult
from dls_can.signals.cycle_times import with_measured_cycle_times
from dls_can.signals.signal_map import SignalMap, format_frame_id


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``decode`` subcommand."""
    parser = subparsers.add_parser(
        "decode", help="decode CAN logs to CSV", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help="python-can log files (.blf, .asc, .log, .csv, .trc)")
    parser.add_argument("--config", metavar="F", help="signal-map TOML (default: powertrain.dbc)")
    parser.add_argument("--out", metavar="F.csv", required=True, help="CSV file to write")
    parser.add_argument("--stats-json", metavar="F", help="write frame/accept/reject counts here")
    parser.set_defaults(func=run)


def _columns(signal_map: SignalMap) -> list[str]:
    return [*signal_map.inputs, *signal_map.outputs]


def _unit(signal_map: SignalMap, name: str) -> str:
    binding = signal_map.inputs.get(name) or signal_map.outputs[name]
    return binding.si_unit


def write_rows(writer: Any, result: BatchResult, signal_map: SignalMap) -> int:
    """Write one CSV row per accepted frame of ``result``; returns the number of rows."""
    names = _columns(signal_map)
    accepted = np.flatnonzero(result.accepted)
    position = np.full(result.reason.shape[0], -1, dtype=np.int64)
    position[accepted] = np.arange(accepted.size)
    cells = np.full((accepted.size, len(names)), "", dtype=object)
    for column, name in enumerate(names):
        rows = result.index.get(name)
        if rows is None or rows.size == 0:
            continue
        cells[position[rows], column] = [repr(float(v)) if v == v else "nan"
                                         for v in result.values[name].tolist()]
    specs = [*signal_map.input_messages.values(), signal_map.output_message]
    labels = {spec.key: (format_frame_id(spec.frame_id, spec.is_extended), spec.name)
              for spec in specs}
    times = result.timestamps[accepted].tolist()
    keys = result.keys[accepted].tolist()
    for k, (t, key) in enumerate(zip(times, keys, strict=True)):
        writer.writerow([f"{t:.6f}", *labels[key], *cells[k]])
    return int(accepted.size)


def run(args: argparse.Namespace) -> int:
    """Decode every log, write the CSV (and stats), then report the first damaged log."""
    inputs = [*args.logs, *([args.config] if args.config else [])]
    check_outputs({"--out": args.out, "--stats-json": args.stats_json}, inputs)
    signal_map = load_signal_map(args.config)
    for note in signal_map.notes:
        print(f"note: {note}", file=sys.stderr)
    decoder = BatchDecoder(signal_map, include_outputs=True)
    out = Path(args.out)
    totals: Counter[str] = Counter()
    frames = accepted = 0
    files: list[dict[str, Any]] = []
    failures: list[LogFormatError] = []
    header = ["timestamp[s]", "frame_id", "message"] + [
        f"{name}[{_unit(signal_map, name)}]" if _unit(signal_map, name) else name
        for name in _columns(signal_map)]
    with atomic_open(out, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for log in args.logs:
            columns = read_log_columns(log)
            order, problem = time_order(columns.path, columns.timestamps)
            if order is not None:  # as replay: frames in time order, the decoders' premise
                columns = columns.take(order)
            if problem is not None:
                print(f"warning: {problem}", file=sys.stderr)
            log_map, measured = with_measured_cycle_times(
                signal_map, columns.timestamps, columns.keys, where=str(log), required=False)
            for note in measured:
                print(f"note: {note}", file=sys.stderr)
            log_decoder = (decoder if log_map is signal_map
                           else BatchDecoder(log_map, include_outputs=True))
            result = log_decoder.decode(columns.timestamps, columns.ids, columns.payloads,
                                        columns.dlcs, error_frames=columns.error_frames,
                                        remote_frames=columns.remote_frames,
                                        extended_frames=columns.extended_frames)
            count = write_rows(writer, result, signal_map)
            rejected = result.rejected_counts()
            frames += len(columns)
            accepted += count
            totals.update(rejected)
            files.append({"path": str(log), "frames": len(columns), "accepted": count,
                          "rejected": dict(sorted(rejected.items())),
                          "error": None if columns.error is None else str(columns.error)})
            if columns.error is not None:
                failures.append(columns.error)
    if args.stats_json:
        stats = {"frames": frames, "accepted": accepted, "rejected": dict(sorted(totals.items())),
                 "files": files}
        write_json(args.stats_json, stats)
    if failures:
        more = f" (and {len(failures) - 1} more damaged log(s))" if len(failures) > 1 else ""
        raise LogFormatError(f"{failures[0]}{more}")
    return 0
