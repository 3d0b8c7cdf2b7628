"""The signal map: default binding, TOML configs, unit conversion, and errors that help."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from dls_can.errors import ConfigError
from dls_can.signals.dbc_files import shipped_dbc_text
from dls_can.signals.input_decoder import InputDecoder
from dls_can.signals.signal_map import INPUT_NAMES, OUTPUT_NAMES, SignalMap

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "configs"
USER_CAR = EXAMPLES / "user_car.toml"


def _write(tmp_path: Path, text: str, *, with_user_dbc: bool = True) -> Path:
    if with_user_dbc:
        (tmp_path / "user_car.dbc").write_text((EXAMPLES / "user_car.dbc").read_text())
    path = tmp_path / "map.toml"
    path.write_text(text)
    return path


def _user_car_with(tmp_path: Path, old: str, new: str) -> Path:
    text = USER_CAR.read_text()
    assert old in text
    return _write(tmp_path, text.replace(old, new, 1))


def test_default_map_binds_every_name() -> None:
    signal_map = SignalMap.default()
    assert set(signal_map.inputs) == set(INPUT_NAMES)
    assert set(signal_map.outputs) == set(OUTPUT_NAMES)
    assert signal_map.input_frame_ids == frozenset({0x1A0, 0x1B0, 0x1C0, 0x3A0})
    assert signal_map.output_message.frame_id == 0x2C0
    assert signal_map.vehicle.tire_radius_m == 0.287
    assert signal_map.vehicle.driven_wheels == ("wheel_speed_fl", "wheel_speed_fr")
    assert "throttle" not in signal_map.required_inputs
    assert "wheel_speed_rl" not in signal_map.required_inputs


def test_default_rpm_converts_to_rad_per_s() -> None:
    binding = SignalMap.default().inputs["output_speed"]
    assert binding.unit == "rpm" and binding.si_unit == "rad/s"
    assert binding.conversion.to_si(60.0) == pytest.approx(2 * math.pi)


def test_default_gear_values_from_value_table() -> None:
    gears = SignalMap.default().inputs["gear"].gear_values
    assert gears == {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 0, 6: -1}


def test_describe_lists_e2e_and_cycle_time() -> None:
    rows = {row["name"]: row for row in SignalMap.default().describe()}
    assert rows["atf_temperature"]["cycle_time_ms"] == 100
    assert rows["load_torque"]["crc_signal"] == "DLS_Estimate_Crc"
    assert rows["wheel_speed_fl"]["data_id"] == 0x10B0


def test_user_car_config() -> None:
    signal_map = SignalMap.from_toml(USER_CAR)
    wheel = signal_map.inputs["wheel_speed_rl"]
    assert wheel.unit == "km/h"
    # 36 km/h = 10 m/s on a 0.316 m tire
    assert wheel.conversion.to_si(36.0) == pytest.approx(10.0 / 0.316)
    assert signal_map.vehicle.driven_wheels == ("wheel_speed_rl", "wheel_speed_rr")
    assert signal_map.inputs["gear"].gear_values == {0: 0, 1: -1, 2: 0, 3: 1, 4: 2, 5: 3, 6: 4,
                                                     7: 5, 8: 6}
    assert signal_map.input_messages[0x3F0].e2e is None
    ems = signal_map.input_messages[0x100].e2e
    assert ems is not None and ems.crc_byte == 7 and ems.data_id == 0xABCD
    assert signal_map.output_message.name == "LoadEst_Out"


def test_config_without_dbc_overrides_defaults(tmp_path: Path) -> None:
    path = _write(tmp_path, '[vehicle]\ntire_radius_m = 0.30\ndriven_axle = "rear"\n'
                            '[decoder]\ntimeout_cycles = 5\n', with_user_dbc=False)
    signal_map = SignalMap.from_toml(path)
    assert signal_map.vehicle.driven_axle == "rear"
    assert signal_map.decoder.timeout_cycles == 5
    assert "wheel_speed_rl" in signal_map.required_inputs


def test_unit_override_km_h_uses_tire_radius(tmp_path: Path) -> None:
    path = _write(tmp_path, '[vehicle]\ntire_radius_m = 0.25\n[inputs.wheel_speed_fl]\n'
                            'message = "ABS_WheelSpeeds"\nsignal = "ABS_WheelSpeedFL"\n'
                            'unit = "km/h"\n', with_user_dbc=False)
    binding = SignalMap.from_toml(path).inputs["wheel_speed_fl"]
    assert binding.conversion.to_si(9.0) == pytest.approx(2.5 / 0.25)


def test_missing_message_suggests_close_match(tmp_path: Path) -> None:
    path = _user_car_with(tmp_path, 'message = "TCM_Status"', 'message = "TCM_Stat"')
    with pytest.raises(ConfigError, match=r'message "TCM_Stat".*did you mean .TCM_Status.'):
        SignalMap.from_toml(path)


def test_missing_signal_suggests_close_match_and_names_file(tmp_path: Path) -> None:
    path = _user_car_with(tmp_path, 'signal = "TurbineRpm"', 'signal = "TurbinRpm"')
    with pytest.raises(ConfigError) as info:
        SignalMap.from_toml(path)
    text = str(info.value)
    assert str(path) in text and '"TurbinRpm"' in text and "'TurbineRpm'" in text
    assert "[inputs.turbine_speed]" in text


def test_signal_in_other_message_is_pointed_out(tmp_path: Path) -> None:
    path = _user_car_with(tmp_path, 'signal = "TurbineRpm"', 'signal = "EngineRpm"')
    with pytest.raises(ConfigError, match=r"it is in message \['EMS_Engine'\]"):
        SignalMap.from_toml(path)


def test_unknown_key_suggests(tmp_path: Path) -> None:
    path = _write(tmp_path, "[vehicle]\ntire_radius = 0.3\n", with_user_dbc=False)
    with pytest.raises(ConfigError, match="tire_radius_m"):
        SignalMap.from_toml(path)


def test_unknown_logical_name_suggests(tmp_path: Path) -> None:
    path = _write(tmp_path, '[inputs.engine_sped]\nmessage = "TCU_Speeds"\nsignal = "x"\n',
                  with_user_dbc=False)
    with pytest.raises(ConfigError, match="engine_speed"):
        SignalMap.from_toml(path)


def test_bad_unit_lists_accepted_units(tmp_path: Path) -> None:
    path = _user_car_with(tmp_path, 'unit = "km/h"', 'unit = "furlong/fortnight"')
    with pytest.raises(ConfigError, match=r"km/h.*but got 'furlong/fortnight'"):
        SignalMap.from_toml(path)


def test_required_input_must_be_mapped(tmp_path: Path) -> None:
    text = USER_CAR.read_text()
    start = text.index("[inputs.output_speed]")
    end = text.index("[inputs.gear]")
    path = _write(tmp_path, text[:start] + text[end:])
    with pytest.raises(ConfigError, match=r"\[inputs.output_speed\]: Expected a mapping"):
        SignalMap.from_toml(path)


def test_outputs_must_share_one_message(tmp_path: Path) -> None:
    path = _user_car_with(tmp_path, 'message = "LoadEst_Out"\nsignal = "LE_TurbTorque"',
                          'message = "TCM_Status"\nsignal = "TurbineRpm"\nunit = "Nm"')
    with pytest.raises(ConfigError, match="one message"):
        SignalMap.from_toml(path)


@pytest.mark.parametrize(("table", "text", "match"), [
    ("vehicle", "tire_radius_m = 3.0", "tire_radius_m in 0.1..1.5"),
    ("vehicle", 'driven_axle = "both"', 'driven_axle "front" or "rear"'),
    ("decoder", "max_counter_skips = 15", "max_counter_skips in 0..14"),
    ("decoder", 'required = ["engine_sped"]', "engine_speed"),
])
def test_settings_out_of_range(tmp_path: Path, table: str, text: str, match: str) -> None:
    path = _write(tmp_path, f"[{table}]\n{text}\n", with_user_dbc=False)
    with pytest.raises(ConfigError, match=match):
        SignalMap.from_toml(path)


def test_missing_dbc_file_is_named(tmp_path: Path) -> None:
    path = _write(tmp_path, 'dbc = "nowhere.dbc"\n', with_user_dbc=False)
    with pytest.raises(ConfigError, match="nowhere.dbc"):
        SignalMap.from_toml(path)


def test_invalid_toml_is_named(tmp_path: Path) -> None:
    path = _write(tmp_path, "[vehicle\n", with_user_dbc=False)
    with pytest.raises(ConfigError, match=r"map.toml: Expected valid TOML"):
        SignalMap.from_toml(path)


def test_missing_cycle_time_is_named_where_it_is_needed(tmp_path: Path) -> None:
    path = _user_car_with(tmp_path, "[messages.TCM_Temps]\ne2e = false",
                          "[messages.TCM_Temps]\ne2e = false\ncycle_time_ms = 0")
    signal_map = SignalMap.from_toml(path)  # decode and replay measure it from the log
    assert [m.name for m in signal_map.missing_cycle_times()] == ["TCM_Temps"]
    with pytest.raises(ConfigError, match=r'daemon: Expected a cycle time.*"TCM_Temps" \(0x'):
        signal_map.require_cycle_times("daemon")
    with pytest.raises(ConfigError, match='cycle time.*"TCM_Temps"'):
        InputDecoder(signal_map)


def test_several_dbcs_merge_and_only_used_ids_clash(tmp_path: Path) -> None:
    path = _write(tmp_path, 'dbc = ["powertrain.dbc", "bench.dbc"]\n', with_user_dbc=False)
    signal_map = SignalMap.from_toml(path)
    assert signal_map.database.get_message_by_frame_id(0x700).name == "BENCH_TruthTorques"
    (tmp_path / "car.dbc").write_text(
        'VERSION ""\nBS_:\nBU_: ECU\nBO_ 416 Car_Speeds: 8 ECU\n'
        ' SG_ Car_Throttle : 0|8@1+ (0.5,0) [0|100] "%" Vector__XXX\n')
    path.write_text('dbc = ["powertrain.dbc", "car.dbc"]\n'
                    '[inputs.throttle]\nmessage = "Car_Speeds"\nsignal = "Car_Throttle"\n')
    with pytest.raises(ConfigError, match=r"0x1A0 is used as TCU_Speeds .* and as Car_Speeds"):
        SignalMap.from_toml(path)


@pytest.mark.parametrize("order", [("powertrain.dbc", "car.dbc"), ("car.dbc", "powertrain.dbc")])
def test_a_used_frame_id_defined_in_two_files_is_an_error_naming_both(
        tmp_path: Path, order: tuple[str, str]) -> None:
    """Issue 28, the car.dbc beside powertrain.dbc case: the default map reads 0x1A0 as
    TCU_Speeds, car.dbc says 0x1A0 is Car_Speeds. Before, Car_Speeds was left out with a note
    and the frame decoded as TCU_Speeds whichever the bus carries; now both files are named."""
    (tmp_path / "car.dbc").write_text(
        'VERSION ""\nBS_:\nBU_: ECU\nBO_ 416 Car_Speeds: 8 ECU\n'
        ' SG_ Car_Throttle : 0|8@1+ (0.5,0) [0|100] "%" Vector__XXX\n')
    path = _write(tmp_path, f"dbc = {list(order)!r}\n".replace("'", '"'), with_user_dbc=False)
    with pytest.raises(ConfigError) as info:
        SignalMap.from_toml(path)
    text = str(info.value)
    assert "frame ID 0x1A0: Expected one definition of a frame the map uses" in text
    assert "TCU_Speeds in dls_can.dbc/powertrain.dbc" in text
    assert f"Car_Speeds in {tmp_path / 'car.dbc'}" in text
    # the same number as a 29-bit frame is another frame: no clash
    (tmp_path / "car.dbc").write_text((tmp_path / "car.dbc").read_text().replace(
        "BO_ 416 ", f"BO_ {416 | 0x80000000} "))
    signal_map = SignalMap.from_toml(path)
    assert signal_map.input_messages[0x1A0].name == "TCU_Speeds"
    assert signal_map.database.get_message_by_name("Car_Speeds").is_extended_frame


def _block(message: str, frame_id: int) -> str:
    """A DBC of the shipped powertrain.dbc's ``message`` alone (its BO_ and SG_ lines, no E2E
    attributes) on ``frame_id``: an old copy of a car's DBC."""
    lines = shipped_dbc_text("powertrain.dbc").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("BO_ ")
                 and line.split()[2] == f"{message}:")
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].startswith(" SG_"))
    head = lines[start].split()
    body = "\n".join([" ".join([head[0], str(frame_id), *head[2:]]), *lines[start + 1:end]])
    return f'VERSION ""\nBS_:\nBU_: TCU DLS\n{body}\n'


def _moved_speeds(tmp_path: Path) -> Path:
    """TCU_Speeds again, on 0x1A1 and without E2E."""
    (tmp_path / "old_car.dbc").write_text(_block("TCU_Speeds", 0x1A1))
    return tmp_path / "old_car.dbc"


@pytest.mark.parametrize("order", [("old_car.dbc", "powertrain.dbc"),
                                   ("powertrain.dbc", "old_car.dbc")])
def test_a_used_message_defined_in_two_files_is_an_error(tmp_path: Path,
                                                        order: tuple[str, str]) -> None:
    """The issue's case: the first definition silently won, the inputs moved to 0x1A1 and
    lost their E2E. Whichever file comes first, the map names both."""
    old = _moved_speeds(tmp_path)
    path = _write(tmp_path, f"dbc = {list(order)!r}\n".replace("'", '"'), with_user_dbc=False)
    with pytest.raises(ConfigError) as info:
        SignalMap.from_toml(path)
    text = str(info.value)
    assert 'message "TCU_Speeds": Expected one definition' in text
    assert str(old) in text and "dls_can.dbc/powertrain.dbc" in text
    assert "0x1A0" in text and "0x1A1" in text


def test_a_duplicate_nobody_uses_is_no_error_but_one_dls_can_sends_is(tmp_path: Path) -> None:
    body = ('VERSION ""\nBS_:\nBU_: ECU\nBO_ {fid} Body_Status: 8 ECU\n'
            ' SG_ Body_Door : 0|8@1+ (1,0) [0|255] "" Vector__XXX\n')
    (tmp_path / "a.dbc").write_text(body.format(fid=1280))
    (tmp_path / "b.dbc").write_text(body.format(fid=1281))
    path = _write(tmp_path, 'dbc = ["powertrain.dbc", "a.dbc", "b.dbc"]\n', with_user_dbc=False)
    assert SignalMap.from_toml(path).input_messages[0x1A0].name == "TCU_Speeds"
    # DLS_Adaptation is no binding, but the daemon sends it (--adapt): one definition only
    (tmp_path / "b.dbc").write_text(_block("DLS_Adaptation", 0x2C5))
    with pytest.raises(ConfigError, match=r'"DLS_Adaptation": Expected one definition.*0x2C1'
                                          r'.*b\.dbc \(0x2C5'):
        SignalMap.from_toml(path)


def test_a_dbc_listed_twice_is_an_error(tmp_path: Path) -> None:
    path = _write(tmp_path, 'dbc = ["powertrain.dbc", "powertrain.dbc"]\n', with_user_dbc=False)
    with pytest.raises(ConfigError, match=r"Expected each `dbc` file once, but 'powertrain.dbc' "
                                          r"is listed twice"):
        SignalMap.from_toml(path)


@pytest.mark.parametrize("entry", ["0", "[]", '"fast"'])
def test_a_message_entry_that_is_no_table_is_a_named_error(tmp_path: Path, entry: str) -> None:
    """What the TOML fuzzer found (a TypeError and an AttributeError before): a ``[messages]``
    entry that is not a table of the message's settings."""
    path = _user_car_with(tmp_path, "[messages.TCM_Temps]\ne2e = false",
                          f"[messages]\nTCM_Temps = {entry}")
    with pytest.raises(ConfigError) as raised:
        SignalMap.from_toml(path)
    message = str(raised.value)
    assert "map.toml" in message and "[messages.TCM_Temps]" in message, message
    assert "Expected a table" in message, message
