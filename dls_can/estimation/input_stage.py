"""The tick's input stage: plausible speeds through the prefilters, the ATF temperature held.

Everything the turbine-torque model is asked about comes out of this stage (the prefiltered
engine and turbine speeds and the last valid ATF temperature), and it depends only on the
measured inputs, never on the observer, the load-step test, the brakes or the adaptation.
:class:`~dls_can.estimation.estimator.Estimator` runs it first in every tick, and replay runs a
copy of it over a whole log ahead of the ticks to ask the model about every tick in one call
(:mod:`dls_can.replay.batch_torque`): one implementation, so both ask about the same inputs.
"""

from __future__ import annotations

import math

from dls_can.estimation.observer.prefilter import EstimatorPrefilters

#: Speeds beyond this magnitude [rad/s] (95,000 rpm) are treated as invalid, not filtered: a
#: sanity bound that keeps garbage from overflowing the filters, whatever the signal layer let by.
MAX_PLAUSIBLE_SPEED = 1.0e4

#: The ATF temperature assumed until the first valid one arrives [degC].
DEFAULT_ATF = 80.0

#: What :meth:`InputStage.advance` returns: inputs usable, inputs back after being lost, and
#: the prefiltered w_e, w_t, w_cr, w_w [rad/s].
StageOutput = tuple[bool, bool, float, float, float, float]


class InputStage:
    """Plausibility of the four speeds, their prefilters and the held ATF temperature.

    Invalid or implausible speeds are not filtered: the prefilters predict instead, and after
    ``max_hold`` seconds without data the inputs count as *lost* (prefilters reset, so the
    next valid measurement starts them afresh).
    """

    __slots__ = ("filters", "dt", "max_hold", "atf", "lost", "invalid_time", "filter_age")

    def __init__(self, filters: EstimatorPrefilters, dt: float, max_hold: float) -> None:
        self.filters = filters
        self.dt = dt
        self.max_hold = max_hold
        self.reset()

    def reset(self) -> None:
        """Back to the start-up state: nothing measured yet."""
        self.filters.reset()
        #: The last valid ATF temperature [degC] (:data:`DEFAULT_ATF` before the first).
        self.atf = DEFAULT_ATF
        #: True after ``max_hold`` without valid inputs, until the next valid tick.
        self.lost = False
        #: Seconds since the last valid tick.
        self.invalid_time = 0.0
        #: Prefilter updates since start or since the inputs were lost.
        self.filter_age = 0

    def copy(self) -> InputStage:
        """An independent twin in the same state (replay advances one over a log ahead)."""
        twin = InputStage(self.filters.copy(), self.dt, self.max_hold)
        twin.filters = self.filters.copy()  # (the constructor's reset cleared the first one)
        twin.atf, twin.lost = self.atf, self.lost
        twin.invalid_time, twin.filter_age = self.invalid_time, self.filter_age
        return twin

    def advance(self, engine_speed: float, turbine_speed: float, output_speed: float,
                wheel_speed: float, atf_temperature: float, valid: bool) -> StageOutput:
        """One tick's measured inputs in; (usable, restarted, w_e, w_t, w_cr, w_w) out."""
        limit = MAX_PLAUSIBLE_SPEED
        ok = (valid and abs(engine_speed) < limit and abs(turbine_speed) < limit
              and abs(output_speed) < limit and abs(wheel_speed) < limit)  # False for NaN too
        restart = False
        if ok:
            restart = self.lost
            self.lost = False
            self.invalid_time = 0.0
            if math.isfinite(atf_temperature):
                self.atf = atf_temperature
            we, wt, wcr, ww = self.filters.update(engine_speed, turbine_speed, output_speed,
                                                  wheel_speed)
            self.filter_age += 1
        else:
            self.invalid_time += self.dt
            if self.invalid_time > self.max_hold and not self.lost:
                # Too long without data: extrapolating further is meaningless; start afresh
                # from the next valid measurement.
                self.lost = True
                self.filters.reset()
                self.filter_age = 0
            we, wt, wcr, ww = self.filters.predict()
        return ok, restart, we, wt, wcr, ww
