"""The gear signal's table: raw values to gear numbers (reverse -1, neutral 0, 1..10).

From a binding's ``gear_values`` in the signal map, else read from the DBC value table's names
("N", "Park", "R", "D3", "Gear 4", ...). What the decoders apply is the table this returns.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from dls_can.errors import ConfigError

#: Gear numbers a gear_values table may map to: reverse (-1), neutral (0), up to 10 forward
#: gears (the most of any production automatic transmission).
GEAR_RANGE = (-1, 10)

_NEUTRAL = {"n", "neutral", "p", "park", "0"}
_REVERSE = {"r", "reverse", "rev", "-1"}
_GEAR_NUMBER = re.compile(r"^(?:d|gear|g)?[ _]?(\d+)$", re.IGNORECASE)


def gear_values(binding_cfg: Mapping[str, Any], signal_choices: Mapping[Any, Any] | None,
                what: str) -> dict[int, int] | None:
    """Raw gear value -> gear number, from the config's ``gear_values`` or the DBC value table.

    None when neither gives one (the raw value is the gear number itself); ConfigError (``what``
    names the binding) for a table that is not raw -> gear in :data:`GEAR_RANGE`.
    """
    configured = binding_cfg.get("gear_values")
    if configured is not None:
        if not isinstance(configured, dict):
            raise ConfigError(
                f"{what}.gear_values: Expected a table raw -> gear, got {configured!r}"
            )
        try:
            mapped = {int(raw, 0): gear for raw, gear in configured.items()}
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"{what}.gear_values: Expected integer raw values and gears, got {configured!r}"
            ) from exc
        for raw, gear in mapped.items():
            if (isinstance(gear, bool) or not isinstance(gear, int)
                    or not GEAR_RANGE[0] <= gear <= GEAR_RANGE[1]):
                raise ConfigError(f"{what}.gear_values: Expected raw {raw} to map to a gear in "
                                  f"{GEAR_RANGE[0]}..{GEAR_RANGE[1]}, but got {gear!r}")
        return mapped
    if not signal_choices:
        return None  # the raw value is the gear number itself
    values: dict[int, int] = {}
    for raw, name in signal_choices.items():
        text = str(name).strip().lower()
        number = _GEAR_NUMBER.match(text)
        if text in _NEUTRAL:
            values[int(raw)] = 0
        elif text in _REVERSE:
            values[int(raw)] = -1
        elif number:
            values[int(raw)] = int(number.group(1))
    return values
