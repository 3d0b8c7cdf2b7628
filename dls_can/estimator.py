"""The driving-load estimator: speed prefilter -> turbine-torque model -> gear-scheduled observer.

:class:`Estimator` is what the 10 ms tick calls: ``step(sample)`` once per period, in plain
floats. ``run_batch(samples)`` gives the same numbers for a replay, evaluating the torque model
once for the whole batch (a neural model is much faster that way). The status rules (see
``docs/estimator.md``), worst first:

* FAULT: inputs invalid for longer than ``observer.max_hold_time``, or the state went non-finite.
* INIT: fewer fixed-gear ticks with valid inputs since start (or since a FAULT) than the slowest
  error mode needs to decay to ``observer.convergence_tolerance``.
* DEGRADED: any fault bit set this tick: the sample's own (timeouts, E2E, invalid signals),
  SIGNAL_INVALID (a non-finite or implausible speed, or ``valid`` False without a reason),
  MODEL_CLAMPED, SHIFT_IN_PROGRESS, GEAR_UNSUPPORTED.
* OK otherwise.

The estimator never reads a clock or a bus; it assumes it is called every ``observer.dt``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dls_can.observer import GearScheduledObserver
from dls_can.observer_design import GearDesign, design_observer, design_shift_observer
from dls_can.parameters import EstimatorParameters
from dls_can.prefilter import SpeedFilterDesign, SpeedPrefilter
from dls_can.sample import Estimate, Sample
from dls_can.status import EstimatorStatus, FaultReason
from dls_can.torque_model import TorqueModel

_HOLD_FAULTS = FaultReason.SHIFT_IN_PROGRESS
_NO_GEAR = FaultReason.GEAR_UNSUPPORTED
_CLAMPED = FaultReason.MODEL_CLAMPED
_INVALID = FaultReason.SIGNAL_INVALID

#: Speeds beyond this magnitude [rad/s] (95,000 rpm) are treated as invalid, not filtered: a
#: sanity bound that keeps garbage from overflowing the filters, whatever the signal layer let by.
MAX_PLAUSIBLE_SPEED = 1.0e4

#: Result of the front half of a tick (prefilter and outage bookkeeping).
_Front = tuple[bool, bool, bool, float, float, float, float, float, float]


class Estimator:
    """Driving-load estimator for one vehicle; one instance per input stream."""

    def __init__(self, params: EstimatorParameters, torque_model: TorqueModel) -> None:
        self.params = params
        self.torque_model = torque_model
        dt = params.observer.dt
        self.dt = dt
        #: Per-gear observer designs (the same ``dls-can model`` prints).
        self.designs: dict[int, GearDesign] = design_observer(params)
        self._observer = GearScheduledObserver(self.designs, design_shift_observer(params))
        pf = params.prefilter
        self._filters = (
            SpeedPrefilter(SpeedFilterDesign(pf.engine_speed, dt)),
            SpeedPrefilter(SpeedFilterDesign(pf.turbine_speed, dt)),
            SpeedPrefilter(SpeedFilterDesign(pf.output_speed, dt)),
            SpeedPrefilter(SpeedFilterDesign(pf.wheel_speed, dt)),
        )
        self._load_var = {g: float(d.covariance[3, 3]) for g, d in self.designs.items()}
        self._decay = {g: d.spectral_radius**2 for g, d in self.designs.items()}
        rho = max(d.spectral_radius for d in self.designs.values())
        #: Fixed-gear valid ticks needed before the status leaves INIT.
        self.convergence_ticks = math.ceil(
            math.log(params.observer.convergence_tolerance) / math.log(rho)
        )
        self._hold_var = params.observer.load_torque_noise**2 * dt
        self._max_hold = params.observer.max_hold_time
        self._first_gear = min(self.designs)
        self.reset()

    def reset(self) -> None:
        """Back to the start-up state (status INIT, nothing known)."""
        for f in self._filters:
            f.reset()
        self._observer.reset()
        self._good_ticks = 0
        self._invalid_time = 0.0
        self._excess_var = 0.0
        self._atf = 80.0
        self._last_gear = self._first_gear
        self._lost = False

    def step(self, sample: Sample) -> Estimate:
        """One tick: prefilter the speeds, estimate T_t, update the observer, rate the result."""
        front = self._front(sample)
        _, _, _, we, wt, _, _, atf, _ = front
        torque, clamped = self.torque_model.turbine_torque(we, wt, atf)
        return self._back(sample, front, torque, clamped)

    def run_batch(self, samples: Sequence[Sample]) -> list[Estimate]:
        """Replay: the same numbers as calling :meth:`step` on each sample, continuing from the
        current state, with the torque model evaluated once for the batch."""
        fronts = [self._front(s) for s in samples]
        if not fronts:
            return []
        columns = np.array([(f[3], f[4], f[7]) for f in fronts], dtype=float)
        torques, clamped = self.torque_model.turbine_torque_batch(
            columns[:, 0], columns[:, 1], columns[:, 2]
        )
        return [
            self._back(s, f, float(t), bool(c))
            for s, f, t, c in zip(samples, fronts, torques.tolist(), clamped.tolist(), strict=True)
        ]

    def _front(self, sample: Sample) -> _Front:
        """Prefilter and outage bookkeeping: (ok, restart, lost, we, wt, wcr, ww, atf, outage)."""
        inputs = (
            sample.engine_speed,
            sample.turbine_speed,
            sample.output_speed,
            sample.wheel_speed,
        )
        finite = all(abs(v) < MAX_PLAUSIBLE_SPEED for v in inputs)  # False for NaN too
        ok = sample.valid and finite
        restart = False
        fe, ft, fo, fw = self._filters
        if ok:
            restart = self._lost
            self._lost = False
            self._invalid_time = 0.0
            if math.isfinite(sample.atf_temperature):
                self._atf = sample.atf_temperature
            we = fe.update(sample.engine_speed)
            wt = ft.update(sample.turbine_speed)
            wcr = fo.update(sample.output_speed)
            ww = fw.update(sample.wheel_speed)
        else:
            self._invalid_time += self.dt
            if self._invalid_time > self._max_hold and not self._lost:
                # Too long without data: extrapolating further is meaningless; start afresh
                # from the next valid measurement, keeping T_L as the prior.
                self._lost = True
                for f in self._filters:
                    f.reset()
            we, wt, wcr, ww = fe.predict(), ft.predict(), fo.predict(), fw.predict()
        return ok, restart, self._lost, we, wt, wcr, ww, self._atf, self._invalid_time

    def _back(self, sample: Sample, front: _Front, torque: float, clamped: bool) -> Estimate:
        """Observer update and status for one tick, given the torque model's answer."""
        ok, restart, lost, _, _, wcr, ww, _, invalid_time = front
        obs = self._observer
        faults = FaultReason(sample.faults)
        gear = sample.gear
        if restart:
            obs.initialise(wcr, ww, obs.load_torque)
            self._good_ticks = 0
        if not ok:
            if sample.valid or not faults:  # a non-finite speed, or invalid without a reason
                faults |= _INVALID
            if gear in self._decay and not sample.shift_active and not lost:
                obs.predict(gear)
            self._excess_var += self._hold_var
        elif sample.shift_active or gear not in self._decay:
            obs.step_shift(wcr, ww, torque)
            faults |= _HOLD_FAULTS if sample.shift_active else _NO_GEAR
            self._excess_var += self._hold_var
        else:
            obs.step(wcr, ww, torque, gear)
            self._excess_var *= self._decay[gear]
            self._good_ticks += 1
            self._last_gear = gear
        if clamped and ok:
            faults |= _CLAMPED
        load = obs.load_torque
        if not math.isfinite(load) or not math.isfinite(obs.shaft_torque):
            obs.reset()
            self._good_ticks = 0
            status = EstimatorStatus.FAULT
        elif invalid_time > self._max_hold:
            self._good_ticks = 0
            status = EstimatorStatus.FAULT
        elif self._good_ticks < self.convergence_ticks:
            status = EstimatorStatus.INIT
        elif faults:
            status = EstimatorStatus.DEGRADED
        else:
            status = EstimatorStatus.OK
        return Estimate(
            t=sample.t,
            load_torque=obs.load_torque,
            shaft_torque=obs.shaft_torque,
            turbine_torque=torque,
            output_speed=wcr,
            wheel_speed=ww,
            load_torque_std=math.sqrt(self._load_var[self._last_gear] + self._excess_var),
            status=status,
            faults=faults,
        )
