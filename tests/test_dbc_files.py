"""Shipped DBC files: they load, their messages round-trip, they agree with dls_can.core.status."""

from __future__ import annotations

import random
from pathlib import Path

import cantools
import pytest

from dls_can.core.status import EstimatorStatus, FaultReason
from dls_can.errors import DbcError
from dls_can.signals.dbc_files import (
    BENCH_DBC,
    POWERTRAIN_DBC,
    load_dbc,
    load_dbc_string,
    load_shipped_dbc,
    shipped_dbc_names,
    shipped_dbc_text,
)
from dls_can.signals.e2e import e2e_settings_from_dbc
from dls_can.signals.output_encoder import MessageEncoder
from dls_can.signals.signal_map import SignalMap


def test_both_dbcs_are_shipped() -> None:
    assert {POWERTRAIN_DBC, BENCH_DBC} <= set(shipped_dbc_names())


@pytest.mark.parametrize("name", shipped_dbc_names())
def test_every_shipped_dbc_loads_and_has_cycle_times(name: str) -> None:
    db = load_shipped_dbc(name)
    assert db.messages
    for message in db.messages:
        assert message.cycle_time, f"{name}: {message.name} lacks GenMsgCycleTime"
        assert not message.is_extended_frame and message.frame_id < 0x800


@pytest.mark.parametrize("name", shipped_dbc_names())
def test_every_message_round_trips_through_cantools(name: str) -> None:
    db = load_shipped_dbc(name)
    rng = random.Random(7)
    for message in db.messages:
        encoder = MessageEncoder(db, message.name)
        skip = {encoder.e2e.crc_signal, encoder.e2e.counter_signal} if encoder.e2e else set()
        for _ in range(50):
            values = {}
            for signal in message.signals:
                if signal.name in skip:
                    continue
                raw = rng.randint(
                    round((signal.minimum - signal.offset) / signal.scale),
                    round((signal.maximum - signal.offset) / signal.scale))
                values[signal.name] = raw * signal.scale + signal.offset
            data = encoder.encode(values)
            decoded = db.decode_message(message.frame_id, data, decode_choices=False)
            for key, value in values.items():
                assert decoded[key] == pytest.approx(value, abs=1e-9), (message.name, key)
            if encoder.e2e is not None:
                assert encoder.e2e.crc_ok(data)


def test_powertrain_e2e_attributes_and_unique_data_ids() -> None:
    db = load_shipped_dbc(POWERTRAIN_DBC)
    settings = [e2e_settings_from_dbc(m) for m in db.messages]
    assert all(s is not None for s in settings)
    assert len({s.data_id for s in settings if s}) == len(settings)


def test_status_value_table_matches_estimator_status() -> None:
    db = load_shipped_dbc(POWERTRAIN_DBC)
    status = db.get_message_by_name("DLS_Estimate").get_signal_by_name("DLS_Status")
    assert {int(k): str(v) for k, v in status.choices.items()} == {
        s.value: s.name for s in EstimatorStatus}
    faults = db.get_message_by_name("DLS_Estimate").get_signal_by_name("DLS_FaultReason")
    assert max(FaultReason).bit_length() <= faults.length and not faults.is_signed


def test_bench_ids_are_ignored_by_the_estimator() -> None:
    bench_ids = {m.frame_id for m in load_shipped_dbc(BENCH_DBC).messages}
    assert all(0x700 <= i <= 0x7FF for i in bench_ids)
    assert not bench_ids & SignalMap.default().input_frame_ids


def test_shipped_text_is_plain_dbc() -> None:
    text = shipped_dbc_text(POWERTRAIN_DBC)
    assert cantools.database.load_string(text, database_format="dbc").messages


def test_unknown_shipped_name_is_named() -> None:
    with pytest.raises(DbcError, match='but got "nope.dbc"'):
        shipped_dbc_text("nope.dbc")


def test_bad_dbc_error_names_file_and_line(tmp_path: Path) -> None:
    lines = shipped_dbc_text(POWERTRAIN_DBC).splitlines()
    lines.insert(20, "SG_ broken : 0|8@1+ (1,0 [0|255] \"\" DLS")
    bad = tmp_path / "broken.dbc"
    bad.write_text("\n".join(lines))
    with pytest.raises(DbcError) as info:
        load_dbc(bad)
    assert str(bad) in str(info.value) and ":21" in str(info.value)


def test_overlapping_signals_are_rejected() -> None:
    text = ('VERSION ""\nBS_:\nBU_: A\nBO_ 256 M: 8 A\n SG_ a : 0|8@1+ (1,0) [0|255] "" A\n'
            ' SG_ b : 4|8@1+ (1,0) [0|255] "" A\n')
    with pytest.raises(DbcError, match="overlap.dbc"):
        load_dbc_string(text, source="overlap.dbc")


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(DbcError, match="missing.dbc"):
        load_dbc(tmp_path / "missing.dbc")
