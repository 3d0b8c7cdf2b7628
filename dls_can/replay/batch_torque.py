"""Replay's turbine torque for every tick of a log in one call of the model.

The estimator's turbine torque is ``model(w_e, w_t, ATF)`` on its *prefiltered* engine and
turbine speeds and its last valid ATF temperature (``Estimator.step_values``). Those depend only
on the measured inputs, never on the observer, the load-step test, the brakes or the adaptation
(its ``kappa`` scales the model's torque after the call). So replay can run the prefilter stage
over the whole log first (:func:`model_inputs`), ask the model for all ticks at once
(``turbine_torque_batch``: one ONNX run for ``nn``, one vectorised lookup for ``lut``) and let
the tick by tick pass take each tick's torque from that table (:class:`PrecomputedTorque`).

The tick stays the reference: :class:`PrecomputedTorque` gets the very inputs the estimator asks
the model about and hands out the precomputed torque only when they are the ones the first pass
computed, bit for bit; otherwise (the estimator's input stage changed, a state this pass does
not follow) it calls the model itself, and counts it. The batch call equals the per-tick call
to within the model's own batch contract (``TorqueModel.turbine_torque_batch``: the same
operations for ``static`` and ``lut``; ``nn``'s ONNX kernels may round a batch in another
order, well inside 1e-9 N m; ``tests/test_replay_batch_torque.py``).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from dls_can.estimation.estimator import Estimator
from dls_can.signals.batch.sampler import SampleColumns
from dls_can.torque.protocol import FloatArray, TorqueModel, uses_temperature

__all__ = ["PrecomputedTorque", "model_inputs", "precomputed_torque"]


def model_inputs(estimator: Estimator, columns: SampleColumns
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The (w_e, w_t, ATF) the estimator will pass its torque model at each tick of
    ``columns``: a copy of its input stage (:class:`~dls_can.estimation.input_stage.InputStage`,
    the one the tick runs) advanced tick by tick; the estimator itself is not changed."""
    stage = estimator.inputs.copy()
    advance = stage.advance
    n = len(columns.valid)
    engine = np.empty(n)
    turbine = np.empty(n)
    temperature = np.empty(n)
    rows = zip(columns.engine_speed, columns.turbine_speed, columns.output_speed,
               columns.wheel_speed, columns.atf_temperature, columns.valid, strict=True)
    for i, (we, wt, wcr, ww, t_atf, valid) in enumerate(rows):
        _, _, engine[i], turbine[i], _, _ = advance(we, wt, wcr, ww, t_atf, valid)
        temperature[i] = stage.atf
    return engine, turbine, temperature


class PrecomputedTorque:
    """A torque model that answers each call from a precomputed table, in order, when asked
    about the inputs the table was computed for; else it asks ``model`` (``fallbacks`` counts
    those calls). Install it as the estimator's ``torque_model`` for one pass over the ticks."""

    def __init__(self, model: TorqueModel, inputs: tuple[FloatArray, FloatArray, FloatArray],
                 torque: FloatArray, clamped: np.ndarray) -> None:
        self.model = model
        self.name = model.name
        self.uses_temperature = uses_temperature(model)
        self.fallbacks = 0
        self._rows: Iterator[tuple[float, float, float, float, bool]] = zip(
            inputs[0].tolist(), inputs[1].tolist(), inputs[2].tolist(), torque.tolist(),
            clamped.astype(bool).tolist(), strict=True)

    def turbine_torque(self, engine_speed: float, turbine_speed: float,
                       atf_temperature: float) -> tuple[float, bool]:
        """The precomputed (T_t, clamped) of this tick, or the model's own answer when the
        inputs are not the precomputed ones (compared as bits: NaN is NaN)."""
        row = next(self._rows, None)
        if row is not None:
            we, wt, atf, torque, clamped = row
            if ((we == engine_speed or we != we and engine_speed != engine_speed)
                    and (wt == turbine_speed or wt != wt and turbine_speed != turbine_speed)
                    and (atf == atf_temperature
                         or atf != atf and atf_temperature != atf_temperature)):
                return torque, clamped
        self.fallbacks += 1
        return self.model.turbine_torque(engine_speed, turbine_speed, atf_temperature)

    def turbine_torque_batch(self, engine_speed: FloatArray, turbine_speed: FloatArray,
                             atf_temperature: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """The model's own batch call (not used by the tick)."""
        return self.model.turbine_torque_batch(engine_speed, turbine_speed, atf_temperature)


def precomputed_torque(estimator: Estimator, columns: SampleColumns) -> PrecomputedTorque | None:
    """The estimator's torque for every tick of ``columns`` in one batch call of its model,
    wrapped for the tick pass; None where the model has no batch call."""
    model = estimator.torque_model
    batch = getattr(model, "turbine_torque_batch", None)
    if batch is None or len(columns.valid) == 0:
        return None
    inputs = model_inputs(estimator, columns)
    torque, clamped = batch(*inputs)
    return PrecomputedTorque(model, inputs, np.asarray(torque, dtype=np.float64),
                             np.asarray(clamped, dtype=bool))
