"""The ``truth`` turbine-torque model: the simulator's own T_t, read from the bench frames.

Feeding the observer the plant's true turbine torque isolates the observer from the torque
model (issue 4): what error remains comes from the observer, the sensors and the driveline
model. The value reaches the estimator the way everything else does, over the bus, in the
``BENCH_TruthTorques`` frame of ``bench.dbc``; the bench driver hands the frames of each tick to
:meth:`TruthTorqueModel.update_from_frames` before it runs the tick.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import can
import numpy as np
from cantools.database import Database

from dls_can.torque.protocol import BoolArray, FloatArray

TRUTH_MESSAGE = "BENCH_TruthTorques"
TRUTH_SIGNAL = "BENCH_TrueTurbineTorque"


class TruthTorqueModel:
    """A TorqueModel that returns the newest true turbine torque received."""

    name = "truth"

    def __init__(self) -> None:
        self.value = math.nan
        self._frame_id: int | None = None

    def update_from_frames(self, frames: Iterable[can.Message], bench_database: Database) -> None:
        """Take T_t from the newest ``BENCH_TruthTorques`` frame among ``frames``, if any."""
        if self._frame_id is None:
            self._frame_id = bench_database.get_message_by_name(TRUTH_MESSAGE).frame_id
        for msg in frames:
            if msg.arbitration_id == self._frame_id and not msg.is_extended_id:
                decoded = bench_database.decode_message(self._frame_id, bytes(msg.data))
                assert isinstance(decoded, dict)
                value = decoded[TRUTH_SIGNAL]
                assert isinstance(value, int | float)
                self.value = float(value)

    def turbine_torque(
        self, engine_speed: float, turbine_speed: float, atf_temperature: float
    ) -> tuple[float, bool]:
        """The newest true T_t; flagged clamped (not trustworthy) until one has arrived."""
        return (0.0, True) if math.isnan(self.value) else (self.value, False)

    def turbine_torque_batch(
        self, engine_speed: FloatArray, turbine_speed: FloatArray, atf_temperature: FloatArray
    ) -> tuple[FloatArray, BoolArray]:
        """The same value for every sample (the truth is per tick, not a function of speed)."""
        torque, clamped = self.turbine_torque(0.0, 0.0, 0.0)
        shape = np.shape(engine_speed)
        return np.full(shape, torque), np.full(shape, clamped)
