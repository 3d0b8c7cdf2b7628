"""Levenberg-Marquardt training on a synthetic converter: accuracy, reproducibility, progress."""

from __future__ import annotations

import numpy as np
import pytest

from dls_can.errors import ModelError
from dls_can.torque.protocol import BoolArray, FloatArray
from dls_can.training.dyno_data import DynoData
from dls_can.training.mlp_fit import (
    TrainingConfig,
    band_metrics,
    evaluate_model,
    fit_metrics,
    split_heldout,
    train_mlp,
)
from tests.helpers.synthetic_dyno import converter_torque, synthetic_dyno


@pytest.fixture(scope="module")
def data() -> DynoData:
    return synthetic_dyno(samples=300, seed=11, noise_nm=0.5)


def test_heldout_relative_error_is_small(data: DynoData) -> None:
    result = train_mlp(data, TrainingConfig(restarts=3, seed=0), progress=None)
    assert result.heldout.samples == 60 and result.training.samples == 240
    assert result.heldout.relative_error < 3.0, result.heldout
    assert result.training.relative_error < 3.0, result.training
    assert set(result.train_index).isdisjoint(result.heldout_index)
    # Away from the noise the network follows the noise-free converter, too.
    rng = np.random.default_rng(5)
    w_e = rng.uniform(100.0, 300.0, 500)
    inputs = np.column_stack([w_e, w_e * rng.uniform(0.05, 0.9, 500), rng.uniform(32, 78, 500)])
    truth = converter_torque(inputs[:, 0], inputs[:, 1], inputs[:, 2])
    assert fit_metrics(result.mlp.predict(inputs), truth).relative_error < 3.0


def test_same_seed_same_network_other_seed_other_split(data: DynoData) -> None:
    config = TrainingConfig(restarts=2, seed=7)
    first = train_mlp(data, config, progress=None)
    second = train_mlp(data, config, progress=None)
    np.testing.assert_array_equal(first.mlp.theta, second.mlp.theta)
    np.testing.assert_array_equal(first.heldout_index, second.heldout_index)
    other = train_mlp(data, TrainingConfig(restarts=2, seed=8), progress=None)
    assert not np.array_equal(first.heldout_index, other.heldout_index)


def test_progress_line_per_restart(data: DynoData) -> None:
    lines: list[str] = []
    result = train_mlp(data, TrainingConfig(restarts=3, seed=1), progress=lines.append)
    assert [line.split(":")[0] for line in lines] == ["restart 1/3", "restart 2/3", "restart 3/3"]
    assert all("training MSE" in line and "evaluations" in line for line in lines)
    best = min(result.restarts, key=lambda r: r.cost)
    assert result.best_restart == best.index


def test_default_progress_goes_to_stderr(
    data: DynoData, capsys: pytest.CaptureFixture[str]
) -> None:
    train_mlp(data, TrainingConfig(restarts=1, hidden=(4,)))
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("restart 1/1: training MSE")


def test_fit_metrics_definition() -> None:
    measured = np.array([3.0, -4.0, 0.0, 5.0])
    predicted = measured + np.array([1.0, -1.0, 1.0, -1.0])
    metrics = fit_metrics(predicted, measured)
    assert metrics.mse == 1.0
    assert metrics.relative_error == pytest.approx(100.0 / np.sqrt(50.0 / 4.0))
    assert metrics.max_abs_error == 1.0 and metrics.samples == 4


class _Scaled:
    """A TorqueModel that is the synthetic converter times a factor."""

    name = "scaled"

    def __init__(self, factor: float) -> None:
        self.factor = factor

    def turbine_torque(
        self, engine_speed: float, turbine_speed: float, atf: float
    ) -> tuple[float, bool]:
        raise AssertionError("evaluate_model uses the batch path")

    def turbine_torque_batch(
        self, engine_speed: FloatArray, turbine_speed: FloatArray, atf: FloatArray
    ) -> tuple[FloatArray, BoolArray]:
        torque = self.factor * converter_torque(engine_speed, turbine_speed, atf)
        return torque, np.zeros(torque.shape, dtype=bool)


def test_evaluate_model_uses_the_protocol() -> None:
    clean = synthetic_dyno(samples=50, seed=2, noise_nm=0.0)
    assert evaluate_model(_Scaled(1.0), clean).mse == pytest.approx(0.0, abs=1e-20)
    assert evaluate_model(_Scaled(1.1), clean).relative_error == pytest.approx(10.0)


def test_band_metrics_split_by_key() -> None:
    measured = np.array([10.0, 10.0, 10.0, 10.0])
    predicted = np.array([11.0, 9.0, 13.0, 10.0])
    key = np.array([30.0, 40.0, 60.0, 80.0])
    low, high, empty = band_metrics(predicted, measured, key, [30.0, 50.0, 85.0, 90.0])
    assert low is not None and low.samples == 2 and low.relative_error == pytest.approx(10.0)
    assert high is not None and high.samples == 2 and high.max_abs_error == 3.0
    assert empty is None
    (whole,) = band_metrics(predicted, measured, key, [30.0, 80.0])
    assert whole is not None and whole.samples == 4  # the last band includes its upper edge


def test_split_is_seeded_and_complete() -> None:
    train, held = split_heldout(100, 0.2, seed=3)
    assert len(held) == 20 and len(train) == 80
    assert sorted(np.concatenate([train, held]).tolist()) == list(range(100))
    np.testing.assert_array_equal(held, split_heldout(100, 0.2, seed=3)[1])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"restarts": 0}, "restarts >= 1"),
        ({"hidden": ()}, "hidden layer sizes"),
        ({"heldout_fraction": 0.0}, "heldout_fraction"),
        ({"l2": -1.0}, "l2 >= 0"),
    ],
)
def test_bad_config_is_refused(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ModelError, match=message):
        TrainingConfig(**kwargs)  # type: ignore[arg-type]  # deliberately bad values
