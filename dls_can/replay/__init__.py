"""Replay of recorded logs through the tick, and the accuracy metrics against a truth.

Owns :func:`replay_file` (the daemon's tick at the log's tick times, frame for frame), its
column-wise path for the float tick, the accuracy metrics ``dls-can bench`` reports too, and
the truth-source interface by which a rig (the virtual bench) contributes its truth frames,
and fleet replay (many logs as tasks on local processes or a Dask cluster, a Parquet dataset).
Imports every layer below it, :mod:`dls_can.signals.batch` included; knows no bench message.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.replay.accuracy import AccuracyMetrics as AccuracyMetrics
    from dls_can.replay.accuracy import MetricSettings as MetricSettings
    from dls_can.replay.accuracy import accuracy_metrics as accuracy_metrics
    from dls_can.replay.fleet import FleetReport as FleetReport
    from dls_can.replay.fleet import expand_inputs as expand_inputs
    from dls_can.replay.fleet import run_fleet as run_fleet
    from dls_can.replay.log_replay import ReplayResult as ReplayResult
    from dls_can.replay.log_replay import replay_columns as replay_columns
    from dls_can.replay.log_replay import replay_file as replay_file
    from dls_can.replay.log_replay import replay_files as replay_files
    from dls_can.replay.truth import LogFrames as LogFrames
    from dls_can.replay.truth import TickTruth as TickTruth
    from dls_can.replay.truth import TruthSource as TruthSource

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "replay_file": "dls_can.replay.log_replay",
    "replay_files": "dls_can.replay.log_replay",
    "replay_columns": "dls_can.replay.log_replay",
    "ReplayResult": "dls_can.replay.log_replay",
    "accuracy_metrics": "dls_can.replay.accuracy",
    "AccuracyMetrics": "dls_can.replay.accuracy",
    "MetricSettings": "dls_can.replay.accuracy",
    "TruthSource": "dls_can.replay.truth",
    "TickTruth": "dls_can.replay.truth",
    "LogFrames": "dls_can.replay.truth",
    "FleetReport": "dls_can.replay.fleet",
    "expand_inputs": "dls_can.replay.fleet",
    "run_fleet": "dls_can.replay.fleet",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
