"""One message's health over a whole log at once: what :class:`MessageHealth` says at each tick.

:class:`~dls_can.signals.message_health.MessageHealth` is sequential (timeouts, a leaky error bucket
and a recovery hysteresis), but almost all of its work is trivial: between *exceptional* events a
good frame only does ``good_streak += 1``, ``errors = max(errors - 1, 0)`` and turns the message
valid once ``good_streak >= recovery_frames``; a query only answers. The exceptional events are
known before the state is:

- a rejected frame (it resets the streak and fills the error bucket);
- a good frame more than ``timeout_s`` after the previous good one (it times the message out);
- the first query more than ``timeout_s`` after the newest good frame (it may time the message
  out; later queries before the next good frame find it invalid already and change nothing).

:func:`advance_health` loops in Python over those events only, calling the very same
``good`` / ``bad`` / ``is_valid`` methods on them, and advances the state across each run of
ordinary good frames in closed form (after ``j`` of them: streak + j, errors - j floored at 0,
valid if it was or ``j >= 1`` and the streak reached ``recovery_frames``). The answers of the
ordinary queries in a run follow from the run's starting state with numpy. Timeouts use the same
expressions on the same float64 values as ``MessageHealth`` (``timestamp - last > timeout_s``,
``now - last_good > timeout_s``), so the result is exactly that of driving the object event by
event; a property test holds it to that.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dls_can.errors import DlsCanError
from dls_can.signals.batch.decoder import REASONS
from dls_can.signals.message_health import CAUSE_FAULT, MessageHealth

#: ``MessageHealth.cause`` values by code in :attr:`HealthTrace.cause` (0: None, i.e. valid).
CAUSES: tuple[str | None, ...] = (None, *CAUSE_FAULT)
_CAUSE_CODE = {cause: code for code, cause in enumerate(CAUSES)}

_BAD, _GAP_GOOD, _STALE_QUERY = 0, 1, 2  # kinds of exceptional event


@dataclass(frozen=True, slots=True)
class HealthTrace:
    """``is_valid(now)`` and the ``cause`` after it at each query of :func:`advance_health`."""

    valid: np.ndarray  # bool per query
    cause: np.ndarray  # int8 code per query, index into CAUSES (0 while valid)


def _check_inputs(timestamps: np.ndarray, reasons: np.ndarray, frame_query: np.ndarray) -> None:
    """Raise a clear error when the frame columns disagree or are out of order."""
    if not timestamps.shape == reasons.shape == frame_query.shape or timestamps.ndim != 1:
        raise DlsCanError(f"Expected frame timestamps, reasons and query indices of one length, "
                          f"but got shapes {timestamps.shape}, {reasons.shape} and "
                          f"{frame_query.shape}")
    if frame_query.size > 1:
        step = np.diff(frame_query)
        if np.any(step < 0):
            at = int(np.flatnonzero(step < 0)[0]) + 1
            raise DlsCanError(f"Expected non-decreasing frame query indices, but frame {at} has "
                              f"{int(frame_query[at])} after {int(frame_query[at - 1])}")


def advance_health(health: MessageHealth, timestamps: np.ndarray, reasons: np.ndarray,
                   frame_query: np.ndarray, query_times: np.ndarray, *,
                   reason_names: Sequence[str] = REASONS) -> HealthTrace:
    """Feed one message's frames and queries to ``health``; its answer at every query.

    Frame ``i`` (at ``timestamps[i]``, reason code ``reasons[i]``: 0 good, else
    ``reason_names[code]`` is passed to ``bad``) is fed before query ``frame_query[i]``, i.e. after
    the queries ``k < frame_query[i]``; frames with ``frame_query[i] >= len(query_times)`` come
    after the last query. ``frame_query`` must be non-decreasing. The result equals calling
    ``good``/``bad`` per frame and ``is_valid(query_times[k])`` per query in that order, and
    ``health`` is left in the state that loop would leave it in (counts, last reason, cause).
    """
    timestamps = np.asarray(timestamps, dtype=np.float64)
    reasons = np.asarray(reasons)
    frame_query = np.asarray(frame_query, dtype=np.int64)
    query_times = np.asarray(query_times, dtype=np.float64)
    _check_inputs(timestamps, reasons, frame_query)
    n_queries = int(query_times.size)
    timeout = health.timeout_s
    recovery = health.recovery_frames

    good = reasons == 0
    good_rows = np.flatnonzero(good)
    good_t = timestamps[good_rows]
    goods_before = np.zeros(timestamps.size + 1, dtype=np.int64)  # goods among frames [0, i)
    np.cumsum(good, out=goods_before[1:])
    frames_before_query = count_at_most(frame_query, n_queries)
    goods_at_query = goods_before[frames_before_query]

    # Good frames that time the message out: more than timeout_s after the previous good one.
    previous = np.empty_like(good_t)
    previous[1:] = good_t[:-1]
    gap = np.zeros(good_t.size, dtype=bool)
    gap[1:] = good_t[1:] - previous[1:] > timeout
    first_last = health.last_good
    if good_t.size and first_last is not None:
        gap[0] = bool(good_t[0] - first_last > timeout)

    # Queries more than timeout_s after the newest good frame; only the first of each such
    # stretch can change anything (the message is invalid after it until the next good frame).
    newest = good_t[np.maximum(goods_at_query - 1, 0)] if good_t.size else np.zeros(n_queries)
    has_good = goods_at_query > 0
    stale = has_good & (query_times - newest > timeout)
    if first_last is not None:
        before_any = ~has_good
        stale[before_any] = query_times[before_any] - first_last > timeout
    stale_rows = np.flatnonzero(stale)
    if stale_rows.size:
        counts = goods_at_query[stale_rows]
        first = np.ones(stale_rows.size, dtype=bool)
        first[1:] = counts[1:] != counts[:-1]
        stale_rows = stale_rows[first]

    # Every exceptional event with its place in the merged frame/query sequence.
    frame_rows = np.concatenate([np.flatnonzero(~good), good_rows[gap]])
    frame_place = frame_rows + np.minimum(frame_query[frame_rows], n_queries)
    query_place = stale_rows + frames_before_query[stale_rows]
    place = np.concatenate([frame_place, query_place])
    order = np.argsort(place, kind="stable")
    place = place[order]
    kind = np.concatenate([np.where(good[frame_rows], _GAP_GOOD, _BAD),
                           np.full(stale_rows.size, _STALE_QUERY)])[order]
    when = np.concatenate([timestamps[frame_rows], query_times[stale_rows]])[order]
    code = np.concatenate([reasons[frame_rows], np.zeros(stale_rows.size, reasons.dtype)])[order]
    goods_at = np.concatenate([goods_before[frame_rows], goods_at_query[stale_rows]])[order]
    newest_at = good_t[np.maximum(goods_at - 1, 0)] if good_t.size else np.zeros(place.size)

    # (valid, good_streak, cause code, goods so far) at the start of each run between events.
    runs: list[tuple[bool, int, int, int]] = []
    query_valid: list[bool] = []
    query_cause: list[int] = []
    goods_seen = 0
    for k, c, t, g, newest_good in zip(kind.tolist(), code.tolist(), when.tolist(),
                                       goods_at.tolist(), newest_at.tolist(), strict=True):
        runs.append((health.valid, health.good_streak, _CAUSE_CODE[health.cause], goods_seen))
        if g > goods_seen:
            _ordinary_goods(health, g - goods_seen, newest_good)
            goods_seen = g
        if k == _BAD:
            health.bad(reason_names[c])
        elif k == _GAP_GOOD:
            health.good(t)
            goods_seen += 1
        else:
            query_valid.append(health.is_valid(t))
            query_cause.append(_CAUSE_CODE[health.cause])
    runs.append((health.valid, health.good_streak, _CAUSE_CODE[health.cause], goods_seen))
    if good_t.size > goods_seen:
        _ordinary_goods(health, good_t.size - goods_seen, float(good_t[-1]))
    seg_valid = np.array([r[0] for r in runs], dtype=bool)
    seg_streak = np.array([r[1] for r in runs], dtype=np.int64)
    seg_cause = np.array([r[2] for r in runs], dtype=np.int8)
    seg_goods = np.array([r[3] for r in runs], dtype=np.int64)

    # Ordinary queries: valid if the run started valid or its goods reached recovery_frames.
    all_query_place = np.arange(n_queries) + frames_before_query
    seg = np.searchsorted(place, all_query_place, side="left")
    run_goods = goods_at_query - seg_goods[seg]
    valid = seg_valid[seg] | ((run_goods >= 1) & (seg_streak[seg] + run_goods >= recovery))
    cause = np.where(valid, np.int8(0), seg_cause[seg]).astype(np.int8)
    if stale_rows.size:
        valid[stale_rows] = np.array(query_valid, dtype=bool)
        cause[stale_rows] = np.array(query_cause, dtype=np.int8)
    return HealthTrace(valid=valid, cause=cause)


def count_at_most(index: np.ndarray, n: int) -> np.ndarray:
    """For each ``k`` in ``range(n)`` how many entries of ``index`` are ``<= k`` (int64).

    ``np.searchsorted(sorted_index, np.arange(n), side="right")`` without the binary searches
    (a histogram and its running sum, about twice as fast on replay's columns).
    """
    counts = np.bincount(np.clip(index, 0, n), minlength=n + 1)
    return np.cumsum(counts[:n])


def _ordinary_goods(health: MessageHealth, count: int, newest: float) -> None:
    """Apply ``count`` good frames none of which times out, the newest at ``newest``."""
    health.last_good = newest
    health.accepted += count
    health.good_streak += count
    health.errors = max(health.errors - count, 0)
    if not health.valid and health.good_streak >= health.recovery_frames:
        health.valid = True
        health.cause = None
