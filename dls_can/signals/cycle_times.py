"""Cycle times measured from a log, for input messages whose DBC has no ``GenMsgCycleTime``.

Real cars' DBCs rarely carry cycle times (none of opendbc's Opel or Hyundai files do), but a
recording shows them: the median interval between consecutive frames of one ID is the cycle
time, robust to a few lost or doubled frames. ``decode`` and ``replay`` use it (and say so);
the daemon, which has no log to look at, still needs it from the DBC or the config.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dls_can.errors import ConfigError
from dls_can.signals.signal_map import SignalMap

#: Fewest intervals a measured cycle time is based on.
MIN_INTERVALS = 3


def measure_cycle_time(timestamps: np.ndarray, ids: np.ndarray, frame_id: int) -> float | None:
    """Median interval [s] between consecutive frames of ``frame_id``; None if too few."""
    times = np.sort(timestamps[ids == frame_id])
    if times.size < MIN_INTERVALS + 1:
        return None
    intervals = np.diff(times)
    intervals = intervals[intervals > 0.0]
    if intervals.size < MIN_INTERVALS:
        return None
    return float(np.median(intervals))


def with_measured_cycle_times(signal_map: SignalMap, timestamps: np.ndarray, ids: np.ndarray,
                              *, where: str, required: bool) -> tuple[SignalMap, list[str]]:
    """The map with every missing input cycle time measured from the log, and notes saying so.

    ``ids`` are the frames' keys (``signal_map.frame_key``: a 29-bit ID carries its flag), so a
    29-bit frame with an input's number is not counted as that input.

    ``required``: a message that cannot be measured (fewer than 4 frames) is a ConfigError
    (replay needs its timeout); otherwise it keeps no cycle time (decode only decodes).
    """
    if not signal_map.missing_cycle_times():
        return signal_map, []
    notes = []
    messages = dict(signal_map.input_messages)
    for key, spec in signal_map.input_messages.items():
        if spec.cycle_time_s is not None:
            continue
        period = measure_cycle_time(timestamps, ids, spec.key)
        if period is None:
            if required:
                raise ConfigError(
                    f'{where}: message "{spec.name}" (0x{spec.frame_id:X}) has no cycle time in '
                    f"the DBC or config, and the log has too few of its frames to measure one: "
                    f"Expected at least {MIN_INTERVALS + 1}, but got "
                    f"{int(np.count_nonzero(ids == spec.key))} "
                    f"(set [messages.{spec.name}] cycle_time_ms)")
            notes.append(f'{where}: message "{spec.name}" (0x{spec.frame_id:X}): no cycle time '
                         f"in the DBC and too few frames to measure one")
            continue
        messages[key] = dataclasses.replace(spec, cycle_time_s=period,
                                                      cycle_source="log")
        notes.append(f'{where}: message "{spec.name}" (0x{spec.frame_id:X}): cycle time '
                     f"{period * 1000.0:.3f} ms measured from the log (median interval; the "
                     f"DBC has no GenMsgCycleTime)")
    return dataclasses.replace(signal_map, input_messages=messages), notes
