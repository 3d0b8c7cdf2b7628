"""E2E protection: CRC-8/SAE-J1850 known answers, the frame CRC layout, the alive counter."""

from __future__ import annotations

import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dls_can.errors import ConfigError, DbcError
from dls_can.signals.dbc_files import load_shipped_dbc
from dls_can.signals.e2e import (
    CRC8_TABLE,
    CounterCheck,
    crc8_sae_j1850,
    crc8_sae_j1850_reference,
    e2e_settings_from_dbc,
)

# AUTOSAR SWS CRC Library, CRC8 (SAE J1850) check values.
KNOWN_ANSWERS = [
    ("313233343536373839", 0x4B),
    ("00000000", 0x59),
    ("F20183", 0x37),
    ("0FAA0055", 0x79),
    ("00FF5511", 0xB8),
    ("332255AABBCCDDEEFF", 0xCB),
    ("926B55", 0x8C),
    ("FFFFFFFF", 0x74),
]


@pytest.mark.parametrize(("hex_data", "expected"), KNOWN_ANSWERS)
def test_known_answers(hex_data: str, expected: int) -> None:
    data = bytes.fromhex(hex_data)
    assert crc8_sae_j1850(data) == expected
    assert crc8_sae_j1850_reference(data) == expected


def test_check_value_of_123456789() -> None:
    assert crc8_sae_j1850(b"123456789") == 0x4B


@given(st.binary(max_size=64))
def test_table_crc_equals_crccheck(data: bytes) -> None:
    assert crc8_sae_j1850(data) == crc8_sae_j1850_reference(data)


def test_table_has_256_distinct_entries() -> None:
    assert len(CRC8_TABLE) == 256 and len(set(CRC8_TABLE)) == 256


def test_frame_crc_covers_data_id_low_high_then_payload_without_crc_byte() -> None:
    message = load_shipped_dbc().get_message_by_name("TCU_Speeds")
    settings = e2e_settings_from_dbc(message)
    assert settings is not None and settings.crc_byte == 0
    payload = bytes([0x00, 0x13, 0x22, 0x31, 0x40, 0x5F, 0x6E, 0x7D])
    expected = crc8_sae_j1850_reference(
        bytes([settings.data_id & 0xFF, settings.data_id >> 8]) + payload[1:])
    assert settings.frame_crc(payload) == expected
    filled = bytearray(payload)
    settings.fill(filled, 9)
    assert settings.crc_ok(bytes(filled)) and settings.counter_of(bytes(filled)) == 9
    assert filled[2:] == payload[2:] and filled[1] & 0xF0 == payload[1] & 0xF0


@given(st.integers(0, 15), st.integers(0, 14))
def test_counter_advances_accepted_up_to_max_skips(start: int, skips: int) -> None:
    for step in range(1, 16):
        check = CounterCheck(max_skips=skips)
        assert check.check(start) is None
        verdict = check.check((start + step) % 16)
        assert verdict == (None if step <= 1 + skips else "counter")


def test_counter_wraps_from_15_to_0() -> None:
    check = CounterCheck(max_skips=0)
    verdicts = [check.check(v % 16) for v in range(10, 40)]
    assert verdicts == [None] * 30


def test_repeated_counter_is_stale_and_keeps_reference() -> None:
    check = CounterCheck(max_skips=0)
    assert [check.check(v) for v in (3, 3, 3, 4)] == [None, "counter_stale", "counter_stale", None]


def test_jump_is_rejected_then_resynchronises() -> None:
    check = CounterCheck(max_skips=1)
    assert [check.check(v) for v in (1, 2, 9, 10, 11)] == [None, None, "counter", None, None]


def test_reset_accepts_any_next_value() -> None:
    check = CounterCheck()
    check.check(5)
    check.reset()
    assert check.check(5) is None


def test_max_skips_out_of_range() -> None:
    with pytest.raises(ConfigError, match="max_skips"):
        CounterCheck(max_skips=15)


def _message(attributes: str, crc: str = "0|8@1+") -> cantools.database.can.Message:
    text = f'''VERSION ""
BS_:
BU_: A
BO_ 291 Probe: 8 A
 SG_ Probe_Crc : {crc} (1,0) [0|255] "" A
 SG_ Probe_Counter : 8|4@1+ (1,0) [0|15] "" A
 SG_ Probe_Value : 16|16@1+ (1,0) [0|65535] "" A
BA_DEF_ BO_ "DlsE2eDataId" INT 0 65535;
BA_DEF_ BO_ "DlsE2eCrcSignal" STRING ;
BA_DEF_ BO_ "DlsE2eCounterSignal" STRING ;
{attributes}
'''
    return cantools.database.load_string(text, database_format="dbc").messages[0]


def test_message_without_attributes_has_no_e2e() -> None:
    assert e2e_settings_from_dbc(_message("")) is None


def test_data_id_defaults_to_frame_id() -> None:
    settings = e2e_settings_from_dbc(_message(
        'BA_ "DlsE2eCrcSignal" BO_ 291 "Probe_Crc";\n'
        'BA_ "DlsE2eCounterSignal" BO_ 291 "Probe_Counter";'))
    assert settings is not None and settings.data_id == 291


def test_missing_counter_attribute_is_named() -> None:
    with pytest.raises(DbcError, match='"Probe".*DlsE2eCounterSignal'):
        e2e_settings_from_dbc(_message('BA_ "DlsE2eCrcSignal" BO_ 291 "Probe_Crc";'))


def test_unknown_crc_signal_is_named() -> None:
    with pytest.raises(DbcError, match='CRC signal "Probe_Crx"'):
        e2e_settings_from_dbc(_message(
            'BA_ "DlsE2eCrcSignal" BO_ 291 "Probe_Crx";\n'
            'BA_ "DlsE2eCounterSignal" BO_ 291 "Probe_Counter";'))


def test_crc_must_be_byte_aligned() -> None:
    with pytest.raises(DbcError, match="byte boundary"):
        e2e_settings_from_dbc(_message(
            'BA_ "DlsE2eCrcSignal" BO_ 291 "Probe_Crc";\n'
            'BA_ "DlsE2eCounterSignal" BO_ 291 "Probe_Counter";', crc="36|8@1+"))
