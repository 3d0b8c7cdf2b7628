"""Torque-converter truth: eq. 20 at 80 degC, oil-temperature loss, coupling region, Kotwicki."""

from __future__ import annotations

import math

import numpy as np
import pytest

from virtual_bench.plant.engine import EngineMap
from virtual_bench.plant.parameters import ConverterParameters, EngineParameters
from virtual_bench.plant.torque_converter import (
    KotwickiConverter,
    PaperConverter,
    eq20_capacity,
    eq20_torque_ratio,
    make_converter,
)

RPM = math.pi / 30.0


@pytest.fixture
def converter() -> PaperConverter:
    return PaperConverter(ConverterParameters())


@pytest.mark.parametrize("r", [0.0, 0.2, 0.5, 0.7, 0.8])
def test_equals_eq20_at_reference_temperature_below_coupling(
    converter: PaperConverter, r: float
) -> None:
    w_e = 2500 * RPM
    t_p, t_t = converter.steady_torques(w_e, r * w_e, 80.0)
    assert t_p == pytest.approx(eq20_capacity(r) * w_e**2, rel=1e-12)
    # Only the rounded torque-ratio kink at 0.85 differs, and only near it.
    assert t_t == pytest.approx(eq20_torque_ratio(r) * t_p, rel=2e-3)


def test_stall_torque_and_stall_speed_plausible(converter: PaperConverter) -> None:
    t_p, t_t = converter.steady_torques(2000 * RPM, 0.0, 80.0)
    assert t_p == pytest.approx(82.2, abs=0.5)  # DESIGN.md: 82 N m at 2000 rpm
    assert t_t / t_p == pytest.approx(2.2, abs=0.01)
    engine = EngineMap(EngineParameters())
    # Full-throttle stall speed: engine torque equals pump torque with the turbine held.
    speeds = np.arange(1000, 4000, 5) * RPM
    balance = [engine.torque(w, 100.0) - converter.steady_torques(w, 0.0, 80.0)[0] for w in speeds]
    stall_rpm = speeds[np.argmax(np.asarray(balance) < 0.0)] / RPM
    assert 2000 <= stall_rpm <= 3000


@pytest.mark.parametrize("engine_rpm", [1200, 2000, 3000])
@pytest.mark.parametrize("r", [0.0, 0.3, 0.6, 0.8, 0.9])
def test_turbine_torque_8_to_25_percent_less_at_30_degc(
    converter: PaperConverter, engine_rpm: float, r: float
) -> None:
    w_e = engine_rpm * RPM
    hot = converter.steady_torques(w_e, r * w_e, 80.0)[1]
    cold = converter.steady_torques(w_e, r * w_e, 30.0)[1]
    loss = 1.0 - cold / hot
    assert 0.08 - 1e-9 <= loss <= 0.25


def test_loss_grows_with_speed_ratio(converter: PaperConverter) -> None:
    w_e = 2000 * RPM
    losses = [
        1
        - converter.steady_torques(w_e, r * w_e, 30.0)[1]
        / converter.steady_torques(w_e, r * w_e, 80.0)[1]
        for r in (0.0, 0.4, 0.8)
    ]
    assert losses[0] < losses[1] < losses[2]


def test_coupling_region_continuous_smooth_zero_at_one_and_reverses(
    converter: PaperConverter,
) -> None:
    w_e = 2000 * RPM
    ratios = np.linspace(0.80, 1.20, 4001)
    t_p = np.array([converter.steady_torques(w_e, r * w_e, 80.0)[0] for r in ratios])
    t_t = np.array([converter.steady_torques(w_e, r * w_e, 80.0)[1] for r in ratios])
    step = np.abs(np.diff(t_p))
    assert step.max() < 0.1  # continuous: no jump between neighbours 1e-4 apart in r
    slope = np.diff(t_p) / np.diff(ratios)
    assert np.abs(np.diff(slope)).max() < 5.0  # continuous first derivative (C1)
    at_one = converter.steady_torques(w_e, w_e, 80.0)
    assert at_one == (pytest.approx(0.0, abs=1e-9), pytest.approx(0.0, abs=1e-9))
    assert np.all(t_p[ratios < 0.999] > 0.0)
    assert np.all(t_p[ratios > 1.001] < 0.0) and np.all(t_t[ratios > 1.001] < 0.0)
    # Eq. 20 would still transmit 20.8 N m at r = 1 and 2000 rpm; the truth does not.
    assert eq20_capacity(1.0) * w_e**2 == pytest.approx(20.8, abs=0.1)


def test_torque_loss_factor_is_in_turbine_not_pump() -> None:
    nominal = PaperConverter(ConverterParameters())
    lossy = PaperConverter(ConverterParameters(torque_loss_factor=0.2))
    w_e, w_t = 2400 * RPM, 1800 * RPM
    (tp0, tt0), (tp1, tt1) = (
        nominal.steady_torques(w_e, w_t, 80.0),
        lossy.steady_torques(w_e, w_t, 80.0),
    )
    assert tp1 == pytest.approx(tp0)
    assert tt1 == pytest.approx(0.8 * tt0)


def test_kotwicki_stall_and_continuity() -> None:
    conv = make_converter(ConverterParameters(model="kotwicki"))
    assert isinstance(conv, KotwickiConverter)
    t_p, t_t = conv.steady_torques(2000 * RPM, 0.0, 80.0)
    assert t_p == pytest.approx(150.5, abs=0.5)
    assert t_t / t_p == pytest.approx(1.68, abs=0.02)
    w_e = 2000 * RPM
    below = conv.steady_torques(w_e, 0.8999 * w_e, 80.0)[0]
    above = conv.steady_torques(w_e, 0.9001 * w_e, 80.0)[0]
    assert below == pytest.approx(above, rel=2e-2)


@pytest.mark.parametrize("model", ["eq20", "kotwicki"])
@pytest.mark.parametrize("oil", [40.0, 80.0])
def test_unit_spread_scales_capacity_and_stall_torque_ratio(model: str, oil: float) -> None:
    """A unit with +5 % capacity and +3 % stall torque ratio: closed form against the nominal."""
    nominal = make_converter(ConverterParameters(model=model))
    unit = make_converter(
        ConverterParameters(model=model, capacity_scale=1.05, torque_ratio_scale=1.03)
    )
    w_e = 2000 * RPM
    stall_p, stall_t = nominal.steady_torques(w_e, 0.0, 80.0)
    stall_ratio = stall_t / stall_p
    for r in (0.0, 0.3, 0.6, 0.95, 0.99, 1.04):
        p0, t0 = nominal.steady_torques(w_e, r * w_e, oil)
        p1, t1 = unit.steady_torques(w_e, r * w_e, oil)
        assert p1 == pytest.approx(1.05 * p0, rel=1e-12)
        # The design torque ratio (80 degC: no drag); its multiplication T_r - 1 is scaled, by
        # 3 % at stall and not at all in coupling (T_r = 1) or overrun.
        p80, t80 = nominal.steady_torques(w_e, r * w_e, 80.0)
        t_r = t80 / p80 if r < 1.0 else 1.0
        spread = 1.0 + 0.03 * (t_r - 1.0) / (stall_ratio - 1.0)
        assert t1 == pytest.approx(1.05 * t0 * spread, rel=1e-9)
        if r >= 0.95:
            assert spread == pytest.approx(1.0, abs=1e-6)
    p1, t1 = unit.steady_torques(w_e, 0.0, 80.0)
    assert (t1 / p1) / stall_ratio == pytest.approx(1.03, rel=1e-12)
