"""From a dyno CSV to a verified model directory, in one call (what ``dls-can train`` runs).

Reads and validates the data, trains the network, compares the eq. 20 static model on the same
held-out samples, pre-evaluates the table and writes ONNX, LUT and manifest. Kept apart from
the CLI so a sweep-and-retrain workflow (the bench's degraded-plant runs) can call it directly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dls_can.dyno_data import DynoData, read_dyno_csv
from dls_can.lut import DEFAULT_SHAPE, build_lut
from dls_can.model_bundle import ModelBundle, write_bundle
from dls_can.torque_domain import ModelDomain
from dls_can.training import (
    FitMetrics,
    TrainingConfig,
    TrainingResult,
    evaluate_model,
    stderr_progress,
    train_mlp,
)


@dataclass(frozen=True)
class BuiltModel:
    """What :func:`build_model` produced: the written bundle and the figures behind it."""

    bundle: ModelBundle
    data: DynoData
    result: TrainingResult
    #: The eq. 20 model's error on the held-out samples; None if it could not be built.
    static_heldout: FitMetrics | None
    #: Why ``static_heldout`` is None (empty otherwise).
    static_note: str


def static_heldout_metrics(
    data: DynoData, result: TrainingResult, params: Any = None
) -> tuple[FitMetrics | None, str]:
    """The eq. 20 static model's error on the held-out samples, or None and the reason.

    ``params`` are :class:`dls_can.parameters.EstimatorParameters` (default: the shipped ones).
    """
    from dls_can.torque_models import make_torque_model

    try:
        model = make_torque_model("static", params=params)
    except ModuleNotFoundError as exc:
        return None, f"unavailable ({exc})"
    return evaluate_model(model, data.subset(result.heldout_index)), ""


def reproduce_command(
    data_path: Path, out: Path, config: TrainingConfig, lut_shape: tuple[int, ...]
) -> str:
    """The ``dls-can train`` command line that rebuilds this model."""
    return (
        f"dls-can train --data {data_path} --out {out} "
        f"--hidden {','.join(str(h) for h in config.hidden)} --seed {config.seed} "
        f"--restarts {config.restarts} --lut-shape {','.join(str(n) for n in lut_shape)} "
        f"--heldout {config.heldout_fraction:g} --l2 {config.l2:g}"
    )


def build_model(
    data_path: Path,
    out: Path,
    config: TrainingConfig | None = None,
    *,
    lut_shape: tuple[int, int, int] = DEFAULT_SHAPE,
    params: Any = None,
    progress: Callable[[str], None] | None = stderr_progress,
) -> BuiltModel:
    """Train on ``data_path`` and write the model directory ``out``; returns it verified.

    ``params`` feed the static comparison (see :func:`static_heldout_metrics`); ``progress``
    gets a line per restart (stderr by default, None for silence).
    """
    config = config or TrainingConfig()
    data = read_dyno_csv(data_path)
    domain = ModelDomain.from_data(data)
    result = train_mlp(data, config, progress)
    static, note = static_heldout_metrics(data, result, params)
    lut = build_lut(result.mlp, domain, lut_shape)
    training: dict[str, Any] = {
        "method": "Levenberg-Marquardt, scipy.optimize.least_squares(method='lm'), "
        "analytic Jacobian",
        "regularisation": "L2 on all parameters, cost = mean(e_n^2) + l2 |theta|^2",
        "l2": config.l2,
        "seed": config.seed,
        "restarts": config.restarts,
        "best_restart": result.best_restart,
        "restart_costs": [record.cost for record in result.restarts],
        "heldout_fraction": config.heldout_fraction,
        "relative_error_definition": "100 * RMS(error) / RMS(measured torque)",
        "training": result.training.as_dict(),
        "heldout": result.heldout.as_dict(),
        "command": reproduce_command(data_path, out, config, lut.shape),
    }
    comparison = {"static_eq20_heldout": static.as_dict() if static is not None else note}
    bundle = write_bundle(
        out,
        result.mlp,
        lut,
        training=training,
        data={"file": data_path.name, "sha256": data.sha256, "samples": len(data)},
        extra={"comparison": comparison},
    )
    return BuiltModel(bundle, data, result, static, note)
