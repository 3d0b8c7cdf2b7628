"""Encoders: physical values to frames with the alive counter advanced and the CRC filled in.

:class:`MessageEncoder` encodes any DBC message from a dict of physical values (DBC units) and
is what the bench uses to publish sensor and truth frames. :class:`OutputEncoder` encodes the
estimator's :class:`~dls_can.core.sample.Estimate` into the estimate frame of a signal map (SI in,
DBC units on the wire). Both use the same bit layouts as the decoders and their own packer
rather than cantools' encoder (about 2-5 us a frame there, before E2E; see
``benchmarks/bench_decode.py``). Values beyond a signal's DBC range saturate; NaN or None
encode the signal's "not available" raw where the DBC declares one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from cantools.database.can import Database

from dls_can.core.sample import Estimate
from dls_can.errors import DbcError, EncodeError
from dls_can.signals.e2e import COUNTER_MODULUS, E2eSettings, e2e_settings_from_dbc
from dls_can.signals.layout import SignalLayout, layout_of
from dls_can.signals.signal_map import SignalMap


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
        self.is_extended: bool = bool(message.is_extended_frame)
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
        self._names = frozenset(self.layouts)
        self._plan = tuple(_pack_plan(layout) for layout in self.layouts.values())
        self._any_big = any(layout.big_endian for layout in self.layouts.values())

    @property
    def plan(self) -> tuple[tuple[Any, ...], ...]:
        """What the packer reads, one tuple per signal in :attr:`layouts` order.

        Each is ``(name, lsb, mask, big_endian, scale, offset, low, high, raw_min, raw_max,
        sna)``: ``low``/``high`` the DBC range (infinite where undeclared), ``sna`` the "not
        available" raw or None. Read-only; for the batch encoder.
        """
        return self._plan

    def raw_for(self, slot: int, value: float | None) -> int:
        """The raw value signal ``slot`` (in :attr:`layouts` order) carries for ``value``."""
        name, *plan = self._plan[slot]
        return self._raw(name, plan, value)

    def encode(self, values: Mapping[str, float | None], *, counter: int | None = None) -> bytes:
        """Encode ``values`` (signal name -> physical value); advances the alive counter.

        ``counter`` forces the counter value (fault injection); otherwise it counts 0..15.
        """
        if not self._names.issuperset(values):
            unknown = sorted(set(values) - self._names)
            raise EncodeError(
                f'message "{self.name}": Expected signals of {sorted(self._names)}, '
                f"but got unknown {unknown}"
            )
        raws = []
        for name, *plan in self._plan:
            if name in values:
                value = values[name]
            elif self.fill_missing:
                value = None
            else:
                raise EncodeError(
                    f'message "{self.name}" (0x{self.frame_id:X}): Expected a value for '
                    f'signal "{name}", but got none'
                )
            raws.append(self._raw(name, plan, value))
        return self.encode_raw(raws, counter=counter)

    def encode_raw(self, raws: list[int], *, counter: int | None = None) -> bytes:
        """Pack raw values (in :attr:`layouts` order), then fill counter and CRC."""
        little = 0
        big = 0
        for raw, (_, lsb, mask, is_big, *_rest) in zip(raws, self._plan, strict=True):
            if is_big:
                big |= (raw & mask) << lsb
            else:
                little |= (raw & mask) << lsb
        length = self.length
        if big:
            little |= int.from_bytes(big.to_bytes(length, "big"), "little")
        e2e = self.e2e
        if e2e is None:
            return little.to_bytes(length, "little")
        value = self.counter if counter is None else counter
        self.counter = (value + 1) % COUNTER_MODULUS
        little |= (value & 0xF) << e2e.counter_start
        data = bytearray(little.to_bytes(length, "little"))
        data[e2e.crc_byte] = e2e.frame_crc(data)
        return bytes(data)

    def _raw(self, name: str, plan: Sequence[Any], value: float | None) -> int:
        _, _, _, scale, offset, low, high, raw_min, raw_max, sna = plan
        if value is None or value != value:  # None or NaN
            if sna is not None:
                return int(sna)
            if self.fill_missing:
                return 0
            raise EncodeError(
                f'message "{self.name}": Expected signal "{name}" value to be a number '
                f'(no "not available" raw is declared), but got {value!r}'
            )
        if value < low:
            value = low
        elif value > high:
            value = high
        quotient = (value - offset) / scale
        if quotient in (math.inf, -math.inf):  # no DBC range to saturate to: the raw limits
            return raw_max if quotient > 0 else raw_min
        raw = round(quotient)
        return raw_min if raw < raw_min else raw_max if raw > raw_max else raw


def _pack_plan(layout: SignalLayout) -> tuple[Any, ...]:
    """The flat tuple the packing loop reads for one signal."""
    sna = min(layout.not_available) if layout.not_available else None
    low = layout.minimum if layout.minimum is not None else -math.inf
    high = layout.maximum if layout.maximum is not None else math.inf
    return (layout.name, layout.lsb, layout.mask, layout.big_endian, layout.scale, layout.offset,
            low, high, layout.raw_min, layout.raw_max, sna)


class OutputEncoder:
    """Encode an :class:`Estimate` into the signal map's estimate frame."""

    def __init__(self, signal_map: SignalMap) -> None:
        spec = signal_map.output_message
        self.frame_id = spec.frame_id
        self._message = MessageEncoder(signal_map.database, spec.name, e2e=spec.e2e or False,
                                       fill_missing=True)
        self._outputs = signal_map.outputs
        message = self._message
        order = [entry[0] for entry in message._plan]
        # signals of the estimate message no logical output uses: "not available" or 0
        self._fixed = [message._raw(entry[0], list(entry[1:]), None) for entry in message._plan]
        self._torques = []
        for logical in ("load_torque", "shaft_torque", "turbine_torque"):
            binding = signal_map.outputs[logical]
            slot = order.index(binding.signal)
            self._torques.append((slot, logical, list(message._plan[slot][1:]),
                                  binding.conversion.scale, binding.conversion.offset))
        self._status_slot = order.index(signal_map.outputs["estimator_status"].signal)
        faults = signal_map.outputs.get("estimator_faults")
        self._faults_slot = None if faults is None else order.index(faults.signal)

    @property
    def message_name(self) -> str:
        """Name of the estimate message."""
        return self._message.name

    @property
    def message_encoder(self) -> MessageEncoder:
        """The estimate message's packer; its ``counter`` is the frame's alive counter."""
        return self._message

    @property
    def fixed_raws(self) -> tuple[int, ...]:
        """Raws of every signal before the estimate is filled in ("not available" or 0)."""
        return tuple(self._fixed)

    @property
    def torque_slots(self) -> tuple[tuple[int, str, float, float], ...]:
        """(slot, logical name, scale, offset) per torque signal: CAN = (SI - offset) / scale."""
        return tuple((slot, name, scale, offset)
                     for slot, name, _, scale, offset in self._torques)

    @property
    def status_slot(self) -> int:
        """Slot (in the message encoder's layouts order) of the estimator status signal."""
        return self._status_slot

    @property
    def faults_slot(self) -> int | None:
        """Slot of the fault-reason signal, None when the signal map has none."""
        return self._faults_slot

    def encode(self, estimate: Estimate) -> tuple[int, bytes]:
        """The estimate frame: (frame ID, payload), counter advanced, CRC filled in."""
        message = self._message
        raws = list(self._fixed)
        for slot, name, plan, scale, offset in self._torques:
            number = getattr(estimate, name)
            value = math.nan if number != number else (number - offset) / scale
            raws[slot] = message._raw(name, plan, value)
        raws[self._status_slot] = int(estimate.status)
        if self._faults_slot is not None:
            raws[self._faults_slot] = int(estimate.faults)
        return self.frame_id, message.encode_raw(raws)
