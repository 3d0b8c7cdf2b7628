"""advance_health gives exactly what driving a MessageHealth frame by frame and query by query
gives: per-query validity and cause, and the final state (counts, last reason, streak, errors)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dls_can.errors import DlsCanError
from dls_can.signals.batch.decoder import REASONS
from dls_can.signals.batch.health import CAUSES, advance_health
from dls_can.signals.message_health import MessageHealth

_BAD_CODES = [REASONS.index(name) for name in ("crc", "counter", "dlc", "range",
                                               "not_available", "counter_stale")]
_STATE = ("last_good", "good_streak", "errors", "valid", "accepted", "rejected", "last_reason",
          "cause")


def _health(timeout: float, recovery: int, limit: int) -> MessageHealth:
    return MessageHealth("Speeds", 0x1A0, timeout, recovery, limit)


def _reference(health: MessageHealth, t: list[float], codes: list[int], frame_query: list[int],
               queries: list[float]) -> tuple[list[bool], list[str | None]]:
    """The per-event loop BatchSampler.samples ran before: a tick's frames, then the query."""
    valid, cause = [], []
    j = 0
    for k, now in enumerate(queries):
        while j < len(t) and frame_query[j] <= k:
            if codes[j] == 0:
                health.good(t[j])
            else:
                health.bad(REASONS[codes[j]])
            j += 1
        valid.append(health.is_valid(now))
        cause.append(health.cause)
    for i in range(j, len(t)):
        if codes[i] == 0:
            health.good(t[i])
        else:
            health.bad(REASONS[codes[i]])
    return valid, cause


@st.composite
def _events(draw: st.DrawFn) -> tuple[list[float], list[int], list[int], list[float], float]:
    """Frames with gaps around the timeout, bad frames, and queries interleaved at random."""
    timeout = draw(st.sampled_from([0.03, 0.05, 0.1, 0.25]))
    gaps = st.one_of(st.sampled_from([0.0, 0.01, timeout, timeout * 0.999, timeout * 1.001,
                                      timeout + 0.01, 3 * timeout, 0.125, 0.25, 0.375]),
                     st.floats(0.0, 4 * timeout))
    # Bursts: runs of good frames, of bad frames and of queries, each a gap after the last event.
    steps = draw(st.lists(st.tuples(st.sampled_from(["good", "good", "bad", "query"]),
                                    st.integers(1, 8), gaps),
                          min_size=0, max_size=40))
    # Round start times keep sums exact, so gaps of exactly timeout_s occur (0.25 is dyadic).
    t_now = draw(st.one_of(st.sampled_from([0.0, 1.0, 512.0]), st.floats(0.0, 1000.0)))
    t: list[float] = []
    codes: list[int] = []
    frame_query: list[int] = []
    queries: list[float] = []
    for kind, count, gap in steps:
        for _ in range(count):
            t_now += gap
            if kind == "query":
                queries.append(t_now + draw(st.sampled_from([0.0, 0.0, -0.005, 0.005, 0.25])))
            else:
                t.append(t_now)
                codes.append(0 if kind == "good" else draw(st.sampled_from(_BAD_CODES)))
                frame_query.append(len(queries))
    return t, codes, frame_query, queries, timeout


@settings(max_examples=400, deadline=None)
@given(events=_events(), recovery=st.integers(0, 6), limit=st.integers(0, 5),
       warm=st.booleans())
def test_advance_health_equals_per_event_loop(events, recovery, limit, warm) -> None:
    t, codes, frame_query, queries, timeout = events
    expected_health = _health(timeout, recovery, limit)
    got_health = _health(timeout, recovery, limit)
    if warm:  # start from a used state, not a fresh one
        for h in (expected_health, got_health):
            for i in range(recovery + 1):
                h.good(-1.0 + 0.001 * i)
            h.bad("crc")
    valid, cause = _reference(expected_health, t, codes, frame_query, queries)
    trace = advance_health(got_health, np.array(t, dtype=float), np.array(codes, dtype=np.int8),
                           np.array(frame_query, dtype=np.int64), np.array(queries, dtype=float))
    assert trace.valid.tolist() == valid
    assert [CAUSES[c] for c in trace.cause.tolist()] == cause
    for name in _STATE:
        assert getattr(got_health, name) == getattr(expected_health, name), name


def test_steady_stream_recovers_then_times_out() -> None:
    health = _health(0.05, 3, 5)
    t = np.arange(10) * 0.01
    queries = np.array([0.015, 0.025, 0.095, 0.2])
    frame_query = np.searchsorted(queries, t, side="left")
    trace = advance_health(health, t, np.zeros(10, dtype=np.int8), frame_query, queries)
    # Three good frames (t = 0, 0.01, 0.02) make it valid at 0.025; 0.2 is 0.11 s after the last.
    assert trace.valid.tolist() == [False, True, True, False]
    assert [CAUSES[c] for c in trace.cause.tolist()] == ["timeout", None, None, "timeout"]
    assert health.accepted == 10 and not health.valid and health.cause == "timeout"


def test_error_bucket_sets_e2e_cause() -> None:
    health = _health(1.0, 1, 2)
    t = np.array([0.0, 0.01, 0.02, 0.03])
    codes = np.array([0, REASONS.index("crc"), REASONS.index("crc"), REASONS.index("range")])
    trace = advance_health(health, t, codes, np.array([0, 1, 2, 3]), np.array([0.0, 0.01,
                                                                                0.02, 0.03]))
    assert trace.valid.tolist() == [True, True, False, False]
    assert [CAUSES[c] for c in trace.cause.tolist()] == [None, None, "e2e", "signal"]
    assert health.rejected == 3 and health.last_reason == "range"


def test_out_of_order_query_indices_are_refused() -> None:
    with pytest.raises(DlsCanError, match="non-decreasing frame query indices"):
        advance_health(_health(0.05, 3, 5), np.array([0.0, 0.01]), np.zeros(2, dtype=np.int8),
                       np.array([1, 0]), np.array([0.0, 0.01]))


def test_timeout_boundary_is_strict() -> None:
    """A query exactly timeout_s after the last good frame is still valid; the next one is not."""
    health = _health(0.25, 1, 5)
    queries = np.array([0.0, 0.25, 0.5, 0.75])
    trace = advance_health(health, np.array([0.0]), np.zeros(1, dtype=np.int8),
                           np.array([0]), queries)
    reference = _health(0.25, 1, 5)
    expected, _ = _reference(reference, [0.0], [0], [0], queries.tolist())
    assert trace.valid.tolist() == expected == [True, True, False, False]
