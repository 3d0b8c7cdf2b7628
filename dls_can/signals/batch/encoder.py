"""Batch encoder: the estimate frames of many ticks at once, bit-identical to the tick's encoder.

Replay encodes one estimate frame per 10 ms tick, 360,000 an hour of log; the per-frame
:meth:`OutputEncoder.encode <dls_can.signals.output_encoder.OutputEncoder.encode>` costs a few
microseconds each in Python. :class:`BatchOutputEncoder` computes the same payloads with numpy:
each signal's raw column (the same conversion, saturation, half-even rounding and raw clamp,
in the same order of float operations), packed into 64-bit words at the positions of the
encoder's own plan (little- and big-endian, any message length), then the alive counter and the
CRC-8/SAE-J1850 with one table lookup per byte position across all frames. It wraps the tick's
encoder, so the alive counter continues from, and is left where, the per-frame calls would
leave it. numpy does the arithmetic; no library packs bit fields column-wise, hence the packer.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dls_can.errors import EncodeError
from dls_can.signals.e2e import COUNTER_MODULUS, CRC8_TABLE, CRC8_TABLE_NP
from dls_can.signals.output_encoder import OutputEncoder

#: Integers up to this magnitude are exact in float64; wider raw fields take the exact
#: per-value path (Python ints), as a 64-bit signal's clamp cannot be done in floats.
_FLOAT_EXACT = 1 << 53
#: Frames per numpy pass, so the working set stays in cache (measured at 360k frames on the
#: development machine: 0.08-0.09 us a frame in passes of 16k-64k, 0.10-0.14 in one pass).
_CHUNK = 1 << 15
_WORD = np.dtype("<u8")
_CRC_INIT = 0xFF
_CRC_XOROUT = 0xFF
_COUNTER_MASK = 0xF  # as MessageEncoder.encode_raw writes it


class BatchOutputEncoder:
    """Encode the estimate frames of many ticks at once, exactly as the wrapped encoder would."""

    def __init__(self, encoder: OutputEncoder) -> None:
        """Wrap ``encoder`` (the tick's own): its signal plan, fixed raws and alive counter."""
        self._encoder = encoder
        message = encoder.message_encoder
        self._message = message
        self._plan = message.plan
        self._length = message.length
        self._words = max(1, -(-self._length // 8))
        fixed = encoder.fixed_raws
        # The slots the estimate fills, in OutputEncoder.encode's order (a later one wins).
        sources: dict[int, tuple[str, Any]] = {}
        for slot, name, scale, offset in encoder.torque_slots:
            sources[slot] = ("torque", (name, scale, offset))
        sources[encoder.status_slot] = ("int", "estimator_status")
        if encoder.faults_slot is not None:
            sources[encoder.faults_slot] = ("int", "estimator_faults")
        self._sources = sources
        little = 0
        big = 0
        for slot, (_, lsb, mask, is_big, *_rest) in enumerate(self._plan):
            if slot not in sources:
                if is_big:
                    big |= (fixed[slot] & mask) << lsb
                else:
                    little |= (fixed[slot] & mask) << lsb
        self._little_template = _split_words(little, self._words)
        self._big_template = _split_words(big, self._words)
        self._any_big = bool(big) or any(self._plan[slot][3] for slot in sources)
        self._fixed = fixed
        e2e = message.e2e
        self._e2e = e2e
        if e2e is not None:
            if not (e2e.length <= self._length and 0 <= e2e.crc_byte < self._length):
                raise EncodeError(
                    f'message "{message.name}": Expected the E2E CRC byte and length inside '
                    f"{self._length} bytes, but got byte {e2e.crc_byte} of {e2e.length}"
                )
            crc = CRC8_TABLE[_CRC_INIT ^ (e2e.data_id & 0xFF)]
            self._crc_seed = CRC8_TABLE[crc ^ (e2e.data_id >> 8)]

    @property
    def encoder(self) -> OutputEncoder:
        """The wrapped per-frame encoder (whose alive counter this one advances)."""
        return self._encoder

    def encode(self, load_torque: np.ndarray, shaft_torque: np.ndarray,
               turbine_torque: np.ndarray, status: np.ndarray, faults: np.ndarray) -> list[bytes]:
        """The estimate frames of many ticks at once: exactly the payloads that calling
        encoder.encode(estimate) on each tick in order would give, alive counter continuing
        from encoder's current counter and left where the per-frame calls would leave it.

        Torques in N m (float; NaN encodes "not available"), ``status`` EstimatorStatus values and
        ``faults`` FaultReason bits (integers), all of one length N (N may be 0). EncodeError for
        mismatched or non-numeric arrays. An infinite torque on a signal without a DBC range
        saturates to the raw limits, as in the per-frame encoder.
        """
        payloads = self.encode_array(load_torque, shaft_torque, turbine_torque, status, faults)
        frames: list[bytes] = payloads.view(f"V{self._length}").ravel().tolist()
        return frames

    def encode_array(self, load_torque: np.ndarray, shaft_torque: np.ndarray,
                     turbine_torque: np.ndarray, status: np.ndarray,
                     faults: np.ndarray) -> np.ndarray:
        """:meth:`encode` as one (N, message length) uint8 array, row k tick k's payload."""
        columns = _columns(load_torque=load_torque, shaft_torque=shaft_torque,
                           turbine_torque=turbine_torque, estimator_status=status,
                           estimator_faults=faults)
        count = len(columns["load_torque"])
        message = self._message
        start = message.counter  # moved only once every frame is encoded (an error leaves it)
        chunks: list[np.ndarray] = [np.zeros((0, self._length), dtype=np.uint8)]
        for begin in range(0, count, _CHUNK):
            end = min(begin + _CHUNK, count)
            chunk = {name: values[begin:end] for name, values in columns.items()}
            chunks.append(self._encode_chunk(chunk, end - begin, begin,
                                             (start + begin) % COUNTER_MODULUS))
        if self._e2e is not None and count:
            message.counter = (start + count) % COUNTER_MODULUS
        return np.concatenate(chunks)

    def _encode_chunk(self, columns: dict[str, np.ndarray], count: int, first: int,
                      counter: int) -> np.ndarray:
        """Encode ``count`` frames from tick ``first``, that one carrying alive counter
        ``counter``."""
        little = [np.full(count, word, dtype=_WORD) for word in self._little_template]
        big = [np.full(count, word, dtype=_WORD) for word in self._big_template]
        for slot, (kind, spec) in self._sources.items():
            _, lsb, mask, is_big, *_rest = self._plan[slot]
            if kind == "torque":
                raws = self._torque_raws(slot, spec, columns[spec[0]], first)
            else:
                raws = columns[spec].astype(_WORD) & np.uint64(mask)
            _place(big if is_big else little, raws, lsb, mask.bit_length())
        e2e = self._e2e
        if e2e is not None:
            counters = (np.arange(counter, counter + count, dtype=np.int64) & _COUNTER_MASK)
            _place(little, counters.astype(_WORD), e2e.counter_start, 4)
        length = self._length
        payload = _as_bytes(little, count)[:, :length]
        if self._any_big:
            payload = payload | _as_bytes(big, count)[:, length - 1::-1]
        if e2e is not None:
            crc = np.full(count, self._crc_seed, dtype=np.uint8)
            for index in range(e2e.length):
                if index != e2e.crc_byte:
                    crc = CRC8_TABLE_NP.take(crc ^ payload[:, index])
            payload[:, e2e.crc_byte] = crc ^ np.uint8(_CRC_XOROUT)
        return np.ascontiguousarray(payload)

    def _torque_raws(self, slot: int, spec: tuple[str, float, float], values: np.ndarray,
                     first: int) -> np.ndarray:
        """Raw field bits (masked, uint64) of one torque signal; ``first`` is the first tick's
        index (for errors). The float operations are OutputEncoder.encode's and
        MessageEncoder._raw's, in their order."""
        name, scale, offset = spec
        (signal, _, mask, _, dbc_scale, dbc_offset, low, high, raw_min, raw_max,
         _) = self._plan[slot]
        with np.errstate(all="ignore"):
            value = (values - offset) / scale
            missing = np.isnan(value)
            if low <= high:
                value = np.clip(value, low, high)  # equal to the if/elif for non-NaN values
            else:
                value = np.where(value < low, low, np.where(value > high, high, value))
            quotient = (value - dbc_offset) / dbc_scale
        if raw_min < -_FLOAT_EXACT or raw_max > _FLOAT_EXACT:
            raw_for = self._message.raw_for
            return np.fromiter((raw_for(slot, number) & mask for number in value.tolist()),
                               dtype=_WORD, count=len(value))
        with np.errstate(invalid="ignore"):
            raw = np.clip(np.rint(quotient), raw_min, raw_max)
            raw[missing] = 0.0
            ints = raw.astype(np.int64)
        ints[missing] = self._fixed[slot]
        return ints.astype(_WORD) & np.uint64(mask)


def _columns(**arrays: Any) -> dict[str, np.ndarray]:
    """The inputs as 1-D arrays of one length: float64 torques, int64 status and faults."""
    columns: dict[str, np.ndarray] = {}
    count: int | None = None
    for name, data in arrays.items():
        array = np.asarray(data)
        is_torque = name.endswith("_torque")
        kinds = "fiub" if is_torque else "iub"
        if array.ndim != 1 or array.dtype.kind not in kinds:
            expected = "numbers" if is_torque else "integers"
            raise EncodeError(
                f'Expected "{name}" as a 1-D array of {expected}, but got a {array.ndim}-D '
                f"array of {array.dtype}"
            )
        if count is None:
            count = len(array)
        elif len(array) != count:
            raise EncodeError(
                f'Expected "{name}" of length {count} (as load_torque), but got {len(array)}'
            )
        columns[name] = (array.astype(np.float64, copy=False) if is_torque
                         else array.astype(np.int64, copy=False))
    return columns


def _split_words(value: int, words: int) -> list[int]:
    """A payload integer as 64-bit words, lowest first."""
    return [(value >> (64 * index)) & 0xFFFF_FFFF_FFFF_FFFF for index in range(words)]


def _place(words: Sequence[np.ndarray], raws: np.ndarray, lsb: int, length: int) -> None:
    """OR ``raws`` (``length`` bits) into the word columns at bit ``lsb`` of the payload integer."""
    index, shift = divmod(lsb, 64)
    words[index] |= raws << np.uint64(shift)
    if shift + length > 64:
        words[index + 1] |= raws >> np.uint64(64 - shift)


def _as_bytes(words: Sequence[np.ndarray], count: int) -> np.ndarray:
    """The word columns as (count, 8 * words) little-endian bytes."""
    stacked = words[0] if len(words) == 1 else np.stack(words, axis=1)
    return np.ascontiguousarray(stacked).view(np.uint8).reshape(count, 8 * len(words))
