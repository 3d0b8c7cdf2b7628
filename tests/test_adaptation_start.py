"""The adaptation stage's start-up: the prefilters' transient, the regression filters' start, and
what the accelerometer may move.

Oracles, each written out here independently of the code:

* the prefilter's start-up transient by running its four equations (paper Fig. 2) on a speed
  ramp from the initialising sample (acceleration 0 there, the car already accelerating);
* the regression filters' start in closed form: two first-order stages of gain alpha answer a
  unit sample at age n with alpha^2 (n + 1) (1 - alpha)^n, so one bad sample among good ones
  leaves exactly that share (normalised by the stages' answer to all ones) in the filtered drive
  equation;
* a scalar Kalman update of the grade and the bias for the accelerometer, M and kappa untouched.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from dls_can.core.parameters import load_parameters
from dls_can.estimation.adaptation.ekf import GRAVITY, AdaptationFilter
from dls_can.estimation.adaptation.stage import Adaptation
from dls_can.estimation.estimator import Estimator
from dls_can.estimation.observer.prefilter import SpeedFilterDesign
from dls_can.torque.static_converter import StaticConverterModel
from virtual_bench.parallel_runs import EstimatorSpec, RunJob, run_job
from virtual_bench.scenario import Scenario


@pytest.mark.parametrize("name", ["wheel_speed", "output_speed", "engine_speed"])
def test_settle_updates_is_when_the_ramp_is_tracked(name: str) -> None:
    """A speed ramp of acceleration A from the initialising sample: the filter's acceleration
    error starts at -A and must stay within 1 % of A from the returned update on."""
    params = load_parameters()
    tuning = getattr(params.prefilter, name)
    dt, accel, tol = 0.01, 40.0, 0.01
    design = SpeedFilterDesign(tuning, dt)
    k1, k2 = design.gain_speed, design.gain_acceleration
    speed, acc = 100.0, 0.0  # initialised at the first measurement, acceleration 0
    errors = []
    for n in range(1, 300):
        measured = 100.0 + accel * n * dt  # exact ramp: no noise, the transient alone
        predicted = speed + dt * acc
        speed = predicted + k1 * (measured - predicted)
        acc += k2 * (measured - predicted)
        errors.append(abs(acc - accel) / accel)
    outside = [n for n, e in enumerate(errors, start=1) if e > tol]
    expected = outside[-1] + 1 if outside else 0
    assert design.settle_updates(tol) == expected
    assert 3 <= expected <= 20  # tens of ms: the filters' bandwidth (wheel: 8 updates)


def test_estimator_withholds_the_stage_until_the_prefilters_settle() -> None:
    """A launch whose speeds become valid with the car already at 4 m/s^2: the prefilters start
    with acceleration 0, so their first samples would put the whole acceleration's inertia torque
    into the drive equation as unexplained load. The drive channels must take no sample before
    the prefilters' settle time, and every sample after it."""
    params = load_parameters()
    params = dataclasses.replace(params, adaptation=dataclasses.replace(params.adaptation,
                                                                        enabled=True))
    est = Estimator(params, StaticConverterModel(params.converter))
    stage = est.adaptation
    assert stage is not None
    r = params.vehicle.tire_radius
    d = params.driveline
    taken: list[float] = []
    accel_errors: list[float] = []
    accel, v0 = 4.0, 2.5  # above min_speed (2 m/s): below it the channels take nothing
    for n in range(60):
        v = v0 + accel * 0.01 * n
        ww = v / r
        wcr = ww / d.final_drive_speed_ratio
        wt = wcr / d.gears[1].speed_ratio
        # the converter near stall (engine 210 rad/s): in the torque model's range
        est.step_values(210.0, wt, wcr, ww, 80.0, 1, False, True, 0, accel, 0.0, 0.0)
        taken.append(stage._weight[1])  # the drive channels' weight: > 0 once a sample is in
        accel_errors.append(abs(est.inputs.filters.accelerations[1] * r - accel))
    first = next(n for n, w in enumerate(taken) if w > 0.0)
    assert first == est.settle_updates  # update number settle_updates + 1 is the first taken
    assert all(b > a for a, b in zip(taken[first:], taken[first + 1:], strict=False))
    # and by then the prefilter's acceleration is the car's to within 1 %, as the design says
    assert accel_errors[first] <= 0.01 * accel < accel_errors[first - 1]


def _two_stage_weight(alpha: float, age: int) -> float:
    """Closed form: the two first-order stages' answer at ``age`` ticks to a unit sample."""
    return alpha * alpha * (age + 1) * (1.0 - alpha) ** age


def test_regression_filters_start_empty_so_no_sample_is_the_whole_past() -> None:
    """The drive equation holds exactly at every sample but the first, whose acceleration is 0
    (the prefilter's start) while the car accelerates at 3 m/s^2. The filtered equation's
    residual at the true mass and grade must be that sample's error times its closed-form share
    of the filter's memory, not the 9 % a start at the first sample leaves after 1 s."""
    params = load_parameters()
    stage = Adaptation(params)
    a = params.adaptation
    dt = params.observer.dt
    alpha = 1.0 - math.exp(-dt / a.filter_time_constant)
    r = params.vehicle.tire_radius
    d = params.driveline
    gear = 1
    r_i, r_d = d.gears[gear].speed_ratio, d.final_drive_speed_ratio
    mass = params.vehicle.mass
    wheels = params.vehicle.wheel_inertia - mass * r * r
    carrier = d.carrier_inertia_in_gear(gear)
    accel, v = 3.0, 3.0
    ww_dot = accel / r
    wcr_dot = ww_dot / r_d
    c_a = params.vehicle.aero_drag_coefficient
    shaft = (mass * r * (accel + GRAVITY * a.rolling_resistance) + wheels * ww_dot
             + r * c_a * v * v)
    torque = r_i * (carrier * wcr_dot + r_d * shaft)  # carrier: I_cr w_cr' = T_t/R_i - R_d T_s
    ticks = 99  # 0.99 s: before the first update (the gear is held 1 s first)
    for n in range(ticks):
        first = n == 0
        stage.tick(torque, gear, True, True, v / r, 0.0 if first else ww_dot,
                   0.0 if first else wcr_dot, math.nan, False)
    assert stage.excited_time == 0.0 and stage.mass == mass  # no update yet
    # the first sample's error in the drive equation: its acceleration terms are missing
    error0 = carrier * wcr_dot / r_d + wheels * ww_dot + mass * r * r * ww_dot
    share = _two_stage_weight(alpha, ticks - 1) / sum(
        _two_stage_weight(alpha, k) for k in range(ticks))
    assert stage.residual == pytest.approx(error0 * share, rel=1e-6, abs=1e-6)
    assert abs(stage.residual) < 0.01 * error0  # (a start at that sample: 9 % of it)


def test_accelerometer_moves_neither_mass_nor_kappa() -> None:
    """With a cross-covariance between M and the grade (what drive updates build), a scalar
    accelerometer update moves the grade and the bias as a Kalman update of [s, b] alone; M and
    kappa and their variances stay (their information comes only from excited drive updates)."""
    flt = AdaptationFilter(mass=1250.0, mass_std=250.0, kappa=1.0, kappa_std=0.1,
                           learn_mass=True, mass_drift=0.1, kappa_drift=1e-4, grade_change=0.001,
                           accelerometer_bias_std=0.1, tire_radius=0.287)
    P = flt.P
    P[0][0], P[2][2], P[3][3] = 40.0**2, 0.01**2, 0.05**2
    P[0][2] = P[2][0] = 0.8 * 40.0 * 0.01  # correlated M and grade
    x_before = list(flt.x)
    p_mm = P[0][0]
    z, var = 0.5, 0.02**2  # the accelerometer says g s + b = 0.5 m/s^2
    # independent: the Kalman update of [s, b] with h = [g, 1]
    pss, pbb, psb = P[2][2], P[3][3], P[2][3]
    S = GRAVITY**2 * pss + 2 * GRAVITY * psb + pbb + var
    innovation = z - (GRAVITY * x_before[2] + x_before[3])
    k_s = (GRAVITY * pss + psb) / S
    k_b = (GRAVITY * psb + pbb) / S
    flt.update_accelerometer(z, var)
    assert flt.x[0] == x_before[0] and flt.x[1] == x_before[1]
    assert flt.P[0][0] == pytest.approx(p_mm)
    assert flt.x[2] == pytest.approx(x_before[2] + k_s * innovation, rel=1e-12)
    assert flt.x[3] == pytest.approx(x_before[3] + k_b * innovation, rel=1e-12)


def test_samples_below_min_speed_are_left_out_and_the_channels_restart() -> None:
    """Creep against a held brake at 1 m/s (the converter's torque, no acceleration: a load the
    drive equation does not know), then a launch above min_speed where the equation holds at
    every sample: the filtered residual at the true mass must be 0 from the first sample above
    it (only those are in the channels), and the drive equation usable 1 s after it, not before."""
    params = load_parameters()
    stage = Adaptation(params)
    a = params.adaptation
    r = params.vehicle.tire_radius
    d = params.driveline
    gear = 1
    r_i, r_d = d.gears[gear].speed_ratio, d.final_drive_speed_ratio
    mass = params.vehicle.mass
    wheels = params.vehicle.wheel_inertia - mass * r * r
    carrier = d.carrier_inertia_in_gear(gear)
    c_a = params.vehicle.aero_drag_coefficient

    def exact(accel: float, v: float) -> tuple[float, float, float]:
        ww_dot = accel / r
        wcr_dot = ww_dot / r_d
        shaft = (mass * r * (accel + GRAVITY * a.rolling_resistance) + wheels * ww_dot
                 + r * c_a * v * v)
        return r_i * (carrier * wcr_dot + r_d * shaft), ww_dot, wcr_dot

    for _ in range(300):  # 3 s creeping against the brake: 600 N m at the wheel unexplained
        torque, _, _ = exact(0.0, 1.0)
        stage.tick(torque + 600.0 * r_i * r_d, gear, True, True, 1.0 / r, 0.0, 0.0, math.nan,
                   False)
    usable_at = None
    v = a.min_speed
    for n in range(150):
        torque, ww_dot, wcr_dot = exact(2.0, v)
        stage.tick(torque, gear, True, True, v / r, ww_dot, wcr_dot, math.nan, False)
        if n < 95:  # before any update: the residual is the channels' alone
            assert abs(stage.residual) < 1e-6 * torque / (r_i * r_d), (n, stage.residual)
        if usable_at is None and stage.monitor.drive_usable:
            usable_at = n
        v += 2.0 * 0.01
    assert usable_at == round(a.shift_settle_time / params.observer.dt) - 1


def _bench(scenario: Scenario, model: str, params_path: Path | None = None,
           adapt: bool | None = True) -> dict[str, object]:
    return run_job(RunJob.single(scenario, model, params=params_path,
                                 adapt=adapt))[0].summary()


@pytest.mark.parametrize("model", ["truth", "nn", "lut"])
def test_a_launch_at_the_nominal_mass_costs_nothing(model: str) -> None:
    """The nonlinear bench's upshift-1-2 (a launch at 40 % throttle at the nominal mass, the
    shipped sensors and ESC_Motion): one launch cannot tell the mass to the 0.1 % its 2nd-gear
    window would need, so the estimate's interval still holds the configured mass, the
    observer runs at it, and T_L is the paper's observer's (before the interval rule: steady
    0.56 / 3.02 % against 0.02 / 1.03 %, RMS 6.1 / 7.1 against 2.1 / 4.5 N m). The estimate
    itself is within 2 of its std of the plant's mass: its std is honest."""
    result, paper = run_job(RunJob(Scenario.load("upshift-1-2"),
                                   (EstimatorSpec(model, True), EstimatorSpec(model, False))))
    on, off = result.summary(), paper.summary()
    assert on["tl_rms_error_nm"] <= 1.05 * off["tl_rms_error_nm"], (on, off)  # issue 26's rule
    assert on["tl_steady_error_pct"] <= off["tl_steady_error_pct"] + 0.2, (on, off)
    mass, std = result.columns["mass_est"][-1], result.columns["mass_std_est"][-1]
    assert abs(mass - 1250.0) <= 2.0 * std, (mass, std)


@pytest.mark.slow
def test_grade_step_with_kappa_learned_and_the_accelerometer(tmp_path: Path) -> None:
    """Issue 14's acceptance with the default signal map (ESC_Motion's accelerometer mapped):
    grade step at 1650 kg with the observer at the mass (kappa learned), T_L settling <= 0.5 s
    with the truth torque, steady error <= 2 % with nn. Before the accelerometer's Schmidt update
    kappa went to 0.926 at the step (nn 10.5 %, 24 s); measured after: truth 0.02 %, 0.35 s,
    nn 0.31 %, 0.31 s."""
    scenario = Scenario.load("grade-step")
    scenario = dataclasses.replace(
        scenario, name="grade-step-1650",
        parameters=scenario.parameters.with_overrides({"vehicle.mass": 1650.0}, "test"))
    params = load_parameters()
    inertia = params.vehicle.wheel_inertia + 400.0 * params.vehicle.tire_radius**2
    path = tmp_path / "at-1650.toml"
    path.write_text(f"[vehicle]\nmass = 1650.0\nwheel_inertia = {inertia!r}\n"
                    "[adaptation]\nenabled = true\nmass_known = true\n")
    truth = _bench(scenario, "truth", path, None)
    nn = _bench(scenario, "nn", path, None)
    assert isinstance(truth["settling_time_s"], float) and truth["settling_time_s"] <= 0.5, truth
    assert isinstance(nn["tl_steady_error_pct"], float) and nn["tl_steady_error_pct"] <= 2.0, nn
    assert abs(float(nn["converter_factor"]) - 1.0) < 0.01, nn  # type: ignore[arg-type]


def test_the_stated_uncertainty_carries_the_mass_estimates() -> None:
    """The observer's I_v follows the estimated mass, so a mass error dM reads as dM r_t^2 w_w'
    of T_L while the car accelerates: the stated T_L variance with the stage on must be the one
    without the mass's uncertainty plus (std(M) r_t^2 w_w')^2, closed form, with w_w' the
    wheel acceleration through the observer's lag."""
    params = load_parameters()
    params = dataclasses.replace(params, adaptation=dataclasses.replace(params.adaptation,
                                                                        enabled=True))
    est = Estimator(params, StaticConverterModel(params.converter))
    rows = []
    r = params.vehicle.tire_radius
    d = params.driveline
    for n in range(205):
        v = 3.0 + 1.5 * 0.01 * n
        ww = v / r
        wcr = ww / d.final_drive_speed_ratio
        wt = wcr / d.gears[2].speed_ratio
        rows.append((max(1.3 * wt, 150.0), wt, wcr, ww, 80.0, 2, False, True, 0))
    # a twin fed the same ticks is in the same state (the compiled Estimator does not deepcopy)
    certain = Estimator(params, StaticConverterModel(params.converter))
    for row in rows[:-1]:
        est.step_values(*row)  # type: ignore[arg-type]
        certain.step_values(*row)  # type: ignore[arg-type]
    stage = est.adaptation
    assert stage is not None and stage._count != stage._every - 1  # next tick: no EKF update
    assert certain.adaptation is not None
    certain.adaptation.filter.P[0][0] = 0.0
    stage.filter.P[0][0] = 80.0**2
    std = est.step_values(*rows[-1])[5]  # type: ignore[arg-type]
    std0 = certain.step_values(*rows[-1])[5]  # type: ignore[arg-type]
    # the wheel acceleration through the observer's lag (its slowest error mode's gain)
    wheel_acc = est._acc_mean
    assert wheel_acc == pytest.approx(1.5 / r, rel=0.01)  # the launch's 1.5 m/s^2
    assert std * std - std0 * std0 == pytest.approx((80.0 * r * r * wheel_acc) ** 2, rel=1e-9)
