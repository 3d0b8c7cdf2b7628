"""The turbine-torque model interface: what feeds the observer its input u = T_t.

Implementations: ``static`` (paper eq. 20, :mod:`dls_can.torque.static_converter`), ``nn`` (the ONNX
network) and ``lut`` (its interpolated table). Speeds are rad/s, temperature degC, torque N m.
Each returns, beside the torque, whether its inputs had to be clamped to the model's valid range,
so the estimator can flag it in its status. A model that does not take the temperature says so
with ``uses_temperature = False`` (see :func:`uses_temperature`): its input decoder then does not
require the ATF message at all.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@runtime_checkable
class TorqueModel(Protocol):
    """Turbine torque from engine speed, turbine speed and ATF temperature."""

    #: Short name as used on the command line (``static``, ``nn``, ``lut``).
    name: str

    def turbine_torque(
        self, engine_speed: float, turbine_speed: float, atf_temperature: float
    ) -> tuple[float, bool]:
        """One tick: (T_t [N m], clamped) from plain floats; no numpy on this path."""
        ...

    def turbine_torque_batch(
        self, engine_speed: FloatArray, turbine_speed: FloatArray, atf_temperature: FloatArray
    ) -> tuple[FloatArray, BoolArray]:
        """Many samples at once (replay); equal to calling :meth:`turbine_torque` per sample."""
        ...


def uses_temperature(model: object) -> bool:
    """Whether ``model`` reads the ATF temperature (its ``uses_temperature``; True if unsaid)."""
    return bool(getattr(model, "uses_temperature", True))
