"""Per-message health: timeout, error budget and recovery hysteresis (cf. opendbc's can_valid).

A message is *valid* after ``recovery_frames`` consecutive good frames. It turns invalid when it
has not been received for ``timeout_cycles`` x its cycle time, or when rejected frames exhaust
its error budget (a leaky bucket: +1 per rejected frame, -1 per good one, invalid at
``error_limit``). Either way it needs ``recovery_frames`` consecutive good frames again. The
cause of the last invalidation is kept so the estimator can report *why* (timeout, E2E, signal).
"""

from __future__ import annotations

from dataclasses import dataclass

from dls_can.core.status import FaultReason

#: Reject reasons that count as E2E failures (vs. signal-content failures).
E2E_REASONS = frozenset({"dlc", "crc", "counter", "counter_stale"})

#: Why a message turns invalid (:attr:`MessageHealth.cause`), and the estimator fault bit each
#: cause sets in a Sample (one table for the per-frame decoder and the batch sampler).
CAUSE_FAULT: dict[str, FaultReason] = {"timeout": FaultReason.INPUT_TIMEOUT,
                                       "e2e": FaultReason.E2E_ERROR,
                                       "signal": FaultReason.SIGNAL_INVALID}


@dataclass(frozen=True, slots=True)
class MessageState:
    """A snapshot of one message's health, for status reports and ``/health``."""

    name: str
    frame_id: int
    valid: bool
    last_timestamp: float | None
    accepted: int
    rejected: int
    last_reject_reason: str | None
    invalid_cause: str | None  # "timeout", "e2e", "signal" or None while valid


class MessageHealth:
    """Timeout and validity bookkeeping of one input message, driven by frame timestamps."""

    __slots__ = ("name", "frame_id", "timeout_s", "recovery_frames", "error_limit", "last_good",
                 "good_streak", "errors", "valid", "accepted", "rejected", "last_reason", "cause")

    def __init__(self, name: str, frame_id: int, timeout_s: float, recovery_frames: int,
                 error_limit: int) -> None:
        self.name = name
        self.frame_id = frame_id
        self.timeout_s = timeout_s
        self.recovery_frames = recovery_frames
        self.error_limit = error_limit
        self.last_good: float | None = None
        self.good_streak = 0
        self.errors = 0
        self.valid = False
        self.accepted = 0
        self.rejected = 0
        self.last_reason: str | None = None
        self.cause: str | None = "timeout"  # never received counts as timed out

    def good(self, timestamp: float) -> None:
        """Record a good frame at ``timestamp``."""
        last = self.last_good
        if last is not None and timestamp - last > self.timeout_s:
            self._invalidate("timeout")
        self.last_good = timestamp
        self.accepted += 1
        self.good_streak += 1
        if self.errors:
            self.errors -= 1
        if not self.valid and self.good_streak >= self.recovery_frames:
            self.valid = True
            self.cause = None

    def bad(self, reason: str) -> None:
        """Record a rejected frame of this message and why."""
        self.rejected += 1
        self.last_reason = reason
        self.good_streak = 0
        if self.errors < self.error_limit:
            self.errors += 1
        if self.errors >= self.error_limit:
            self._invalidate("e2e" if reason in E2E_REASONS else "signal")

    def is_valid(self, now: float) -> bool:
        """Whether the message is valid at time ``now`` (a timeout is detected here too)."""
        if self.valid and (self.last_good is None or now - self.last_good > self.timeout_s):
            self._invalidate("timeout")
        return self.valid

    def _invalidate(self, cause: str) -> None:
        self.cause = cause
        self.valid = False
        self.good_streak = 0

    def state(self) -> MessageState:
        """A snapshot of this message's health."""
        return MessageState(self.name, self.frame_id, self.valid, self.last_good, self.accepted,
                            self.rejected, self.last_reason, None if self.valid else self.cause)
