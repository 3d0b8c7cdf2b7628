"""The second stage: mass / grade / kappa EKF, excitation gating, mass-scheduled observer.

Oracle: the drive equation (eq. 12 with the carrier-side shaft torque) written out again here in
closed form for a car of known mass on a known road; the filter must find what generated the data.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

from dls_can.core.parameters import EstimatorParameters, load_parameters
from dls_can.estimation.adaptation.ekf import GRAVITY, AdaptationFilter
from dls_can.estimation.adaptation.event import LearningEvent, chi_square_quantile
from dls_can.estimation.adaptation.excitation import ExcitationMonitor
from dls_can.estimation.adaptation.mass_schedule import MassSchedule, grid_masses, with_mass
from dls_can.estimation.adaptation.stage import Adaptation
from dls_can.estimation.observer.design import design_observer
from dls_can.estimation.observer.gear_scheduled import _gain, _model

R_T = 0.287
MU = 0.015
C_A = 0.2367


def drive_torque(mass: float, accel: float, grade: float, speed: float, wheels: float) -> float:
    """Closed form: the wheel torque a car needs, eq. 12 + inertia (grade as rise over run)."""
    s = grade / math.sqrt(1.0 + grade * grade)
    return (mass * R_T * (accel + GRAVITY * (s + MU)) + wheels * accel / R_T
            + R_T * C_A * speed * abs(speed))


def _filter(learn_mass: bool, mass: float = 1250.0, kappa: float = 1.0) -> AdaptationFilter:
    return AdaptationFilter(mass=mass, mass_std=250.0, kappa=kappa, kappa_std=0.1,
                            learn_mass=learn_mass, mass_drift=0.1, kappa_drift=1e-4,
                            grade_change=0.002, accelerometer_bias_std=0.1, tire_radius=R_T)


def _trip(n: int = 3000, dt: float = 0.1, seed: int = 3) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """Accelerations (launches and cruises), grade (slow hills) and speed over a synthetic trip."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    accel = 1.2 * np.sin(2 * np.pi * t / 23.0) * (np.sin(2 * np.pi * t / 61.0) > -0.3)
    accel += 0.05 * rng.standard_normal(n)
    grade = 0.04 * np.sin(2 * np.pi * t / 97.0) + 0.01 * np.sin(2 * np.pi * t / 31.0)
    speed = 15.0 + np.cumsum(accel) * dt
    return accel, grade, speed


@pytest.mark.parametrize("mass", [1100.0, 1450.0, 1650.0])
def test_mass_and_grade_from_the_drive_equation(mass: float) -> None:
    accel, grade, speed = _trip()
    flt = _filter(True)
    wheels = 4.0
    rng = np.random.default_rng(1)
    grade_err = []
    for k, (acc, gr, v) in enumerate(zip(accel, grade, speed, strict=True)):
        u = drive_torque(mass, acc, gr, v, wheels) + 5.0 * rng.standard_normal()
        d = wheels * acc / R_T + R_T * C_A * v * abs(v)
        flt.predict(0.1, abs(v) * 0.1)
        flt.update_drive(u, d, R_T * (acc + GRAVITY * MU), 10.0**2, bool(abs(acc) > 0.25))
        if k > 1000:
            grade_err.append(flt.grade_sine - gr / math.sqrt(1 + gr * gr))
    assert flt.mass == pytest.approx(mass, rel=0.01)
    assert math.sqrt(np.mean(np.square(grade_err))) < 0.002  # 0.2 %-points


def test_kappa_with_the_mass_known() -> None:
    accel, grade, speed = _trip()
    mass, kappa = 1250.0, 0.9
    flt = _filter(False)
    for acc, gr, v in zip(accel, grade, speed, strict=True):
        wheel_torque = drive_torque(mass, acc, gr, v, 4.0)
        u = wheel_torque / kappa  # the model says 1/kappa times the torque the car gets
        d = 4.0 * acc / R_T + R_T * C_A * v * abs(v)
        flt.predict(0.1, abs(v) * 0.1)
        flt.update_drive(u, d, R_T * (acc + GRAVITY * MU), 10.0**2, bool(abs(acc) > 0.25))
    assert flt.kappa == pytest.approx(kappa, abs=0.005)
    assert flt.mass == 1250.0  # held exactly: zero variance


def test_unexcited_updates_move_neither_mass_nor_kappa() -> None:
    """The Schmidt update: gain rows zeroed, covariance consistent (stays symmetric, PSD)."""
    flt = _filter(True)
    for _ in range(500):
        flt.predict(0.1, 2.0)
        flt.update_drive(900.0, 20.0, R_T * GRAVITY * MU, 100.0, False)  # a 1500 kg car's torque
    assert flt.mass == 1250.0
    P = np.array(flt.P)
    assert np.allclose(P, P.T) and np.min(np.linalg.eigvalsh(P)) > -1e-9
    assert flt.grade_sine > 0.0  # the unexplained torque went into the grade


def _event(grade: Callable[[int], float]) -> tuple[AdaptationFilter, LearningEvent]:
    """10 s at 1 m/s^2 with the mass learned to 30 kg and the grade known to 0.2 %-points, the
    true grade ``grade(k)`` at update k. The filter in use takes the updates with M held, the
    event's trial with M free."""
    mass, wheels, v = 1250.0, 4.0, 10.0
    flt = _filter(True)
    flt.P[0][0] = 30.0**2
    flt.P[2][2] = 0.002**2
    event = LearningEvent(flt)
    for k in range(100):
        u = drive_torque(mass, 1.0, grade(k), v, wheels)
        d = wheels * 1.0 / R_T + R_T * C_A * v * abs(v)
        a = R_T * (1.0 + GRAVITY * MU)
        flt.predict(0.1, v * 0.1)
        event.trial.predict(0.1, v * 0.1)
        event.add(*event.trial.update_drive(u, d, a, 10.0**2, True))
        flt.update_drive(u, d, a, 10.0**2, False)
        v += 0.1
    return flt, event


def test_a_grade_jump_within_an_event_is_not_read_as_mass() -> None:
    """A grade jumping 0 -> 5 % after 2 s (as over a brake or a stop the filter did not see):
    the jump's innovation is far beyond its spread, so it moves the trial's grade only, and the
    mass stays (measured: +24 kg without the gate, SLOW_GATE = inf)."""
    flt, event = _event(lambda k: 0.05 if k >= 20 else 0.0)
    flt.take(event.trial, event.share)
    assert flt.mass == pytest.approx(1250.0, rel=0.01)
    assert 100.0 * flt.grade_sine == pytest.approx(100.0 * 0.05 / math.sqrt(1.0025), abs=0.1)


def test_an_event_noisier_than_its_model_is_taken_by_its_share() -> None:
    """Drive torques with noise three times the std the filter assumes (a torque model far off
    its band): each innovation mostly within SLOW_GATE of its own spread, their normalised
    squares together ~9 times their count, so the event is taken by the share chi-square
    quantile / sum (scipy's quantile, the sum recomputed here from the residuals) and the mass
    moves by that share of what the trial learned."""
    from scipy.stats import chi2

    rng = np.random.default_rng(8)
    mass, wheels, v = 1400.0, 4.0, 10.0
    flt = _filter(True)
    event = LearningEvent(flt)
    nis = 0.0
    for k in range(60):
        acc = 0.5 + 1.5 * abs(math.sin(0.2 * k))
        u = drive_torque(mass, acc, 0.0, v, wheels) + 30.0 * rng.standard_normal()
        d = wheels * acc / R_T + R_T * C_A * v * abs(v)
        a = R_T * (acc + GRAVITY * MU)
        flt.predict(0.1, v * 0.1)
        event.trial.predict(0.1, v * 0.1)
        residual, variance = event.trial.update_drive(u, d, a, 10.0**2, True)
        event.add(residual, variance)
        nis += residual * residual / variance
        flt.update_drive(u, d, a, 10.0**2, False)
    share = chi2.ppf(0.999, 60) / nis
    assert 0.05 < share < 0.3
    assert event.share == pytest.approx(share, rel=0.01)
    before, learned = flt.mass, event.trial.mass
    flt.take(event.trial, event.share)
    assert flt.mass - before == pytest.approx(event.share * (learned - before), rel=1e-9)


def test_a_consistent_event_is_taken_whole() -> None:
    """A constant grade: the innovations within their spread, share 1, and the filter takes
    the trial's state and covariance exactly."""
    flt, event = _event(lambda k: 0.0)
    assert event.nis <= chi_square_quantile(event.updates)
    assert event.share == 1.0
    flt.take(event.trial, event.share)
    assert flt.x == event.trial.x and flt.P == event.trial.P


@pytest.mark.parametrize("dof", [10, 40, 100, 400])
def test_the_consistency_quantile_is_the_chi_square_one(dof: int) -> None:
    """Wilson-Hilferty's cube-root normal approximation against scipy's exact quantile."""
    from scipy.stats import chi2

    assert chi_square_quantile(dof) == pytest.approx(chi2.ppf(0.999, dof), rel=0.01)


def test_a_load_beyond_the_gate_while_coasting_is_held_out() -> None:
    """hold_on_load: a load 3 std beyond the prediction (a brake coming on) updates nothing; a
    smaller one, or less load than predicted, updates the grade as usual."""
    flt = _filter(True)
    flt.P[2][2] = 0.002**2
    d, a = R_T * C_A * 100.0, R_T * GRAVITY * MU
    flat = 1250.0 * a + d  # the coasting car's drive torque on the flat, in closed form
    x0, p0 = list(flt.x), [row[:] for row in flt.P]
    # 300 N m more torque than the observed deceleration needs: an unexplained load, a brake
    flt.update_drive(flat + 300.0, d, a, 10.0**2, False, hold_on_load=True)
    assert (flt.x, flt.P) == (x0, p0)
    flt.update_drive(flat - 300.0, d, a, 10.0**2, False, hold_on_load=True)  # less load
    assert flt.grade_sine < -0.001
    flt = _filter(True)
    flt.P[2][2] = 0.002**2
    flt.update_drive(flat + 5.0, d, a, 10.0**2, False, hold_on_load=True)  # within the noise
    assert flt.grade_sine > 0.0


def test_accelerometer_gives_the_grade_and_its_bias() -> None:
    flt = _filter(True, mass=1450.0)
    flt.P[0][0] = 1.0  # mass (nearly) known: the drive equation pins the grade, the IMU its bias
    rng = np.random.default_rng(5)
    for k in range(2000):
        gr = 0.03 + 0.02 * math.sin(k / 100.0)
        s = gr / math.sqrt(1 + gr * gr)
        u = drive_torque(1450.0, 0.0, gr, 20.0, 4.0)
        flt.predict(0.1, 2.0)
        flt.update_drive(u, R_T * C_A * 400.0, R_T * GRAVITY * MU, 100.0, False)
        flt.update_accelerometer(GRAVITY * s + 0.08 + 0.05 * rng.standard_normal(), 0.05**2)
    assert flt.x[3] == pytest.approx(0.08, abs=0.01)


def _steady_cruise(flt: AdaptationFilter, mass: float, bias: float) -> None:
    """300 s at a constant 80 km/h up a constant 3 % grade: no excitation, so the drive
    equation is taken unexcited (grade, bias and torque error only, M and kappa held)."""
    rng = np.random.default_rng(11)
    v, gr = 22.2, 0.03
    s = gr / math.sqrt(1 + gr * gr)
    for _ in range(3000):
        u = drive_torque(mass, 0.0, gr, v, 4.0) + 10.0 * rng.standard_normal()
        flt.predict(0.1, v * 0.1)
        flt.update_drive(u, R_T * C_A * v * v, R_T * GRAVITY * MU, 10.0**2, False)
        flt.update_accelerometer(GRAVITY * s + bias + 0.05 * rng.standard_normal(), 0.05**2)


def test_a_steady_cruise_teaches_the_bias_once_the_mass_is_known() -> None:
    """Issue 26, item 3. At constant speed the drive equation gives the grade as
    (u - d) / (M g r_t) - mu_r: its grade is only as good as M is known. With M known to 1 %
    (learned on earlier launches) the cruise teaches the accelerometer's 0.08 m/s^2 bias to
    within 0.01 m/s^2 (oracle: the bias the data was made with)."""
    known = _filter(True, mass=1450.0)
    known.P[0][0] = 14.5**2
    _steady_cruise(known, 1450.0, 0.08)
    assert known.x[3] == pytest.approx(0.08, abs=0.01)
    assert known.std(3) < 0.01


@pytest.mark.xfail(strict=True, reason=(
    "open (issue 26, item 3): with the prior's +-20 % on M a 300 s unexcited cruise with an "
    "accelerometer drifts the bias to -0.065 m/s^2 (truth 0.08, the mass exact) while its std "
    "falls to 0.030: the drive Jacobian's M column -(a + c s) is relinearised at the moving "
    "grade estimate, which the Schmidt update's cross-covariance does not allow for. A linear "
    "filter with that column fixed at the true grade ends at 0.116 +- 0.069 (consistent); "
    "docs/adaptation.md, 'What is identifiable: the accelerometer's bias'"))
def test_a_steady_cruise_with_the_mass_unknown_does_not_claim_the_bias() -> None:
    """With the prior's +-20 % on M (nothing excited: M held) the grade from the drive
    equation is uncertain by 20 % of (sin theta + mu_r), about 0.09 m/s^2 in bias: the bias
    cannot be learned, and the filter must say so (its estimate within 2 of its std of the
    bias the data was made with, for the right mass and for a car 200 kg off)."""
    for mass in (1250.0, 1450.0):
        unknown = _filter(True, mass=1250.0)
        _steady_cruise(unknown, mass, 0.08)
        assert unknown.mass == 1250.0
        assert abs(unknown.x[3] - 0.08) <= 2.0 * unknown.std(3), (mass, unknown.x[3])


def test_excitation_monitor_gates() -> None:
    mon = ExcitationMonitor(shift_settle_time=1.0, min_acceleration=0.25, min_speed=2.0)
    for _ in range(100):
        mon.tick(0.01, 2, True, True, False, 10.0, 1.0, True)
    assert not mon.drive_usable  # 0.99 s in gear (the first tick only notes the gear)
    mon.tick(0.01, 2, True, True, False, 10.0, 1.0, True)
    assert mon.drive_usable and mon.excited
    mon.tick(0.01, 2, True, True, False, 10.0, 1.0, False)
    assert mon.drive_usable and not mon.excited  # no traction
    for _ in range(99):
        mon.tick(0.01, 2, True, True, False, 10.0, 1.0, True)
    assert not mon.excited  # traction for 0.99 s only
    mon.tick(0.01, 2, True, True, False, 10.0, 0.1, True)
    assert not mon.excited  # no acceleration
    mon.tick(0.01, 2, True, True, False, 10.0, -1.0, True)
    assert mon.drive_usable and not mon.excited  # a deceleration (a brake could hide in it)
    mon.tick(0.01, 3, True, True, False, 10.0, 1.0, True)
    assert not mon.drive_usable  # a gear change starts the settle time again
    for _ in range(200):
        mon.tick(0.01, 3, True, True, True, 10.0, 1.0, True)
    assert not mon.drive_usable  # braking
    for _ in range(200):
        mon.tick(0.01, 3, True, True, False, 1.0, 1.0, True)
    assert not mon.drive_usable  # too slow


def test_schedule_equals_the_direct_design_at_grid_masses() -> None:
    params = load_parameters()
    schedule = MassSchedule(params)
    for mass in grid_masses(params)[::2]:
        direct = design_observer(with_mass(params, mass))
        models, gains = schedule.at(mass)
        for gear, d in direct.items():
            assert models[gear] == pytest.approx(_model(d), rel=1e-12, abs=1e-15)
            assert gains[gear] == pytest.approx(_gain(d), rel=1e-12, abs=1e-15)


def test_schedule_between_grid_masses_is_the_design_there() -> None:
    """Interpolated in 1/I_v: within 1e-4 of each element (linear in M would be 1.4 % off)."""
    params = load_parameters()
    schedule = MassSchedule(params)
    for mass in (1025.0, 1372.0, 1777.0):
        direct = design_observer(with_mass(params, mass))
        models, gains = schedule.at(mass)
        for gear, d in direct.items():
            exact = np.array(_model(d))
            assert np.max(np.abs(np.array(models[gear]) - exact) / (np.abs(exact) + 1e-9)) < 1e-4
            gain = np.array(_gain(d))
            assert np.max(np.abs(np.array(gains[gear]) - gain)) < 2e-3 * np.max(np.abs(gain))


def test_with_mass_keeps_the_wheels_inertia() -> None:
    params = load_parameters()
    heavy = with_mass(params, 1650.0)
    v, h = params.vehicle, heavy.vehicle
    assert h.wheel_inertia - h.mass * R_T**2 == pytest.approx(v.wheel_inertia - v.mass * R_T**2)
    assert h.wheel_inertia == pytest.approx(107.0 + 400.0 * R_T**2)


def _stage_inputs(mass: float, acc: float, grade: float, v: float, gear: int,
                  p: EstimatorParameters) -> tuple[float, float, float, float]:
    """The tick inputs (T_t, w_w, w_w', w_cr') a car of ``mass`` produces, in closed form."""
    d = p.driveline
    r_i, r_d = d.gears[gear].speed_ratio, d.final_drive_speed_ratio
    wheels = p.vehicle.wheel_inertia - p.vehicle.mass * R_T**2
    ww_dot = acc / R_T
    t_s = drive_torque(mass, acc, grade, v, wheels)
    wcr_dot = ww_dot / r_d
    # carrier: I_cr,i w_cr' = T_t / R_i - R_d T_s
    torque = r_i * (d.carrier_inertia_in_gear(gear) * wcr_dot + r_d * t_s)
    return torque, v / R_T, ww_dot, wcr_dot


@pytest.mark.parametrize("mass", [1100.0, 1650.0])
def test_stage_learns_the_mass_through_its_filters_and_gates(mass: float) -> None:
    params = load_parameters()
    stage = Adaptation(params)
    accel, grade, speed = _trip(n=30000, dt=0.01)  # 300 s
    for acc, gr, v in zip(accel, grade, speed, strict=True):
        torque, ww, ww_dot, wcr_dot = _stage_inputs(mass, acc, gr, v, 2, params)
        stage.tick(torque, 2, True, True, ww, ww_dot, wcr_dot, math.nan, False)
    # measured: 1100 -> 1120 kg (+1.8 %), 1650 -> 1648 kg; the grade takes what the mass leaves
    assert stage.mass == pytest.approx(mass, rel=0.025)
    assert stage.grade_pct == pytest.approx(100 * grade[-1], abs=0.3)


def test_stage_detects_braking_without_a_signal() -> None:
    params = load_parameters()
    stage = Adaptation(params)
    flags, grades = [], []
    for k in range(1500):
        braking = 800 <= k < 1000
        acc = -2.0 if braking else 0.0
        torque, ww, ww_dot, wcr_dot = _stage_inputs(1250.0, 0.0, 0.0, 20.0, 3, params)
        if braking:  # coasting (no drive torque) and a brake of 700 N m slows the car
            torque = 0.0
            ww_dot = acc / R_T
            wcr_dot = ww_dot * params.driveline.final_drive_ratio_input_over_output
        stage.tick(torque, 3, True, True, ww, ww_dot, wcr_dot, math.nan, None)
        flags.append(stage.braking_detected)
        grades.append(stage.grade_pct)
    flags_arr = np.array(flags)
    assert not flags_arr[:800].any()
    assert flags_arr[850:1000].all()
    assert not flags_arr[1200:].any()
    assert stage.mass == pytest.approx(1250.0, abs=1.0)  # never learned through the brake
    # the brake coming on is held out of the grade (measured 0.80 %-points at most before the
    # detection; 1.80 when every update could move the grade)
    assert max(abs(g) for g in grades[790:1000]) < 1.0


def test_braking_detection_ends_when_the_car_pulls_away_on_a_new_grade() -> None:
    """The grade changes under a detected brake (flat -> 3 % uphill over 64 m: 106 N m at 1250 kg
    that the held reference cannot explain); once the driver pulls away the detection must end
    and the grade come back, not stay latched by the stale reference."""
    params = load_parameters()
    stage = Adaptation(params)
    stage.filter.P[0][0] = 30.0**2  # the mass learned before (30 kg: the real trip's at 270 s)
    r_d = params.driveline.final_drive_ratio_input_over_output
    flags, v = [], 20.0
    for k in range(2800):
        if k < 800:  # cruise on the flat
            acc, grade = 0.0, 0.0
        elif k < 1200:  # coast and a 700 N m brake, onto the hill
            acc, grade = -2.0, 0.03 * (k - 800) / 400
        else:  # the driver pulls away at 0.5 m/s^2 on the 3 % hill
            acc, grade = 0.5, 0.03
        v += acc * 0.01
        torque, ww, ww_dot, wcr_dot = _stage_inputs(1250.0, acc, grade, v, 3, params)
        if 800 <= k < 1200:
            torque, wcr_dot = 0.0, ww_dot * r_d
        stage.tick(torque, 3, True, True, ww, ww_dot, wcr_dot, math.nan, None)
        flags.append(stage.braking_detected)
    flags_arr = np.array(flags)
    assert flags_arr[850:1200].all()
    assert not flags_arr[1300:].any()  # within 1 s of the pull-away (the filters' lag)
    assert stage.grade_pct == pytest.approx(3.0, abs=0.2)
    assert stage.mass == pytest.approx(1250.0, rel=0.03)


def test_disabled_adaptation_is_the_papers_estimator() -> None:
    from dls_can.estimation.estimator import Estimator
    from dls_can.torque.static_converter import StaticConverterModel

    params = load_parameters()
    off = dataclasses.replace(params, adaptation=dataclasses.replace(params.adaptation,
                                                                     enabled=False))
    est = Estimator(off, StaticConverterModel(off.converter))
    assert est.adaptation is None


def test_enabled_stage_feeds_the_mass_back_into_the_observer() -> None:
    """With the stage on, the observer runs the schedule's matrices at the estimated mass."""
    from dls_can.estimation.estimator import Estimator
    from dls_can.torque.static_converter import StaticConverterModel

    params = load_parameters()
    on = dataclasses.replace(params, adaptation=dataclasses.replace(params.adaptation,
                                                                    enabled=True))
    est = Estimator(on, StaticConverterModel(on.converter))
    assert est.adaptation is not None
    est.adaptation.filter.x[0] = 1650.0
    est.adaptation.filter.P[0][0] = 20.0**2  # learned to 20 kg: the observer takes 1610 kg
    est.step_values(200.0, 150.0, 60.0, 18.0, 80.0, 2, False, True, 0)
    assert est.adaptation.observer_mass == pytest.approx(1650.0 - 2.0 * 20.0)
    models, gains = MassSchedule(on).at(1610.0)
    assert est._observer._models == models and est._observer._gains == gains


@pytest.mark.parametrize("between", [1, pytest.param(4, marks=pytest.mark.slow)])
def test_common_lyapunov_function_over_gears_and_masses(between: int) -> None:
    """One P for every gear at every grid mass and between them: switching gears and moving the
    mass estimate, at any rate, cannot make the observer's error grow (measured: rho 0.972)."""
    from dls_can.estimation.adaptation.mass_schedule import mass_switching_stability

    analysis = mass_switching_stability(load_parameters(), between=between)
    assert analysis.common_lyapunov is not None
    assert analysis.contraction < 0.99


def test_stage_learns_kappa_with_the_mass_known() -> None:
    """mass_known: a model 1/0.9 too strong (a converter 10 % weak) gives kappa ~ 0.9."""
    params = load_parameters()
    known = dataclasses.replace(params, adaptation=dataclasses.replace(params.adaptation,
                                                                       mass_known=True))
    stage = Adaptation(known)
    accel, grade, speed = _trip(n=30000, dt=0.01)
    for acc, gr, v in zip(accel, grade, speed, strict=True):
        torque, ww, ww_dot, wcr_dot = _stage_inputs(1250.0, acc, gr, v, 2, known)
        stage.tick(torque / 0.9, 2, True, True, ww, ww_dot, wcr_dot, math.nan, False)
    assert stage.mass == 1250.0
    assert stage.kappa == pytest.approx(0.9, rel=0.02)  # measured 0.886


def test_stage_takes_the_grade_from_the_accelerometer_and_learns_its_bias() -> None:
    """The same trip with an accelerometer (a_x = V' + g sin(theta) + 0.08 m/s^2 bias, 0.05 m/s^2
    noise): the grade follows it closer than the drive equation alone, and the bias is learned
    (the drive equation pins the grade, so a_x - g s leaves the bias)."""
    params = load_parameters()
    rng = np.random.default_rng(7)
    accel, grade, speed = _trip(n=30000, dt=0.01)
    errors: dict[bool, list[float]] = {False: [], True: []}
    stages = {imu: Adaptation(params) for imu in (False, True)}
    for k, (acc, gr, v) in enumerate(zip(accel, grade, speed, strict=True)):
        torque, ww, ww_dot, wcr_dot = _stage_inputs(1450.0, acc, gr, v, 2, params)
        a_x = acc + GRAVITY * math.sin(math.atan(gr)) + 0.08 + 0.05 * rng.standard_normal()
        for imu, stage in stages.items():
            stage.tick(torque, 2, True, True, ww, ww_dot, wcr_dot, a_x if imu else math.nan,
                       False)
            if k >= 6000:
                errors[imu].append(stage.grade_pct - 100 * gr)
    rms = {imu: float(np.sqrt(np.mean(np.square(e)))) for imu, e in errors.items()}
    assert rms[True] < 0.5 * rms[False], rms
    assert rms[True] < 0.15, rms  # measured 0.073 with the kinematic grade (0.239 without)
    assert stages[True].filter.x[3] == pytest.approx(0.08, abs=0.02)
    assert stages[True].mass == pytest.approx(1450.0, rel=0.02)


def test_stage_freezes_through_a_signalled_brake() -> None:
    """braking=True from the brake signal: code 1 (SIGNAL), no detection, the mass untouched
    however large the unexplained load."""
    params = load_parameters()
    stage = Adaptation(params)
    accel, grade, speed = _trip(n=6000, dt=0.01)
    for k, (acc, gr, v) in enumerate(zip(accel, grade, speed, strict=True)):
        torque, ww, ww_dot, wcr_dot = _stage_inputs(1250.0, acc, gr, v, 2, params)
        stage.tick(0.2 * torque, 2, True, True, ww, ww_dot, wcr_dot, math.nan, True)
        if k == 10:
            assert stage.braking_code == 1 and not stage.braking_detected
    assert stage.mass == 1250.0 and stage.excited_time == 0.0


def test_reported_grade_without_accelerometer_is_the_road_load_less_rolling_and_drag() -> None:
    """Without an accelerometer the grade is read from the (reported) road load T_L, eq. 12
    written out again: T_L = r_t (M g (sin + mu_r cos) + C_a V^2); held while braking (signal),
    below the stage's min_speed, and with the torque model out of range."""
    params = load_parameters()
    stage = Adaptation(params)
    mass = stage.mass
    grade = 0.04  # rise over run
    theta = math.atan(grade)
    v = 15.0

    def road_load(g: float, speed: float) -> float:
        th = math.atan(g)
        return R_T * (mass * GRAVITY * (math.sin(th) + MU * math.cos(th)) + C_A * speed * speed)

    stage.tick(300.0, 2, True, True, v / R_T, 0.0, 0.0, math.nan, False)
    assert stage.grade_pct == pytest.approx(0.0, abs=1e-9)  # nothing observed yet: the EKF's
    stage.observe_load(road_load(grade, v), v / R_T, True)
    # sin + mu (cos - 1): within 1e-5 of sin(theta)
    assert stage.grade_sine == pytest.approx(math.sin(theta), abs=2e-5)
    assert stage.grade_pct == pytest.approx(100 * grade, abs=2e-3)
    before = stage.grade_pct
    stage.tick(300.0, 2, True, True, v / R_T, 0.0, 0.0, math.nan, True)  # braking (signal)
    stage.observe_load(road_load(grade, v) + 600.0, v / R_T, True)
    assert stage.grade_pct == before
    stage.tick(300.0, 2, True, True, v / R_T, 0.0, 0.0, math.nan, False)
    stage.observe_load(road_load(0.08, v), v / R_T, False)  # model out of range
    stage.observe_load(road_load(0.08, 1.5), 1.5 / R_T, True)  # below min_speed (2 m/s)
    assert stage.grade_pct == before
    # reversing, rolling resistance and drag act the other way: T_L = r (M g (s - mu) - C_a V^2)
    reverse = R_T * (mass * GRAVITY * (math.sin(math.atan(-0.02)) - MU) - C_A * 9.0)
    stage.observe_load(reverse, -3.0 / R_T, True)
    assert stage.grade_pct == pytest.approx(-2.0, abs=2e-3)


def test_with_an_accelerometer_the_road_load_grade_is_blended_in() -> None:
    """Both grades present: the reported one is (1 - w) (q - b/g) + w s_load, w the documented
    minimum-variance weight; the brake hold's road load follows the accelerometer's alone."""
    from dls_can.estimation.adaptation.stage import LOAD_GRADE_WEIGHT

    params = load_parameters()
    stage = Adaptation(params)
    v = 15.0
    for _ in range(300):  # 3 s on a 2 % road, accelerometer biased 0.08 m/s^2
        a_x = GRAVITY * math.sin(math.atan(0.02)) + 0.08
        stage.tick(300.0, 2, True, True, v / R_T, 0.0, 0.0, a_x, False)
    kin = stage.kinematic.q - stage.filter.x[3] / GRAVITY
    load = R_T * (stage.mass * GRAVITY * (math.sin(math.atan(0.05)) + MU) + C_A * v * v)
    stage.observe_load(load, v / R_T, True)
    s_load = math.sin(math.atan(0.05))
    s1, s2, r = 0.140, 0.190, 0.19  # the documented error statistics
    weight = (s1 * s1 - r * s1 * s2) / (s1 * s1 + s2 * s2 - 2 * r * s1 * s2)
    assert abs(LOAD_GRADE_WEIGHT - weight) < 0.005
    assert stage.grade_sine == pytest.approx((1 - LOAD_GRADE_WEIGHT) * kin
                                             + LOAD_GRADE_WEIGHT * s_load, abs=2e-5)
    drag = R_T * C_A * v * v
    assert stage.road_load(v / R_T) == pytest.approx(
        stage.mass * R_T * GRAVITY * (kin + MU) + drag, rel=1e-9)


@pytest.mark.parametrize(("estimate", "std", "expected"), [
    (1650.0, 250.0, 1250.0),  # the interval 1150..2150 holds the configured mass
    (1650.0, 100.0, 1450.0),  # 1450..1850: its edge nearest 1250
    (1650.0, 10.0, 1630.0),
    (1000.0, 50.0, 1100.0),  # below: the upper edge
    (1250.0, 0.0, 1250.0),
])
def test_the_observer_takes_the_interval_point_nearest_the_configured_mass(
        estimate: float, std: float, expected: float) -> None:
    stage = Adaptation(load_parameters())
    stage.filter.x[0] = estimate
    stage.filter.P[0][0] = std * std
    assert stage.observer_mass == pytest.approx(expected)
    offset = expected - estimate
    assert stage.observer_mass_std == pytest.approx(math.sqrt(offset**2 + std**2))


def test_the_observer_mass_is_never_farther_from_a_covered_truth_than_the_nominal() -> None:
    """The guarantee the rule gives: whenever the true mass lies in the estimate's interval,
    the observer's mass error is at most the configured mass's (random estimates, stds and
    true masses; a brute-force check of the inequality)."""
    stage = Adaptation(load_parameters())
    rng = np.random.default_rng(4)
    k = stage._confidence
    checked = 0
    for _ in range(5000):
        estimate = 1250.0 + 600.0 * rng.standard_normal()
        std = abs(150.0 * rng.standard_normal())
        truth = estimate + k * std * rng.uniform(-1.0, 1.0)
        stage.filter.x[0], stage.filter.P[0][0] = estimate, std * std
        assert abs(stage.observer_mass - truth) <= abs(1250.0 - truth) + 1e-9
        checked += 1
    assert checked == 5000
