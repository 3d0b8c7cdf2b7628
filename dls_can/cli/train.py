"""``dls-can train``: fit the turbine-torque network to a dyno CSV and write a model directory.

Reads and validates the CSV, trains the paper's network by Levenberg-Marquardt with seeded
restarts (a progress line per restart on stderr), writes ONNX, LUT and manifest, and prints the
training and held-out error beside the eq. 20 static model's error on the same held-out samples.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from dls_can.dyno_data import DynoData, read_dyno_csv
from dls_can.lut import DEFAULT_SHAPE, build_lut
from dls_can.model_bundle import write_bundle
from dls_can.torque_domain import ModelDomain
from dls_can.training import FitMetrics, TrainingConfig, TrainingResult, evaluate_model, train_mlp

RAD_S_TO_RPM = 60.0 / (2.0 * 3.141592653589793)


def _int_list(text: str, *, count: int | None, minimum: int, what: str) -> tuple[int, ...]:
    try:
        values = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"Expected {what} as comma-separated integers, but got {text!r}"
        ) from None
    if count is not None and len(values) != count:
        raise argparse.ArgumentTypeError(
            f"Expected {count} values for {what}, but got {len(values)} in {text!r}"
        )
    if any(value < minimum for value in values):
        raise argparse.ArgumentTypeError(f"Expected {what} values >= {minimum}, but got {text!r}")
    return values


def _hidden(text: str) -> tuple[int, ...]:
    return _int_list(text, count=None, minimum=1, what="hidden layer sizes")


def _lut_shape(text: str) -> tuple[int, ...]:
    return _int_list(text, count=3, minimum=2, what="LUT shape")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``train`` subcommand."""
    parser = subparsers.add_parser(
        "train",
        help="train the turbine-torque network from dyno data",
        description=(
            "Fit the 3-input tanh network (paper sec. 4.2) to a dyno CSV by Levenberg-Marquardt "
            "and write turbine_torque.onnx, turbine_torque_lut.npz and manifest.json to --out. "
            "CSV columns: engine_speed_rpm, turbine_speed_rpm, atf_temperature_degc, "
            "turbine_torque_nm (see docs/torque-model.md)."
        ),
    )
    parser.add_argument("--data", type=Path, required=True, help="dyno CSV file")
    parser.add_argument("--out", type=Path, required=True, help="model directory to write")
    parser.add_argument(
        "--hidden", type=_hidden, default=(8, 2), help="hidden layer sizes (default 8,2)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of split and restarts")
    parser.add_argument("--restarts", type=int, default=5, help="random restarts (default 5)")
    parser.add_argument(
        "--lut-shape",
        type=_lut_shape,
        default=DEFAULT_SHAPE,
        help="LUT points over engine speed, speed ratio, ATF temperature (default 25,25,11)",
    )
    parser.add_argument(
        "--heldout", type=float, default=0.2, help="fraction held out (default 0.2)"
    )
    parser.add_argument(
        "--l2", type=float, default=TrainingConfig.l2, help="L2 weight (default %(default)g)"
    )
    parser.add_argument(
        "--params",
        type=Path,
        default=None,
        help="estimator parameter TOML whose [converter] the eq. 20 comparison uses",
    )
    parser.set_defaults(func=run)


def _metrics_line(label: str, metrics: FitMetrics) -> str:
    return (
        f"{label:<24} MSE {metrics.mse:9.4g} N m^2   relative error {metrics.relative_error:6.2f} %"
        f"   max |error| {metrics.max_abs_error:7.3g} N m   ({metrics.samples} samples)"
    )


def static_comparison(
    data: DynoData, result: TrainingResult, params_path: Path | None
) -> tuple[FitMetrics | None, str]:
    """The eq. 20 static model's error on the held-out samples, or None and the reason."""
    try:
        from dls_can.torque_models import make_torque_model

        params = None
        if params_path is not None:
            from dls_can.parameters import load_parameters

            params = load_parameters(params_path)
        model = make_torque_model("static", params=params)
    except ModuleNotFoundError as exc:
        return None, f"unavailable ({exc})"
    metrics = evaluate_model(model, data.subset(result.heldout_index))
    return metrics, ""


def run(args: argparse.Namespace) -> int:
    """Train, write the model directory and print the figures; returns the exit code."""
    data = read_dyno_csv(args.data)
    domain = ModelDomain.from_data(data)
    print(
        f"data {args.data}: {len(data)} samples, sha256 {data.sha256[:16]}..., engine speed "
        f"{domain.engine_speed[0] * RAD_S_TO_RPM:.0f}-{domain.engine_speed[1] * RAD_S_TO_RPM:.0f}"
        f" rpm, speed ratio {domain.speed_ratio[0]:.3f}-{domain.speed_ratio[1]:.3f}, "
        f"ATF {domain.atf_temperature[0]:.1f}-{domain.atf_temperature[1]:.1f} degC"
    )
    config = TrainingConfig(
        hidden=tuple(args.hidden),
        seed=args.seed,
        restarts=args.restarts,
        heldout_fraction=args.heldout,
        l2=args.l2,
    )
    result = train_mlp(data, config)
    sizes = "-".join(str(s) for s in result.mlp.sizes)
    print(f"network {sizes} tanh, best of {config.restarts} restarts: #{result.best_restart + 1}")
    print(_metrics_line("training", result.training))
    print(_metrics_line("held-out", result.heldout))
    static, reason = static_comparison(data, result, args.params)
    if static is not None:
        print(_metrics_line("static eq. 20 held-out", static))
    else:
        print(f"{'static eq. 20 held-out':<24} {reason}")
    n_e, n_r, n_t = args.lut_shape
    lut = build_lut(result.mlp, domain, (n_e, n_r, n_t))
    command = (
        f"dls-can train --data {args.data} --out {args.out} "
        f"--hidden {','.join(str(h) for h in config.hidden)} --seed {config.seed} "
        f"--restarts {config.restarts} --lut-shape {','.join(str(n) for n in lut.shape)} "
        f"--heldout {config.heldout_fraction:g} --l2 {config.l2:g}"
    )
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
        "command": command,
    }
    extra: dict[str, Any] = {
        "comparison": {
            "static_eq20_heldout": static.as_dict() if static is not None else reason,
        }
    }
    bundle = write_bundle(
        args.out,
        result.mlp,
        lut,
        training=training,
        data={"file": args.data.name, "sha256": data.sha256, "samples": len(data)},
        extra=extra,
    )
    deviation = bundle.manifest["lut"]["versus_onnx"]
    shape = "x".join(str(n) for n in lut.shape)
    print(
        f"LUT {shape} vs ONNX: max |deviation| {deviation['max_abs_deviation']:.3g} N m "
        f"({deviation['max_deviation_pct_of_span']:.3f} % of the table's span), "
        f"RMS {deviation['rms_deviation']:.3g} N m over {deviation['points']} random points"
    )
    print(f"wrote {bundle.onnx_path}, {bundle.lut_path}, {bundle.directory / 'manifest.json'}")
    sys.stdout.flush()
    return 0
