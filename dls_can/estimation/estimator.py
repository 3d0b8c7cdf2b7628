"""The driving-load estimator: speed prefilter -> turbine-torque model -> gear-scheduled observer.

:class:`Estimator` is what the 10 ms tick calls: ``step(sample)`` once per period, in plain
floats (``step_values`` is the same on plain values, for replay's column-wise samples). The
status rules (see ``docs/estimator.md``), worst first:

* FAULT: inputs invalid for longer than ``observer.max_hold_time``, or the state went non-finite.
* INIT: fewer fixed-gear ticks with valid inputs since start (or since a FAULT) than the slowest
  error mode needs to decay to ``observer.convergence_tolerance``.
* DEGRADED: any fault bit set this tick: the sample's own (timeouts, E2E, invalid signals),
  SIGNAL_INVALID (a non-finite or implausible speed, or ``valid`` False without a reason),
  MODEL_CLAMPED, SHIFT_IN_PROGRESS, GEAR_UNSUPPORTED, LOW_SPEED (slower than
  ``observer.min_speed``), BRAKE_UNKNOWN (a brake whose torque is not known: the switch's hold,
  or one the adaptation stage found from the residual).
* OK otherwise.

The estimator never reads a clock or a bus; it assumes it is called every ``observer.dt``.

``load_torque_std`` is the estimate's uncertainty, three independent parts added as variances
(``docs/estimator.md``), and a fourth with the adaptation stage:

* the observer's: the steady-state error covariance of its gain under the noise of the speeds
  it is given, the prefilters' own posterior speed std (not the design's inflated noise
  settings, which are tuning knobs: they give ~62 N m where the bench scatters by ~2 N m),
  plus the growth while holding through a shift or invalid inputs;
* the torque model's: its held-out error band at this operating point
  (:mod:`dls_can.torque.error_band`) times the gear's reduction 1 / (R_i R_d), since a steady
  T_t error dT_t biases T_L by dT_t / (R_i R_d); zero for a model without a band;
* the tracking lag: after a change of load the estimate trails the truth for the observer's
  time constant tau; ``|T_L,est - mean_tau(T_L,est)|`` (an exponential mean with that time
  constant) is the lag of a first-order tracker on the same course, zero when the estimate is
  steady;
* with the adaptation stage, the mass's: the observer's I_v follows the estimated mass, so its
  std reads as std(M) r_t^2 w_w' of T_L while the car accelerates (docs/adaptation.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dls_can.core.parameters import EstimatorParameters
from dls_can.core.sample import Estimate, Sample
from dls_can.core.status import EstimatorStatus, FaultReason, fault_reason, status_of
from dls_can.estimation.adaptation.ekf import GRAVITY
from dls_can.estimation.adaptation.mass_schedule import wheels_inertia
from dls_can.estimation.adaptation.stage import Adaptation
from dls_can.estimation.brakes.hold import BrakeHold
from dls_can.estimation.brakes.pressure_model import BrakeTorque, step_answer
from dls_can.estimation.input_stage import InputStage
from dls_can.estimation.observer.design import (
    GearDesign,
    ShiftDesign,
    design_observer,
    design_shift_observer,
    steady_state_covariance,
)
from dls_can.estimation.observer.gear_scheduled import GearScheduledObserver
from dls_can.estimation.observer.load_step import LoadStepDetector, step_signatures
from dls_can.estimation.observer.prefilter import EstimatorPrefilters, SpeedFilterDesign
from dls_can.torque.protocol import TorqueModel

# Fault bits and status numbers as plain ints: IntFlag arithmetic costs ~0.3 us an operation.
_HOLD_FAULTS = int(FaultReason.SHIFT_IN_PROGRESS)
_NO_GEAR = int(FaultReason.GEAR_UNSUPPORTED)
_CLAMPED = int(FaultReason.MODEL_CLAMPED)
_INVALID = int(FaultReason.SIGNAL_INVALID)
_LOW_SPEED = int(FaultReason.LOW_SPEED)
_BRAKE_UNKNOWN = int(FaultReason.BRAKE_UNKNOWN)
_INIT, _OK, _DEGRADED, _FAULT = (int(s) for s in (EstimatorStatus.INIT, EstimatorStatus.OK,
                                                  EstimatorStatus.DEGRADED, EstimatorStatus.FAULT))

#: What :meth:`Estimator.step_values` returns: T_L, T_s, T_t, w_cr, w_w, T_L std [N m, rad/s],
#: status and fault bits as ints.
StepValues = tuple[float, float, float, float, float, float, int, int]


@dataclass(frozen=True)
class EstimatorDesign:
    """What an estimator computes once from its parameters (read only, shared): the per-gear
    observer designs, the shift observer, the four speed prefilters (engine, turbine, output,
    wheel), per gear the observer's T_L variance under the prefiltered speeds' noise, and per
    gear its T_L answer to a unit load step (what the brake gain is learned through)."""

    gears: dict[int, GearDesign]
    shift: ShiftDesign
    filters: tuple[SpeedFilterDesign, SpeedFilterDesign, SpeedFilterDesign, SpeedFilterDesign]
    load_variance: dict[int, float]
    load_answers: dict[int, np.ndarray]


#: Designs by repr(parameters), as mass_schedule's grid: replay and the fleet build one estimator
#: per log with equal parameters, and the design (DAREs, matrix exponentials: 15-25 ms, and
#: 0.3-0.7 s where OpenBLAS runs its threads on a loaded host) would be repeated for each.
#: Bounded: the oldest entries are dropped.
_DESIGNS: dict[str, EstimatorDesign] = {}
_DESIGNS_SIZE = 8


def estimator_design(params: EstimatorParameters) -> EstimatorDesign:
    """The design for ``params`` (computed once per process for equal parameters)."""
    key = repr(params)
    found = _DESIGNS.get(key)
    if found is not None:
        return found
    dt = params.observer.dt
    gears = design_observer(params)
    pf = params.prefilter
    filters = (SpeedFilterDesign(pf.engine_speed, dt), SpeedFilterDesign(pf.turbine_speed, dt),
               SpeedFilterDesign(pf.output_speed, dt), SpeedFilterDesign(pf.wheel_speed, dt))
    speed_noise = np.diag([filters[2].speed_std**2, filters[3].speed_std**2])
    variance = {
        g: float(steady_state_covariance(d.Ad, d.C, d.L, np.zeros_like(d.Q), speed_noise)[3, 3])
        for g, d in gears.items()
    }
    ticks = round(3.0 / dt)  # the slowest gear's error mode is gone well within 3 s
    answers = {g: step_answer(step_signatures(d, filters[2], filters[3], ticks)[1][:, 3])
               for g, d in gears.items()}
    found = EstimatorDesign(gears, design_shift_observer(params), filters, variance, answers)
    if len(_DESIGNS) >= _DESIGNS_SIZE:
        _DESIGNS.pop(next(iter(_DESIGNS)))
    _DESIGNS[key] = found
    return found


class Estimator:
    """Driving-load estimator for one vehicle; one instance per input stream."""

    def __init__(self, params: EstimatorParameters, torque_model: TorqueModel, *,
                 kappa: float = 1.0) -> None:
        """``kappa``: the converter factor to start from (a persisted one; docs/adaptation.md)."""
        self.params = params
        self.torque_model = torque_model
        dt = params.observer.dt
        self.dt = dt
        design = estimator_design(params)
        #: Per-gear observer designs (the same ``dls-can model`` prints).
        self.designs: dict[int, GearDesign] = dict(design.gears)
        vehicle = params.vehicle
        aero_gain = (vehicle.tire_radius**3 * vehicle.aero_drag_coefficient
                     if params.observer.aero_feedforward else 0.0)
        self._observer = GearScheduledObserver(self.designs, design.shift, aero_gain)
        self._filters = EstimatorPrefilters(*design.filters)
        #: Speeds' plausibility, prefilters and the held ATF temperature (replay runs a copy
        #: ahead of the ticks for the torque model's batch call).
        self.inputs = InputStage(self._filters, dt, params.observer.max_hold_time)
        #: Per gear: the observer's T_L variance under the prefiltered speeds' noise [N m^2].
        self.load_variance = dict(design.load_variance)
        self._load_var = self.load_variance
        self._decay = {g: d.spectral_radius**2 for g, d in self.designs.items()}
        self._lag_gain = {g: 1.0 - d.spectral_radius for g, d in self.designs.items()}
        driveline = params.driveline
        #: Per gear: T_L per N m of T_t, 1 / (R_i R_d).
        self.reduction = {
            g: 1.0 / (driveline.gears[g].speed_ratio * driveline.final_drive_speed_ratio)
            for g in self.designs
        }
        self._band = getattr(torque_model, "error_band", None)
        rho = max(d.spectral_radius for d in self.designs.values())
        #: Fixed-gear valid ticks needed before the status leaves INIT.
        self.convergence_ticks = math.ceil(
            math.log(params.observer.convergence_tolerance) / math.log(rho)
        )
        self._hold_var = params.observer.load_torque_noise**2 * dt
        #: Slower than this driven-wheel speed [rad/s] the estimate is flagged LOW_SPEED.
        self._min_wheel_speed = params.observer.min_speed / params.vehicle.tire_radius
        #: After a stop the observer restarts above ``min_speed`` (docs/estimator.md, "Stops
        #: and launches"): per gear (R_i, I_cr,i) for the carrier-side shaft torque, and the flat
        #: road's rolling load [N m] for a start from rest with nothing better known.
        self._restart_after_stop = params.observer.restart_after_stop
        self._carrier = {g: (driveline.gears[g].speed_ratio, driveline.carrier_inertia_in_gear(g))
                         for g in self.designs}
        self._final_drive = driveline.final_drive_speed_ratio
        self._flat_load = (vehicle.mass * GRAVITY * vehicle.tire_radius
                           * params.adaptation.rolling_resistance)
        self._first_gear = min(self.designs)
        #: The second stage (mass, grade, kappa), None with ``[adaptation] enabled = false``.
        self.adaptation = Adaptation(params, kappa) if params.adaptation.enabled else None
        #: Prefilter updates after an initialisation before the stage takes its accelerations:
        #: the output and wheel filters start with acceleration 0 (their transient, from the
        #: design, within ``convergence_tolerance`` of the true acceleration after this many).
        self.settle_updates = max(f.settle_updates(params.observer.convergence_tolerance)
                                  for f in design.filters[2:])
        #: T_L through a brake application when a brake signal is mapped (docs/adaptation.md).
        self.brake_hold = BrakeHold(params.vehicle.tire_radius,
                                    params.vehicle.aero_drag_coefficient)
        self._pressure_threshold = params.brakes.pressure_threshold
        self._r2 = params.vehicle.tire_radius**2
        brakes = params.brakes
        self._hold = brakes.hold_load_torque
        self._inertia = params.vehicle.wheel_inertia
        self._wheels = wheels_inertia(params)  # I_v less M r_t^2, as the mass schedule takes it
        #: The brake torque from the pressure, with its gain learned (``[brakes]
        #: pressure_gain``), None when off; used on ticks with a pressure signal.
        self.brake_torque = (BrakeTorque(brakes.pressure_gain, self._inertia,
                                         design.load_answers,
                                         brakes.gain_memory / dt, params.vehicle.tire_radius,
                                         params.vehicle.aero_drag_coefficient)
                             if brakes.hold_load_torque and brakes.pressure_gain > 0.0 else None)
        #: The load-step test and correction (``[load_step]``), None when disabled.
        self.load_steps = (LoadStepDetector(self.designs, design.filters[2], design.filters[3],
                                            params.load_step, dt)
                           if params.load_step.enabled else None)
        self.reset()

    def reset(self) -> None:
        """Back to the start-up state (status INIT, nothing known)."""
        self.inputs.reset()
        self._observer.reset()
        self._good_ticks = 0
        self._excess_var = 0.0
        self._last_gear = self._first_gear
        self._lag_mean = math.nan
        self._acc_mean = math.nan
        self._stopped = False
        #: Restarts of the observer after a stop since the start (``restart_after_stop``).
        self.restarts_after_stop = 0
        self._moving_load = math.nan
        self.brake_hold.reset()
        if self.brake_torque is not None:
            self.brake_torque.reset()
        if self.load_steps is not None:
            self.load_steps.reset()
        if self.adaptation is not None:
            self.adaptation.reset()
            models = self.adaptation.observer_models()
            if models is not None:
                self._observer.schedule(*models)

    def step(self, sample: Sample) -> Estimate:
        """One tick: prefilter the speeds, estimate T_t, update the observer, rate the result."""
        load, shaft, torque, wcr, ww, std, status, faults = self.step_values(
            sample.engine_speed, sample.turbine_speed, sample.output_speed, sample.wheel_speed,
            sample.atf_temperature, sample.gear, sample.shift_active, sample.valid,
            int(sample.faults), sample.longitudinal_acceleration, sample.brake_switch,
            sample.brake_pressure)
        return Estimate(t=sample.t, load_torque=load, shaft_torque=shaft, turbine_torque=torque,
                        output_speed=wcr, wheel_speed=ww, load_torque_std=std,
                        status=status_of(status), faults=fault_reason(faults))

    def _adapt(self, adapt: Adaptation, torque: float, gear: int, fixed: bool, clean: bool,
               wheel_speed: float, accel: float, braking: bool | None,
               measured_speed: float) -> None:
        """The hook of the second stage (docs/adaptation.md): one tick of it, and the observer's
        matrices re-interpolated when the mass estimate has moved."""
        output_acc, wheel_acc = self._filters.accelerations
        adapt.tick(torque, gear, fixed, clean, wheel_speed, wheel_acc, output_acc, accel, braking,
                   measured_speed)
        models = adapt.observer_models()
        if models is not None:
            self._observer.schedule(*models)

    def step_values(self, engine_speed: float, turbine_speed: float, output_speed: float,
                    wheel_speed: float, atf_temperature: float, gear: int, shift_active: bool,
                    valid: bool, faults: int, accel: float = math.nan,
                    brake_switch: float = math.nan, brake_pressure: float = math.nan
                    ) -> StepValues:
        """:meth:`step` on plain values, returning plain values (no objects built).

        The one implementation of a tick: :meth:`step` wraps it, replay calls it directly for
        its column-wise samples. Inputs are a :class:`Sample`'s fields (``faults`` as int bits;
        the optional ESC inputs NaN when absent); returns (T_L, T_s, T_t, w_cr, w_w, T_L std,
        status as int, fault bits as int).
        """
        # A brake signal this tick (switch or pressure; NaN compares False): None without one.
        braking: bool | None = None
        if brake_switch == brake_switch or brake_pressure == brake_pressure:
            braking = brake_switch > 0.5 or brake_pressure > self._pressure_threshold
        inputs = self.inputs
        # (after a loss of the inputs the observer restarts from them, keeping T_L as the prior)
        ok, restart, we, wt, wcr, ww = inputs.advance(engine_speed, turbine_speed, output_speed,
                                                      wheel_speed, atf_temperature, valid)
        torque, clamped = self.torque_model.turbine_torque(we, wt, inputs.atf)
        adapt = self.adaptation
        model_torque = torque
        if adapt is not None:
            torque *= adapt.kappa

        obs = self._observer
        decay = self._decay
        hold = self.brake_hold
        # the brake torque as a known input when the pressure is there, else the hold
        brake = self.brake_torque
        if brake is not None and brake_pressure != brake_pressure and brake.pressure == 0.0:
            brake = None  # no pressure signal (one lost mid-brake takes its torque out first)
        if brake is None and braking and self._hold and not hold.active:
            hold.begin(obs.load_torque, self._road_load(ww))
        if restart:
            obs.initialise(wcr, ww, obs.load_torque)
            self._good_ticks = 0
        slow = ok and abs(ww) < self._min_wheel_speed
        if self._restart_after_stop and ok:
            if slow:
                self._stopped = True
            elif self._stopped and not shift_active and gear in decay:
                self._stopped = False
                self._restart_from_stop(wcr, ww, torque, gear, brake)
        steps = self.load_steps
        if steps is not None and (not ok or shift_active or gear not in decay or hold.active
                                  or braking or (brake is not None and brake.active)
                                  or self._good_ticks < self.convergence_ticks):
            steps.clear()  # the test needs the fixed-gain loop of one gear, converged
            steps = None
        if not ok:
            if valid or not faults:  # a non-finite speed, or invalid without a reason
                faults |= _INVALID
            if gear in decay and not shift_active and not inputs.lost:
                obs.predict(gear)
            self._excess_var += self._hold_var
        elif shift_active or gear not in decay:
            obs.step_shift(wcr, ww, torque)
            faults |= _HOLD_FAULTS if shift_active else _NO_GEAR
            self._excess_var += self._hold_var
        else:
            obs.step(wcr, ww, torque, gear)
            if steps is not None:
                correction = steps.update(gear, obs.innovation, obs.load_torque)
                if correction is not None:
                    obs.correct(correction)
            self._excess_var *= decay[gear]
            self._good_ticks += 1
            self._last_gear = gear
        if clamped and ok:
            faults |= _CLAMPED
        if slow or (ok and self._stopped):
            faults |= _LOW_SPEED
        if hold.active:
            faults |= _BRAKE_UNKNOWN
        if adapt is not None:
            fixed = ok and not shift_active and gear in decay
            measured = wheel_speed if ok else math.nan
            if inputs.filter_age > self.settle_updates:
                self._adapt(adapt, model_torque, gear, fixed, ok and not clamped, ww, accel,
                            braking, measured)
            else:  # the prefilters' start-up: their accelerations are not yet the car's (the
                # kinematic grade takes the measured speed, not the prefilter: it runs on)
                self._adapt(adapt, model_torque, gear, False, False, ww, accel, braking, measured)
            if adapt.braking_detected:
                faults |= _BRAKE_UNKNOWN
        if not (math.isfinite(obs.load_torque) and math.isfinite(obs.shaft_torque)):
            obs.reset()
            if self.brake_torque is not None:
                self.brake_torque.reset()  # its torque is no longer in the observer's state
            self._good_ticks = 0
            status = _FAULT
        elif inputs.invalid_time > inputs.max_hold:
            self._good_ticks = 0
            status = _FAULT
        elif self._good_ticks < self.convergence_ticks:
            status = _INIT
        elif faults:
            status = _DEGRADED
        else:
            status = _OK
        if brake is not None:
            # after the update: this tick's pressure acts over the coming tick (its speeds do
            # not show it yet), so the observer's prediction takes it from here
            # the observer's I_v, which follows the estimated mass
            inertia = (self._inertia if adapt is None
                       else self._wheels + adapt.observer_mass * self._r2)
            obs.load_torque += brake.change(brake_pressure, bool(braking), inertia)
            # at rest a brake is a reaction (whatever holds the car), not g p: not learned from
            brake.learn(obs.load_torque, ww, gear, ok and not shift_active and gear in decay
                        and not (slow and self._restart_after_stop))
        load = obs.load_torque
        if brake is not None:
            load -= brake.torque
        if hold.active:
            load = hold.value(self._road_load(ww))
            if not braking:  # released (or the signal lost): the observer restarts from it
                hold.reset()
                obs.load_torque = load
                # its speed states trail the brake's fading torque as its T_L did: restart them
                # from the prefiltered speeds too (else the lag pulls T_L below the road load)
                obs.output_speed, obs.wheel_speed = wcr, ww
        if adapt is not None:  # the reported T_L (the hold's through a brake): its grade
            adapt.observe_load(load, ww, ok and not clamped, brake is not None)
        if ok and not slow and not self._stopped and math.isfinite(load):
            self._moving_load = load  # the road load a restart after a stop starts from
        gear_now = self._last_gear
        var = self._load_var[gear_now] + self._excess_var
        if self._lag_mean == self._lag_mean:  # not NaN
            self._lag_mean += self._lag_gain[gear_now] * (load - self._lag_mean)
            lag = load - self._lag_mean
            var += lag * lag
        elif math.isfinite(load):
            self._lag_mean = load
        band = self._band
        if band is not None and torque == torque:
            spread = band(we, wt, self.inputs.atf, torque) * self.reduction[gear_now]
            var += spread * spread
        if adapt is not None:
            # the observer's I_v follows the estimated mass: an error dM of it reads as
            # dM r_t^2 w_w' of T_L while the car accelerates, through the observer's own lag
            # (the wheel acceleration's noise above its bandwidth does not reach T_L)
            acc = self._filters.accelerations[1]
            if self._acc_mean == self._acc_mean:
                self._acc_mean += self._lag_gain[gear_now] * (acc - self._acc_mean)
            else:
                self._acc_mean = acc
            inertia = adapt.observer_mass_std * self._r2 * self._acc_mean
            var += inertia * inertia
        return (load, obs.shaft_torque, torque, wcr, ww, math.sqrt(var), status, faults)

    def _restart_from_stop(self, output_speed: float, wheel_speed: float, torque: float,
                           gear: int, brake: BrakeTorque | None) -> None:
        """The first fixed-gear tick above ``min_speed`` after a stop: restart the observer.

        Below it the observer's T_L is no road load (at rest the brake and the creep torque hold
        the car; as it moves off, the wheel speed reads 0 until its second tooth edge and then
        lags by about an edge interval), and carrying that state into the drive costs a
        transient of hundreds of N m (docs/estimator.md, "Stops and launches"). The restart:
        speeds from the prefilters, T_s from the carrier equation (I_cr,i w_cr' = T_t / R_i -
        R_d T_s: the carrier inertia is small, so the prefilter's acceleration error hardly
        enters, unlike I_v w_w'), T_L from the road load known before the stop (the adaptation
        stage's grade and mass if it runs, else the last T_L reported while moving, else the
        flat road's rolling load), plus the brake torque the pressure model carries in the
        state."""
        self.restarts_after_stop += 1
        if self.adaptation is not None:
            load = self._road_load(wheel_speed)
        elif math.isfinite(self._moving_load):
            load = self._moving_load
        else:
            load = self._flat_load + self.brake_hold.aero_load(wheel_speed)
        if brake is not None:
            load += brake.torque
        ratio, inertia = self._carrier[gear]
        shaft = (torque / ratio - inertia * self._filters.accelerations[0]) / self._final_drive
        self._observer.restart(output_speed, wheel_speed, shaft, load, torque)
        if self.load_steps is not None:
            self.load_steps.clear()  # its innovations were the standstill's

    def _road_load(self, wheel_speed: float) -> float:
        """The modelled road load [N m] the brake hold follows: the adaptation's (grade and
        drag), or the drag alone without the stage."""
        adapt = self.adaptation
        if adapt is not None:
            return adapt.road_load(wheel_speed)
        return self.brake_hold.aero_load(wheel_speed)

