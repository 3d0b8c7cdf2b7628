"""Issue 14's converter-drift run: the real trip with a converter that delivers 10 % less turbine
torque than the unit the models learned, the `nn` model, the adaptation stage on with
``mass_known = true`` (kappa learned, M held at ``vehicle.mass``).

    python scripts/kappa_run.py

Prints, with and without the ESC_Motion signals: the final kappa (goal 0.9 +- 3 %), and the T_L
steady error over the last 100 s of the trip (goal <= 3 %) and over the whole trip, computed by
:func:`dls_can.replay.accuracy.accuracy_metrics` on the bench's per-tick columns with the ticks
the bench leaves out (braking, below the metrics' minimum speed) left out too. Simulated time,
deterministic (the scenario's seed).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dls_can.core.parameters import load_parameters
from dls_can.replay.accuracy import MetricSettings, accuracy_metrics
from dls_can.signals.signal_map import SignalMap, build_signal_map
from virtual_bench.bench_runner import run_in_process
from virtual_bench.scenario import Scenario

#: The converter's torque loss of the run (the built-in torque-loss-10 scenario's).
TORQUE_LOSS = 0.10
NO_ESC = {"inputs": {"longitudinal_acceleration": False, "brake_switch": False,
                     "brake_pressure": False}}


def main() -> None:
    """Run the trip with both signal maps and print the figures."""
    base = Scenario.load("real-trip")
    scenario = dataclasses.replace(base, parameters=base.parameters.with_overrides(
        {"converter.torque_loss_factor": TORQUE_LOSS}))
    shipped = load_parameters()
    params = dataclasses.replace(shipped, adaptation=dataclasses.replace(
        shipped.adaptation, enabled=True, mass_known=True))
    maps = {"with ESC_Motion (default map)": SignalMap.default(),
            "without ESC_Motion": build_signal_map(NO_ESC, base_dir=None, source="no ESC")}
    settings = MetricSettings()
    print("| signals | kappa | T_L steady, last 100 s | T_L steady, whole trip |")
    print("|---|---|---|---|")
    for label, signal_map in maps.items():
        result = run_in_process(scenario, torque_model="nn", params=params,
                                signal_map=signal_map)
        c = result.columns
        t = c["t"]
        excluded = (c["brake"] > 0.0) | ~(c["vehicle_speed"] >= settings.min_speed)
        last = t >= t[-1] - 100.0
        late = accuracy_metrics(t[last], c["tl_true"][last], c["tl_est"][last],
                                c["shift_active"][last].astype(bool), excluded=excluded[last])
        whole = result.summary()
        kappa = float(np.asarray(c["kappa_est"])[-1])
        print(f"| {label} | {kappa:.3f} | {late.tl_steady_error_pct:.2f} % | "
              f"{whole['tl_steady_error_pct']:.2f} % |")


if __name__ == "__main__":
    main()
