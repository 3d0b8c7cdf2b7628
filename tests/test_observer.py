"""The gear-scheduled observer against a linear plant of the same model integrated at 1 ms."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest

from dls_can.core.parameters import load_parameters
from dls_can.estimation.observer import GearScheduledObserver
from dls_can.estimation.observer_design import design_observer, design_shift_observer
from tests.linear_plant import LinearPlant

PARAMS = load_parameters()
DT = PARAMS.observer.dt
DESIGNS = design_observer(PARAMS)
SHIFT = design_shift_observer(PARAMS)
GEARS = sorted(DESIGNS)
STEP = 176.0  # 5 % grade: M g r_t 0.05


def _reduction(gear: int) -> float:
    return PARAMS.driveline.gears[gear].speed_ratio * PARAMS.driveline.final_drive_speed_ratio


@dataclass
class Run:
    """Per-tick records of a closed loop: true and estimated T_L and T_s."""

    load: list[float] = field(default_factory=list)
    load_hat: list[float] = field(default_factory=list)
    shaft: list[float] = field(default_factory=list)
    shaft_hat: list[float] = field(default_factory=list)


def _simulate(
    plant: LinearPlant,
    observer: GearScheduledObserver,
    ticks: int,
    load: Callable[[int], float],
    plant_input: Callable[[int], float],
    observer_input: Callable[[int], float],
    mode: Callable[[int], tuple[int, bool]],
) -> Run:
    """Tick k: measure y_k, observer step with u_k, then the plant runs over [k, k+1] with u_k.

    ``mode(k)`` gives (gear, shift_active) for tick k; the plant takes that gear from tick k on.
    The recorded true load at tick k is the one that acted over the period ending at k.
    """
    run = Run()
    true_load = load(0)
    for k in range(ticks):
        gear, shifting = mode(k)
        if shifting:
            observer.step_shift(plant.output_speed, plant.wheel_speed, observer_input(k))
        else:
            observer.step(plant.output_speed, plant.wheel_speed, observer_input(k), gear)
        run.load.append(true_load)
        run.load_hat.append(observer.load_torque)
        run.shaft.append(plant.shaft_torque)
        run.shaft_hat.append(observer.shaft_torque)
        plant.gear = gear
        true_load = load(k)
        plant.advance(plant_input(k), true_load, DT)
    return run


def _settling_time(run: Run, k_step: int, band: float) -> float:
    errors = np.abs(np.array(run.load_hat) - np.array(run.load))
    outside = np.nonzero(errors[k_step:] > band)[0]
    last = int(outside[-1]) + 1 if outside.size else 0
    return last * DT


def _cruise(gear: int, load: float) -> tuple[LinearPlant, GearScheduledObserver, float]:
    plant = LinearPlant(PARAMS, gear)
    u = plant.settle(load, wheel_speed=20.0)
    observer = GearScheduledObserver(DESIGNS, SHIFT)
    observer.initialise(plant.output_speed * 1.01, plant.wheel_speed * 0.99)  # T_L unknown: 0
    return plant, observer, u


@pytest.mark.parametrize("gear", GEARS)
def test_load_step_settles_within_half_a_second(gear: int) -> None:
    load0 = 100.0  # rolling on concrete plus some aero drag
    plant, observer, u = _cruise(gear, load0)
    k_step = 150
    run = _simulate(
        plant,
        observer,
        400,
        load=lambda k: load0 if k < k_step else load0 + STEP,
        plant_input=lambda k: u,
        observer_input=lambda k: u,
        mode=lambda k: (gear, False),
    )
    settling = _settling_time(run, k_step, 0.05 * STEP)
    steady_error = abs(run.load_hat[-1] - run.load[-1]) / run.load[-1]
    assert settling <= 0.5, f"gear {gear}: settled after {settling:.2f} s"
    assert steady_error <= 0.01, f"gear {gear}: steady-state error {100 * steady_error:.3f} %"
    assert abs(run.load_hat[k_step - 1] - load0) <= 0.01 * load0  # converged before the step


def test_turbine_torque_error_gives_the_predicted_bias() -> None:
    """10 % T_t error: the observer explains the extra carrier torque dT_t / R_i as load.

    Derivation: in steady state the estimate reproduces the measured speeds, so the estimated
    carrier acceleration is right: (T_t + dT_t) / R_i - R_d T_s_hat = T_t / R_i - R_d T_s, i.e.
    dT_s = dT_t / (R_i R_d); the wheel equation then gives dT_L = dT_s = dT_t / (R_i R_d), the same
    fraction of the traction torque T_t / (R_i R_d) as the error is of T_t.
    """
    gear, u, error = 2, 150.0, 0.10
    plant = LinearPlant(PARAMS, gear)
    plant.settle_accelerating(300.0, u, wheel_speed=10.0)
    observer = GearScheduledObserver(DESIGNS, SHIFT)
    observer.initialise(plant.output_speed, plant.wheel_speed, 300.0)
    run = _simulate(
        plant,
        observer,
        300,
        load=lambda k: 300.0,
        plant_input=lambda k: u,  # the vehicle accelerates: traction 783 N m, load 300 N m
        observer_input=lambda k: u * (1.0 + error),
        mode=lambda k: (gear, False),
    )
    bias = run.load_hat[-1] - run.load[-1]
    physical = error * u / _reduction(gear)
    d = DESIGNS[gear]
    K = np.eye(4) - d.L @ d.C
    from_design = np.linalg.solve(np.eye(4) - d.error_matrix, K @ d.Bd[:, 0] * error * u)[3]
    assert physical == pytest.approx(78.3, abs=0.1)  # DESIGN.md: about 77 N m
    assert from_design == pytest.approx(physical, rel=1e-6)
    assert bias == pytest.approx(physical, rel=0.01)


@pytest.mark.parametrize(("old", "new"), [(1, 2), (2, 3), (3, 4), (4, 3), (2, 1)])
def test_no_jump_in_load_at_a_gear_change_in_steady_state(old: int, new: int) -> None:
    load = 250.0
    plant, observer, _ = _cruise(old, load)
    k_change = 200
    run = _simulate(
        plant,
        observer,
        300,
        load=lambda k: load,
        plant_input=lambda k: _reduction(old if k < k_change else new) * load,
        observer_input=lambda k: _reduction(old if k < k_change else new) * load,
        mode=lambda k: (old if k < k_change else new, False),
    )
    before = np.array(run.load_hat[k_change - 20 : k_change])
    after = np.array(run.load_hat[k_change:])
    # A switch that is not bumpless moves T_L by tens of N m; 0.05 N m is 0.02 % of the load.
    assert np.abs(before - load).max() < 0.05
    assert np.abs(after - load).max() < 0.05, "T_L moved at the gear change"


def _shift_run(hold: bool) -> Run:
    """Cruise in 2nd; a 0.5 s 2-3 shift whose clutch torques the observer cannot know (the
    carrier sees 55 % of the nominal torque, then 3rd gear); the load is constant."""
    load = 250.0
    plant, observer, _ = _cruise(2, load)
    start, end = 200, 250
    observer_u = {2: _reduction(2) * load, 3: _reduction(3) * load}

    def plant_u(k: int) -> float:
        if start <= k < end:
            return 0.55 * observer_u[2]
        return observer_u[2] if k < start else observer_u[3]

    def mode(k: int) -> tuple[int, bool]:
        if start <= k < end:
            return 2, hold
        return (2 if k < start else 3), False

    return _simulate(
        plant,
        observer,
        400,
        load=lambda k: load,
        plant_input=plant_u,
        observer_input=lambda k: observer_u[2] if k < end else observer_u[3],
        mode=mode,
    )


def test_shift_strategy_holds_load_and_keeps_tracking_the_shaft() -> None:
    held = _shift_run(hold=True)
    naive = _shift_run(hold=False)
    window = slice(200, 400)
    held_err = np.abs(np.array(held.load_hat[window]) - 250.0).max()
    naive_err = np.abs(np.array(naive.load_hat[window]) - 250.0).max()
    assert held_err < 5.0, f"T_L moved by {held_err:.1f} N m during/after the shift"
    assert naive_err > 10.0 * held_err, "running the fixed-gear model through a shift is no worse?"
    # The torque dip reaches the shaft; the reduced observer follows it.
    shaft = np.array(held.shaft[200:250])
    shaft_err = np.abs(np.array(held.shaft_hat[200:250]) - shaft).max()
    assert shaft.min() < 250.0 - 50.0
    assert shaft_err < 0.1 * (shaft.max() - shaft.min())


def test_predict_propagates_the_model_and_holds_load() -> None:
    load = 180.0
    plant, observer, u = _cruise(3, load)
    _simulate(plant, observer, 200, lambda k: load, lambda k: u * 1.2, lambda k: u * 1.2,
              lambda k: (3, False))  # fmt: skip
    observer.step(plant.output_speed, plant.wheel_speed, u * 1.2, 3)  # catch up to the plant
    for _ in range(10):
        plant.advance(u * 1.2, load, DT)
        observer.predict(3)
    assert observer.output_speed == pytest.approx(plant.output_speed, rel=1e-6)
    assert observer.wheel_speed == pytest.approx(plant.wheel_speed, rel=1e-6)
    assert observer.load_torque == pytest.approx(load, rel=1e-4)
