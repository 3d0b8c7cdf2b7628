"""Simulator speed: the 300 s real trip against the 50x real-time goal, and the per-step cost of
the plain-float RK4 against a naive numpy-array RK4 of the same model, in the same run.

Run: ``/tmp/venv/bin/python benchmarks/bench_simulator.py [--repeat N]``. Prints figures, asserts
nothing (performance goals are not unit tests).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from virtual_bench.scenario import Scenario
from virtual_bench.simulator import Simulator

GOAL_X_REAL_TIME = 50.0


def trip_seconds(record: bool) -> float:
    """Wall time of the whole 300 s real trip (advance only, or run() recording every 10 ms)."""
    scenario = Scenario.load("real-trip")
    sim = Simulator(scenario)
    start = time.perf_counter()
    if record:
        sim.run()
    else:
        sim.advance(scenario.duration)
    return time.perf_counter() - start


def naive_numpy_rk4(sim: Simulator, steps: int) -> tuple[float, np.ndarray]:
    """The same derivative and inputs, integrated with numpy-array RK4 (x + h/2 k1 ...)."""
    deriv = sim._deriv
    u = sim._u
    x = np.array(sim._state, dtype=float)
    h = sim.step_size

    def f(state: np.ndarray) -> np.ndarray:
        return np.array(deriv(*state, u)[:7])

    start = time.perf_counter()
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return time.perf_counter() - start, x


def float_rk4(sim: Simulator, steps: int) -> tuple[float, np.ndarray]:
    """The simulator's own step() (inputs, shift logic, RK4 on local floats, sensors)."""
    start = time.perf_counter()
    for _ in range(steps):
        sim.step()
    return time.perf_counter() - start, np.array(sim._state)


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure (median)")
    args = parser.parse_args()

    plain = [trip_seconds(record=False) for _ in range(args.repeat)]
    recorded = [trip_seconds(record=True) for _ in range(args.repeat)]
    for label, values in (("advance(300 s)", plain), ("run(), 10 ms record", recorded)):
        sec = statistics.median(values)
        print(
            f"real-trip 300 s, {label:20s}: {sec:6.2f} s  = {300.0 / sec:5.1f}x real time  "
            f"({sec / 300_000 * 1e6:5.1f} us/step; goal >= {GOAL_X_REAL_TIME:.0f}x: "
            f"{'met' if 300.0 / sec >= GOAL_X_REAL_TIME else 'NOT met'})"
        )

    # Per-step cost, same model and inputs: a locked-gear cruise (no shift, no input change).
    steps = 20_000
    scenario = Scenario.load("torque-loss-10")
    naive_times, float_times = [], []
    for _ in range(args.repeat):
        t_naive, x_naive = naive_numpy_rk4(Simulator(scenario, seed=1), steps)
        t_float, x_float = float_rk4(Simulator(scenario, seed=1), steps)
        naive_times.append(t_naive)
        float_times.append(t_float)
    naive_us = statistics.median(naive_times) / steps * 1e6
    float_us = statistics.median(float_times) / steps * 1e6
    print(f"per 1 ms step, naive numpy-array RK4 (derivative only): {naive_us:6.1f} us")
    print(f"per 1 ms step, Simulator.step() (RK4 on floats + sensors): {float_us:6.1f} us")
    print(f"ratio naive / simulator: {naive_us / float_us:4.2f}x")
    print(f"same end state (max |diff|): {np.abs(x_naive - x_float).max():.2e}")


if __name__ == "__main__":
    main()
