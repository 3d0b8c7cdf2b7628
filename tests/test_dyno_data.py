"""Dyno CSV: round trip in SI units, and refusal of bad files naming file, row and column."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from dls_can.errors import ConfigError, DlsCanError
from dls_can.training.dyno_data import (
    COLUMNS,
    RPM_TO_RAD_S,
    DynoDataError,
    read_dyno_csv,
    write_dyno_csv,
)

HEADER = ",".join(COLUMNS)


def _rows(count: int = 12) -> list[str]:
    return [f"{1000 + 100 * i},{50 * i},{30 + 4 * i},{100 - 5 * i}" for i in range(count)]


def _write(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "dyno.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_round_trip_converts_rpm_to_rad_s(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    engine = rng.uniform(90.0, 400.0, 20)
    turbine = engine * rng.uniform(0.0, 0.95, 20)
    temperature = rng.uniform(30.0, 80.0, 20)
    torque = rng.uniform(-5.0, 300.0, 20)
    path = write_dyno_csv(
        tmp_path / "sweep.csv", engine, turbine, temperature, torque, comments=["seed 3"]
    )
    assert path.read_text().startswith("# seed 3\n" + ",".join(COLUMNS))
    data = read_dyno_csv(path)
    assert len(data) == 20
    np.testing.assert_allclose(data.engine_speed, engine, rtol=1e-8)
    np.testing.assert_allclose(data.turbine_speed, turbine, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(data.atf_temperature, temperature, atol=1e-6)
    np.testing.assert_allclose(data.turbine_torque, torque, atol=1e-6)
    assert data.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert data.inputs().shape == (20, 3)


def test_reads_rpm_and_ignores_comments_and_extra_columns(tmp_path: Path) -> None:
    lines = ["# rig 2, 2026-12-01", "time_s," + HEADER]
    lines += [f"{i * 0.01}," + row for i, row in enumerate(_rows())]
    data = read_dyno_csv(_write(tmp_path, lines))
    assert data.engine_speed[1] == pytest.approx(1100 * 2 * math.pi / 60)
    assert data.turbine_speed[2] == pytest.approx(100 * RPM_TO_RAD_S)
    assert data.turbine_torque[3] == 85.0


def test_missing_column_is_named(tmp_path: Path) -> None:
    header = "engine_speed_rpm,turbine_speed_rpm,turbine_torque_nm"
    path = _write(tmp_path, [header] + ["1000,500,100"] * 12)
    with pytest.raises(DynoDataError, match=r"dyno\.csv: row 1: .*\['atf_temperature_degc'\]"):
        read_dyno_csv(path)


def test_non_numeric_cell_names_row_and_column(tmp_path: Path) -> None:
    rows = _rows()
    rows[4] = "1400,200,hot,80"
    path = _write(tmp_path, ["# comment", HEADER, *rows])
    with pytest.raises(DynoDataError) as exc:
        read_dyno_csv(path)
    message = str(exc.value)
    assert str(path) in message
    assert 'row 7: Expected column "atf_temperature_degc" to hold a number' in message
    assert "'hot'" in message


@pytest.mark.parametrize(
    ("row", "expected"),
    [
        ("-5,0,50,10", 'Expected column "engine_speed_rpm" value >= 1, but got -5'),
        ("2000,-1,50,10", 'Expected column "turbine_speed_rpm" value >= 0, but got -1'),
        ("2000,100,200,10", 'Expected column "atf_temperature_degc" value <= 160, but got 200'),
        ("2000,100,50,9999", 'Expected column "turbine_torque_nm" value <= 3000, but got 9999'),
        ("2000,100,50,nan", 'Expected column "turbine_torque_nm" to be finite'),
    ],
)
def test_out_of_range_values_are_refused(tmp_path: Path, row: str, expected: str) -> None:
    rows = _rows()
    rows[0] = row
    with pytest.raises(DynoDataError, match="row 2: " + expected):
        read_dyno_csv(_write(tmp_path, [HEADER, *rows]))


def test_short_row_and_too_few_rows_are_refused(tmp_path: Path) -> None:
    rows = _rows()
    rows[2] = "1000,500"
    with pytest.raises(DynoDataError, match="row 4: Expected 4 cells, but got 2"):
        read_dyno_csv(_write(tmp_path, [HEADER, *rows]))
    with pytest.raises(DynoDataError, match="at least 10 data rows, but got 3"):
        read_dyno_csv(_write(tmp_path, [HEADER, *_rows(3)]))


def test_missing_or_empty_file(tmp_path: Path) -> None:
    with pytest.raises(DynoDataError, match="Expected a readable dyno CSV, but got"):
        read_dyno_csv(tmp_path / "absent.csv")
    with pytest.raises(DynoDataError, match="header line"):
        read_dyno_csv(_write(tmp_path, ["# only a comment"]))


def test_errors_are_config_errors() -> None:
    assert issubclass(DynoDataError, ConfigError)
    assert issubclass(DynoDataError, DlsCanError)
    assert issubclass(DynoDataError, ValueError)


def test_write_refuses_out_of_range_and_ragged(tmp_path: Path) -> None:
    ones = np.ones(12)
    with pytest.raises(DynoDataError, match='sample 0: Expected column "engine_speed_rpm"'):
        write_dyno_csv(tmp_path / "x.csv", -ones, ones, 50 * ones, ones)
    with pytest.raises(DynoDataError, match="equal length"):
        write_dyno_csv(tmp_path / "x.csv", 100 * ones, ones[:5], 50 * ones, ones)
