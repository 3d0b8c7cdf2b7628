"""Turbine-torque models: the protocol, eq. 20, the network, the table, and their files.

Owns :class:`TorqueModel` (what the estimator asks of a model), the registry by command-line
name (``static``, ``nn``, ``lut``), the static converter model (paper eq. 20), the MLP and its
ONNX file and runtime session, the lookup table, the model's validity domain and the model
bundle (manifest, hashes). A new model is a module here plus a name in the registry
(docs/architecture.md). Imports only the base layer; the estimator and training sit above it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.torque.bundle import ModelBundle as ModelBundle
    from dls_can.torque.bundle import load_bundle as load_bundle
    from dls_can.torque.bundle import write_bundle as write_bundle
    from dls_can.torque.domain import ModelDomain as ModelDomain
    from dls_can.torque.mlp import Mlp as Mlp
    from dls_can.torque.nn_model import OnnxTorqueModel as OnnxTorqueModel
    from dls_can.torque.protocol import TorqueModel as TorqueModel
    from dls_can.torque.registry import TORQUE_MODEL_NAMES as TORQUE_MODEL_NAMES
    from dls_can.torque.registry import default_model_dir as default_model_dir
    from dls_can.torque.registry import make_torque_model as make_torque_model
    from dls_can.torque.static_converter import StaticConverterModel as StaticConverterModel
    from dls_can.torque.table import TorqueLut as TorqueLut
    from dls_can.torque.table_model import LutTorqueModel as LutTorqueModel
    from dls_can.torque.table_model import TableTorqueModel as TableTorqueModel

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "TorqueModel": "dls_can.torque.protocol",
    "make_torque_model": "dls_can.torque.registry",
    "TORQUE_MODEL_NAMES": "dls_can.torque.registry",
    "default_model_dir": "dls_can.torque.registry",
    "StaticConverterModel": "dls_can.torque.static_converter",
    "OnnxTorqueModel": "dls_can.torque.nn_model",
    "TableTorqueModel": "dls_can.torque.table_model",
    "LutTorqueModel": "dls_can.torque.table_model",
    "TorqueLut": "dls_can.torque.table",
    "ModelDomain": "dls_can.torque.domain",
    "Mlp": "dls_can.torque.mlp",
    "ModelBundle": "dls_can.torque.bundle",
    "load_bundle": "dls_can.torque.bundle",
    "write_bundle": "dls_can.torque.bundle",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
