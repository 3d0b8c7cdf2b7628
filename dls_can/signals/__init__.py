"""The signal layer: DBC files, the signal map, E2E, message health, per-frame decode/encode.

Owns everything between CAN frames and SI values: the shipped and user DBC files, the signal map
(which DBC signal feeds which estimator input, units, cycle times, E2E settings), bit layouts,
the E2E profile (alive counter, CRC-8/SAE-J1850), per-message health (timeouts, error budget,
recovery), the per-frame :class:`InputDecoder` and the encoders of the estimate frame. The
compiled rules both this layer and its column-wise twins in :mod:`dls_can.signals.batch` read
live here (docs/signals.md). Imports only the base layer (:mod:`dls_can.core`,
:mod:`dls_can.errors`), never ``signals.batch``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.signals.dbc_files import load_dbc as load_dbc
    from dls_can.signals.dbc_files import load_shipped_dbc as load_shipped_dbc
    from dls_can.signals.e2e import E2eSettings as E2eSettings
    from dls_can.signals.e2e import crc8_sae_j1850 as crc8_sae_j1850
    from dls_can.signals.input_decoder import InputDecoder as InputDecoder
    from dls_can.signals.layout import SignalLayout as SignalLayout
    from dls_can.signals.layout import layout_of as layout_of
    from dls_can.signals.message_health import MessageHealth as MessageHealth
    from dls_can.signals.message_health import MessageState as MessageState
    from dls_can.signals.message_rules import REJECT_REASONS as REJECT_REASONS
    from dls_can.signals.message_rules import MessageRules as MessageRules
    from dls_can.signals.output_encoder import MessageEncoder as MessageEncoder
    from dls_can.signals.output_encoder import OutputEncoder as OutputEncoder
    from dls_can.signals.signal_map import MessageSpec as MessageSpec
    from dls_can.signals.signal_map import SignalBinding as SignalBinding
    from dls_can.signals.signal_map import SignalMap as SignalMap

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "SignalMap": "dls_can.signals.signal_map",
    "SignalBinding": "dls_can.signals.signal_map",
    "MessageSpec": "dls_can.signals.signal_map",
    "InputDecoder": "dls_can.signals.input_decoder",
    "REJECT_REASONS": "dls_can.signals.message_rules",
    "MessageRules": "dls_can.signals.message_rules",
    "OutputEncoder": "dls_can.signals.output_encoder",
    "MessageEncoder": "dls_can.signals.output_encoder",
    "MessageHealth": "dls_can.signals.message_health",
    "MessageState": "dls_can.signals.message_health",
    "SignalLayout": "dls_can.signals.layout",
    "layout_of": "dls_can.signals.layout",
    "E2eSettings": "dls_can.signals.e2e",
    "crc8_sae_j1850": "dls_can.signals.e2e",
    "load_dbc": "dls_can.signals.dbc_files",
    "load_shipped_dbc": "dls_can.signals.dbc_files",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
