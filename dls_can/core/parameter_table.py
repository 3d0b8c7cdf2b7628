"""Reading a parameter TOML table with every key checked (:mod:`dls_can.core.parameters`).

A :class:`ParameterTable` hands out its keys one at a time, each number checked against its
range, and refuses what is left over by name, with the closest known spelling: a typo in a
parameter file is an error, never a silently ignored key.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

from dls_can.errors import ConfigError

#: Keys that people commonly use for a ratio, each with why it is refused.
AMBIGUOUS_RATIO_KEYS = {
    "ratio": "it does not say whether input/output or output/input is meant",
    "gear_ratio": "it does not say whether input/output or output/input is meant",
    "speed_ratio": "write the data-sheet ratio (e.g. 2.921 for 2.921:1) instead",
    "reduction_ratio": "it does not say whether input/output or output/input is meant",
}


class ParameterTable:
    """A TOML table being read: tracks which keys were used so leftovers can be refused."""

    def __init__(self, data: Any, path: str, source: str) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f'{source}: Expected "{path}" to be a table, but got {data!r}')
        self.data: dict[str, Any] = data
        self.path = path
        self.source = source
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def get(self, name: str) -> Any:
        self.used.add(name)
        if name not in self.data:
            raise ConfigError(f'{self.source}: missing key "{self.key(name)}"')
        return self.data[name]

    def table(self, name: str) -> ParameterTable:
        return ParameterTable(self.get(name), self.key(name), self.source)

    def number(
        self,
        name: str,
        *,
        low: float | None = None,
        high: float | None = None,
        low_open: bool = False,
        high_open: bool = False,
        hint: str = "",
    ) -> float:
        value = self.get(name)
        return check_number(
            value, self.key(name), self.source, low, high, low_open, high_open, hint
        )

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        for name in unknown:
            if name in AMBIGUOUS_RATIO_KEYS:
                raise ConfigError(
                    f'{self.source}: key "{self.key(name)}" is refused: '
                    f"{AMBIGUOUS_RATIO_KEYS[name]}; use "
                    f'"{self.key("ratio_input_over_output")}" (2.921 for 2.921:1)'
                )
            close = difflib.get_close_matches(name, sorted(self.used), n=1)
            hint = f'; did you mean "{self.key(close[0])}"?' if close else ""
            known = ", ".join(sorted(self.used))
            raise ConfigError(
                f'{self.source}: unknown key "{self.key(name)}"{hint} (known: {known})'
            )


def check_number(
    value: Any,
    key: str,
    source: str,
    low: float | None,
    high: float | None,
    low_open: bool,
    high_open: bool,
    hint: str,
) -> float:
    """``value`` as a float, or a ConfigError naming ``key`` in ``source`` and the range."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f'{source}: Expected "{key}" to be a number, but got {value!r}')
    x = float(value)
    suffix = f" ({hint})" if hint else ""
    if not math.isfinite(x):
        raise ConfigError(f'{source}: Expected "{key}" to be finite, but got {x}{suffix}')
    if low is not None and (x <= low if low_open else x < low):
        op = ">" if low_open else ">="
        raise ConfigError(f'{source}: Expected "{key}" value {op} {low}, but got {x}{suffix}')
    if high is not None and (x >= high if high_open else x > high):
        op = "<" if high_open else "<="
        raise ConfigError(f'{source}: Expected "{key}" value {op} {high}, but got {x}{suffix}')
    return x


def read_flag(t: ParameterTable, name: str) -> bool:
    """Key ``name`` of ``t`` as a bool (true or false in the TOML, nothing else)."""
    value = t.get(name)
    if not isinstance(value, bool):
        raise ConfigError(
            f'{t.source}: Expected "{t.key(name)}" to be true or false, but got {value!r}'
        )
    return value
