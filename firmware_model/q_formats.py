"""The fixed-point number formats, and integer constants quantised into them.

A :class:`QFormat` is a signed word with ``frac_bits`` fraction bits (Qm.n). The formats are
derived from the ranges of the CAN signals (:func:`derive_formats`): the speed word must hold the
largest speed any bound input signal can carry, with one bit of headroom for the prefilter's
overshoot; the torque word the estimate frame's torque range with three bits of headroom (the
axle torque swings past T_L in shifts); the acceleration word the largest prefilter correction.
Everything else follows. The same :class:`FixedFormats` feeds the docs table and the C generator.

Constants are applied in two shapes, both ``round_shift(sum, shift)`` of an int64 sum:

* :class:`Affine`: ``y = round_shift(x * mult + add, shift)`` (unit conversions, LUT indexing,
  raw outputs), and
* :class:`Row`: ``y = round_shift(sum_j x_j * mult_j, shift)`` (one row of a matrix product).

Multipliers are at most 2^28 in magnitude and inputs int32, so a product is below 2^59 and a sum
of up to eight products cannot overflow int64.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from dls_can.errors import ConfigError
from firmware_model.c_semantics import round_shift

#: Largest multiplier magnitude (exclusive): products of int32 inputs stay below 2^59.
MULT_LIMIT = 1 << 28


@dataclass(frozen=True)
class QFormat:
    """A signed fixed-point word: ``value = integer / 2^frac_bits``."""

    name: str
    quantity: str
    unit: str
    word_bits: int
    frac_bits: int

    @property
    def one(self) -> int:
        """The integer that represents 1.0."""
        return 1 << self.frac_bits

    @property
    def int_min(self) -> int:
        """Smallest integer of the word."""
        return -(1 << (self.word_bits - 1))

    @property
    def int_max(self) -> int:
        """Largest integer of the word."""
        return (1 << (self.word_bits - 1)) - 1

    @property
    def range(self) -> tuple[float, float]:
        """(smallest, largest) representable value in ``unit``."""
        return self.int_min / self.one, self.int_max / self.one

    @property
    def resolution(self) -> float:
        """One LSB in ``unit``."""
        return 1.0 / self.one

    @property
    def q_name(self) -> str:
        """Q notation, e.g. ``Q11.20`` for an int32 with 20 fraction bits."""
        return f"Q{self.word_bits - 1 - self.frac_bits}.{self.frac_bits}"

    def quantise(self, value: float) -> int:
        """``value`` to the nearest integer of this format (half away from zero), saturated."""
        scaled = value * self.one
        q = int(math.floor(abs(scaled) + 0.5)) * (1 if scaled >= 0 else -1)
        return min(max(q, self.int_min), self.int_max)

    def to_float(self, q: int) -> float:
        """The value an integer of this format stands for."""
        return q / self.one


@dataclass(frozen=True)
class Affine:
    """``y = round_shift(x * mult + add, shift)``: a scaled constant with an offset."""

    mult: int
    add: int
    shift: int

    def apply(self, x: int) -> int:
        """Evaluate on an integer input (int64 intermediate)."""
        return round_shift(x * self.mult + self.add, self.shift)


@dataclass(frozen=True)
class Row:
    """``y = round_shift(sum_j x_j * mult_j, shift)``: one row of a fixed-point matrix product."""

    mults: tuple[int, ...]
    shift: int

    def apply(self, xs: Sequence[int]) -> int:
        """Evaluate on integer inputs (int64 accumulator)."""
        acc = 0
        for x, m in zip(xs, self.mults, strict=True):
            acc += x * m
        return round_shift(acc, self.shift)


def _nearest(value: float) -> int:
    """Round half away from zero to an int (the quantisation of every constant)."""
    return int(math.floor(abs(value) + 0.5)) * (1 if value >= 0 else -1)


def _max_shift(coefficients: Sequence[float], limit: int = MULT_LIMIT, cap: int = 62) -> int:
    """The largest shift s (0..cap) with every |c| * 2^s below ``limit`` after rounding."""
    biggest = max((abs(c) for c in coefficients), default=0.0)
    if biggest == 0.0:
        return 0
    shift = min(cap, max(0, math.floor(math.log2((limit - 1) / biggest))))
    while shift > 0 and _nearest(biggest * 2.0**shift) >= limit:
        shift -= 1
    if _nearest(biggest * 2.0**shift) >= limit:
        raise ConfigError(f"Expected a coefficient below {limit} at shift 0, but got {biggest}")
    return shift


def affine(scale: float, offset: float, in_frac: int, out_frac: int,
           limit: int = MULT_LIMIT) -> Affine:
    """Quantise ``y = x * scale + offset`` from ``in_frac`` to ``out_frac`` fraction bits, the
    multiplier below ``limit`` in magnitude (2^28: products of int32 inputs below 2^59)."""
    gain = scale * 2.0 ** (out_frac - in_frac)
    shift = _max_shift([gain], limit)
    return Affine(
        _nearest(gain * 2.0**shift), _nearest(offset * 2.0 ** (out_frac + shift)), shift
    )


def row(coefficients: Sequence[float], in_fracs: Sequence[int], out_frac: int) -> Row:
    """Quantise ``y = sum_j c_j x_j`` (inputs with ``in_fracs``) to ``out_frac`` fraction bits,
    with one shift for the row chosen so that the largest coefficient uses 28 bits."""
    gains = [c * 2.0 ** (out_frac - f) for c, f in zip(coefficients, in_fracs, strict=True)]
    shift = _max_shift(gains)
    return Row(tuple(_nearest(g * 2.0**shift) for g in gains), shift)


@dataclass(frozen=True)
class FixedFormats:
    """Every format of the fixed-point estimator (see the table in ``docs/fixed-point.md``)."""

    speed: QFormat
    acceleration: QFormat
    torque: QFormat
    temperature: QFormat
    ratio: QFormat
    cell: QFormat
    table: QFormat

    def all(self) -> tuple[QFormat, ...]:
        """The formats in table order."""
        return (self.speed, self.acceleration, self.torque, self.temperature, self.ratio,
                self.cell, self.table)


def int_bits_for(magnitude: float) -> int:
    """Integer bits (without sign) needed to hold values up to ``magnitude``."""
    return max(0, math.ceil(math.log2(magnitude + 1e-12))) if magnitude > 1.0 else 0


def derive_formats(
    max_speed: float,
    max_output_torque: float,
    max_temperature: float,
    max_speed_gain_per_s: float,
    max_table_torque: float,
) -> FixedFormats:
    """The formats for signals with these ranges (magnitudes in SI units).

    ``max_speed`` [rad/s]: the largest speed a bound input can carry; ``max_output_torque``
    [N m]: the estimate frame's torque range; ``max_temperature`` [degC]: the ATF signal's range;
    ``max_speed_gain_per_s`` [1/s]: the largest prefilter acceleration gain; ``max_table_torque``
    [N m]: the largest |value| of the torque table (int16 words).
    """
    speed_int = int_bits_for(max_speed) + 1  # prefilter overshoot headroom
    torque_int = int_bits_for(max_output_torque) + 3  # T_s swings past the frame's range
    accel_int = int_bits_for(2.0 * max_speed_gain_per_s * 2.0**speed_int)
    temp_int = int_bits_for(max_temperature) + 1
    table_int = int_bits_for(max_table_torque)
    if speed_int > 24 or torque_int > 24 or accel_int > 28 or table_int > 14:
        raise ConfigError(
            f"Expected signal ranges that fit int32 words with >= 7 fraction bits, but got speed "
            f"{max_speed} rad/s, torque {max_output_torque} N m, table {max_table_torque} N m"
        )
    return FixedFormats(
        speed=QFormat("speed", "speeds (prefiltered, observer w_cr, w_w)", "rad/s", 32,
                      31 - speed_int),
        acceleration=QFormat("acceleration", "prefilter accelerations", "rad/s^2", 32,
                             31 - accel_int),
        torque=QFormat("torque", "torques (T_t, T_s, T_L)", "N m", 32, 31 - torque_int),
        temperature=QFormat("temperature", "ATF temperature", "degC", 32, 31 - temp_int),
        ratio=QFormat("ratio", "speed ratio w_t / w_e", "-", 32, 24),
        cell=QFormat("cell", "LUT cell position (index . fraction)", "cells", 32, 16),
        table=QFormat("table", "LUT turbine torque values", "N m", 16, 15 - table_int),
    )


def format_table(formats: FixedFormats) -> str:
    """The formats as a Markdown table: word, Q notation, fraction bits, range, resolution."""
    lines = [
        "| quantity | unit | word | Q | fraction bits | range | resolution |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in formats.all():
        low, high = f.range
        lines.append(
            f"| {f.quantity} | {f.unit} | int{f.word_bits} | {f.q_name} | {f.frac_bits} | "
            f"{low:.6g} .. {high:.6g} | {f.resolution:.3g} |"
        )
    return "\n".join(lines) + "\n"
