"""dls-can: real-time driving-load torque estimation from CAN bus signals.

A 4-state linear observer (Kim, Hong and Yi) on transmission output and wheel speed, fed by an
estimated turbine torque, with the DBC signal layer, a 10 ms loop, log replay and a virtual bench.

The package is one folder per layer, each importing only the layers below it (docs/architecture.md,
held by tests/test_architecture.py): base types and errors (:mod:`dls_can.core`,
:mod:`dls_can.errors`) -> :mod:`dls_can.signals` and :mod:`dls_can.logs` -> :mod:`dls_can.torque`
-> :mod:`dls_can.estimation` and :mod:`dls_can.training` -> :mod:`dls_can.runtime` ->
:mod:`dls_can.replay` -> :mod:`dls_can.cli`. The names most programs need are re-exported here,
lazily: ``import dls_can`` loads nothing heavy until a name is used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.core.parameters import EstimatorParameters as EstimatorParameters
    from dls_can.core.parameters import load_parameters as load_parameters
    from dls_can.core.sample import Estimate as Estimate
    from dls_can.core.sample import Sample as Sample
    from dls_can.core.status import EstimatorStatus as EstimatorStatus
    from dls_can.core.status import FaultReason as FaultReason
    from dls_can.errors import ConfigError as ConfigError
    from dls_can.errors import DlsCanError as DlsCanError
    from dls_can.estimation.estimator import Estimator as Estimator
    from dls_can.logs.log_reader import read_log as read_log
    from dls_can.replay.log_replay import ReplayResult as ReplayResult
    from dls_can.replay.log_replay import replay_file as replay_file
    from dls_can.runtime.tick import EstimatorTick as EstimatorTick
    from dls_can.runtime.tick import Tick as Tick
    from dls_can.runtime.tick import TickResult as TickResult
    from dls_can.runtime.tick_factory import TickSpec as TickSpec
    from dls_can.runtime.tick_factory import make_tick as make_tick
    from dls_can.signals.input_decoder import InputDecoder as InputDecoder
    from dls_can.signals.output_encoder import OutputEncoder as OutputEncoder
    from dls_can.signals.signal_map import SignalMap as SignalMap
    from dls_can.torque.protocol import TorqueModel as TorqueModel
    from dls_can.torque.registry import make_torque_model as make_torque_model
    from dls_can.version import __version__ as __version__

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "__version__": "dls_can.version",
    "DlsCanError": "dls_can.errors",
    "ConfigError": "dls_can.errors",
    "EstimatorParameters": "dls_can.core.parameters",
    "load_parameters": "dls_can.core.parameters",
    "Sample": "dls_can.core.sample",
    "Estimate": "dls_can.core.sample",
    "EstimatorStatus": "dls_can.core.status",
    "FaultReason": "dls_can.core.status",
    "SignalMap": "dls_can.signals.signal_map",
    "InputDecoder": "dls_can.signals.input_decoder",
    "OutputEncoder": "dls_can.signals.output_encoder",
    "read_log": "dls_can.logs.log_reader",
    "TorqueModel": "dls_can.torque.protocol",
    "make_torque_model": "dls_can.torque.registry",
    "Estimator": "dls_can.estimation.estimator",
    "EstimatorTick": "dls_can.runtime.tick",
    "TickResult": "dls_can.runtime.tick",
    "Tick": "dls_can.runtime.tick",
    "TickSpec": "dls_can.runtime.tick_factory",
    "make_tick": "dls_can.runtime.tick_factory",
    "replay_file": "dls_can.replay.log_replay",
    "ReplayResult": "dls_can.replay.log_replay",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
