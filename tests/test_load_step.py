"""The load-step test (GLR) and its correction, on the 1 ms RK4 linear plant.

Oracles: the signatures against the shipped prefilters and observer run on the RK4 plant
(paper eq. 18 integrated from the raw parameters, not the design's matrix exponential); the
test's sizes and likelihood ratios against a weighted least-squares fit of each hypothesis
(numpy's lstsq, a second implementation); the corrected estimator against the observer's own
settling without the test.
"""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import pytest

from dls_can.estimation.estimator import Estimator, estimator_design
from dls_can.estimation.load_step import hypothesis_matrix, step_signatures
from dls_can.estimation.observer import GearScheduledObserver
from dls_can.estimation.prefilter import EstimatorPrefilters
from tests.helpers.closed_loops import (
    DT,
    ENGINE,
    PARAMS,
    STATIC,
    TURBINE,
    U,
    estimator_cruise,
    plant_sample,
)

DESIGN = estimator_design(PARAMS)
OFF = replace(PARAMS, load_step=replace(PARAMS.load_step, enabled=False))
WINDOW = 40


@pytest.mark.parametrize("gear", [1, 3])
def test_signatures_are_what_the_prefilters_and_the_observer_do_on_the_plant(gear: int) -> None:
    """A 100 N m step on the RK4 plant at cruise: the observer's innovations and its error,
    tick by tick, are the signatures times 100."""
    plant, load = estimator_cruise(gear)
    filters = EstimatorPrefilters(*DESIGN.filters)
    observer = GearScheduledObserver(DESIGN.gears, DESIGN.shift)
    step, k_step = 100.0, 300
    innovations, observer_errors = [], []
    for k in range(k_step + WINDOW):
        if k == k_step:
            load += step  # acts from tick k_step on; this tick's speeds are not yet affected
        _, _, wcr, ww = filters.update(ENGINE, TURBINE, plant.output_speed, plant.wheel_speed)
        if k == 0:
            observer.initialise(wcr, ww, load)
        observer.step(wcr, ww, U, gear)
        if k >= k_step:
            truth = (plant.output_speed, plant.wheel_speed, plant.shaft_torque, load)
            estimate = (observer.output_speed, observer.wheel_speed, observer.shaft_torque,
                        observer.load_torque)
            innovations.append(observer.innovation)
            observer_errors.append(np.subtract(truth, estimate))
        plant.advance(U, load, DT)
    G, F = step_signatures(DESIGN.gears[gear], DESIGN.filters[2], DESIGN.filters[3], WINDOW)
    for measured, signature in ((innovations, G), (observer_errors, F)):
        measured_array = np.array(measured)
        scale = np.max(np.abs(signature * step), axis=0)
        np.testing.assert_allclose(measured_array, signature * step, rtol=0.0,
                                   atol=0.01 * float(np.max(scale)))
        assert np.all(np.abs(measured_array - signature * step) <= 0.02 * scale + 1e-9)


def test_sizes_and_ratios_are_the_weighted_least_squares_fit_of_each_hypothesis() -> None:
    """The detector's product T r against numpy's lstsq of each hypothesis' signature on the
    whitened innovations (size, explained energy d^2 / J, information J)."""
    G, _ = step_signatures(DESIGN.gears[2], DESIGN.filters[2], DESIGN.filters[3], WINDOW)
    rng = np.random.default_rng(5)
    noise = np.array([[0.03, 0.0], [0.01, 0.02]])
    weight = np.linalg.inv(noise @ noise.T)
    true_age, true_size = 17, 80.0
    newest_first = rng.normal(size=(WINDOW, 2)) @ noise.T
    for m in range(true_age + 1):  # the step's signature, m ticks after it
        newest_first[true_age - m] += G[m] * true_size
    T, information = hypothesis_matrix(G, weight)
    d = T @ newest_first[::-1].reshape(-1)  # oldest tick first, interleaved
    sizes = np.divide(d, information, out=np.zeros_like(d), where=information > 0.0)
    root = np.linalg.cholesky(weight)  # W = root root', whitening by root'
    for age in range(1, WINDOW):
        signature = np.array([G[age - i] for i in range(age + 1)])  # row i: i ticks ago
        a = (signature @ root).reshape(-1, 1)
        b = (newest_first[: age + 1] @ root).reshape(-1)
        fit, *_ = np.linalg.lstsq(a, b, rcond=None)
        explained = float(np.sum(b * b) - np.sum((b - a[:, 0] * fit[0]) ** 2))
        assert sizes[age] == pytest.approx(fit[0], rel=1e-9, abs=1e-9)
        assert d[age] * sizes[age] == pytest.approx(explained, rel=1e-9, abs=1e-9)
        assert information[age] == pytest.approx(float(a[:, 0] @ a[:, 0]), rel=1e-12)
    assert sizes[true_age] == pytest.approx(true_size, abs=4.0 / np.sqrt(information[true_age]))
    ratios = d * sizes
    assert abs(int(np.argmax(ratios)) - true_age) <= 3  # early ticks of a step tell little


def _step_run(params: object, step: float = 120.0, noise: float = 0.002,
              ticks: int = 900, k_step: int = 600,
              ramp: int = 0) -> tuple[np.ndarray, Estimator]:
    """Cruise in 3rd on the RK4 plant with white speed noise, T_L + ``step`` from k_step (over
    ``ramp`` ticks); returns the T_L error per tick from k_step on."""
    plant, load0 = estimator_cruise(3)
    est = Estimator(params, STATIC)  # type: ignore[arg-type]
    rng = random.Random(3)
    load, errors = load0, []
    for k in range(ticks):
        sample = plant_sample(k, plant)
        sample.output_speed += rng.gauss(0.0, noise)
        sample.wheel_speed += rng.gauss(0.0, noise)
        if k >= k_step:
            errors.append(est.step(sample).load_torque - load)
        else:
            est.step(sample)
        load = load0 + step * min(1.0, max(0.0, (k - k_step + 1) / (ramp + 1)))
        plant.advance(U, load, DT)
    return np.array(errors), est


def _settling(errors: np.ndarray, band: float) -> float:
    outside = np.flatnonzero(np.abs(errors) > band)
    return (int(outside[-1]) + 1) * DT if outside.size else 0.0


def test_a_load_step_is_corrected_at_once_and_without_the_overshoot() -> None:
    errors, est = _step_run(PARAMS)
    errors_off, _ = _step_run(OFF)
    assert est.load_steps is not None and est.load_steps.detections == 1
    assert est.load_steps.last_step == pytest.approx(120.0, abs=6.0)
    band = 0.05 * 120.0
    assert _settling(errors, band) <= 0.2
    assert _settling(errors_off, band) >= 0.35  # the observer alone (docs/estimator.md)
    corrected = 1 + int(np.flatnonzero(np.abs(errors[1:]) < band)[0])  # [0]: before the step
    assert np.max(np.abs(errors[corrected:])) < 1.0  # the whole state was corrected: no tail
    assert np.max(errors_off) > 3.0  # the observer alone overshoots (~4 %)


def test_no_correction_in_a_steady_cruise_or_a_slow_load_change() -> None:
    _, steady = _step_run(PARAMS, step=0.0, noise=0.01, ticks=3000)
    assert steady.load_steps is not None and steady.load_steps.detections == 0
    below, _ = _step_run(PARAMS, step=15.0)  # under min_step: the observer's to follow
    below_off, _ = _step_run(OFF, step=15.0)
    np.testing.assert_array_equal(below, below_off)


def test_a_load_that_ramps_in_is_corrected_once_it_has_come_in() -> None:
    """200 N m over 0.2 s (a surface change over the car's length): one correction, after the
    ramp, not one per part of it. A step fitted to a ramp takes most of it (the ramp's first
    ticks read as a later step); the observer does the rest."""
    errors, est = _step_run(PARAMS, step=200.0, ramp=20)
    assert est.load_steps is not None and est.load_steps.detections == 1
    assert 0.85 * 200.0 <= est.load_steps.last_step <= 1.02 * 200.0
    assert _settling(errors, 0.05 * 200.0) - 0.2 <= 0.3  # from the ramp's end
