"""Estimator parameters: shipped defaults after DESIGN.md section 4, and clear refusals."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from dls_can.core.parameters import default_parameter_data, load_parameters
from dls_can.errors import ConfigError, DlsCanError


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "estimator.toml"
    path.write_text(text)
    return path


def test_defaults_follow_design_table() -> None:
    p = load_parameters()
    assert (p.vehicle.mass, p.vehicle.wheel_inertia, p.vehicle.shaft_stiffness) == (
        1250.0,
        107.0,
        6742.0,
    )
    assert (p.vehicle.aero_drag_coefficient, p.vehicle.tire_radius) == (0.2367, 0.287)
    ratios = [g.ratio_input_over_output for g in p.driveline.gears.values()]
    assert ratios == [2.921, 1.568, 1.0, 0.705]
    assert p.driveline.final_drive_ratio_input_over_output == 3.33
    assert p.converter.capacity_factor_coefficients == (-1.695e-3, 0.2946e-3, 1.874e-3)
    assert p.observer.dt == 0.01


def test_speed_ratios_are_output_over_input_below_one_for_reductions() -> None:
    d = load_parameters().driveline
    assert d.gears[1].speed_ratio == pytest.approx(1 / 2.921)
    assert d.final_drive_speed_ratio == pytest.approx(1 / 3.33)
    assert d.gears[1].speed_ratio < d.gears[2].speed_ratio < 1.0 < d.gears[4].speed_ratio


def test_carrier_inertia_reflects_turbine_side_through_the_gear() -> None:
    d = load_parameters().driveline
    # Paper eq. 4 divided by R_1^2: I_cr + (I_t + I_si) / R_1^2 + I_ci / R_2^2.
    expected = 0.10 + (0.05 + 0.03) * 2.921**2 + 0.02 * 1.568**2
    assert d.carrier_inertia_in_gear(1) == pytest.approx(expected)
    assert d.carrier_inertia_in_gear(1) > d.carrier_inertia_in_gear(4)


def test_override_file_changes_only_its_keys(tmp_path: Path) -> None:
    p = load_parameters(_write(tmp_path, "[vehicle]\nmass = 1400.0\n"))
    assert p.vehicle.mass == 1400.0
    assert p.vehicle.wheel_inertia == 107.0
    assert len(p.driveline.gears) == 4


def test_gear_table_replaces_whole_gear_set(tmp_path: Path) -> None:
    text = (
        "[driveline.gears.1]\nratio_input_over_output = 2.393\nturbine_speed_inertia = 0.03\n"
        "carrier_speed_inertia = 0.0\n"
        "[driveline.gears.2]\nratio_input_over_output = 1.45\nturbine_speed_inertia = 0.02\n"
        "carrier_speed_inertia = 0.0\n"
    )
    p = load_parameters(_write(tmp_path, text))
    assert sorted(p.driveline.gears) == [1, 2]


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        (
            "[driveline]\ncarrier_inertia = -0.1\n",
            ['"driveline.carrier_inertia"', "> 0.0", "-0.1"],
        ),
        (
            "[vehicle]\nwheel_inertia = -107\n",
            ['"vehicle.wheel_inertia"', "> 0.0", "-107"],
        ),
        (
            "[driveline.final_drive]\nratio_input_over_output = 0.3003\n",
            ['"driveline.final_drive.ratio_input_over_output"', "> 1.0", "0.3003", "R_d"],
        ),
        (
            "[driveline.gears.1]\nratio_input_over_output = 0.342\nturbine_speed_inertia = 0.03\n"
            "carrier_speed_inertia = 0.0\n",
            ['"driveline.gears.1.ratio_input_over_output"', "> 1.0", "0.342", "R_i"],
        ),
        (
            "[observer]\ndt = 0.5\n",
            ['"observer.dt"', "<= 0.1", "0.5"],
        ),
        (
            '[observer]\ngain_design = "lqr"\n',
            ['"observer.gain_design"', '"kalman" or "poles"', "lqr"],
        ),
        (
            "[vehicle]\nmass = 'heavy'\n",
            ['"vehicle.mass"', "a number", "heavy"],
        ),
        (
            "[observer]\nplacement_poles = [-10.0, -20.0, 5.0, -30.0]\n",
            ['"observer.placement_poles[2]"', "< 0.0", "5.0"],
        ),
        (
            "[load_step]\nconfirm_time = 0.3\n",  # beyond half the 0.4 s window
            ['"load_step.confirm_time"', "<= 0.2", "0.3"],
        ),
        (
            "[load_step]\nenabled = 1\n",
            ['"load_step.enabled"', "true or false", "1"],
        ),
    ],
)
def test_bad_values_name_key_value_and_range(
    tmp_path: Path, text: str, fragments: list[str]
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_parameters(path)
    message = str(exc.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message
    assert isinstance(exc.value, DlsCanError) and isinstance(exc.value, ValueError)


def test_missing_gear_is_refused(tmp_path: Path) -> None:
    gear = "turbine_speed_inertia = 0.02\ncarrier_speed_inertia = 0.0\n"
    text = (
        f"[driveline.gears.1]\nratio_input_over_output = 2.9\n{gear}"
        f"[driveline.gears.2]\nratio_input_over_output = 1.5\n{gear}"
        f"[driveline.gears.4]\nratio_input_over_output = 0.7\n{gear}"
    )
    with pytest.raises(ConfigError, match=r'missing gear "driveline.gears.3".*\[1, 2, 4\]'):
        load_parameters(_write(tmp_path, text))


def test_gears_must_step_down_in_ratio(tmp_path: Path) -> None:
    gear = "turbine_speed_inertia = 0.02\ncarrier_speed_inertia = 0.0\n"
    text = (
        f"[driveline.gears.1]\nratio_input_over_output = 2.9\n{gear}"
        f"[driveline.gears.2]\nratio_input_over_output = 3.1\n{gear}"
    )
    with pytest.raises(
        ConfigError, match=r'"driveline.gears.2.ratio_input_over_output" value < 2.9'
    ):
        load_parameters(_write(tmp_path, text))


def test_unknown_key_suggests_close_match(tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match=r'unknown key "vehicle.shaft_stifness".*"vehicle.shaft_stiffness"'
    ):
        load_parameters(_write(tmp_path, "[vehicle]\nshaft_stifness = 6000.0\n"))


def test_ambiguous_ratio_key_is_refused(tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match=r'"driveline.final_drive.ratio" is refused.*ratio_input_over_output'
    ):
        load_parameters(_write(tmp_path, "[driveline.final_drive]\nratio = 3.33\n"))


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="Expected a readable parameter file, but got"):
        load_parameters(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="Expected valid TOML in the parameter file"):
        load_parameters(_write(tmp_path, "[vehicle\nmass = 1\n"))


def test_to_dict_is_json_ready_and_complete() -> None:
    d = load_parameters().to_dict()
    text = json.dumps(d)
    assert json.loads(text)["driveline"]["gears"]["2"]["ratio_input_over_output"] == 1.568
    shipped = default_parameter_data()["observer"]["load_torque_noise"]
    assert math.isclose(d["observer"]["load_torque_noise"], shipped)
