"""End-to-end (E2E) protection of CAN frames: CRC-8/SAE-J1850 and a 4-bit alive counter.

Which signal is the CRC, which the alive counter, and the 16-bit data ID are message attributes
in the DBC (``DlsE2eCrcSignal``, ``DlsE2eCounterSignal``, ``DlsE2eDataId``), so a user's DBC can
declare its own. The CRC runs over the data ID, low byte first, then every payload byte except
the CRC byte, in byte order (see ``docs/e2e.md``).

The CRC itself is crccheck's :class:`~crccheck.crc.Crc8SaeJ1850` (poly 0x1D, init 0xFF, xorout
0xFF). Its byte table is built once *with crccheck* (CRC of each single byte with zero init and
no final xor) so the per-frame path and the numpy batch path index the same table instead of
calling crccheck's pure-Python loop (~7 us a frame) on the 10 ms path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cantools.database.can import Message, Signal
from crccheck.crc import Crc, Crc8SaeJ1850

from dls_can.errors import ConfigError, DbcError

#: DBC message attribute holding the 16-bit data ID mixed into the CRC.
DATA_ID_ATTRIBUTE = "DlsE2eDataId"
#: DBC message attribute naming the CRC signal (8 bits, byte-aligned).
CRC_SIGNAL_ATTRIBUTE = "DlsE2eCrcSignal"
#: DBC message attribute naming the alive-counter signal (4 bits).
COUNTER_SIGNAL_ATTRIBUTE = "DlsE2eCounterSignal"
#: Modulus of the alive counter.
COUNTER_MODULUS = 16

_CRC_INIT = 0xFF
_CRC_XOROUT = 0xFF


def _build_table() -> tuple[int, ...]:
    engine = Crc(8, 0x1D, initvalue=0x00, xor_output=0x00)
    return tuple(engine.calc(bytes([value])) for value in range(256))


#: The CRC-8/SAE-J1850 byte table, from crccheck.
CRC8_TABLE: tuple[int, ...] = _build_table()
#: The same table as a numpy array for the batch decoder.
CRC8_TABLE_NP: np.ndarray = np.array(CRC8_TABLE, dtype=np.uint8)


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850 of ``data`` (equal to ``crccheck.crc.Crc8SaeJ1850.calc``)."""
    table = CRC8_TABLE
    crc = _CRC_INIT
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ _CRC_XOROUT


def crc8_sae_j1850_reference(data: bytes) -> int:
    """The same CRC computed by crccheck itself (slow; for tests and the check value)."""
    return int(Crc8SaeJ1850.calc(data))


@dataclass(frozen=True, slots=True)
class E2eSettings:
    """E2E settings of one message: data ID, CRC byte position, counter bit field."""

    message_name: str
    data_id: int
    crc_signal: str
    counter_signal: str
    crc_byte: int
    counter_start: int  # bit position (LSB) in the little-endian 64-bit payload integer
    counter_length: int
    length: int  # payload length the CRC covers

    @property
    def counter_modulus(self) -> int:
        """Modulus of the alive counter (16 for a 4-bit counter)."""
        return 1 << self.counter_length

    def frame_crc(self, data: bytes | bytearray) -> int:
        """The CRC this frame should carry: over data ID (low, high) and all bytes but the CRC."""
        table = CRC8_TABLE
        crc = table[_CRC_INIT ^ (self.data_id & 0xFF)]
        crc = table[crc ^ (self.data_id >> 8)]
        skip = self.crc_byte
        for index in range(self.length):
            if index != skip:
                crc = table[crc ^ data[index]]
        return crc ^ _CRC_XOROUT

    def crc_ok(self, data: bytes) -> bool:
        """True when the frame's CRC byte matches the CRC of its content."""
        return data[self.crc_byte] == self.frame_crc(data)

    def counter_of(self, data: bytes) -> int:
        """The alive counter carried by ``data``."""
        value = int.from_bytes(data[: self.length], "little")
        return (value >> self.counter_start) & ((1 << self.counter_length) - 1)

    def fill(self, data: bytearray, counter: int) -> None:
        """Write ``counter`` and then the CRC into ``data`` in place."""
        mask = ((1 << self.counter_length) - 1) << self.counter_start
        value = int.from_bytes(data[: self.length], "little") & ~mask
        value |= (counter % (1 << self.counter_length)) << self.counter_start
        data[: self.length] = value.to_bytes(self.length, "little")
        data[self.crc_byte] = self.frame_crc(data)


def _attribute(message: Message, name: str) -> object | None:
    attributes = message.dbc.attributes if message.dbc is not None else {}
    attribute = attributes.get(name)
    return None if attribute is None else attribute.value


def e2e_settings_from_dbc(
    message: Message,
    *,
    data_id: int | None = None,
    crc_signal: str | None = None,
    counter_signal: str | None = None,
) -> E2eSettings | None:
    """Read a message's E2E settings from its DBC attributes (keyword arguments override).

    Returns None when the message declares neither a CRC nor a counter signal. A declared but
    unusable setting (missing signal, CRC not a byte-aligned 8-bit field, counter not 4 bits
    little-endian, data ID outside 0..65535) raises DbcError naming message and signal.
    """
    crc_name = crc_signal if crc_signal is not None else _attribute(message, CRC_SIGNAL_ATTRIBUTE)
    counter_name = (
        counter_signal
        if counter_signal is not None
        else _attribute(message, COUNTER_SIGNAL_ATTRIBUTE)
    )
    if not crc_name and not counter_name:
        return None
    where = f'message "{message.name}" (0x{message.frame_id:X})'
    if not crc_name or not counter_name:
        raise DbcError(
            f"{where}: Expected both {CRC_SIGNAL_ATTRIBUTE} and {COUNTER_SIGNAL_ATTRIBUTE}, "
            f"but got crc={crc_name!r}, counter={counter_name!r}"
        )
    raw_id = data_id if data_id is not None else _attribute(message, DATA_ID_ATTRIBUTE)
    if raw_id is None:
        raw_id = message.frame_id
    if not isinstance(raw_id, int) or not 0 <= raw_id <= 0xFFFF:
        raise DbcError(f"{where}: Expected {DATA_ID_ATTRIBUTE} in 0..65535, but got {raw_id!r}")
    crc = _signal(message, str(crc_name), "CRC")
    counter = _signal(message, str(counter_name), "counter")
    if crc.length != 8 or crc.start % 8 != 0 or crc.byte_order != "little_endian":
        raise DbcError(
            f'{where}: Expected CRC signal "{crc.name}" to be 8 bits on a byte boundary, '
            f"but got {crc.length} bits at bit {crc.start} ({crc.byte_order})"
        )
    if counter.length != 4 or counter.byte_order != "little_endian":
        raise DbcError(
            f'{where}: Expected counter signal "{counter.name}" to be 4 bits little-endian, '
            f"but got {counter.length} bits ({counter.byte_order})"
        )
    return E2eSettings(
        message_name=message.name,
        data_id=raw_id,
        crc_signal=crc.name,
        counter_signal=counter.name,
        crc_byte=crc.start // 8,
        counter_start=counter.start,
        counter_length=counter.length,
        length=message.length,
    )


def _signal(message: Message, name: str, role: str) -> Signal:
    try:
        return message.get_signal_by_name(name)
    except KeyError:
        names = [signal.name for signal in message.signals]
        raise DbcError(
            f'message "{message.name}": Expected {role} signal "{name}", one of {names}'
        ) from None


class CounterCheck:
    """Alive-counter check of one message: accepts, flags stale, or flags a jump and resyncs.

    A counter that advances by 1..(1 + max_skips) modulo 16 is accepted; the same value again is
    ``counter_stale`` (a repeated or replayed frame) and leaves the reference unchanged; a larger
    jump is ``counter`` but becomes the new reference, so the next consecutive frame is accepted.
    The first frame seen is accepted.
    """

    __slots__ = ("last", "max_skips", "max_step", "modulus")

    def __init__(self, max_skips: int = 2, modulus: int = COUNTER_MODULUS) -> None:
        if not 0 <= max_skips <= COUNTER_MODULUS - 2:
            raise ConfigError(f"Expected max_skips in 0..14, but got {max_skips}")
        self.max_skips = max_skips
        self.max_step = 1 + max_skips  # the largest accepted step (the batch decoder's too)
        self.modulus = modulus
        self.last: int | None = None

    def check(self, counter: int) -> str | None:
        """Check one counter value; returns None (accepted) or the reject reason."""
        last = self.last
        self.last = counter
        if last is None:
            return None
        delta = (counter - last) % self.modulus
        if delta == 0:
            return "counter_stale"
        if delta <= self.max_step:
            return None
        return "counter"

    def reset(self) -> None:
        """Forget the reference (e.g. after a timeout); the next frame is accepted."""
        self.last = None
