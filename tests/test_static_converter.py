"""The static converter model: paper eq. 20 in rad/s, the coupling fix, overrun and limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dls_can.core.parameters import load_parameters
from dls_can.torque.protocol import TorqueModel
from dls_can.torque.static_converter import StaticConverterModel

RPM = 2.0 * math.pi / 60.0


@pytest.fixture(scope="module")
def model() -> StaticConverterModel:
    return StaticConverterModel(load_parameters().converter)


def _eq20(we: float, wt: float) -> float:
    r = wt / we
    cp = 1e-3 * (-1.695 * r * r + 0.2946 * r + 1.874)
    tr = -1.412 * r + 2.2 if r < 0.85 else 1.0
    return tr * cp * we * we


def test_is_a_torque_model(model: StaticConverterModel) -> None:
    assert isinstance(model, TorqueModel)
    assert model.name == "static"


def test_stall_torque_at_2000_rpm(model: StaticConverterModel) -> None:
    we = 2000.0 * RPM
    torque, clamped = model.turbine_torque(we, 0.0, 80.0)
    # T_p = 1.874e-3 w_e^2 = 82.2 N m, torque ratio 2.2 at stall (DESIGN.md section 4).
    assert torque == pytest.approx(2.2 * 1.874e-3 * we * we)
    assert 180.0 < torque < 182.0
    assert not clamped


@pytest.mark.parametrize("r", [0.0, 0.2, 0.5, 0.8, 0.849, 0.85, 0.88, 0.9])
def test_equals_eq20_below_coupling_region(model: StaticConverterModel, r: float) -> None:
    we = 300.0
    torque, clamped = model.turbine_torque(we, r * we, 80.0)
    assert torque == pytest.approx(_eq20(we, r * we), rel=1e-12)
    assert not clamped


def test_coupling_region_blends_to_zero_at_unity_ratio(model: StaticConverterModel) -> None:
    we = 300.0
    assert _eq20(we, we) > 40.0  # eq. 20 alone would transmit 42 N m without slip
    torque, clamped = model.turbine_torque(we, we, 80.0)
    assert torque == 0.0 and not clamped
    ratios = np.linspace(0.9, 1.0, 101)
    torques = [model.turbine_torque(we, r * we, 80.0)[0] for r in ratios]
    assert all(a >= b for a, b in zip(torques, torques[1:], strict=False)), "not monotone"


def test_coupling_blend_is_continuous_with_continuous_slope(model: StaticConverterModel) -> None:
    we, rc, h = 300.0, 0.9, 1e-6

    def f(r: float) -> float:
        return model.turbine_torque(we, r * we, 80.0)[0]

    assert f(rc + h) == pytest.approx(f(rc - h), abs=1e-3)
    slope_below = (f(rc) - f(rc - h)) / h
    slope_above = (f(rc + h) - f(rc)) / h
    assert slope_above == pytest.approx(slope_below, rel=1e-3)


def test_overrun_gives_negative_torque_continuous_at_one_and_flagged(
    model: StaticConverterModel,
) -> None:
    we = 150.0
    just_above, clamped_above = model.turbine_torque(we, 1.0001 * we, 80.0)
    assert just_above == pytest.approx(0.0, abs=1e-3)
    coast, clamped = model.turbine_torque(we, 1.3 * we, 80.0)
    assert coast < 0.0 and clamped and clamped_above


@pytest.mark.parametrize(
    ("we", "wt"),
    [(0.0, 0.0), (0.0, 100.0), (1e-9, 50.0), (-5.0, 10.0), (20.0, 10.0), (math.nan, 1.0),
     (100.0, math.inf), (100.0, -3.0), (2000.0, 100.0)],
)  # fmt: skip
def test_outside_validity_is_finite_and_flagged(
    model: StaticConverterModel, we: float, wt: float
) -> None:
    torque, clamped = model.turbine_torque(we, wt, 80.0)
    assert math.isfinite(torque)
    assert clamped


def test_engine_speed_above_range_is_clamped_to_max(model: StaticConverterModel) -> None:
    top = load_parameters().converter.max_engine_speed
    assert model.turbine_torque(900.0, 0.0, 80.0)[0] == model.turbine_torque(top, 0.0, 80.0)[0]


def test_batch_gives_the_same_numbers(model: StaticConverterModel) -> None:
    rng = np.random.default_rng(3)
    we = np.concatenate([rng.uniform(-10.0, 800.0, 2000), [0.0, 1e-9, math.nan, 300.0, 300.0]])
    wt = np.concatenate([rng.uniform(-10.0, 800.0, 2000), [0.0, 10.0, 1.0, 270.0, 300.0]])
    atf = np.full_like(we, 80.0)
    torque, clamped = model.turbine_torque_batch(we, wt, atf)
    single = [model.turbine_torque(a, b, 80.0) for a, b in zip(we, wt, strict=True)]
    np.testing.assert_array_equal(torque, [s[0] for s in single])
    np.testing.assert_array_equal(clamped, [s[1] for s in single])


@settings(max_examples=300, deadline=None)
@given(
    we=st.floats(allow_nan=True, allow_infinity=True, width=64),
    wt=st.floats(allow_nan=True, allow_infinity=True, width=64),
)
def test_any_input_gives_a_finite_torque_equal_in_batch(we: float, wt: float) -> None:
    model = StaticConverterModel(load_parameters().converter)
    torque, clamped = model.turbine_torque(we, wt, 80.0)
    assert math.isfinite(torque)
    batch, batch_clamped = model.turbine_torque_batch(
        np.array([we]), np.array([wt]), np.array([80.0])
    )
    assert batch[0] == torque and bool(batch_clamped[0]) == clamped


@pytest.mark.parametrize(("wt", "flagged"), [(-1e-10, False), (-9e-4, False), (-2e-3, True)])
def test_a_stopped_turbine_a_hair_below_zero_is_not_flagged(
    model: StaticConverterModel, wt: float, flagged: bool
) -> None:
    """At standstill in gear the prefiltered turbine speed rings around 0 by ~1e-10 rad/s."""
    torque, clamped = model.turbine_torque(80.0, wt, 80.0)
    assert clamped is flagged
    assert torque == model.turbine_torque(80.0, 0.0, 80.0)[0]
    batch, batch_clamped = model.turbine_torque_batch(np.array([80.0]), np.array([wt]),
                                                      np.array([80.0]))
    assert batch[0] == torque and bool(batch_clamped[0]) is flagged
