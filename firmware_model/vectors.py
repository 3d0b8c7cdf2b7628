"""Test vectors: per-tick raw inputs and raw outputs as CSV, shared by Python and the C harness.

A vector directory holds two files:

* ``inputs.csv``: header ``tick,t_us,engine_speed,turbine_speed,output_speed,wheel_left,
  wheel_right,atf_temperature,gear,shift_active,valid,faults,brake_switch,brake_pressure,
  brake_valid``, then one row of integers per tick (``t_us``: the tick's time in
  microseconds, for the reader; the model ignores it).
* ``outputs.csv``: header ``tick,load_torque,shaft_torque,turbine_torque,status,faults,
  saturations``, one row per tick: the raw values of the estimate frame and the saturation
  counter after the tick.

Only integers, comma-separated, ``\\n`` line ends, so the C harness parses them with ``strtoll``
and its output can be compared with Python's byte for byte.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

from dls_can.core.output_files import write_text
from dls_can.errors import LogFormatError
from firmware_model.fixed_estimator import FixedInput, FixedOutput

INPUT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(FixedInput))
OUTPUT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(FixedOutput))
INPUT_HEADER = ",".join(("tick", "t_us", *INPUT_FIELDS))
OUTPUT_HEADER = ",".join(("tick", *OUTPUT_FIELDS))
INPUTS_NAME = "inputs.csv"
OUTPUTS_NAME = "outputs.csv"


def format_outputs(outputs: Sequence[FixedOutput]) -> str:
    """The text of ``outputs.csv`` (what the C harness must write byte for byte)."""
    lines = [OUTPUT_HEADER]
    for k, out in enumerate(outputs):
        lines.append(",".join(str(v) for v in (k, *(getattr(out, n) for n in OUTPUT_FIELDS))))
    return "\n".join(lines) + "\n"


def write_inputs(path: Path, inputs: Sequence[FixedInput],
                 times: Sequence[float] | None = None) -> Path:
    """Write ``inputs.csv`` (``times`` in seconds, default 10 ms apart from 0)."""
    lines = [INPUT_HEADER]
    for k, inp in enumerate(inputs):
        t_us = round((times[k] if times is not None else 0.01 * k) * 1e6)
        lines.append(",".join(str(v) for v in (k, t_us, *(getattr(inp, n) for n in INPUT_FIELDS))))
    write_text(path, "\n".join(lines) + "\n", encoding="ascii")
    return path


def write_vectors(
    directory: Path | str,
    inputs: Sequence[FixedInput],
    outputs: Sequence[FixedOutput],
    times: Sequence[float] | None = None,
) -> tuple[Path, Path]:
    """Write ``inputs.csv`` and ``outputs.csv`` into ``directory`` (created if needed).

    ``outputs`` are the Python fixed-point model's, one per input row; ``times`` the ticks'
    times [s] (optional). Returns the two paths.
    """
    if len(inputs) != len(outputs):
        raise ValueError(
            f"Expected one output per input tick, but got {len(inputs)} inputs and "
            f"{len(outputs)} outputs"
        )
    if times is not None and len(times) != len(inputs):
        raise ValueError(f"Expected {len(inputs)} tick times, but got {len(times)}")
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    inputs_path = write_inputs(out_dir / INPUTS_NAME, inputs, times)
    outputs_path = out_dir / OUTPUTS_NAME
    write_text(outputs_path, format_outputs(outputs), encoding="ascii")
    return inputs_path, outputs_path


def _rows(path: Path, header: str) -> list[list[int]]:
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{path}: Expected a readable vector file, but got: {exc}") from exc
    if not lines or lines[0] != header:
        seen = lines[0] if lines else "(empty file)"
        raise LogFormatError(f'{path}: Expected header "{header}", but got "{seen}"')
    width = header.count(",") + 1
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        parts = line.split(",")
        if len(parts) != width:
            raise LogFormatError(
                f"{path} line {number}: Expected {width} integers, but got {len(parts)}"
            )
        try:
            rows.append([int(p) for p in parts])
        except ValueError:
            raise LogFormatError(
                f"{path} line {number}: Expected integers, but got {line!r}"
            ) from None
    return rows


def read_inputs(path: Path | str) -> tuple[list[FixedInput], list[float]]:
    """Read ``inputs.csv``: the inputs and the tick times [s]."""
    rows = _rows(Path(path), INPUT_HEADER)
    return [FixedInput(*r[2:]) for r in rows], [r[1] * 1e-6 for r in rows]


def read_outputs(path: Path | str) -> list[FixedOutput]:
    """Read ``outputs.csv`` (Python's or the C harness's)."""
    return [FixedOutput(*r[1:]) for r in _rows(Path(path), OUTPUT_HEADER)]


def read_vectors(directory: Path | str) -> tuple[list[FixedInput], list[FixedOutput]]:
    """Read both files of a vector directory."""
    d = Path(directory)
    inputs, _ = read_inputs(d / INPUTS_NAME)
    return inputs, read_outputs(d / OUTPUTS_NAME)
