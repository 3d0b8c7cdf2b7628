"""What real cars' DBCs need: spellings of units, assumed units, cycle times from the log, and a
clear error when only a vehicle speed is there."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dls_can.cli import main
from dls_can.errors import ConfigError
from dls_can.signals.cycle_times import measure_cycle_time, with_measured_cycle_times
from dls_can.signals.signal_map import build_signal_map
from dls_can.signals.units import SignalKind, conversion_for

CAR_DBC = '''VERSION ""
BS_:
BU_: ECU TCU
BO_ 416 ECU_Data: 8 ECU
 SG_ RPM : 15|16@0+ (1,0) [0|65535] "U/min" TCU
 SG_ TPS : 31|8@0+ (1,0) [0|100] "" TCU
BO_ 736 TCU_Data: 8 TCU
 SG_ TOT : 31|8@0- (1,-40) [-40|215] "" ECU
 SG_ VehicleSpeed : 47|16@0+ (0.01,0) [0|300] "km/h" ECU
'''


@pytest.mark.parametrize(("unit", "kind", "value", "si"), [
    ("°C", SignalKind.TEMPERATURE, 90.0, 90.0), ("degC", SignalKind.TEMPERATURE, 90.0, 90.0),
    ("C", SignalKind.TEMPERATURE, 90.0, 90.0), ("deg C", SignalKind.TEMPERATURE, 90.0, 90.0),
    ("Degrees C", SignalKind.TEMPERATURE, 90.0, 90.0), ("degF", SignalKind.TEMPERATURE, 212.0, 100),
    ("rpm", SignalKind.SHAFT_SPEED, 60.0, 2 * math.pi), ("1/min", SignalKind.SHAFT_SPEED, 60.0,
                                                         2 * math.pi),
    ("U/min", SignalKind.SHAFT_SPEED, 60.0, 2 * math.pi), ("RPM", SignalKind.SHAFT_SPEED, 60.0,
                                                           2 * math.pi),
    ("Unit_MinutInver", SignalKind.SHAFT_SPEED, 60.0, 2 * math.pi),
    ("km/h", SignalKind.WHEEL_SPEED, 3.6, 1 / 0.3), ("kph", SignalKind.WHEEL_SPEED, 3.6, 1 / 0.3),
    ("km / h", SignalKind.WHEEL_SPEED, 3.6, 1 / 0.3),
    ("%", SignalKind.PERCENT, 40.0, 40.0), ("pct", SignalKind.PERCENT, 40.0, 40.0),
    ("Unit_PerCent", SignalKind.PERCENT, 40.0, 40.0),
])
def test_cars_unit_spellings(unit: str, kind: SignalKind, value: float, si: float) -> None:
    conversion = conversion_for(unit, kind, tire_radius_m=0.3, what="x")
    assert conversion.to_si(value) == pytest.approx(si)
    assert conversion.assumed is None


def test_missing_and_ambiguous_units_are_assumed_and_said() -> None:
    bare = conversion_for("", SignalKind.TEMPERATURE, tire_radius_m=0.3, what="x")
    assert (bare.unit, bare.to_si(80.0), bare.assumed) == ("degC", 80.0,
                                                           "the DBC gives no unit; degC assumed")
    deg = conversion_for("deg", SignalKind.TEMPERATURE, tire_radius_m=0.3, what="x")
    assert deg.to_si(80.0) == 80.0 and deg.assumed == "'deg' read as degC"
    rpm = conversion_for("", SignalKind.SHAFT_SPEED, tire_radius_m=0.3, what="x")
    assert rpm.to_si(60.0) == pytest.approx(2 * math.pi) and "rpm assumed" in str(rpm.assumed)
    with pytest.raises(ConfigError, match="Expected a unit of wheel speed"):
        conversion_for("", SignalKind.WHEEL_SPEED, tire_radius_m=0.3, what="x")  # rpm or km/h?


def _car(tmp_path: Path, inputs: dict, required: list[str]) -> dict:
    (tmp_path / "car.dbc").write_text(CAR_DBC)
    return {"dbc": "car.dbc", "inputs": inputs, "decoder": {"required": required}}


def test_car_dbc_alone_gets_the_shipped_outputs_and_notes_assumed_units(tmp_path: Path) -> None:
    config = _car(tmp_path, {"engine_speed": {"message": "ECU_Data", "signal": "RPM"},
                             "throttle": {"message": "ECU_Data", "signal": "TPS"},
                             "atf_temperature": {"message": "TCU_Data", "signal": "TOT"}},
                  ["engine_speed", "atf_temperature"])
    signal_map = build_signal_map(config, base_dir=tmp_path, source="car")
    assert signal_map.output_message.name == "DLS_Estimate"
    assert signal_map.inputs["engine_speed"].conversion.to_si(60.0) == pytest.approx(2 * math.pi)
    notes = "\n".join(signal_map.notes)
    assert "no estimate message in the map's DBC" in notes
    assert "[inputs.atf_temperature] TCU_Data.TOT: the DBC gives no unit; degC assumed" in notes
    assert "[inputs.throttle] ECU_Data.TPS: the DBC gives no unit; % assumed" in notes
    assert [m.name for m in signal_map.missing_cycle_times()] == ["ECU_Data", "TCU_Data"]


def test_only_a_vehicle_speed_says_what_the_observer_needs(tmp_path: Path) -> None:
    config = _car(tmp_path, {"engine_speed": {"message": "ECU_Data", "signal": "RPM"}},
                  ["engine_speed", "output_speed"])
    with pytest.raises(ConfigError, match=r"\[inputs.output_speed\].*output-shaft speed.*twist"):
        build_signal_map(config, base_dir=tmp_path, source="car")
    config["inputs"]["output_speed"] = {"message": "TCU_Data", "signal": "VehicleSpeed"}
    with pytest.raises(ConfigError, match=r"'km/h'.*vehicle speed is the wheel end.*twist"):
        build_signal_map(config, base_dir=tmp_path, source="car")


def test_cycle_time_is_the_median_interval() -> None:
    t = np.array([0.0, 0.02, 0.04, 0.041, 0.06, 0.08, 0.16, 0.18, 0.5])
    ids = np.array([1, 1, 1, 2, 1, 1, 1, 1, 2])
    # intervals 20, 20, 20, 20, 80 (a dropout), 20 ms: the median is 20 ms
    assert measure_cycle_time(t, ids, 1) == pytest.approx(0.02)
    assert measure_cycle_time(t, ids, 2) is None  # two frames are too few


def test_replay_needs_a_measurable_cycle_time(tmp_path: Path) -> None:
    config = _car(tmp_path, {"engine_speed": {"message": "ECU_Data", "signal": "RPM"}},
                  ["engine_speed"])
    signal_map = build_signal_map(config, base_dir=tmp_path, source="car")
    t = np.arange(10) * 0.05
    measured, notes = with_measured_cycle_times(signal_map, t, np.full(10, 0x1A0), where="x.log",
                                                required=True)
    assert measured.input_messages[0x1A0].cycle_time_s == pytest.approx(0.05)
    assert measured.input_messages[0x1A0].cycle_source == "log"
    assert "50.000 ms measured from the log" in notes[0]
    with pytest.raises(ConfigError, match=r'x.log: message "ECU_Data".*Expected at least 4, but '
                                          r"got 2"):
        with_measured_cycle_times(signal_map, t[:2], np.full(2, 0x1A0), where="x.log",
                                  required=True)


def test_decode_measures_cycle_times_and_says_so(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "car.dbc").write_text(CAR_DBC)
    (tmp_path / "map.toml").write_text(
        'dbc = "car.dbc"\n[decoder]\nrequired = ["engine_speed"]\n'
        '[inputs.engine_speed]\nmessage = "ECU_Data"\nsignal = "RPM"\n')
    lines = [f"({k * 0.02:.6f}) can0 1A0#00{1500 + k:04X}0000000000\n" for k in range(20)]
    (tmp_path / "car.log").write_text("".join(lines))
    assert main(["decode", str(tmp_path / "car.log"), "--config", str(tmp_path / "map.toml"),
                 "--out", str(tmp_path / "out.csv")]) == 0
    err = capsys.readouterr().err
    assert 'message "ECU_Data" (0x1A0): cycle time 20.000 ms measured from the log' in err
    rows = (tmp_path / "out.csv").read_text().splitlines()
    assert len(rows) == 21
    assert float(rows[1].split(",")[3]) == pytest.approx(1500 * 2 * math.pi / 60)


def test_daemon_names_the_messages_without_cycle_time(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "car.dbc").write_text(CAR_DBC)
    (tmp_path / "map.toml").write_text(
        'dbc = "car.dbc"\n[decoder]\nrequired = ["engine_speed"]\n'
        '[inputs.engine_speed]\nmessage = "ECU_Data"\nsignal = "RPM"\n')
    assert main(["daemon", "--config", str(tmp_path / "map.toml"), "--check-config"]) == 1
    err = capsys.readouterr().err
    assert 'daemon (on a live bus the timeouts need them): Expected a cycle time' in err
    assert '"ECU_Data" (0x1A0)' in err and "[messages.ECU_Data] cycle_time_ms" in err
    (tmp_path / "map.toml").write_text((tmp_path / "map.toml").read_text()
                                       + "[messages.ECU_Data]\ncycle_time_ms = 20\n")
    assert main(["daemon", "--config", str(tmp_path / "map.toml"), "--check-config"]) == 0
