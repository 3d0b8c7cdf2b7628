"""Samples at tick times from a batch-decoded log: what ``InputDecoder.sample`` returns each tick.

Replay's fast path. :class:`~dls_can.batch_decoder.BatchDecoder` gives every frame's verdict and
value in one vectorised pass (equal to :class:`~dls_can.input_decoder.InputDecoder` frame by
frame, a property test holds it to that). What it cannot vectorise is each message's health
(timeouts, the leaky error bucket, the recovery hysteresis), which is sequential: here the very
same :class:`~dls_can.timeouts.MessageHealth` objects are driven with each frame's verdict
(``good(t)`` / ``bad(reason)``) and asked ``is_valid(now)`` at each tick, exactly as
``InputDecoder.feed`` and ``InputDecoder.sample`` do; the newest accepted value of each signal at
each tick is found by ``searchsorted``. A test holds the Samples equal to the per-frame decoder's.
"""

from __future__ import annotations

import math

import numpy as np

from dls_can.batch_decoder import REASONS, BatchResult
from dls_can.input_decoder import _CAUSE_FAULT
from dls_can.sample import Sample
from dls_can.signal_map import SignalMap
from dls_can.status import FaultReason
from dls_can.timeouts import MessageHealth


class BatchSampler:
    """Per-tick Samples of one signal map's inputs from a :class:`BatchResult`."""

    def __init__(self, signal_map: SignalMap) -> None:
        self.signal_map = signal_map
        settings = signal_map.decoder
        self.health: dict[int, MessageHealth] = {}
        for fid, spec in signal_map.input_messages.items():
            assert spec.cycle_time_s is not None
            self.health[fid] = MessageHealth(spec.name, fid,
                                             settings.timeout_cycles * spec.cycle_time_s,
                                             settings.recovery_frames, settings.error_limit)
        # Messages of the required inputs, each once (is_valid at one instant is idempotent and
        # the fault bits are OR-ed, so asking once per message gives the decoder's answer).
        self._required = list({signal_map.inputs[name].frame_id: None
                               for name in signal_map.required_inputs})
        self._cause = {cause: int(bit) for cause, bit in _CAUSE_FAULT.items()}

    def _latest(self, result: BatchResult, name: str, frame_tick: np.ndarray,
                ticks: int) -> list[float]:
        """Newest accepted value of ``name`` at each tick (NaN before the first)."""
        rows = result.index.get(name)
        if rows is None or rows.size == 0:
            return [math.nan] * ticks
        where = np.searchsorted(frame_tick[rows], np.arange(ticks), side="right") - 1
        values = np.where(where >= 0, result.values[name][np.maximum(where, 0)], np.nan)
        return values.tolist()

    def samples(self, result: BatchResult, frame_tick: np.ndarray,
                tick_times: np.ndarray) -> list[Sample]:
        """The Sample of each tick; frame ``i`` is fed before tick ``frame_tick[i]``.

        ``frame_tick`` must be non-decreasing over the frames (they are in time order); frames
        with ``frame_tick >= len(tick_times)`` are never fed, error and remote frames and IDs
        other than the inputs never touch a message's health.
        """
        ticks = int(tick_times.size)
        columns = {name: self._latest(result, name, frame_tick, ticks)
                   for name in self.signal_map.inputs}
        nan_column = [math.nan] * ticks
        left, right = self.signal_map.vehicle.driven_wheels
        engine = columns.get("engine_speed", nan_column)
        turbine = columns.get("turbine_speed", nan_column)
        output = columns.get("output_speed", nan_column)
        fl, fr = columns.get(left, nan_column), columns.get(right, nan_column)
        atf = columns.get("atf_temperature", nan_column)
        gear = columns.get("gear", nan_column)
        shift = columns.get("shift_active", nan_column)
        throttle = columns.get("throttle", nan_column)

        ids = result.ids
        health_rows = np.flatnonzero(np.isin(ids, np.array(sorted(self.health), dtype=np.int64))
                                     & (result.reason != REASONS.index("error_frame"))
                                     & (result.reason != REASONS.index("remote_frame"))
                                     & (frame_tick < ticks))
        event_t = result.timestamps[health_rows].tolist()
        event_id = ids[health_rows].tolist()
        event_reason = result.reason[health_rows].tolist()
        bounds = np.searchsorted(frame_tick[health_rows], np.arange(ticks + 1),
                                 side="left").tolist()
        health = self.health
        required = [health[fid] for fid in self._required]
        cause_bit = self._cause
        timeout_bit = int(FaultReason.INPUT_TIMEOUT)
        none = FaultReason.NONE
        out: list[Sample] = []
        for k, now in enumerate(tick_times.tolist()):
            for j in range(bounds[k], bounds[k + 1]):
                code = event_reason[j]
                if code == 0:
                    health[event_id[j]].good(event_t[j])
                else:
                    health[event_id[j]].bad(REASONS[code])
            bits = 0
            for h in required:
                if not h.is_valid(now):
                    bits |= cause_bit.get(h.cause or "timeout", timeout_bit)
            g, s = gear[k], shift[k]
            out.append(Sample(
                t=now,
                engine_speed=engine[k],
                turbine_speed=turbine[k],
                output_speed=output[k],
                wheel_speed=0.5 * (fl[k] + fr[k]),
                atf_temperature=atf[k],
                gear=0 if math.isnan(g) else int(g),
                shift_active=False if math.isnan(s) else s != 0.0,
                throttle=throttle[k],
                valid=bits == 0,
                faults=FaultReason(bits) if bits else none,
            ))
        return out
