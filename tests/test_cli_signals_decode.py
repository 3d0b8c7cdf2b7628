"""``dls-can signals`` and ``dls-can decode`` end to end."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from dls_can.cli import main
from tests.helpers import make_logs

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "configs"


def test_signals_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["signals"]) == 0
    out = capsys.readouterr().out
    assert "TCU_OutputSpeed" in out and "0x1A0" in out and "TCU_Speeds_Crc" in out
    assert "DLS_Estimate_Counter" in out and "0x11C0" in out


def test_signals_json_for_user_config(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["signals", "--config", str(EXAMPLES / "user_car.toml"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = {row["name"]: row for row in report["signals"]}
    assert report["vehicle"] == {"tire_radius_m": 0.316, "driven_axle": "rear"}
    assert rows["wheel_speed_rl"]["unit"] == "km/h"
    assert rows["wheel_speed_rl"]["cycle_time_ms"] == 20
    assert rows["engine_speed"]["crc_signal"] == "EMS_Chksum"
    assert rows["engine_speed"]["data_id"] == 0xABCD
    assert rows["atf_temperature"]["crc_signal"] is None
    assert rows["load_torque"]["signal"] == "LE_DriveLoad"


def test_signals_bad_config_fails_with_named_key(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "bad.toml"
    config.write_text('[inputs.output_speed]\nmessage = "TCU_Speed"\nsignal = "TCU_OutputSpeed"\n')
    assert main(["signals", "--config", str(config)]) == 1
    err = capsys.readouterr().err
    assert "bad.toml" in err and '"TCU_Speed"' in err and "TCU_Speeds" in err


def test_decode_writes_csv_and_stats(recorded_logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.csv"
    stats = tmp_path / "stats.json"
    logs = [str(recorded_logs / "powertrain_1s.blf"), str(recorded_logs / "powertrain_1s.asc")]
    assert main(["decode", *logs, "--out", str(out), "--stats-json", str(stats)]) == 0
    report = json.loads(stats.read_text())
    expected = make_logs.EXPECTED
    assert report["frames"] == 2 * expected["frames"]
    assert report["accepted"] == 2 * expected["accepted"]
    assert report["rejected"] == {k: 2 * v for k, v in expected["rejected"].items()}
    assert [f["error"] for f in report["files"]] == [None, None]
    with out.open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == report["accepted"]
    speeds = [r for r in rows if r["message"] == "TCU_Speeds"]
    assert speeds[0]["frame_id"] == "0x1A0"
    assert float(speeds[0]["output_speed[rad/s]"]) == pytest.approx(1211.5 * 2 * math.pi / 60)
    assert speeds[0]["wheel_speed_fl[rad/s]"] == "" and speeds[0]["gear"] == "2.0"
    temps = [r for r in rows if r["message"] == "TCU_Temperatures"]
    assert len(temps) == 20 and float(temps[0]["atf_temperature[degC]"]) == pytest.approx(72.5)


def test_decode_damaged_log_keeps_what_it_read_and_fails(
        recorded_logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    content = (recorded_logs / "powertrain_1s.log").read_text().splitlines(keepends=True)
    content[120] = "(garbage\n"
    damaged = tmp_path / "damaged.log"
    damaged.write_text("".join(content))
    out = tmp_path / "out.csv"
    stats = tmp_path / "stats.json"
    assert main(["decode", str(damaged), "--out", str(out), "--stats-json", str(stats)]) == 1
    err = capsys.readouterr().err
    assert "damaged.log" in err and "line 121" in err
    report = json.loads(stats.read_text())
    assert report["frames"] == 120 and report["files"][0]["error"]
    assert len(out.read_text().splitlines()) == 1 + report["accepted"]


def test_decode_includes_estimate_frames(tmp_path: Path) -> None:
    import can

    from dls_can.core.sample import Estimate
    from dls_can.core.status import EstimatorStatus, FaultReason
    from dls_can.signals.output_encoder import OutputEncoder
    from dls_can.signals.signal_map import SignalMap

    encoder = OutputEncoder(SignalMap.default())
    log = tmp_path / "daemon.asc"
    with can.Logger(str(log)) as logger:
        for message in make_logs.messages()[:30]:
            logger.on_message_received(message)
        for k, (load, status) in enumerate([(math.nan, EstimatorStatus.INIT),
                                            (250.5, EstimatorStatus.OK)]):
            estimate = Estimate(k * 0.01, load, 10.0, 20.0, 1.0, 1.0, 1.0, status,
                                FaultReason.NONE)
            frame_id, data = encoder.encode(estimate)
            logger.on_message_received(can.Message(timestamp=1_700_000_001.0 + k * 0.01,
                                                   arbitration_id=frame_id, data=data,
                                                   is_extended_id=False))
    out = tmp_path / "out.csv"
    assert main(["decode", str(log), "--out", str(out)]) == 0
    with out.open() as handle:
        rows = [r for r in csv.DictReader(handle) if r["message"] == "DLS_Estimate"]
    assert [r["load_torque[N m]"] for r in rows] == ["nan", "250.5"]
    assert [r["estimator_status"] for r in rows] == ["0.0", "1.0"]


def test_decode_csv_text_is_what_csv_writer_writes() -> None:
    """The pattern-template CSV (decode's fast path) against ``csv.writer`` over the cells of
    ``write_rows`` (the Parquet path): same bytes, on frames with rejections, signals missing
    from some frames of a message, NaN and negative values."""
    import io

    import numpy as np

    from dls_can.cli.decode_logs import csv_text, write_rows
    from dls_can.signals.batch.decoder import BatchResult
    from dls_can.signals.signal_map import SignalMap

    signal_map = SignalMap.default()
    rng = np.random.default_rng(7)
    specs = [*signal_map.input_messages.values()]
    n = 400
    which = rng.integers(0, len(specs), n)
    ids = np.array([specs[k].frame_id for k in which], dtype=np.int64)
    reason = np.where(rng.random(n) < 0.2, 1, 0).astype(np.int8)
    index, values = {}, {}
    for name, binding in signal_map.inputs.items():
        carrying = [k for k, spec in enumerate(specs) if spec.name == binding.message]
        rows = np.flatnonzero(np.isin(which, carrying) & (rng.random(n) < 0.8))
        index[name] = rows
        values[name] = np.where(rng.random(rows.size) < 0.1, np.nan,
                                rng.normal(0.0, 300.0, rows.size))
    result = BatchResult(1.7e9 + np.cumsum(rng.random(n) * 1e-3), ids, reason, index, values)
    buffer = io.StringIO(newline="")
    expected_count = write_rows(csv.writer(buffer), result, signal_map)
    text, count = csv_text(result, signal_map)
    assert count == expected_count == int((reason == 0).sum())
    assert text == buffer.getvalue()
    assert any(",," in line for line in text.splitlines())  # partial rows were exercised
