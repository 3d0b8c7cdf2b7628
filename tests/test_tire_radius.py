"""The tire radius has one source, the estimator parameters; a signal map may only agree."""

from __future__ import annotations

from pathlib import Path

import pytest

from dls_can.core.parameters import load_parameters
from dls_can.errors import ConfigError
from dls_can.runtime.tick_factory import TickSpec
from dls_can.signals.signal_map import SignalMap

KMH_WHEEL = ('[inputs.wheel_speed_fl]\nmessage = "ABS_WheelSpeeds"\nsignal = "ABS_WheelSpeedFL"\n'
             'unit = "km/h"\n')


def _file(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_default_map_uses_the_shipped_parameters_radius() -> None:
    assert SignalMap.default().vehicle.tire_radius_m == load_parameters().vehicle.tire_radius


def test_the_parameters_radius_converts_km_h(tmp_path: Path) -> None:
    path = _file(tmp_path, "map.toml", KMH_WHEEL)
    binding = SignalMap.from_toml(path, tire_radius_m=0.33).inputs["wheel_speed_fl"]
    assert binding.conversion.to_si(36.0) == pytest.approx(10.0 / 0.33)  # 36 km/h = 10 m/s


def test_a_map_that_repeats_the_radius_must_agree(tmp_path: Path) -> None:
    path = _file(tmp_path, "map.toml", "[vehicle]\ntire_radius_m = 0.30\n" + KMH_WHEEL)
    assert SignalMap.from_toml(path, tire_radius_m=0.30).vehicle.tire_radius_m == 0.30
    assert SignalMap.from_toml(path).vehicle.tire_radius_m == 0.30  # no parameters given
    with pytest.raises(ConfigError, match=r"map.toml: Expected \[vehicle\] tire_radius_m to "
                       r"equal the estimator parameters' vehicle.tire_radius \(0.287 m\), but "
                       r"got 0.3 m"):
        SignalMap.from_toml(path, tire_radius_m=0.287)


def test_the_tick_builds_its_map_with_the_parameters_radius(tmp_path: Path) -> None:
    params = _file(tmp_path, "params.toml", "[vehicle]\ntire_radius = 0.33\n")
    plain = _file(tmp_path, "map.toml", KMH_WHEEL)
    spec = TickSpec(config=str(plain), params=str(params))
    assert spec.signal_map().vehicle.tire_radius_m == 0.33
    assert TickSpec(params=str(params)).signal_map().vehicle.tire_radius_m == 0.33
    other = _file(tmp_path, "other.toml", "[vehicle]\ntire_radius_m = 0.30\n")
    with pytest.raises(ConfigError, match="give it once, in the estimator parameters"):
        TickSpec(config=str(other), params=str(params)).signal_map()
