"""The estimator: the paper's observer, the adaptation stage, the brakes, and one step.

Owns the estimation chain for one 10 ms step, one idea per folder: ``observer/`` (the speed
prefilter of Fig. 2, the observer design: eq. 18 discretised, gains per gear, the shift observer
and its switching check; the gear-scheduled observer; the load-step test), ``adaptation/`` (mass,
grade and converter factor), ``brakes/`` (the brake torque from the pressure, the hold), and
:class:`Estimator` (``estimator.py``: plausibility, outage hold, status), which runs them. It
never reads a clock or a bus. Imports the base layer and
:class:`~dls_can.torque.protocol.TorqueModel` from :mod:`dls_can.torque`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports
from dls_can.speedups import activate as _activate_speedups

# Before any of the tick's modules is imported: the compiled ones, or the Python reference
# (dls_can/speedups.py: not built, out of date, or DLS_CAN_PURE_PYTHON set).
_activate_speedups()

if TYPE_CHECKING:
    from dls_can.estimation.estimator import Estimator as Estimator
    from dls_can.estimation.observer.design import design_observer as design_observer
    from dls_can.estimation.observer.design import switching_stability as switching_stability
    from dls_can.estimation.observer.gear_scheduled import (
        GearScheduledObserver as GearScheduledObserver,
    )
    from dls_can.estimation.observer.prefilter import EstimatorPrefilters as EstimatorPrefilters

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "Estimator": "dls_can.estimation.estimator",
    "GearScheduledObserver": "dls_can.estimation.observer.gear_scheduled",
    "design_observer": "dls_can.estimation.observer.design",
    "switching_stability": "dls_can.estimation.observer.design",
    "EstimatorPrefilters": "dls_can.estimation.observer.prefilter",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
