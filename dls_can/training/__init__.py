"""Training a turbine-torque model from dyno data: read the data, fit, build the bundle.

Owns the dyno CSV (read, validate, write), the Levenberg-Marquardt fit of the MLP with its
metrics, and building a model folder (network, table, manifest) that :mod:`dls_can.torque`
loads. Imports the base layer and :mod:`dls_can.torque`; nothing at run time imports it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.training.dyno_data import DynoData as DynoData
    from dls_can.training.dyno_data import read_dyno_csv as read_dyno_csv
    from dls_can.training.dyno_data import write_dyno_csv as write_dyno_csv
    from dls_can.training.mlp_fit import TrainingConfig as TrainingConfig
    from dls_can.training.mlp_fit import train_mlp as train_mlp
    from dls_can.training.model_builder import BuiltModel as BuiltModel
    from dls_can.training.model_builder import build_model as build_model

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "DynoData": "dls_can.training.dyno_data",
    "read_dyno_csv": "dls_can.training.dyno_data",
    "write_dyno_csv": "dls_can.training.dyno_data",
    "TrainingConfig": "dls_can.training.mlp_fit",
    "train_mlp": "dls_can.training.mlp_fit",
    "build_model": "dls_can.training.model_builder",
    "BuiltModel": "dls_can.training.model_builder",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
