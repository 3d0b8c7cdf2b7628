"""Error band by region, the within-2-std metric, the dense sweep region, relative weighting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dls_can.errors import ConfigError, ModelError
from dls_can.replay.accuracy import accuracy_metrics
from dls_can.torque.error_band import ErrorBand, region_report
from dls_can.training.dyno_data import DynoData
from dls_can.training.mlp_fit import TrainingConfig, train_mlp
from virtual_bench.dyno_rig import RPM, DenseRegion, dyno_sweep


def _points(n: int = 600) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(1)
    w_e = rng.uniform(80, 400, n)
    ratio = rng.uniform(0.0, 1.1, n)
    oil = rng.uniform(30, 90, n)
    return w_e, ratio * w_e, oil, ratio


def test_band_is_the_cells_floored_relative_rms() -> None:
    w_e, w_t, oil, ratio = _points()
    measured = 100.0 * (1.0 - ratio) + 3.0
    # 1 % error in the converter range, 4 % in the coupling's upper half: known per cell.
    relative = np.where((ratio >= 0.9) & (ratio < 1.0), 0.04, 0.01)
    sign = np.where(np.arange(ratio.size) % 2, 1.0, -1.0)
    predicted = measured + sign * relative * np.maximum(np.abs(measured), 10.0)
    band = ErrorBand.from_heldout(w_e, w_t, oil, measured, predicted)
    assert band.relative[1][0] == pytest.approx(0.01, rel=1e-9)  # 0.5 <= r < 0.8
    assert band.relative[3][2] == pytest.approx(0.04, rel=1e-9)  # 0.9 <= r < 1
    assert band(300.0, 0.95 * 300.0, 85.0, 50.0) == pytest.approx(0.04 * 50.0)
    assert band(300.0, 0.6 * 300.0, 40.0, 2.0) == pytest.approx(0.01 * 10.0)  # the floor
    again = ErrorBand.from_dict(band.as_dict())
    assert again == band
    with pytest.raises(ModelError, match="m.json: Expected an error band"):
        ErrorBand.from_dict({"ratio_edges": [0, 1]}, "m.json")


def test_region_report_names_the_regions_and_their_errors() -> None:
    w_e, w_t, oil, ratio = _points()
    measured = 100.0 * (1.0 - ratio) + 3.0
    predicted = measured + 0.5
    rows = {r["region"]: r for r in region_report(w_e, w_t, oil, measured, predicted)}
    coupling = rows["coupling 0.8<=r<=1"]
    inside = (ratio >= 0.8) & (ratio <= 1.0)
    assert coupling["samples"] == int(inside.sum())
    rms_t = math.sqrt(float(np.mean(measured[inside] ** 2)))
    assert coupling["relative_error_pct"] == pytest.approx(100 * 0.5 / rms_t)
    assert rows["all"]["max_abs_error"] == pytest.approx(0.5)
    assert {"stall r<0.1", "low torque |T|<40", "overrun r>1"} <= set(rows)


def test_within_two_std_counts_the_ticks_inside_the_stated_band() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    truth = np.full(t.size, 100.0)
    error = np.where(np.arange(t.size) % 10 == 0, 5.0, 1.0)  # 10 % of ticks at 5 N m
    std = np.full(t.size, 2.0)
    metrics = accuracy_metrics(t, truth, truth + error, np.zeros(t.size, bool), tl_std=std)
    assert metrics.tl_within_2std_pct == pytest.approx(90.0, abs=0.2)  # after the warm-up
    assert metrics.tl_std_median_nm == pytest.approx(2.0)
    plain = accuracy_metrics(t, truth, truth + error, np.zeros(t.size, bool))
    assert plain.tl_within_2std_pct is None and plain.tl_std_median_nm is None


def test_dense_region_holds_its_share_of_the_points() -> None:
    dense = DenseRegion(engine_speed_rpm=(800.0, 2500.0), speed_ratio=(0.85, 1.0), fraction=0.6)
    plain = dyno_sweep(200, seed=3)
    sweep = dyno_sweep(200, seed=3, dense=dense)
    def share(result: object) -> float:
        rpm = result.engine_speed / RPM  # type: ignore[attr-defined]
        r = result.turbine_speed / result.engine_speed  # type: ignore[attr-defined]
        return float(np.mean((rpm >= 800) & (rpm <= 2500) & (r >= 0.85) & (r <= 1.0)))
    assert sweep.engine_speed.size == 200
    assert share(sweep) >= 0.6 > 0.2 > share(plain)
    with pytest.raises(ConfigError, match="fraction in \\(0, 1\\)"):
        DenseRegion(fraction=1.0)


def test_relative_weighting_fits_light_load_better() -> None:
    """Same data, same network: weighting by max(|T|, 10 N m) cuts the error at light load."""
    w_e, w_t, oil, ratio = _points(400)
    torque = 1.6e-3 * w_e * (w_e - w_t) * (1.0 + 0.3 * ratio) * (1.0 - 0.002 * (80 - oil))
    data = DynoData(w_e, w_t, oil, torque)
    light = np.abs(torque) < 40.0
    errors = {}
    for weighting in ("absolute", "relative"):
        config = TrainingConfig(hidden=(6,), restarts=1, seed=2, weighting=weighting)
        mlp = train_mlp(data, config, progress=None).mlp
        e = mlp.predict(data.inputs()) - torque
        errors[weighting] = float(np.sqrt(np.mean((e[light] / np.maximum(np.abs(torque[light]),
                                                                          10.0)) ** 2)))
    assert errors["relative"] < 0.7 * errors["absolute"]
