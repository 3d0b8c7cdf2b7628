"""The live view's model: what ``dls-can monitor`` shows of the estimator on a bus.

Owns :class:`BusMonitor` (the inputs through the daemon's own decoder with each message's
health, the estimate frames decoded, T_L's history, the live error against a rig's truth) and
the panels drawn from its snapshots (``view``, needing rich). Imports every layer below it:
the signal layer for decoding and :mod:`dls_can.replay.truth` for the truth sources; no bus is
opened here (the CLI's reader feeds it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.monitor.bus_monitor import BusMonitor as BusMonitor
    from dls_can.monitor.bus_monitor import Snapshot as Snapshot

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "BusMonitor": "dls_can.monitor.bus_monitor",
    "Snapshot": "dls_can.monitor.bus_monitor",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
