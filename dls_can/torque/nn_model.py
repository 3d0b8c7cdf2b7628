"""The ``nn`` turbine-torque model: the trained network run by onnxruntime.

One single-threaded :class:`onnxruntime.InferenceSession` (intra- and inter-op threads 1, so a
10 ms loop does not compete with a thread pool and results do not depend on the host's cores).
Per tick, the inputs are written into a preallocated ``[1, 3]`` buffer; in batch (replay) the
whole log goes through ``run`` in chunks of :data:`BATCH_CHUNK` rows. Inputs outside the
training range (the manifest's box in engine speed, speed ratio and ATF temperature) are
clamped to it and flagged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from dls_can.errors import ModelError
from dls_can.torque.bundle import ModelBundle, load_bundle
from dls_can.torque.onnx_io import INPUT_NAME, OUTPUT_NAME

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Rows per onnxruntime call in batch: bounds the intermediate buffers for long replays (a whole
#: log at once allocates 8 doubles per sample per layer) at no cost in throughput.
BATCH_CHUNK = 65536


def onnx_session(path: Path) -> ort.InferenceSession:
    """A single-threaded CPU session for ``path``, its input and output checked."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3
    try:
        session = ort.InferenceSession(
            str(path), sess_options=options, providers=["CPUExecutionProvider"]
        )
    except Exception as exc:  # onnxruntime raises its own Fail/InvalidGraph types
        raise ModelError(
            f"{path}: Expected an ONNX model onnxruntime can load, but: {exc}"
        ) from exc
    inputs = [(i.name, i.type, list(i.shape)) for i in session.get_inputs()]
    outputs = [o.name for o in session.get_outputs()]
    if len(inputs) != 1 or inputs[0][0] != INPUT_NAME or inputs[0][1] != "tensor(double)":
        raise ModelError(
            f'{path}: Expected one input "{INPUT_NAME}" of tensor(double) [N, 3], but got {inputs}'
        )
    if outputs != [OUTPUT_NAME]:
        raise ModelError(f'{path}: Expected one output "{OUTPUT_NAME}", but got {outputs}')
    return session


class OnnxTorqueModel:
    """The :class:`~dls_can.torque.protocol.TorqueModel` ``nn``: the ONNX network, clamped."""

    name = "nn"

    def __init__(self, bundle: ModelBundle | Path | str) -> None:
        """Load and verify the model directory (or use an already verified bundle)."""
        self.bundle = bundle if isinstance(bundle, ModelBundle) else load_bundle(bundle)
        self.domain = self.bundle.domain
        self._session = onnx_session(self.bundle.onnx_path)
        self._buffer = np.zeros((1, 3), dtype=np.float64)
        self._feed = {INPUT_NAME: self._buffer}
        self._outputs = [OUTPUT_NAME]
        self._clamp = self.domain.clamp

    def turbine_torque(
        self, engine_speed: float, turbine_speed: float, atf_temperature: float
    ) -> tuple[float, bool]:
        """One tick: (T_t [N m], clamped); speeds rad/s, ATF degC."""
        w_e, w_t, temp, _, clamped = self._clamp(engine_speed, turbine_speed, atf_temperature)
        buffer = self._buffer
        buffer[0, 0] = w_e
        buffer[0, 1] = w_t
        buffer[0, 2] = temp
        return float(self._session.run(self._outputs, self._feed)[0][0, 0]), clamped

    def turbine_torque_batch(
        self, engine_speed: FloatArray, turbine_speed: FloatArray, atf_temperature: FloatArray
    ) -> tuple[FloatArray, BoolArray]:
        """Many samples in one ``run``: (T_t [N m], clamped) arrays."""
        w_e, w_t, temp, _, clamped = self.domain.clamp_batch(
            engine_speed, turbine_speed, atf_temperature
        )
        if w_e.size == 0:
            return np.zeros(0), np.zeros(0, dtype=bool)
        inputs = np.ascontiguousarray(np.column_stack([w_e, w_t, temp]), dtype=np.float64)
        torque = np.empty(inputs.shape[0], dtype=np.float64)
        for start in range(0, inputs.shape[0], BATCH_CHUNK):
            chunk = inputs[start : start + BATCH_CHUNK]
            torque[start : start + BATCH_CHUNK] = self._session.run(
                self._outputs, {INPUT_NAME: chunk}
            )[0][:, 0]
        return torque, clamped
