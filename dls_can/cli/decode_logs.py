"""The work of ``dls-can decode`` (see :mod:`dls_can.cli.decode`): the logs through the batch
decoder into CSV or Parquet rows, with the counts per file.

Imported by the command only once every input file has passed its first-bytes look
(:func:`~dls_can.logs.log_formats.sniff_file`), so a file that is no log is refused without
loading numpy, python-can and cantools.
"""


from __future__ import annotations

import argparse
import contextlib
import csv
import io
import sys
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from dls_can.cli.signals import load_signal_map
from dls_can.core.output_files import atomic_open, atomic_path, write_json
from dls_can.errors import LogFormatError, MissingDependencyError, require_extra
from dls_can.logs.blf_columns import read_columns
from dls_can.logs.log_reader import LogColumns, time_order, widen
from dls_can.logs.stream import STDIN, stdin_chunks
from dls_can.signals.batch.decoder import REASONS, BatchDecoder, BatchResult
from dls_can.signals.cycle_times import with_measured_cycle_times
from dls_can.signals.signal_map import SignalMap, format_frame_id


def _columns(signal_map: SignalMap) -> list[str]:
    return [*signal_map.inputs, *signal_map.outputs]


def _unit(signal_map: SignalMap, name: str) -> str:
    binding = signal_map.inputs.get(name) or signal_map.outputs[name]
    return binding.si_unit


def write_rows(writer: Any, result: BatchResult, signal_map: SignalMap) -> int:
    """Write one CSV row per accepted frame of ``result``; returns the number of rows.

    Built column by column (``map`` and numpy fancy indexing, then one ``writerows``): the
    per-row and per-cell Python work was three quarters of decoding a BLF log."""
    names = _columns(signal_map)
    accepted = np.flatnonzero(result.accepted)
    position = np.full(result.reason.shape[0], -1, dtype=np.int64)
    position[accepted] = np.arange(accepted.size)
    columns: list[list[str]] = []
    for name in names:
        cells = np.full(accepted.size, "", dtype=object)
        rows = result.index.get(name)
        if rows is not None and rows.size:
            # repr: the shortest text that reads back as the same float ("nan" for NaN)
            cells[position[rows]] = list(map(repr, result.values[name].tolist()))
        columns.append(cells.tolist())
    specs = [*signal_map.input_messages.values(), signal_map.output_message]
    frame_ids = {spec.key: format_frame_id(spec.frame_id, spec.is_extended) for spec in specs}
    messages = {spec.key: spec.name for spec in specs}
    keys = result.keys[accepted].tolist()
    times = list(map("{:.6f}".format, result.timestamps[accepted].tolist()))
    writer.writerows(zip(times, map(frame_ids.__getitem__, keys),
                         map(messages.__getitem__, keys), *columns, strict=True))
    return int(accepted.size)


def csv_text(result: BatchResult, signal_map: SignalMap) -> tuple[str, int]:
    """The CSV lines :func:`write_rows` gives ``csv.writer`` (same cells, same quoting, CRLF),
    built as text; returns (text, number of rows).

    The rows of one message with the same signals present share every cell but the time and
    the values, so each such pattern is one ``%`` template: a tenth of the CSV writer's
    per-cell work, which was half the time of decoding a 1 MB BLF (issue 28's <= 1 s)."""
    names = _columns(signal_map)
    accepted = np.flatnonzero(result.accepted)
    if accepted.size == 0:
        return "", 0
    position = np.full(result.reason.shape[0], -1, dtype=np.int64)
    position[accepted] = np.arange(accepted.size)
    present = np.zeros((len(names), accepted.size), dtype=bool)
    cells: dict[int, np.ndarray] = {}  # column -> its text cells (where present)
    for c, name in enumerate(names):
        rows = result.index.get(name)
        if rows is None or not rows.size:
            continue
        column = np.empty(accepted.size, dtype=object)
        column[position[rows]] = list(map(repr, result.values[name].tolist()))
        present[c, position[rows]] = True
        cells[c] = column
    specs = {spec.key: spec for spec in [*signal_map.input_messages.values(),
                                         signal_map.output_message]}
    keys = result.keys[accepted]
    which, first = _patterns(keys, present)
    times = np.array(list(map("{:.6f}".format, result.timestamps[accepted].tolist())),
                     dtype=object)
    lines = np.empty(accepted.size, dtype=object)
    order = np.argsort(which, kind="stable")
    bounds = np.searchsorted(which[order], np.arange(first.size + 1))
    for p, row in enumerate(first.tolist()):
        spec = specs[int(keys[row])]
        columns = np.flatnonzero(present[:, row]).tolist()
        prefix = _csv_cells([format_frame_id(spec.frame_id, spec.is_extended), spec.name])
        template = "%s," + prefix.replace("%", "%%") + "".join(
            ",%s" if present[c, row] else "," for c in range(len(names))) + "\r\n"
        rows = order[bounds[p]:bounds[p + 1]]
        arguments = zip(times[rows].tolist(), *(cells[c][rows].tolist() for c in columns),
                        strict=True)
        lines[rows] = [template % args for args in arguments]
    return "".join(lines.tolist()), int(accepted.size)


def _patterns(keys: np.ndarray, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the number of its (message, signals present) pattern; and per pattern, its
    first row. Integer codes, not ``np.unique(axis=1)``, whose sort of rows is 10x slower."""
    code = np.unique(keys, return_inverse=True)[1].reshape(-1).astype(np.int64)
    for c in range(present.shape[0]):
        code = code * 2 + present[c]
        if c % 16 == 15:  # renumber densely before the codes could overflow
            code = np.unique(code, return_inverse=True)[1].reshape(-1).astype(np.int64)
    _, first, which = np.unique(code, return_index=True, return_inverse=True)
    return which.reshape(-1), first


def _csv_cells(cells: list[str]) -> str:
    """``cells`` joined as ``csv.writer`` writes them (quoted where they need it)."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="").writerow(cells)
    return buffer.getvalue()


class _Rows:
    """Rows kept for a Parquet file (written at the end; CSV rows are written as they come)."""

    def __init__(self, out: str | None) -> None:
        self.parquet = out is not None and out.lower().endswith(".parquet")
        self.rows: list[Sequence[Any]] = []
        if self.parquet:
            require_pyarrow(out)

    def writerows(self, rows: Iterable[Sequence[Any]]) -> None:  # the CSV's cells, collected
        self.rows.extend(rows)


def require_pyarrow(out: str | None) -> None:
    """MissingDependencyError naming ``--out`` and the extra when pyarrow is missing."""
    try:
        require_extra("parquet")
    except MissingDependencyError as exc:
        raise MissingDependencyError(f"--out {out}: {exc} (or write a .csv file, or to "
                                     "stdout)") from None


def write_parquet(path: str, header: list[str], rows: list[Sequence[Any]]) -> None:
    """The CSV's table as Parquet: timestamp float64, frame ID int64, message, SI floats."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: dict[str, Any] = {
        header[0]: pa.array([float(r[0]) for r in rows], pa.float64()),
        header[1]: pa.array([int(r[1], 16) for r in rows], pa.int64()),
        header[2]: pa.array([r[2] for r in rows], pa.string()),
    }
    for k, name in enumerate(header[3:], start=3):
        columns[name] = pa.array([None if r[k] == "" else float(r[k]) for r in rows],
                                 pa.float64())
    with atomic_path(path) as temporary:
        pq.write_table(pa.table(columns), temporary)


def _drop_head(result: BatchResult, count: int) -> BatchResult:
    """``result`` without its first ``count`` frames (the carried-over context)."""
    if count == 0:
        return result
    index, values = {}, {}
    for name, rows in result.index.items():
        keep = rows >= count
        index[name] = rows[keep] - count
        values[name] = result.values[name][keep]
    extended = None if result.extended is None else result.extended[count:]
    return BatchResult(result.timestamps[count:], result.ids[count:], result.reason[count:],
                       index, values, extended)


_NO_REFERENCE = {"crc", "dlc", "error_frame", "remote_frame", "unknown_id"}


def decode_chunks(make_decoder: Callable[[LogColumns], BatchDecoder],
                  chunks: Iterator[LogColumns]) -> Iterator[tuple[LogColumns, BatchResult]]:
    """Decode a log chunk by chunk with the verdicts of decoding it whole.

    A frame's verdict depends on its own content and on the previous CRC-good frame of its
    message (the counter reference and the gap for the timeout), so the last such frame of
    each ID is carried into the next chunk ahead of it, and its row dropped again. The decoder
    is made from the first chunk (cycle times measured from it where the DBC has none).
    """
    carry: dict[int, tuple[float, np.ndarray, int]] = {}  # frame key -> t, payload, DLC
    decoder: BatchDecoder | None = None
    for chunk in chunks:
        if decoder is None:
            decoder = make_decoder(chunk)
        keys = sorted(carry)
        head = len(keys)
        t = np.concatenate([[carry[k][0] for k in keys], chunk.timestamps])
        ids = np.concatenate([np.array(keys, dtype=np.int64) & 0x1FFFFFFF, chunk.ids])
        extended = np.concatenate([np.array(keys, dtype=np.int64) >= 0x80000000,
                                   chunk.extended_frames])
        width = max([chunk.payloads.shape[1], *(carry[k][1].size for k in keys)])  # FD: > 8
        carried = np.zeros((head, width), dtype=np.uint8)
        for row, key in enumerate(keys):
            carried[row, : carry[key][1].size] = carry[key][1]
        payloads = np.concatenate([carried, widen(chunk.payloads, width)])
        dlcs = np.concatenate([np.array([carry[k][2] for k in keys], dtype=np.int64),
                               chunk.dlcs])
        errors = np.concatenate([np.zeros(head, dtype=bool), chunk.error_frames])
        remotes = np.concatenate([np.zeros(head, dtype=bool), chunk.remote_frames])
        result = decoder.decode(t, ids, payloads, dlcs, error_frames=errors,
                                remote_frames=remotes, extended_frames=extended)
        carry.update(_references(result, t, payloads, dlcs, head))
        yield chunk, _drop_head(result, head)


def _references(result: BatchResult, t: np.ndarray, payloads: np.ndarray, dlcs: np.ndarray,
                head: int) -> dict[int, tuple[float, np.ndarray, int]]:
    """Per frame key, the last frame of this chunk (rows from ``head``) that the next frame of
    its message is checked against (counter, gap): t, payload, DLC."""
    codes = [REASONS.index(r) for r in _NO_REFERENCE]
    rows = head + np.flatnonzero(~np.isin(result.reason[head:], codes))
    keys = result.keys[rows]
    unique, last_reversed = np.unique(keys[::-1], return_index=True)
    last = rows[rows.size - 1 - last_reversed]
    return {int(key): (float(t[row]), payloads[row].copy(), int(dlcs[row]))
            for key, row in zip(unique.tolist(), last.tolist(), strict=True)}


def _log_chunks(log: str, fmt: str | None) -> Iterator[LogColumns]:
    """A file whole, in time order (as replay takes it); stdin as it comes, chunk by chunk."""
    if log == STDIN:
        yield from stdin_chunks(fmt or "candump")
        return
    columns = read_columns(log)  # BLF and MF4 straight into columns, the rest via python-can
    order, problem = time_order(columns.path, columns.timestamps)
    if order is not None:
        columns = columns.take(order)
    if problem is not None:
        print(f"warning: {problem}", file=sys.stderr)
    yield columns


def decode_logs(args: argparse.Namespace) -> int:
    """Decode every log, write the rows (and stats), then report the first damaged log."""
    signal_map = load_signal_map(args.config)
    for note in signal_map.notes:
        print(f"note: {note}", file=sys.stderr)
    totals: Counter[str] = Counter()
    frames = accepted = 0
    files: list[dict[str, Any]] = []
    failures: list[LogFormatError] = []
    header = ["timestamp[s]", "frame_id", "message"] + [
        f"{name}[{_unit(signal_map, name)}]" if _unit(signal_map, name) else name
        for name in _columns(signal_map)]
    sink = _Rows(args.out)
    with contextlib.ExitStack() as stack:
        if sink.parquet:
            writer: Any = sink
        else:
            handle = sys.stdout if args.out is None else stack.enter_context(
                atomic_open(args.out, "w", newline="", encoding="utf-8"))
            writer = csv.writer(handle)
            writer.writerow(header)
        for log in args.logs:
            log_frames = log_accepted = 0
            rejected: Counter[str] = Counter()
            error: LogFormatError | None = None

            def make(first: LogColumns, log: str = log) -> BatchDecoder:
                log_map, measured = with_measured_cycle_times(
                    signal_map, first.timestamps, first.keys, where=str(log), required=False)
                for note in measured:
                    print(f"note: {note}", file=sys.stderr)
                return BatchDecoder(log_map, include_outputs=True)

            for columns, result in decode_chunks(make, _log_chunks(log, args.format)):
                if sink.parquet:
                    count = write_rows(writer, result, signal_map)
                else:
                    text, count = csv_text(result, signal_map)
                    handle.write(text)
                if args.out is None:
                    sys.stdout.flush()
                rejected.update(result.rejected_counts())
                log_frames += len(columns)
                log_accepted += count
                error = columns.error or error
            frames += log_frames
            accepted += log_accepted
            totals.update(rejected)
            files.append({"path": str(log), "frames": log_frames, "accepted": log_accepted,
                          "rejected": dict(sorted(rejected.items())),
                          "error": None if error is None else str(error)})
            if error is not None:
                failures.append(error)
    if sink.parquet:
        assert args.out is not None
        write_parquet(args.out, header, sink.rows)
    if args.stats_json:
        stats = {"frames": frames, "accepted": accepted, "rejected": dict(sorted(totals.items())),
                 "files": files}
        write_json(args.stats_json, stats)
    if failures:
        more = f" (and {len(failures) - 1} more damaged log(s))" if len(failures) > 1 else ""
        raise LogFormatError(f"{failures[0]}{more}")
    return 0
