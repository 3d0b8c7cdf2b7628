"""Print the estimator's test figures (for docs/estimator.md and the issue note).

Runs the same closed loops as ``tests/test_observer.py`` and ``tests/test_estimator.py`` (the
1 ms linear plant) and prints, per gear, the settling time after a 176 N m load step, the
steady-state error, the bias from a 10 % turbine-torque error against its prediction, and the
shift-hold figures.

    python -m tests.estimator_figures        (from the repository root, dls-can installed)
"""

from __future__ import annotations

import numpy as np

from dls_can.estimation.estimator import Estimator
from tests.helpers.closed_loops import (
    DT,
    GEARS,
    PARAMS,
    STATIC,
    STEP,
    ScaledModel,
    U,
    estimator_cruise,
    observer_cruise,
    plant_sample,
    reduction,
    settling_time,
    shift_run,
    simulate,
)
from tests.helpers.linear_plant import LinearPlant


def _observer_step(gear: int) -> tuple[float, float]:
    load0 = 100.0
    plant, observer, u = observer_cruise(gear, load0)
    run = simulate(
        plant,
        observer,
        400,
        lambda k: load0 if k < 150 else load0 + STEP,
        lambda k: u,
        lambda k: u,
        lambda k: (gear, False),
    )
    error = abs(run.load_hat[-1] - run.load[-1]) / run.load[-1]
    return settling_time(run, 150, 0.05 * STEP), error


def _estimator_step(gear: int) -> tuple[float, float]:
    plant, load0 = estimator_cruise(gear)
    est = Estimator(PARAMS, STATIC)
    estimates, loads, load = [], [], load0
    for k in range(450):
        estimates.append(est.step(plant_sample(k, plant)).load_torque)
        loads.append(load)
        load = load0 if k < 150 else load0 + STEP
        plant.advance(U, load, DT)
    err = np.abs(np.array(estimates) - np.array(loads))
    outside = np.nonzero(err[150:] > 0.05 * STEP)[0]
    settling = (int(outside[-1]) + 1) * DT if outside.size else 0.0
    return settling, err[-1] / loads[-1]


def _estimator_bias(gear: int) -> tuple[float, float]:
    load = 300.0
    plant = LinearPlant(PARAMS, gear)
    plant.settle_accelerating(load, U, wheel_speed=10.0)
    est = Estimator(PARAMS, ScaledModel(1.10))
    for k in range(400):
        e = est.step(plant_sample(k, plant))
        plant.advance(U, load, DT)
    return e.load_torque - load, 0.10 * U / reduction(gear)


def main() -> None:
    """Print the figures."""
    print("gear | observer: settle [s], ss err [%] | estimator: settle [s], ss err [%] | "
          "10 % T_t error: bias [N m], predicted [N m]")  # fmt: skip
    for gear in GEARS:
        s_obs, e_obs = _observer_step(gear)
        s_est, e_est = _estimator_step(gear)
        bias, predicted = _estimator_bias(gear)
        print(
            f"{gear:4d} | {s_obs:6.2f} {100 * e_obs:9.4f} | {s_est:6.2f} {100 * e_est:9.4f} | "
            f"{bias:8.2f} {predicted:8.2f}"
        )
    held, naive = shift_run(hold=True), shift_run(hold=False)
    h = np.abs(np.array(held.load_hat[200:]) - 250.0).max()
    n = np.abs(np.array(naive.load_hat[200:]) - 250.0).max()
    shaft = np.array(held.shaft[200:250])
    s = np.abs(np.array(held.shaft_hat[200:250]) - shaft).max()
    print(
        f"2-3 shift, 0.5 s, carrier torque 55 %: T_L error held {h:.2f} N m, fixed-gear model "
        f"run through {n:.1f} N m; T_s error during shift {s:.2f} N m of a "
        f"{shaft.max() - shaft.min():.0f} N m dip"
    )


if __name__ == "__main__":
    main()
