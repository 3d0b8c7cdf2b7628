"""Dyno data for the turbine-torque model: read, validate and write the CSV.

One row is one steady operating point of the torque converter on a test rig: engine (pump)
speed, turbine speed, ATF temperature and the measured turbine torque. The file uses the units
a rig logs (rpm, degC, N m); :class:`DynoData` holds SI values (rad/s, degC, N m). The format is
documented in ``docs/torque-model.md``. Bad files are refused with a :class:`DynoDataError`
that names the file, the row (1-based line number) and the column.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from dls_can.core.digest import file_sha256
from dls_can.core.output_files import atomic_open
from dls_can.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

RPM_TO_RAD_S = 2.0 * math.pi / 60.0

#: The required columns, in the order :func:`write_dyno_csv` writes them.
COLUMNS: tuple[str, ...] = (
    "engine_speed_rpm",
    "turbine_speed_rpm",
    "atf_temperature_degc",
    "turbine_torque_nm",
)

#: Plausible range of each column (inclusive); values outside are refused as a unit or sensor slip.
COLUMN_RANGES: dict[str, tuple[float, float]] = {
    "engine_speed_rpm": (1.0, 10000.0),
    "turbine_speed_rpm": (0.0, 10000.0),
    "atf_temperature_degc": (-40.0, 160.0),
    "turbine_torque_nm": (-2000.0, 3000.0),
}

#: Fewest rows a file may hold: the 3-8-2-1 network has 53 parameters.
MIN_ROWS = 10


class DynoDataError(ConfigError):
    """A dyno CSV file is missing, malformed or holds out-of-range values."""


@dataclass(frozen=True)
class DynoData:
    """Validated dyno samples in SI units, one array element per CSV row.

    ``engine_speed`` and ``turbine_speed`` are rad/s, ``atf_temperature`` degC and
    ``turbine_torque`` N m. ``source`` is the file read (None if built in memory) and ``sha256``
    the hex digest of its bytes, recorded in the model manifest.
    """

    engine_speed: FloatArray
    turbine_speed: FloatArray
    atf_temperature: FloatArray
    turbine_torque: FloatArray
    source: Path | None = None
    sha256: str = ""

    def __len__(self) -> int:
        """Number of samples."""
        return int(self.engine_speed.shape[0])

    def inputs(self) -> FloatArray:
        """Network inputs ``[N, 3]``: engine and turbine speed [rad/s], ATF temperature [degC]."""
        return np.column_stack([self.engine_speed, self.turbine_speed, self.atf_temperature])

    def speed_ratio(self) -> FloatArray:
        """Turbine over engine speed, r = w_t / w_e, per sample."""
        return self.turbine_speed / self.engine_speed

    def subset(self, index: npt.NDArray[np.intp]) -> DynoData:
        """The samples at ``index`` (same source and hash)."""
        return DynoData(
            self.engine_speed[index],
            self.turbine_speed[index],
            self.atf_temperature[index],
            self.turbine_torque[index],
            self.source,
            self.sha256,
        )


def _parse_cell(path: Path, line: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DynoDataError(
            f'{path}: row {line}: Expected column "{column}" to hold a number, but got {text!r}'
        ) from None
    if not math.isfinite(value):
        raise DynoDataError(
            f'{path}: row {line}: Expected column "{column}" to be finite, but got {text!r}'
        )
    low, high = COLUMN_RANGES[column]
    if value < low:
        raise DynoDataError(
            f'{path}: row {line}: Expected column "{column}" value >= {low:g}, but got {value:g}'
        )
    if value > high:
        raise DynoDataError(
            f'{path}: row {line}: Expected column "{column}" value <= {high:g}, but got {value:g}'
        )
    return value


def read_dyno_csv(path: Path | str) -> DynoData:
    """Read and validate a dyno CSV (see ``docs/torque-model.md``); SI units in the result.

    Lines starting with ``#`` are comments; the first other line is the header. Extra columns
    are allowed and ignored; every required column must be present, and every cell of it numeric,
    finite and within :data:`COLUMN_RANGES`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DynoDataError(
            f"{path}: Expected a readable dyno CSV, but got: {exc.strerror or exc}"
        ) from exc
    except UnicodeDecodeError as exc:
        raise DynoDataError(f"{path}: Expected UTF-8 text, but got undecodable bytes") from exc
    numbered = [
        (number, line)
        for number, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not numbered:
        raise DynoDataError(
            f"{path}: Expected a header line with columns {list(COLUMNS)}, but got none"
        )
    reader = csv.reader([line for _, line in numbered])
    header = [name.strip() for name in next(reader)]
    missing = [name for name in COLUMNS if name not in header]
    if missing:
        raise DynoDataError(
            f"{path}: row {numbered[0][0]}: Expected columns {list(COLUMNS)}, "
            f"but column(s) {missing} are missing (header: {header})"
        )
    where = {name: header.index(name) for name in COLUMNS}
    values: dict[str, list[float]] = {name: [] for name in COLUMNS}
    for (line, _), cells in zip(numbered[1:], reader, strict=True):
        if len(cells) != len(header):
            raise DynoDataError(
                f"{path}: row {line}: Expected {len(header)} cells, but got {len(cells)}"
            )
        for name in COLUMNS:
            values[name].append(_parse_cell(path, line, name, cells[where[name]].strip()))
    if len(values[COLUMNS[0]]) < MIN_ROWS:
        raise DynoDataError(
            f"{path}: Expected at least {MIN_ROWS} data rows, but got {len(values[COLUMNS[0]])}"
        )
    return DynoData(
        engine_speed=np.asarray(values["engine_speed_rpm"]) * RPM_TO_RAD_S,
        turbine_speed=np.asarray(values["turbine_speed_rpm"]) * RPM_TO_RAD_S,
        atf_temperature=np.asarray(values["atf_temperature_degc"], dtype=np.float64),
        turbine_torque=np.asarray(values["turbine_torque_nm"], dtype=np.float64),
        source=path,
        sha256=file_sha256(path),
    )


def write_dyno_csv(
    path: Path | str,
    engine_speed: Sequence[float] | FloatArray,
    turbine_speed: Sequence[float] | FloatArray,
    atf_temperature: Sequence[float] | FloatArray,
    turbine_torque: Sequence[float] | FloatArray,
    *,
    comments: Sequence[str] = (),
) -> Path:
    """Write a dyno CSV from SI arrays (speeds rad/s, ATF degC, torque N m); returns the path.

    ``comments`` become leading ``#`` lines (e.g. the sweep's command line and seed). The values
    are checked against :data:`COLUMN_RANGES` first, so a file written here always reads back.
    """
    path = Path(path)
    columns = {
        "engine_speed_rpm": np.asarray(engine_speed, dtype=np.float64) / RPM_TO_RAD_S,
        "turbine_speed_rpm": np.asarray(turbine_speed, dtype=np.float64) / RPM_TO_RAD_S,
        "atf_temperature_degc": np.asarray(atf_temperature, dtype=np.float64),
        "turbine_torque_nm": np.asarray(turbine_torque, dtype=np.float64),
    }
    lengths = {name: column.shape for name, column in columns.items()}
    if len(set(lengths.values())) != 1 or len(columns[COLUMNS[0]].shape) != 1:
        raise DynoDataError(f"{path}: Expected four 1-D columns of equal length, but got {lengths}")
    for name, column in columns.items():
        low, high = COLUMN_RANGES[name]
        bad = np.flatnonzero(~np.isfinite(column) | (column < low) | (column > high))
        if bad.size:
            raise DynoDataError(
                f'{path}: sample {int(bad[0])}: Expected column "{name}" within '
                f"[{low:g}, {high:g}], but got {column[bad[0]]:g}"
            )
    with atomic_open(path, "w", encoding="utf-8", newline="") as stream:
        for comment in comments:
            for line in comment.splitlines() or [""]:
                stream.write(f"# {line}\n")
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(COLUMNS)
        for row in zip(*(columns[name] for name in COLUMNS), strict=True):
            writer.writerow([f"{value:.6f}" for value in row])
    return path
