"""C integer semantics on Python ints, exactly as the generated C code computes them.

Python integers never overflow, shift negatives arithmetically and divide by flooring, so each C
operation the firmware uses is spelled out here once and both the Python model and the C
generator follow these definitions:

* int32 / int64 wrap-around (two's complement, as the C conversion on gcc and every ECU compiler
  does it) for the few places that wrap on purpose (:func:`wrap_i32`, :func:`wrap_i64`).
* Saturation to a range, counted (:class:`Saturation`): states and outputs never wrap; a value
  that would leave its word is clipped and the event counted, because a silent wrap of a torque
  from +32767 to -32768 is the worst failure an ECU can have.
* Arithmetic shift right of negatives (:func:`asr`): floor division by 2^n, which is what gcc
  does for ``>>`` on signed operands (implementation-defined in C99, arithmetic on every target
  this code is meant for; the generated C only shifts left on non-negative values or not at all).
* Division truncating toward zero (:func:`div_trunc`), C99 6.5.5.
* Rounding: **round half away from zero by add-and-shift** on the magnitude
  (:func:`round_shift`): ``x >= 0: (x + 2^(n-1)) >> n``, ``x < 0: -((-x + 2^(n-1)) >> n)``. It is
  symmetric, so rounding errors of positive and negative torques do not bias T_L.
"""

from __future__ import annotations

INT16_MIN = -(1 << 15)
INT16_MAX = (1 << 15) - 1
INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
INT64_MIN = -(1 << 63)
INT64_MAX = (1 << 63) - 1
UINT32_MAX = (1 << 32) - 1


def wrap_i32(x: int) -> int:
    """``(int32_t)(uint32_t)x``: two's-complement wrap into int32."""
    return ((x + (1 << 31)) & UINT32_MAX) - (1 << 31)


def wrap_i64(x: int) -> int:
    """``(int64_t)(uint64_t)x``: two's-complement wrap into int64."""
    return ((x + (1 << 63)) & ((1 << 64) - 1)) - (1 << 63)


def asr(x: int, n: int) -> int:
    """Arithmetic shift right of a signed value (floor of x / 2^n), as gcc's ``x >> n``."""
    if n < 0:
        raise ValueError(f"Expected a shift count >= 0, but got {n}")
    return x >> n


def div_trunc(a: int, b: int) -> int:
    """C99 integer division ``a / b``: the quotient truncated toward zero."""
    if b == 0:
        raise ZeroDivisionError(f"Expected a non-zero divisor for {a} / {b}")
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def round_shift(x: int, n: int) -> int:
    """x / 2^n rounded half away from zero, by add-and-shift on the magnitude (see module doc)."""
    if n <= 0:
        if n < 0:
            raise ValueError(f"Expected a shift count >= 0, but got {n}")
        return x
    half = 1 << (n - 1)
    return (x + half) >> n if x >= 0 else -((half - x) >> n)


class Saturation:
    """Clip values to a range and count every clip (the C state's ``saturations`` counter).

    The counter is a uint32 in C; it wraps there after 4e9 events, so it wraps here too.
    """

    __slots__ = ("count",)

    def __init__(self) -> None:
        self.count = 0

    def clip(self, x: int, low: int, high: int) -> int:
        """``x`` limited to [low, high]; counts one saturation if it had to be limited."""
        if x < low:
            self.count = (self.count + 1) & UINT32_MAX
            return low
        if x > high:
            self.count = (self.count + 1) & UINT32_MAX
            return high
        return x

    def i32(self, x: int) -> int:
        """``x`` saturated to int32."""
        return self.clip(x, INT32_MIN, INT32_MAX)
