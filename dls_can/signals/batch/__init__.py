"""The column-wise twins of the signal layer: whole logs decoded, sampled and encoded at once.

Owns :class:`BatchDecoder` (every frame's verdict and SI values, as
:class:`~dls_can.signals.input_decoder.InputDecoder` gives them frame by frame),
:func:`advance_health` and :class:`BatchSampler` (each tick's Sample from the messages' health)
and :class:`BatchOutputEncoder` (many estimate frames at once). They read the per-frame layer's
compiled tables, so a signal rule is written once; property tests hold each twin equal to its
per-frame counterpart. Imports the base layer and :mod:`dls_can.signals`; used only by replay's
batch path and ``dls-can decode`` (the tick the daemon and the bench drive stays per-frame).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.signals.batch.decoder import BatchDecoder as BatchDecoder
    from dls_can.signals.batch.decoder import BatchResult as BatchResult
    from dls_can.signals.batch.encoder import BatchOutputEncoder as BatchOutputEncoder
    from dls_can.signals.batch.health import HealthTrace as HealthTrace
    from dls_can.signals.batch.health import advance_health as advance_health
    from dls_can.signals.batch.sampler import BatchSampler as BatchSampler
    from dls_can.signals.batch.sampler import SampleColumns as SampleColumns

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "BatchDecoder": "dls_can.signals.batch.decoder",
    "BatchResult": "dls_can.signals.batch.decoder",
    "BatchOutputEncoder": "dls_can.signals.batch.encoder",
    "BatchSampler": "dls_can.signals.batch.sampler",
    "SampleColumns": "dls_can.signals.batch.sampler",
    "advance_health": "dls_can.signals.batch.health",
    "HealthTrace": "dls_can.signals.batch.health",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
