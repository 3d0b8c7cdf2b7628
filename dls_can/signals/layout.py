"""Where a DBC signal sits in a frame and how its raw value is read and written.

One :class:`SignalLayout` per mapped signal, precomputed from cantools' model, serves the
per-frame decoder, the numpy batch decoder and the encoders alike, so all three agree bit for
bit. Positions are expressed as the LSB index in the payload read as one integer: little-endian
(Intel) signals in the little-endian integer, big-endian (Motorola) ones in the big-endian
integer of the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cantools.database.can import Message, Signal

from dls_can.errors import DbcError

#: Value-table names that mark a raw value as "signal not available" (case-insensitive).
NOT_AVAILABLE_NAMES = frozenset(
    {"sna", "na", "n/a", "not available", "not_available", "notavailable", "unavailable", "invalid"}
)


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """Bit position, width, sign, scaling, range and "not available" raws of one DBC signal."""

    name: str
    lsb: int  # LSB index in the payload integer of ``message_length`` bytes
    length: int
    big_endian: bool
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    not_available: frozenset[int]
    message_length: int

    @property
    def mask(self) -> int:
        """Mask of ``length`` ones."""
        return (1 << self.length) - 1

    @property
    def raw_min(self) -> int:
        """Smallest raw value the field can hold."""
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        """Largest raw value the field can hold."""
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1

    def extract(self, little: int, big: int) -> int:
        """The raw (sign-extended) value, given the payload as little- and big-endian integers."""
        raw = ((big if self.big_endian else little) >> self.lsb) & self.mask
        if self.signed and raw >> (self.length - 1):
            raw -= 1 << self.length
        return raw

    def extract_array(self, payloads: np.ndarray) -> np.ndarray:
        """:meth:`extract` for every row of an (N, 8) uint8 payload array (zero-padded): int64."""
        if payloads.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        words = np.ascontiguousarray(payloads).view("<u8").reshape(-1)
        if self.big_endian:
            words = words.byteswap() >> np.uint64(8 * (8 - self.message_length))
        raw = ((words >> np.uint64(self.lsb)) & np.uint64(self.mask)).astype(np.int64)
        if self.signed:
            raw = np.where(raw >> (self.length - 1), raw - (1 << self.length), raw)
        return raw

    def physical(self, raw: int) -> float:
        """Raw to physical (DBC units): ``raw * scale + offset``."""
        return raw * self.scale + self.offset

    def in_range(self, physical: float) -> bool:
        """Whether a physical value lies in the DBC's [min|max] (a 1e-6 LSB tolerance)."""
        tolerance = abs(self.scale) * 1e-6
        if self.minimum is not None and physical < self.minimum - tolerance:
            return False
        return not (self.maximum is not None and physical > self.maximum + tolerance)

    def raw_for(self, physical: float) -> int:
        """Physical value to raw, rounded to the nearest LSB and saturated to the DBC range."""
        low = self.minimum if self.minimum is not None else -float("inf")
        high = self.maximum if self.maximum is not None else float("inf")
        clipped = min(max(physical, low), high)
        raw = round((clipped - self.offset) / self.scale)
        return min(max(raw, self.raw_min), self.raw_max)

    def insert(self, raw: int) -> tuple[int, int]:
        """The bits of ``raw`` placed as (little-endian part, big-endian part) of the payload."""
        bits = (raw & self.mask) << self.lsb
        return (0, bits) if self.big_endian else (bits, 0)


def layout_of(message: Message, signal: Signal) -> SignalLayout:
    """Build the layout of ``signal`` in ``message``; DbcError for float or multiplexed signals."""
    where = f'signal "{signal.name}" of message "{message.name}" (0x{message.frame_id:X})'
    if signal.is_float:
        raise DbcError(f"{where}: Expected an integer signal, but got an IEEE float signal")
    if signal.multiplexer_ids:
        raise DbcError(f"{where}: Expected a plain signal, but got a multiplexed one")
    length = message.length
    if signal.byte_order == "big_endian":
        msb = (length - 1 - signal.start // 8) * 8 + signal.start % 8
        lsb = msb - (signal.length - 1)
        big = True
    else:
        lsb = signal.start
        big = False
    if lsb < 0 or lsb + signal.length > 8 * length:
        raise DbcError(f"{where}: Expected the signal inside {length} bytes, but it is not")
    choices: dict[int, object] = dict(signal.choices or {})
    not_available = frozenset(
        int(raw)
        for raw, name in choices.items()
        if str(name).strip().lower() in NOT_AVAILABLE_NAMES
    )
    return SignalLayout(
        name=signal.name,
        lsb=lsb,
        length=signal.length,
        big_endian=big,
        signed=signal.is_signed,
        scale=float(signal.scale),
        offset=float(signal.offset),
        minimum=None if signal.minimum is None else float(signal.minimum),
        maximum=None if signal.maximum is None else float(signal.maximum),
        not_available=not_available,
        message_length=length,
    )
