"""Pick a turbine-torque model by its command-line name: ``static``, ``nn`` or ``lut``.

``nn`` and ``lut`` read a verified model directory (default: the one shipped in the package data
``dls_can.data``); ``static`` is paper eq. 20 with the estimator's converter parameters. Each
implementation is imported only when asked for, so ``static`` needs no onnxruntime.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dls_can.errors import ConfigError

if TYPE_CHECKING:  # numpy is imported only when a model is made (not for ``--help``)
    from dls_can.torque.protocol import TorqueModel

#: The names :func:`make_torque_model` accepts.
TORQUE_MODEL_NAMES: tuple[str, ...] = ("static", "nn", "lut")


def default_model_dir() -> Path:
    """The package-data directory holding the shipped default model."""
    return Path(str(resources.files("dls_can.data")))


def make_torque_model(
    name: str, *, model_dir: Path | None = None, params: Any = None
) -> TorqueModel:
    """The torque model called ``name``.

    ``model_dir`` selects a trained model for ``nn``/``lut`` (default :func:`default_model_dir`);
    ``params`` is the :class:`dls_can.core.parameters.EstimatorParameters` whose ``converter`` the
    ``static`` model uses (default: the shipped parameters). A missing or modified model raises
    :class:`~dls_can.errors.ModelError`; nothing falls back to another model.
    """
    if name == "static":
        from dls_can.torque.static_converter import StaticConverterModel

        if params is None:
            from dls_can.core.parameters import load_parameters

            params = load_parameters()
        return StaticConverterModel(params.converter)
    if name == "nn":
        from dls_can.torque.nn_model import OnnxTorqueModel

        return OnnxTorqueModel(model_dir or default_model_dir())
    if name == "lut":
        from dls_can.torque.table_model import LutTorqueModel

        return LutTorqueModel(model_dir or default_model_dir())
    raise ConfigError(f"Expected torque model one of {list(TORQUE_MODEL_NAMES)}, but got {name!r}")
