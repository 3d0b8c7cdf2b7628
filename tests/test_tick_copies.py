"""The tick's objects copy themselves whole: replay advances a copy of the input stage ahead of
the ticks (dls_can/replay/batch_torque.py), the adaptation stage tries an event on a copy of
its filter. Written out attribute by attribute (a compiled class has neither ``__slots__`` nor
``object.__new__``), so each test checks every attribute the class's source declares in its
``__slots__`` (read from the source, as the compiled class has none) and that the copy is
independent of the original."""

from __future__ import annotations

import ast
import math

from dls_can.core.parameters import load_parameters
from dls_can.estimation.adaptation.ekf import AdaptationFilter
from dls_can.estimation.estimator import Estimator
from dls_can.estimation.input_stage import InputStage
from dls_can.estimation.observer.prefilter import EstimatorPrefilters
from dls_can.speedups import source_path
from dls_can.torque.static_converter import StaticConverterModel


def declared_slots(cls: type) -> tuple[str, ...]:
    """The names in ``cls``'s ``__slots__`` as its source writes them."""
    path = source_path(cls.__module__)  # the .py (a compiled module's file is the .so)
    assert path is not None, cls.__module__
    source = path.read_text()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ClassDef) and node.name == cls.__name__:
            for statement in node.body:
                if (isinstance(statement, ast.Assign)
                        and getattr(statement.targets[0], "id", "") == "__slots__"):
                    return tuple(ast.literal_eval(statement.value))
    raise AssertionError(f"{cls.__name__} declares no __slots__")


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _an_estimator_that_has_run() -> Estimator:
    params = load_parameters()
    estimator = Estimator(params, StaticConverterModel(params.converter))
    for k in range(50):
        estimator.step_values(200.0 + k, 150.0 + k, 60.0, 20.0, 60.0 + k, 2, False, k < 40, 0)
    return estimator


def test_the_input_stage_copy_keeps_every_attribute_and_is_independent() -> None:
    stage = _an_estimator_that_has_run().inputs
    assert stage.lost is False and stage.invalid_time > 0.0 and stage.atf == 99.0
    twin = stage.copy()
    for name in declared_slots(InputStage):
        if name != "filters":
            assert _same(getattr(twin, name), getattr(stage, name)), name
    assert twin.filters is not stage.filters
    for name in declared_slots(EstimatorPrefilters):
        assert _same(getattr(twin.filters, name), getattr(stage.filters, name)), name
    before = stage.filters.speeds
    assert twin.advance(300.0, 250.0, 70.0, 25.0, 40.0, True)[2:] != before
    assert stage.filters.speeds == before and stage.atf == 99.0  # the original did not move


def test_the_adaptation_filter_copy_keeps_every_attribute_and_is_independent() -> None:
    filt = AdaptationFilter(mass=1400.0, mass_std=200.0, kappa=1.02, kappa_std=0.05,
                            learn_mass=False, mass_drift=0.1, kappa_drift=0.001,
                            grade_change=0.002, accelerometer_bias_std=0.2, tire_radius=0.31,
                            torque_error=7.0, torque_correlation=2.5)
    twin = filt.copy()
    for name in declared_slots(AdaptationFilter):
        assert _same(getattr(twin, name), getattr(filt, name)), name
    twin.x[0] += 1.0
    twin.P[0][0] += 1.0
    assert filt.x[0] == 1400.0 and filt.P[0][0] == 0.0  # learn_mass False: M held
