"""Simulator: steady states, energy balance, shifts, convergence, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dls_can.errors import ConfigError
from virtual_bench.profile import Profile
from virtual_bench.scenario import Scenario
from virtual_bench.simulator import Simulator, Trace


def _window(trace: Trace, t0: float, t1: float) -> np.ndarray:
    t = trace["t"]
    return (t >= t0) & (t <= t1)


def test_constant_speed_on_grade_shaft_torque_equals_load() -> None:
    sim = Simulator(Scenario.load("grade-step"))
    trace = sim.run(38.0)
    on_hill = _window(trace, 30.0, 38.0)
    load = trace["load_torque"][on_hill]
    assert load.mean() == pytest.approx(
        0.287 * (0.2367 * (60 / 3.6) ** 2 + 1250 * 9.80665 * (0.05 / np.sqrt(1.0025) + 0.015)),
        rel=2e-3,
    )
    assert np.abs(trace["shaft_torque"][on_hill] - load).max() < 0.005 * load.mean()
    assert np.abs(trace["vehicle_speed"][on_hill] - 60 / 3.6).max() < 0.05


def test_power_balance_in_gear() -> None:
    """Turbine work = change of kinetic + spring energy + road, brake and damper losses."""
    scenario = Scenario(
        name="energy",
        duration=6.0,
        throttle=Profile([0.0, 1.0, 1.5, 6.0], [20.0, 20.0, 45.0, 45.0]),
        grade=Profile.constant(0.02),
        initial_speed=50 / 3.6,
        initial_gear=3,
    )
    sim = Simulator(scenario, seed=1)
    tr = sim.run(record_every=0.001)
    assert not tr["shift_active"].any() and set(tr["gear"]) == {3}
    p = scenario.parameters
    ks, c = p.driveline.shaft_stiffness, p.driveline.shaft_damping
    rd = p.transmission.final_reduction
    i_cr = p.transmission.carrier_inertia_in_gear(3)
    twist = rd * tr["output_speed"] - tr["wheel_speed"]
    spring = tr["shaft_torque"] - c * twist
    energy = (
        0.5 * i_cr * tr["output_speed"] ** 2
        + 0.5 * p.vehicle.equivalent_inertia * tr["wheel_speed"] ** 2
        + spring**2 / (2 * ks)
    )
    p_in = tr["turbine_torque"] * tr["turbine_speed"]
    p_out = (tr["load_torque"] + tr["brake_torque"]) * tr["wheel_speed"] + c * twist**2
    net = np.concatenate(
        [[0.0], np.cumsum(0.5 * (p_in - p_out)[1:] + 0.5 * (p_in - p_out)[:-1]) * 0.001]
    )
    gained = energy - energy[0]
    work_in = np.cumsum(p_in) * 0.001
    assert np.abs(net - gained).max() < 1e-3 * work_in[-1]


def test_upshift_completes_with_lock_up_and_no_nan() -> None:
    sim = Simulator(Scenario.load("upshift-1-2"))
    tr = sim.run(record_every=0.001)
    for name in tr.columns:
        if tr[name].dtype.kind == "f":
            assert np.isfinite(tr[name]).all(), name
    gear, active, phase = tr["gear"], tr["shift_active"], tr["shift_phase"]
    assert gear[0] == 1 and gear[-1] == 2
    start = np.flatnonzero(active)[0]
    end = np.flatnonzero(active)[-1]
    assert 0.2 < tr["t"][end] - tr["t"][start] < 1.0
    assert set(phase[start : end + 1]) == {1, 2}  # torque phase, then inertia phase
    after = slice(end + 1, None)
    ratio = tr["turbine_speed"][after] / tr["output_speed"][after]
    assert ratio == pytest.approx(1.568, rel=1e-9)  # locked in 2nd
    # The engine pulls down during the inertia phase: the turbine is slowed to 2nd's speed.
    inertia = phase == 2
    assert np.all(np.diff(tr["turbine_speed"][inertia]) < 0.5)


def test_downshift_kickdown_completes() -> None:
    scenario = Scenario(
        name="kickdown",
        duration=5.0,
        throttle=Profile([0.0, 1.0, 1.05], [20.0, 20.0, 95.0]),
        initial_speed=70 / 3.6,
        initial_gear=4,
    )
    tr = Simulator(scenario).run(record_every=0.001)
    assert tr["gear"][-1] < 4
    lock = np.flatnonzero(np.diff(tr["gear"]))[0] + 1
    g = tr["gear"][lock]
    ratios = {1: 2.921, 2: 1.568, 3: 1.0}
    assert tr["turbine_speed"][lock] / tr["output_speed"][lock] == pytest.approx(ratios[g])
    assert np.isfinite(tr["shaft_torque"]).all()


@pytest.mark.parametrize(("name", "duration"), [("grade-step", 20.0), ("upshift-1-2", 8.0)])
def test_convergence_halving_the_step_changes_load_torque_below_0_1_percent(
    name: str, duration: float
) -> None:
    scenario = Scenario.load(name)
    scenario = dataclasses.replace(scenario, duration=duration)
    coarse = Simulator(scenario, seed=1).run(record_every=0.01)
    fine = Simulator(scenario, seed=1, step_size=0.0005).run(record_every=0.01)
    scale = np.abs(fine["load_torque"]).max()
    assert np.abs(coarse["load_torque"] - fine["load_torque"]).max() < 1e-3 * scale


def test_same_seed_identical_trace_other_seed_differs() -> None:
    scenario = dataclasses.replace(Scenario.load("real-trip"), duration=5.0)
    a = Simulator(scenario, seed=7).run()
    b = Simulator(scenario, seed=7).run()
    c = Simulator(scenario, seed=8).run()
    for name in a.columns:
        assert np.array_equal(a[name], b[name]), name
    assert not np.array_equal(a["meas_engine_speed_rpm"], c["meas_engine_speed_rpm"])
    assert np.array_equal(a["load_torque"], c["load_torque"])  # the plant itself has no noise


def test_api_time_advance_truth_measure() -> None:
    sim = Simulator(Scenario.load("torque-loss-10"))
    assert sim.time == 0.0
    sim.advance(0.01)
    assert sim.time == pytest.approx(0.01)
    sim.step()
    assert sim.time == pytest.approx(0.011)
    truth, meas = sim.truth, sim.measure()
    assert truth.gear == meas.gear == 3
    assert meas.engine_speed_rpm == pytest.approx(truth.engine_speed * 30 / np.pi, abs=15.0)
    assert meas.t == pytest.approx(0.01)
    with pytest.raises(ConfigError, match="step_size"):
        Simulator(Scenario.load("torque-loss-10"), step_size=0.003)
    with pytest.raises(ConfigError, match="trace column"):
        sim.run(0.02)["no_such_column"]


def test_torque_loss_scenarios_deliver_less_turbine_torque_than_eq20() -> None:
    from virtual_bench.plant.torque_converter import eq20_capacity, eq20_torque_ratio

    for name, loss in (("torque-loss-10", 0.10), ("torque-loss-20", 0.20)):
        sim = Simulator(Scenario.load(name))
        sim.advance(2.0)
        tr = sim.truth
        r = tr.turbine_speed / tr.engine_speed
        assert r < 0.85
        nominal = eq20_torque_ratio(r) * eq20_capacity(r) * tr.engine_speed**2
        assert tr.turbine_torque / nominal == pytest.approx(1.0 - loss, abs=0.005)


def test_kotwicki_plant_runs_and_balances() -> None:
    scenario = Scenario.load("grade-step")
    params = scenario.parameters.with_overrides({"converter.model": "kotwicki"})
    scenario = dataclasses.replace(scenario, parameters=params, duration=30.0)
    tr = Simulator(scenario).run()
    on_hill = _window(tr, 25.0, 30.0)
    assert set(tr["gear"]) == {3}
    load = tr["load_torque"][on_hill]
    assert np.abs(tr["shaft_torque"][on_hill] - load).max() < 0.02 * load.mean()
    assert np.abs(tr["vehicle_speed"][on_hill] - 60 / 3.6).max() < 0.1
