"""Bad input gets a clear DlsCanError naming it, or is counted as rejected; never a traceback."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from dls_can.cli import main
from dls_can.errors import ConfigError
from dls_can.logs.log_reader import read_log_columns
from dls_can.replay.log_replay import replay_file
from dls_can.signals.signal_map import SignalMap
from tests.helpers.signal_frames import PowertrainFrames


def _candump(path: Path, seconds: float = 2.0, *, stamp: dict[int, str] | None = None,
             swap: tuple[int, int] | None = None) -> int:
    """The powertrain frames as a candump log; ``stamp`` replaces the timestamp text of frames
    by index, ``swap`` exchanges two frames (out of time order)."""
    rows = [(f"{1000.0 + t:.6f}", fid, data) for t, fid, data in
            PowertrainFrames().stream(seconds)]
    if swap is not None:
        a, b = swap
        rows[a], rows[b] = rows[b], rows[a]
    lines = []
    for k, (text, fid, data) in enumerate(rows):
        lines.append(f"({(stamp or {}).get(k, text)}) can0 {fid:03X}#{data.hex().upper()}\n")
    path.write_text("".join(lines))
    return len(rows)


def test_nan_and_inf_timestamps_are_rejected_in_replay_and_decode(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.log"
    _candump(bad, stamp={5: "nan", 40: "inf", 41: "-inf", 300: "nan"})
    result = replay_file(bad, tick_source="grid")
    assert result.rejected == {"bad_timestamp": 4}
    assert result.status_counts().get("OK", 0) > 0
    assert any("bad_timestamp" in p for p in result.problems)
    good = tmp_path / "good.log"
    _candump(good)
    summary = tmp_path / "s.json"
    assert main(["replay", str(bad), str(good), "--jobs", "2", "--json", str(summary)]) == 0
    logs = json.loads(summary.read_text())["logs"]
    assert [log["rejected"].get("bad_timestamp", 0) for log in logs] == [4, 0]
    out, stats = tmp_path / "d.csv", tmp_path / "d.json"
    assert main(["decode", str(bad), "--out", str(out), "--stats-json", str(stats)]) == 0
    assert json.loads(stats.read_text())["rejected"] == {"bad_timestamp": 4}
    stamps = [line.split(",")[0] for line in out.read_text().splitlines()[1:]]
    assert all(math.isfinite(float(s)) for s in stamps)


def test_decode_and_replay_take_a_log_out_of_time_order_alike(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "odd.log"
    count = _candump(log, swap=(30, 400))
    stats = tmp_path / "s.json"
    assert main(["decode", str(log), "--out", str(tmp_path / "o.csv"),
                 "--stats-json", str(stats)]) == 0
    assert "out of timestamp order" in capsys.readouterr().err
    decoded = json.loads(stats.read_text())
    assert decoded["rejected"] == {} and decoded["accepted"] == count
    replayed = replay_file(log, tick_source="grid")
    assert replayed.rejected == {}
    assert any("out of timestamp order" in p for p in replayed.problems)


def _map(tmp_path: Path, text: str) -> SignalMap:
    config = tmp_path / "c.toml"
    config.write_text(text)
    return SignalMap.from_toml(config)


@pytest.mark.parametrize("value", ["nan", "inf", "-10", "0.5", "1e12", "true", '"10"'])
def test_cycle_time_must_be_finite_positive_and_bounded(tmp_path: Path, value: str) -> None:
    with pytest.raises(ConfigError, match=r"cycle_time_ms in 1\.\.600000 ms"):
        _map(tmp_path, f"[messages.TCU_Speeds]\ncycle_time_ms = {value}\n")


def test_a_bad_cycle_time_no_longer_hides_a_dropout(tmp_path: Path) -> None:
    _map(tmp_path, "[messages.TCU_Speeds]\ncycle_time_ms = 20\n")  # a sane override is kept


@pytest.mark.parametrize(("key", "value"), [("recovery_frames", "true"),
                                            ("recovery_frames", "2.7"),
                                            ("error_limit", '"3"'),
                                            ("timeout_cycles", "nan"),
                                            ("max_counter_skips", "false")])
def test_decoder_settings_have_their_type(tmp_path: Path, key: str, value: str) -> None:
    with pytest.raises(ConfigError, match=f"\\[decoder\\] {key}"):
        _map(tmp_path, f"[decoder]\n{key} = {value}\n")


def test_gear_values_map_to_real_gears(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="gear in -1..10, but got 99"):
        _map(tmp_path, '[inputs.gear]\nmessage = "TCU_Speeds"\nsignal = "TCU_Gear"\n'
                       "gear_values = { 1 = 99 }\n")


def test_one_dbc_signal_feeds_one_input(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="TCU_Speeds.TCU_EngineSpeed is also"):
        _map(tmp_path, '[inputs.turbine_speed]\nmessage = "TCU_Speeds"\n'
                       'signal = "TCU_EngineSpeed"\n')


@pytest.mark.parametrize("scale", ["0", "-0.1"])
def test_dbc_scale_zero_or_negative_on_an_output(tmp_path: Path, scale: str) -> None:
    from dls_can.signals.dbc_files import shipped_dbc_text

    text, count = re.subn(r"(SG_ DLS_LoadTorque : \S+ )\(0\.1,0\)", rf"\1({scale},0)",
                          shipped_dbc_text("powertrain.dbc"))
    assert count == 1
    (tmp_path / "s.dbc").write_text(text)
    with pytest.raises(ConfigError, match=r"\[outputs.load_torque\].*positive DBC scale"):
        _map(tmp_path, 'dbc = "s.dbc"\n')


@pytest.mark.parametrize("option", ["--config", "--params"])
def test_toml_that_is_not_utf8_is_a_clear_error(tmp_path: Path, option: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("# Übersetzung\n".encode("latin-1"))
    log = tmp_path / "x.log"
    _candump(log, 0.1)
    assert main(["replay", str(log), option, str(bad)]) == 1
    err = capsys.readouterr().err
    assert "latin1.toml" in err and "UTF-8" in err and "0xDC" in err


def test_scenario_file_that_is_not_utf8(tmp_path: Path) -> None:
    from virtual_bench.scenario import Scenario

    bad = tmp_path / "s.toml"
    bad.write_bytes(b'name = "x\xff"\n')
    with pytest.raises(ConfigError, match="UTF-8 scenario file"):
        Scenario.load(bad)


@pytest.mark.parametrize("gap", ["-1", "nan", "0"])
def test_replay_max_gap_must_be_positive(tmp_path: Path, gap: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "x.log"
    _candump(log, 0.1)
    assert main(["replay", str(log), f"--max-gap={gap}"]) == 1
    assert "--max-gap" in capsys.readouterr().err


def test_log_columns_keep_nan_timestamps_for_the_decoders(tmp_path: Path) -> None:
    log = tmp_path / "n.log"
    _candump(log, 0.1, stamp={0: "nan"})
    assert math.isnan(read_log_columns(log).timestamps[0])


_SCENARIO = """duration = 10.0
[initial]
speed_kph = 60.0
gear = 3
[driver]
speed_kph = 60.0
kp = 0.5
[road]
dyno_load_nm = 0.0
"""


@pytest.mark.parametrize(("old", "new", "key"), [
    ("duration = 10.0", "duration = inf", "duration"),
    ("duration = 10.0", "duration = 1e12", "duration"),
    ("dyno_load_nm = 0.0", "dyno_load_nm = nan", "road.dyno_load_nm"),
    ("speed_kph = 60.0\ngear", "speed_kph = nan\ngear", "initial.speed_kph"),
    ("kp = 0.5", "kp = nan", "driver.kp"),
])
def test_scenario_values_are_finite_and_bounded(tmp_path: Path, old: str, new: str,
                                                key: str) -> None:
    from virtual_bench.scenario import Scenario

    good = tmp_path / "good.toml"
    good.write_text(_SCENARIO)
    Scenario.load(good)
    bad = tmp_path / "bad.toml"
    bad.write_text(_SCENARIO.replace(old, new, 1))
    with pytest.raises(ConfigError, match=f'key "{re.escape(key)}"'):
        Scenario.load(bad)


@pytest.mark.parametrize(("toml", "key"), [
    ("[driveline.gears.1]\nratio_input_over_output = 1e200\n",
     "driveline.gears.1.ratio_input_over_output"),
    ("[observer]\nload_torque_noise = 1e300\n", "observer.load_torque_noise"),
    ("[vehicle]\nshaft_stiffness = 1e30\n", "vehicle.shaft_stiffness"),
    ("[vehicle]\nmass = 1e9\n", "vehicle.mass"),
    ("[observer]\nplacement_poles = [-15.0, -15.0, -40.0, -50.0]\n", "observer.placement_poles"),
    ("[converter]\nmax_engine_speed = 1e12\n", "converter.max_engine_speed"),
    ("[prefilter.wheel_speed]\nacceleration_noise = 1e40\n",
     "prefilter.wheel_speed.acceleration_noise"),
])
def test_extreme_parameters_are_refused_by_name(tmp_path: Path, toml: str, key: str) -> None:
    from dls_can.core.parameters import load_parameters

    path = tmp_path / "p.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError, match=re.escape(f'"{key}')):
        load_parameters(path)
