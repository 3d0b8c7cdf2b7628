"""Plant parameters: defaults equal the estimator's, dotted overrides, named errors."""

from __future__ import annotations

import pytest

from dls_can.core.parameters import load_parameters
from dls_can.errors import ConfigError
from virtual_bench.plant.parameters import PlantParameters, parameter_keys


def test_defaults_are_the_estimators_model() -> None:
    plant = PlantParameters()
    est = load_parameters()
    assert plant.vehicle.equivalent_inertia == pytest.approx(est.vehicle.wheel_inertia, rel=1e-6)
    assert plant.vehicle.mass == est.vehicle.mass
    assert plant.driveline.shaft_stiffness == est.vehicle.shaft_stiffness
    assert plant.vehicle.tyre_radius == est.vehicle.tire_radius
    assert plant.vehicle.aero_coefficient == est.vehicle.aero_drag_coefficient
    tr = plant.transmission
    assert tr.final_reduction == pytest.approx(est.driveline.final_drive_speed_ratio)
    for gear in range(1, 5):
        assert tr.reduction(gear) == pytest.approx(est.driveline.gears[gear].speed_ratio)
        assert tr.carrier_inertia_in_gear(gear) == pytest.approx(
            est.driveline.carrier_inertia_in_gear(gear), rel=1e-3
        )


def test_shift_mass_matrix_reduces_to_both_gears() -> None:
    tr = PlantParameters().transmission
    for a, b in ((1, 2), (2, 3), (3, 4), (2, 1), (4, 3)):
        m_tt, m_tc, m_cc = tr.shift_mass_matrix(a, b)
        for gear in (a, b):
            g = 1.0 / tr.reduction(gear)
            assert m_tt * g * g + 2 * m_tc * g + m_cc == pytest.approx(
                tr.carrier_inertia_in_gear(gear)
            )
        assert m_tt * m_cc - m_tc * m_tc > 0.0  # positive definite


def test_override_by_dotted_key() -> None:
    p = PlantParameters().with_overrides(
        {"vehicle.mass": 1500, "driveline.shaft_stiffness": 8764.6, "converter.model": "kotwicki"}
    )
    assert p.vehicle.mass == 1500.0
    assert p.vehicle.equivalent_inertia > 107.0
    assert p.driveline.shaft_stiffness == 8764.6
    assert p.converter.model == "kotwicki"
    assert "converter.torque_loss_factor" in parameter_keys()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"vehicle.masss": 1}, 'unknown "masss"'),
        ({"wheel.mass": 1}, '"wheel.mass"'),
        ({"vehicle.mass": "heavy"}, '"vehicle.mass" a number'),
        ({"vehicle.mass": -5.0}, '"vehicle.mass" value in'),
        ({"converter.torque_loss_factor": 1.5}, "torque_loss_factor"),
        ({"converter.model": "magic"}, '"eq20" or "kotwicki"'),
        ({"transmission.gear_ratios": [1, 2, 3, 4]}, "four falling ratios"),
    ],
)
def test_bad_override_names_key(overrides: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match="scen.toml") as exc:
        PlantParameters().with_overrides(overrides, "scen.toml")
    assert message in str(exc.value)
