"""Why dyno-step-load does not settle into its 5 % band: the figures of docs/estimator.md section 3.

    python scripts/dyno_settling_noise.py [--part sensors|pickups|seeds|windows|load_step|all]

Runs the built-in scenario on the bench (simulated time, in process) and prints markdown tables:

* ``sensors``: truth torque, seed 6, with one sensor effect of the scenario switched off at a
  time (the 10 Hz low-pass, white noise, the tooth-pitch error, all of them): settling time of
  each step (the bench's own metric, from the frames) and the std of the T_L error between the
  steps (per-tick columns, ticks more than 0.7 s before or 1.5 s after a step);
* ``pickups``: the tooth-pitch error kept on one group of pickups only (engine, turbine, output,
  driven wheels, other wheels), the others' set to zero after they are drawn (so every pickup's
  pattern stays the one of the seed);
* ``seeds``: truth, nn and lut on seeds 6 and 11-15: the bench's settling time and, for
  comparison, an "in the band for a dwell of 1 s" definition on the same smoothed error;
* ``windows``: the ECU's two speed measurements (``[sensors] contiguous_windows``): the M/T
  method (each speed from the previous sample's last edge, the default) against the earlier
  model (from the first edge inside the 10 ms window): truth, nn and lut on dyno-step-load and
  grade-step, seeds 6 and 11-15;
* ``load_step``: the observer alone against the observer with the load-step test
  (``[load_step]``, docs/estimator.md section 3): truth, nn and lut on dyno-step-load and
  grade-step, seeds 6 and 11-15.

The parts before ``load_step`` analyse the observer alone, so they run with the load-step test
off (``[load_step] enabled = false``), as their figures in the docs were taken. The
per-pickup variant patches ``virtual_bench.sensors.ToothWheel`` inside this process only;
nothing shipped changes.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any
from unittest import mock

import numpy as np

from dls_can.core.parameters import EstimatorParameters, load_parameters
from dls_can.replay.accuracy import MetricSettings, find_steps
from virtual_bench import sensors
from virtual_bench.bench_runner import BenchResult, run_in_process
from virtual_bench.scenario import Scenario

SCENARIO = "dyno-step-load"
SEEDS = (6, 11, 12, 13, 14, 15)
#: Pickup groups in the order SensorSuite builds its tooth wheels.
PICKUPS = {"engine": (0,), "turbine": (1,), "output": (2,), "driven wheels": (3, 4),
           "other wheels": (5, 6)}


SHIPPED = load_parameters()
#: The observer alone: the shipped parameters with the load-step test off.
OBSERVER_ALONE = dataclasses.replace(
    SHIPPED, load_step=dataclasses.replace(SHIPPED.load_step, enabled=False))


def run(scenario: Scenario, model: str = "truth", seed: int | None = None,
        params: EstimatorParameters = OBSERVER_ALONE) -> BenchResult:
    """One in-process bench run (the observer alone unless ``params`` say otherwise)."""
    return run_in_process(scenario, torque_model=model, seed=seed, params=params)


def quiet_error_std(result: BenchResult) -> float:
    """Std of the T_L error away from the steps (ticks > 0.7 s before and > 1.5 s after)."""
    c = result.columns
    t, error = c["t"], c["tl_est"] - c["tl_true"]
    quiet = t > 3.0
    for step in result.accuracy.steps:
        quiet &= ~((t > step.time_s - 0.7) & (t < step.time_s + 1.5))
    return float(np.std(error[quiet]))


def dwell_settling(result: BenchResult, dwell_s: float = 1.0) -> list[float | None]:
    """Per step: time from its end until the smoothed error is in the band for ``dwell_s``."""
    settings = MetricSettings()
    c = result.columns
    t, true = c["t"], c["tl_true"]
    error = c["tl_est"] - true
    width = max(1, round(settings.settling_smoothing_s / float(np.median(np.diff(t)))))
    smoothed = np.convolve(error, np.ones(width) / width, mode="same")
    steps = find_steps(t, true, settings)
    need = round(dwell_s / float(np.median(np.diff(t))))
    out: list[float | None] = []
    for number, (start, end, last) in enumerate(steps):
        stop = steps[number + 1][0] if number + 1 < len(steps) else t.size
        band = settings.settling_band * abs(float(true[last] - true[start]))
        inside = np.abs(smoothed[end:stop]) <= band
        run_length, found = 0, None
        for index, flag in enumerate(inside):
            run_length = run_length + 1 if flag else 0
            if run_length >= need:
                found = float(t[end + index - need + 1] - t[end])
                break
        out.append(found)
    return out


def steps_text(result: BenchResult) -> str:
    """The bench's settling time of each step."""
    return ", ".join(f"{s.settling_time_s:.2f}" for s in result.accuracy.steps)


@contextmanager
def pitch_error_only_on(keep: tuple[int, ...]) -> Iterator[None]:
    """Tooth wheels built inside the block keep their drawn pitch errors only if listed."""
    original = sensors.ToothWheel.__init__
    built = [0]

    def init(self: sensors.ToothWheel, teeth: int, config: Any, rng: Any) -> None:
        original(self, teeth, config, rng)
        if built[0] % 7 not in keep:
            self._err = [0.0] * teeth
            self._next = self.pitch
        built[0] += 1

    with mock.patch.object(sensors.ToothWheel, "__init__", init):
        yield


def part_sensors(base: Scenario) -> None:
    print("| sensors (truth, seed 6) | settling per step [s] | T_L error std between steps |")
    print("|---|---|---|")
    variants: list[tuple[str, dict[str, Any]]] = [
        ("as in the scenario", {}),
        ("without the 10 Hz low-pass", {"lowpass_10hz": False}),
        ("without white noise", {"noise": False}),
        ("tooth_pitch_error = 0", {"tooth_pitch_error": 0.0}),
        ("ideal (no noise, no tooth wheels)", {"noise": False, "tooth_wheels": False}),
        ("ideal, no low-pass", {"noise": False, "tooth_wheels": False, "lowpass_10hz": False}),
    ]
    for label, overrides in variants:
        scenario = dataclasses.replace(base, sensors=base.sensors.with_overrides(overrides))
        result = run(scenario)
        print(f"| {label} | {steps_text(result)} | {quiet_error_std(result):.2f} N m |")


def part_pickups(base: Scenario) -> None:
    print("| pitch error only on | settling per step [s] | T_L error std between steps |")
    print("|---|---|---|")
    for label, keep in PICKUPS.items():
        with pitch_error_only_on(keep):
            result = run(base)
        print(f"| {label} | {steps_text(result)} | {quiet_error_std(result):.2f} N m |")


def part_seeds(base: Scenario) -> None:
    print("| model | seed | bench settling [s] (worst) | per step | dwell 1 s per step [s] |")
    print("|---|---|---|---|---|")
    for model in ("truth", "nn", "lut"):
        for seed in SEEDS:
            result = run(base, model, seed)
            dwell = ", ".join("-" if d is None else f"{d:.2f}" for d in dwell_settling(result))
            print(f"| {model} | {seed} | {result.accuracy.settling_time_s:.2f} | "
                  f"{steps_text(result)} | {dwell} |")


def part_windows(base: Scenario) -> None:
    print("| scenario | model | speed windows | settling, worst step, seeds 6, 11-15 [s] |")
    print("|---|---|---|---|")
    for name in (SCENARIO, "grade-step"):
        for model in ("truth", "nn", "lut"):
            for contiguous in (True, False):
                scenario = Scenario.load(name)
                scenario = dataclasses.replace(scenario, sensors=scenario.sensors.with_overrides(
                    {"contiguous_windows": contiguous}))
                worst = [run(scenario, model, seed).accuracy.settling_time_s for seed in SEEDS]
                label = "M/T (joined)" if contiguous else "first edge in window"
                print(f"| {name} | {model} | {label} | {', '.join(f'{w:.2f}' for w in worst)} |")


def part_load_step(base: Scenario) -> None:
    print("| scenario | model | estimator | settling, worst step, seeds 6, 11-15 [s] |")
    print("|---|---|---|---|")
    for name in (SCENARIO, "grade-step"):
        for model in ("truth", "nn", "lut"):
            for label, params in (("observer alone", OBSERVER_ALONE),
                                  ("with the load-step test", SHIPPED)):
                worst = [run(Scenario.load(name), model, seed, params).accuracy.settling_time_s
                         for seed in SEEDS]
                print(f"| {name} | {model} | {label} | {', '.join(f'{w:.2f}' for w in worst)} |")


PARTS: dict[str, Callable[[Scenario], None]] = {
    "sensors": part_sensors, "pickups": part_pickups, "seeds": part_seeds,
    "windows": part_windows, "load_step": part_load_step,
}


def main() -> None:
    """Print the chosen tables."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", choices=[*PARTS, "all"], default="all")
    args = parser.parse_args()
    base = Scenario.load(SCENARIO)
    for name, part in PARTS.items():
        if args.part in (name, "all"):
            part(base)
            print()


if __name__ == "__main__":
    main()
