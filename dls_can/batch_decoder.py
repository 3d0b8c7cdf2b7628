"""Vectorised decoding of whole logs: arrays of frames in, one column per logical signal out.

:class:`BatchDecoder` applies exactly the checks of :class:`~dls_can.input_decoder.InputDecoder`
(same order, same reasons, same arithmetic) to numpy arrays, so its per-frame verdicts and values
equal feeding the frames one by one; a property test holds it to that. The alive-counter check
vectorises because the reference after any frame is that frame's counter (a stale frame repeats
the reference; a jump becomes it), so each frame only needs the previous CRC-good frame of its
message. The CRC indexes crccheck's byte table column by column.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from dls_can.e2e import COUNTER_MODULUS, CRC8_TABLE_NP, E2eSettings
from dls_can.input_decoder import REJECT_REASONS, compile_fields
from dls_can.signal_map import SignalMap

#: Code 0 in :attr:`BatchResult.reason` means accepted; code i > 0 is ``REASONS[i]``.
REASONS: tuple[str, ...] = ("accepted", *REJECT_REASONS)
_CODE = {name: code for code, name in enumerate(REASONS)}


@dataclass
class BatchResult:
    """Per-frame verdicts and per-signal value columns of one decoded log."""

    timestamps: np.ndarray
    ids: np.ndarray
    reason: np.ndarray  # int8 code per frame, 0 = accepted, see REASONS
    index: dict[str, np.ndarray] = field(default_factory=dict)  # frames carrying each signal
    values: dict[str, np.ndarray] = field(default_factory=dict)  # SI values at those frames

    @property
    def accepted(self) -> np.ndarray:
        """Boolean mask of accepted frames."""
        return self.reason == 0

    def rejected_counts(self) -> Counter[str]:
        """Rejected frames by reason (same keys as ``InputDecoder.rejected``)."""
        counts = np.bincount(self.reason.astype(np.int64), minlength=len(REASONS))
        return Counter({REASONS[c]: int(n) for c, n in enumerate(counts) if c and n})

    def column(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(timestamps, SI values) of logical signal ``name`` at the frames that carry it."""
        rows = self.index[name]
        return self.timestamps[rows], self.values[name]


def _extract(words: np.ndarray, lsb: int, length: int, signed: bool) -> np.ndarray:
    raw = (words >> np.uint64(lsb)) & np.uint64((1 << length) - 1)
    if not signed:
        return raw.astype(np.int64)
    value = raw.astype(np.int64)
    return np.where(value >= (1 << (length - 1)), value - (1 << length), value)


class BatchDecoder:
    """Decode arrays of frames through a :class:`SignalMap` in one pass per message."""

    def __init__(self, signal_map: SignalMap) -> None:
        self.signal_map = signal_map
        settings = signal_map.decoder
        self._plans = []
        for spec in signal_map.input_messages.values():
            assert spec.cycle_time_s is not None
            timeout = settings.timeout_cycles * spec.cycle_time_s
            self._plans.append((spec, compile_fields(spec), timeout))
        self._max_step = 1 + settings.max_counter_skips
        self._known = np.array(sorted(signal_map.input_frame_ids), dtype=np.int64)

    def decode(self, timestamps: np.ndarray, ids: np.ndarray, payloads: np.ndarray,
               dlcs: np.ndarray, *, error_frames: np.ndarray | None = None,
               remote_frames: np.ndarray | None = None) -> BatchResult:
        """Decode N frames: timestamps [s], IDs, payloads (N, 8) uint8 zero-padded, DLCs."""
        t = np.asarray(timestamps, dtype=np.float64)
        frame_ids = np.asarray(ids, dtype=np.int64)
        data = np.ascontiguousarray(payloads, dtype=np.uint8)
        lengths = np.asarray(dlcs, dtype=np.int64)
        n = t.shape[0]
        if data.shape != (n, 8) or frame_ids.shape != (n,) or lengths.shape != (n,):
            raise ValueError(f"Expected timestamps (N,), ids (N,), payloads (N, 8), dlcs (N,) with "
                             f"N={n}, but got {frame_ids.shape}, {data.shape}, {lengths.shape}")
        reason = np.zeros(n, dtype=np.int8)
        if error_frames is not None:
            reason[np.asarray(error_frames, dtype=bool)] = _CODE["error_frame"]
        if remote_frames is not None:
            reason[(reason == 0) & np.asarray(remote_frames, dtype=bool)] = _CODE["remote_frame"]
        reason[(reason == 0) & ~np.isin(frame_ids, self._known)] = _CODE["unknown_id"]
        result = BatchResult(t, frame_ids, reason)
        words = data.view("<u8").reshape(n)
        for spec, fields, timeout in self._plans:
            rows = np.flatnonzero((frame_ids == spec.frame_id) & (reason == 0))
            bad_dlc = lengths[rows] != spec.length
            reason[rows[bad_dlc]] = _CODE["dlc"]
            rows = rows[~bad_dlc]
            status = np.zeros(rows.shape[0], dtype=np.int8)
            word = words[rows]
            if spec.e2e is not None:
                self._check_e2e(spec.e2e, data[rows], word, t[rows], timeout, status)
            big = word.byteswap() >> np.uint64(8 * (8 - spec.length)) if any(
                f.big_endian for f in fields) else word
            decoded: list[tuple[str, np.ndarray, np.ndarray]] = []
            for f in fields:
                raw = _extract(big if f.big_endian else word, f.lsb,
                               int(f.mask).bit_length(), bool(f.sign_bit))
                physical = raw * f.scale + f.offset
                not_available = (np.isin(raw, np.fromiter(f.not_available, dtype=np.int64))
                                 if f.not_available else np.zeros(raw.shape, dtype=bool))
                out_of_range = ~((physical >= f.low) & (physical <= f.high))
                if f.gear_values is not None:
                    keys = np.fromiter(f.gear_values, dtype=np.int64)
                    out_of_range |= ~np.isin(raw, keys)
                    si = _map_gears(raw, f.gear_values)
                else:
                    si = physical * f.to_si_scale + f.to_si_offset
                failed = not_available | out_of_range
                if f.required:
                    pending = status == 0
                    status[pending & not_available] = _CODE["not_available"]
                    status[pending & ~not_available & out_of_range] = _CODE["range"]
                else:
                    si = np.where(failed, np.nan, si)
                decoded.append((f.logical, rows, si))
            reason[rows] = status
            good = status == 0
            for logical, member_rows, si in decoded:
                result.index[logical] = member_rows[good]
                result.values[logical] = si[good]
        return result

    def _check_e2e(self, e2e: E2eSettings, payload: np.ndarray, word: np.ndarray,
                   t: np.ndarray, timeout: float, status: np.ndarray) -> None:
        table = CRC8_TABLE_NP
        crc = np.full(payload.shape[0], 0xFF, dtype=np.uint8)
        crc = table[crc ^ np.uint8(e2e.data_id & 0xFF)]
        crc = table[crc ^ np.uint8(e2e.data_id >> 8)]
        for column in range(e2e.length):
            if column != e2e.crc_byte:
                crc = table[crc ^ payload[:, column]]
        crc_bad = (crc ^ np.uint8(0xFF)) != payload[:, e2e.crc_byte]
        status[crc_bad] = _CODE["crc"]
        checked = np.flatnonzero(~crc_bad)
        if checked.size < 2:
            return
        counter = ((word[checked] >> np.uint64(e2e.counter_start))
                   & np.uint64((1 << e2e.counter_length) - 1)).astype(np.int64)
        delta = (counter[1:] - counter[:-1]) % COUNTER_MODULUS
        fresh = (t[checked][1:] - t[checked][:-1]) > timeout
        stale = (delta == 0) & ~fresh
        jump = (delta > self._max_step) & ~fresh
        later = checked[1:]
        status[later[stale]] = _CODE["counter_stale"]
        status[later[jump]] = _CODE["counter"]


def _map_gears(raw: np.ndarray, lookup: dict[int, int]) -> np.ndarray:
    if raw.size == 0:
        return np.zeros(0, dtype=np.float64)
    low = int(raw.min())
    table = np.zeros(int(raw.max()) - low + 1, dtype=np.float64)
    for key, gear in lookup.items():
        if low <= key <= low + table.size - 1:
            table[key - low] = gear
    return table[raw - low]
