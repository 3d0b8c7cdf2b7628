"""Brakes with a brake signal: the bench's ESC sensors and bridge, and T_L through a brake (the
brake torque from the pressure, or held).

Oracles: the sensor model's closed form (a_x = V' + g sin(theta) + bias, p = T_b / gain), cantools
for the ESC_Motion frames the bridge sends, and the nonlinear bench for the hold (its true load
torque, which has no brake in it). The default lane runs the brake-release scenario's first
release; ``-m slow`` all three with two torque models.
"""

from __future__ import annotations

import math
import re
import statistics
from dataclasses import replace
from pathlib import Path

import pytest

from dls_can.core.parameters import EstimatorParameters, load_parameters
from dls_can.runtime.tick_factory import with_adaptation
from virtual_bench.esc_sensors import EscSensors
from virtual_bench.plant.parameters import GRAVITY

SCENARIOS = Path(__file__).resolve().parents[1] / "virtual_bench" / "scenarios"


def _sensors(noise: bool, seed: int = 3) -> EscSensors:
    return EscSensors(noise=noise, accelerometer_noise=0.05, accelerometer_bias=0.08,
                      accelerometer_resolution=0.001, brake_gain=80.0, pressure_noise=0.1,
                      pressure_resolution=0.1, switch_torque=10.0, seed=seed)


def test_esc_readings_are_the_closed_form_without_noise() -> None:
    s = _sensors(noise=False)
    sine = math.sin(math.atan(0.04))
    r = s.sample(-1.5, sine, 800.0)
    assert r.longitudinal_acceleration_mps2 == pytest.approx(-1.5 + GRAVITY * sine + 0.08,
                                                             abs=5e-4)
    assert (r.brake_switch, r.brake_pressure_bar) == (1.0, pytest.approx(10.0))
    released = s.sample(0.3, 0.0, 5.0)  # below the switch's 10 N m: off, ~0 bar
    assert (released.brake_switch, released.brake_pressure_bar) == (0.0, pytest.approx(0.1))
    assert s.sample(0.0, 0.0, -400.0).brake_pressure_bar == pytest.approx(5.0)  # reversing


def test_esc_noise_has_the_stated_statistics() -> None:
    s = _sensors(noise=True)
    readings = [s.sample(0.0, 0.0, 1600.0) for _ in range(4000)]
    accel = [r.longitudinal_acceleration_mps2 for r in readings]
    pressure = [r.brake_pressure_bar for r in readings]
    assert statistics.fmean(accel) == pytest.approx(0.08, abs=0.004)  # the bias
    assert statistics.stdev(accel) == pytest.approx(0.05, rel=0.06)
    assert statistics.fmean(pressure) == pytest.approx(20.0, abs=0.01)
    assert statistics.stdev(pressure) == pytest.approx(0.1, rel=0.1)  # 0.1 bar steps
    again = [_sensors(noise=True).sample(0.0, 0.0, 1600.0) for _ in range(2)]
    assert again[0] == again[1] == readings[0]  # seeded


def _short(folder: Path, name: str, seconds: float, extra: str = "") -> Path:
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    text = re.sub(r"(?m)^duration = .*$", f"duration = {seconds}", text)
    path = folder / f"{name}-short.toml"
    path.write_text(text + extra, encoding="utf-8")
    return path


def test_the_simulated_accelerometer_senses_the_grade(tmp_path: Path) -> None:
    """On a 4 % grade at constant throttle the reading is g sin(theta) + V' + bias."""
    from virtual_bench.scenario import Scenario
    from virtual_bench.simulator import Simulator

    path = tmp_path / "hill.toml"
    path.write_text('name = "hill"\ndescription = "4 % grade"\nduration = 2.0\nseed = 1\n'
                    "[initial]\nsteady = true\ngear = 3\n[driver]\nthrottle_pct = 30.0\n"
                    "[road]\ngrade_pct = 4.0\n[sensors]\nnoise = false\n", encoding="utf-8")
    sim = Simulator(Scenario.from_file(path))
    trace = sim.run(2.0)
    speed = trace["vehicle_speed"]
    accel = (speed[-1] - speed[0]) / (trace["t"][-1] - trace["t"][0])
    reading = statistics.fmean(trace["meas_longitudinal_acceleration_mps2"])
    assert reading == pytest.approx(GRAVITY * math.sin(math.atan(0.04)) + accel + 0.08,
                                    abs=0.005)
    assert set(trace["meas_brake_switch"]) == {0.0}


def test_the_bridge_sends_esc_motion_every_20_ms() -> None:
    from dls_can.signals.signal_map import SignalMap
    from virtual_bench.bridge import DynoBridge
    from virtual_bench.scenario import Scenario
    from virtual_bench.simulator import Simulator

    sm = SignalMap.default()
    bridge = DynoBridge(sm)
    sim = Simulator(Scenario.load("brake-release"))
    sim.advance(10.5)  # in the first brake application
    steps = [k for k in range(200) if any(
        m.arbitration_id == 0x1C0 for m in bridge.frames_due(k, sim.truth, sim.measure()))]
    assert steps == list(range(0, 200, 20))
    frame = next(m for m in bridge.frames_due(0, sim.truth, sim.measure())
                 if m.arbitration_id == 0x1C0)
    decoded = sm.database.decode_message(0x1C0, bytes(frame.data), decode_choices=False)
    m = sim.measure()
    assert decoded["ESC_BrakeSwitch"] == m.brake_switch == 1.0
    assert decoded["ESC_BrakePressure"] == pytest.approx(m.brake_pressure_bar, abs=0.05)
    assert decoded["ESC_BrakePressure"] == pytest.approx(600.0 / 80.0, abs=0.5)
    assert decoded["ESC_LongAccel"] == pytest.approx(m.longitudinal_acceleration_mps2,
                                                     abs=5e-4)


def _no_hold(params: EstimatorParameters) -> EstimatorParameters:
    return replace(params, brakes=replace(params.brakes, hold_load_torque=False))


def _recovery(path: Path, model: str, params: EstimatorParameters) -> dict:
    from virtual_bench.bench_runner import run_in_process
    from virtual_bench.scenario import Scenario

    return run_in_process(Scenario.from_file(path), torque_model=model,
                          params=params).summary()


@pytest.mark.parametrize("pressure_gain", [80.0, 0.0])
def test_first_release_recovers_within_0_3_s_with_the_brake_signal(tmp_path: Path,
                                                                   pressure_gain: float) -> None:
    """brake-release to 15 s (the 600 N m application, released at 12 s): with the brake torque
    from the pressure (the default) or the hold (``pressure_gain = 0``) T_L is within 5 % of the
    brake torque (30 N m) at once; the paper's observer takes ~0.35 s."""
    path = _short(tmp_path, "brake-release", 15.0)
    shipped = with_adaptation(load_parameters(), False)
    params = replace(shipped, brakes=replace(shipped.brakes, pressure_gain=pressure_gain))
    held = _recovery(path, "truth", params)
    assert held["brake_recovery_s"] is not None and held["brake_recovery_s"] <= 0.3, held
    plain = _recovery(path, "truth", _no_hold(params))
    assert plain["brake_recovery_s"] > 0.3, plain
    assert held["tl_rms_error_nm"] < plain["tl_rms_error_nm"]


@pytest.mark.slow
@pytest.mark.parametrize("adapt", [False, True])
@pytest.mark.parametrize("model", ["truth", "nn"])
def test_every_release_recovers_within_0_3_s(model: str, adapt: bool) -> None:
    row = _recovery(SCENARIOS / "brake-release.toml", model,
                    with_adaptation(load_parameters(), adapt))
    assert row["brake_recovery_s"] is not None and row["brake_recovery_s"] <= 0.3, row
