"""The estimator: speed prefilter, observer design, the gear-scheduled observer, one step.

Owns the paper's estimation chain for one 10 ms step: the speed prefilter (Fig. 2), the observer
design (eq. 18 discretised, Kalman or placement gains per gear, the shift observer and its
switching check), the gear-scheduled observer and :class:`Estimator` (plausibility, outage hold,
status). It never reads a clock or a bus. Imports the base layer and
:class:`~dls_can.torque.protocol.TorqueModel` from :mod:`dls_can.torque`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dls_can._lazy import lazy_exports

if TYPE_CHECKING:
    from dls_can.estimation.estimator import Estimator as Estimator
    from dls_can.estimation.observer import GearScheduledObserver as GearScheduledObserver
    from dls_can.estimation.observer_design import design_observer as design_observer
    from dls_can.estimation.observer_design import switching_stability as switching_stability
    from dls_can.estimation.prefilter import EstimatorPrefilters as EstimatorPrefilters

#: Public name -> the module that defines it (imported on first use).
_EXPORTS: dict[str, str] = {
    "Estimator": "dls_can.estimation.estimator",
    "GearScheduledObserver": "dls_can.estimation.observer",
    "design_observer": "dls_can.estimation.observer_design",
    "switching_stability": "dls_can.estimation.observer_design",
    "EstimatorPrefilters": "dls_can.estimation.prefilter",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
