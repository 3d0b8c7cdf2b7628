"""The network: analytic Jacobian against finite differences, normalisation, plain-Python path."""

from __future__ import annotations

import numpy as np
import pytest

from dls_can.errors import ModelError
from dls_can.torque.mlp import (
    Mlp,
    Normalisation,
    PlainMlp,
    forward,
    jacobian,
    layer_sizes,
    pack,
    parameter_count,
    unpack,
)


def _random_mlp(hidden: tuple[int, ...] = (8, 2), seed: int = 0) -> Mlp:
    rng = np.random.default_rng(seed)
    sizes = layer_sizes(3, hidden)
    normalisation = Normalisation((80.0, 0.0, 30.0), (420.0, 400.0, 80.0), -10.0, 350.0)
    return Mlp(sizes, rng.normal(0.0, 0.8, parameter_count(sizes)), normalisation)


def test_paper_network_has_53_parameters() -> None:
    assert layer_sizes(3, (8, 2)) == (3, 8, 2, 1)
    assert parameter_count((3, 8, 2, 1)) == 3 * 8 + 8 + 8 * 2 + 2 + 2 + 1


@pytest.mark.parametrize("hidden", [(8, 2), (5,), (4, 3, 2)])
def test_jacobian_matches_central_differences(hidden: tuple[int, ...]) -> None:
    rng = np.random.default_rng(1)
    sizes = layer_sizes(3, hidden)
    theta = rng.normal(0.0, 0.7, parameter_count(sizes))
    x = rng.uniform(-1.0, 1.0, (17, 3))
    analytic = jacobian(theta, x, sizes)
    assert analytic.shape == (17, theta.size)
    step = 1e-6
    numeric = np.empty_like(analytic)
    for k in range(theta.size):
        up, down = theta.copy(), theta.copy()
        up[k] += step
        down[k] -= step
        numeric[:, k] = (forward(up, x, sizes) - forward(down, x, sizes)) / (2 * step)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-8)


def test_pack_unpack_round_trip_and_shape_check() -> None:
    sizes = (3, 8, 2, 1)
    theta = np.arange(parameter_count(sizes), dtype=float)
    layers = unpack(theta, sizes)
    assert [w.shape for w, _ in layers] == [(3, 8), (8, 2), (2, 1)]
    np.testing.assert_array_equal(pack(layers), theta)
    with pytest.raises(ModelError, match="Expected 53 parameters"):
        unpack(theta[:-1], sizes)


def test_normalisation_maps_data_range_to_unit_interval() -> None:
    rng = np.random.default_rng(2)
    inputs = rng.uniform([80, 0, 30], [400, 380, 80], (50, 3))
    output = rng.uniform(-5, 300, 50)
    norm = Normalisation.from_data(inputs, output)
    scaled = norm.normalise_inputs(inputs)
    np.testing.assert_allclose(scaled.min(axis=0), -1.0)
    np.testing.assert_allclose(scaled.max(axis=0), 1.0)
    y = norm.normalise_output(output)
    assert y.min() == pytest.approx(-1.0) and y.max() == pytest.approx(1.0)
    np.testing.assert_allclose(y * norm.output_scale + norm.output_offset, output)


def test_constant_input_is_refused() -> None:
    inputs = np.column_stack([np.linspace(80, 400, 10), np.linspace(0, 300, 10), np.full(10, 70.0)])
    with pytest.raises(ModelError, match='input "atf_temperature" to vary'):
        Normalisation.from_data(inputs, np.linspace(0, 1, 10))


@pytest.mark.parametrize("hidden", [(8, 2), (6,), (4, 3, 2)])
def test_plain_python_equals_numpy(hidden: tuple[int, ...]) -> None:
    mlp = _random_mlp(hidden)
    plain = PlainMlp(mlp)
    rng = np.random.default_rng(4)
    inputs = rng.uniform([80, 0, 30], [420, 400, 80], (40, 3))
    expected = mlp.predict(inputs)
    got = [plain(*map(float, row)) for row in inputs]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-10)


def test_plain_python_equals_numpy_in_the_slip_form() -> None:
    base = _random_mlp((12, 4), seed=5)
    mlp = Mlp(base.sizes, base.theta, Normalisation((80.0, 0.0, 30.0), (420.0, 1.1, 80.0),
                                                    0.0, 3e-3), "slip")
    plain = PlainMlp(mlp)
    rng = np.random.default_rng(6)
    inputs = rng.uniform([80, 0, 30], [420, 400, 80], (40, 3))
    got = [plain(*map(float, row)) for row in inputs]
    np.testing.assert_allclose(got, mlp.predict(inputs), rtol=1e-12, atol=1e-10)
    assert plain(300.0, 300.0, 50.0) == 0.0
