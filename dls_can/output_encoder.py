"""Encoders: physical values to frames with the alive counter advanced and the CRC filled in.

:class:`MessageEncoder` encodes any DBC message from a dict of physical values (DBC units) and
is what the bench uses to publish sensor and truth frames. :class:`OutputEncoder` encodes the
estimator's :class:`~dls_can.sample.Estimate` into the estimate frame of a signal map (SI in,
DBC units on the wire). Both use the same bit layouts as the decoders and their own packer
rather than cantools' encoder (about 2-5 us a frame there, before E2E; see
``benchmarks/bench_decode.py``). Values beyond a signal's DBC range saturate; NaN or None
encode the signal's "not available" raw where the DBC declares one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from cantools.database.can import Database

from dls_can.e2e import COUNTER_MODULUS, E2eSettings, e2e_settings_from_dbc
from dls_can.errors import DbcError, EncodeError
from dls_can.sample import Estimate
from dls_can.signal_layout import SignalLayout, layout_of
from dls_can.signal_map import SignalMap


class MessageEncoder:
    """Encode one DBC message from physical values, E2E counter and CRC filled in."""

    def __init__(self, database: Database, message_name: str, *,
                 e2e: E2eSettings | None | bool = True, fill_missing: bool = False) -> None:
        """``e2e`` True reads the DBC's E2E attributes, False disables E2E, or pass settings.

        ``fill_missing`` encodes signals absent from ``values`` as "not available" (or raw 0)
        instead of raising EncodeError.
        """
        try:
            message = database.get_message_by_name(message_name)
        except KeyError:
            names = [m.name for m in database.messages]
            raise EncodeError(
                f'Expected a message named "{message_name}", one of {names}'
            ) from None
        self.name = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.is_extended_id: bool = bool(message.is_extended_frame)
        if e2e is True:
            try:
                self.e2e: E2eSettings | None = e2e_settings_from_dbc(message)
            except DbcError as exc:
                raise EncodeError(str(exc)) from exc
        else:
            self.e2e = e2e or None
        skip = {self.e2e.crc_signal, self.e2e.counter_signal} if self.e2e else set()
        self.layouts: dict[str, SignalLayout] = {
            s.name: layout_of(message, s) for s in message.signals if s.name not in skip}
        self.fill_missing = fill_missing
        self.counter = 0

    def encode(self, values: Mapping[str, float | None], *, counter: int | None = None) -> bytes:
        """Encode ``values`` (signal name -> physical value); advances the alive counter.

        ``counter`` forces the counter value (fault injection); otherwise it counts 0..15.
        """
        little = 0
        big = 0
        for name, layout in self.layouts.items():
            if name in values:
                value = values[name]
            else:
                if not self.fill_missing:
                    raise EncodeError(
                        f'message "{self.name}" (0x{self.frame_id:X}): expected a value for '
                        f'signal "{name}", but got none'
                    )
                value = None
            raw = self._raw(layout, value)
            bits = (raw & layout.mask) << layout.lsb
            if layout.big_endian:
                big |= bits
            else:
                little |= bits
        if big:
            little |= int.from_bytes(big.to_bytes(self.length, "big"), "little")
        unknown = set(values) - set(self.layouts)
        if unknown:
            raise EncodeError(
                f'message "{self.name}": expected signals of {sorted(self.layouts)}, '
                f"but got unknown {sorted(unknown)}"
            )
        data = bytearray(little.to_bytes(self.length, "little"))
        if self.e2e is not None:
            value = self.counter if counter is None else counter
            self.e2e.fill(data, value)
            self.counter = (value + 1) % COUNTER_MODULUS
        return bytes(data)

    def _raw(self, layout: SignalLayout, value: float | None) -> int:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            if layout.not_available:
                return min(layout.not_available)
            if self.fill_missing:
                return 0
            raise EncodeError(
                f'message "{self.name}": expected signal "{layout.name}" value to be a number '
                f'(no "not available" raw is declared), but got {value!r}'
            )
        return layout.raw_for(float(value))


class OutputEncoder:
    """Encode an :class:`Estimate` into the signal map's estimate frame."""

    def __init__(self, signal_map: SignalMap) -> None:
        spec = signal_map.output_message
        self.frame_id = spec.frame_id
        self._message = MessageEncoder(signal_map.database, spec.name, e2e=spec.e2e or False,
                                       fill_missing=True)
        self._outputs = signal_map.outputs

    @property
    def message_name(self) -> str:
        """Name of the estimate message."""
        return self._message.name

    def encode(self, estimate: Estimate) -> tuple[int, bytes]:
        """The estimate frame: (frame ID, payload), counter advanced, CRC filled in."""
        values: dict[str, float | None] = {}
        outputs = self._outputs
        for logical, number in (("load_torque", estimate.load_torque),
                                ("shaft_torque", estimate.shaft_torque),
                                ("turbine_torque", estimate.turbine_torque)):
            binding = outputs[logical]
            values[binding.signal] = (math.nan if math.isnan(number)
                                      else binding.conversion.from_si(number))
        values[outputs["estimator_status"].signal] = float(int(estimate.status))
        faults = outputs.get("estimator_faults")
        if faults is not None:
            values[faults.signal] = float(int(estimate.faults))
        return self.frame_id, self._message.encode(values)
