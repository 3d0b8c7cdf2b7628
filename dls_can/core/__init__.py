"""Base types every layer shares: estimator parameters, samples and estimates, status.

Owns the values that cross layers: :class:`EstimatorParameters` (the estimator's TOML file:
vehicle, driveline, converter, prefilter, observer), :class:`Sample` (one tick's decoded inputs)
and :class:`Estimate` (one tick's output), :class:`EstimatorStatus` and :class:`FaultReason`
(the status and fault bits the estimate frame carries), and small file helpers. The base layer:
it imports only :mod:`dls_can.errors` and :mod:`dls_can.version`, and every other layer may
import it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.core.digest import file_sha256 as file_sha256
    from dls_can.core.parameters import EstimatorParameters as EstimatorParameters
    from dls_can.core.parameters import VehicleParameters as VehicleParameters
    from dls_can.core.parameters import load_parameters as load_parameters
    from dls_can.core.parameters import parse_parameters as parse_parameters
    from dls_can.core.sample import Estimate as Estimate
    from dls_can.core.sample import Sample as Sample
    from dls_can.core.status import EstimatorStatus as EstimatorStatus
    from dls_can.core.status import FaultReason as FaultReason

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "EstimatorParameters": "dls_can.core.parameters",
    "VehicleParameters": "dls_can.core.parameters",
    "load_parameters": "dls_can.core.parameters",
    "parse_parameters": "dls_can.core.parameters",
    "Sample": "dls_can.core.sample",
    "Estimate": "dls_can.core.sample",
    "EstimatorStatus": "dls_can.core.status",
    "FaultReason": "dls_can.core.status",
    "file_sha256": "dls_can.core.digest",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
