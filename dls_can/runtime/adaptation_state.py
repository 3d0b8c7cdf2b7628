"""The converter factor kappa kept across daemon restarts: a small JSON file, written atomically.

kappa changes over months (converter wear, a fluid change), not minutes, so the daemon reads it
once at start (``--adaptation-state FILE``; a missing file means kappa = 1) and writes it when it
stops, through :func:`~dls_can.core.output_files.write_json` (temporary file, fsync, rename: a
crash leaves the old file or the new one, never half of one). Writing only at the stop keeps file
I/O off the 10 ms tick; a crash loses that session's learning, not the stored value.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from dls_can.core.output_files import write_json
from dls_can.errors import ConfigError

#: kappa outside this band is refused: no converter is 50 % off its model.
KAPPA_RANGE = (0.5, 1.5)
FORMAT = "dls-can adaptation state 1"


def read_kappa(path: Path) -> float:
    """kappa from the state file at ``path``; 1.0 if there is none yet."""
    if not path.exists():
        return 1.0
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: Expected a dls-can adaptation state (JSON), but it cannot "
                          f"be read: {exc}") from exc
    kappa = data.get("converter_factor") if isinstance(data, dict) else None
    if (not isinstance(kappa, int | float) or isinstance(kappa, bool) or not math.isfinite(kappa)
            or not KAPPA_RANGE[0] <= kappa <= KAPPA_RANGE[1]):
        raise ConfigError(f'{path}: Expected "converter_factor" a number in {KAPPA_RANGE[0]}..'
                          f"{KAPPA_RANGE[1]}, but got {kappa!r}")
    return float(kappa)


def write_kappa(path: Path, kappa: float, *, learned: bool) -> None:
    """Store kappa atomically (``learned``: whether this session learned it or held it)."""
    if not math.isfinite(kappa):
        return  # never store garbage; the old value stays
    kappa = min(max(kappa, KAPPA_RANGE[0]), KAPPA_RANGE[1])
    write_json(path, {"format": FORMAT, "converter_factor": kappa, "learned": learned,
                      "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
