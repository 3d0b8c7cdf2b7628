"""AUTOSAR ARXML wherever a DBC is accepted: the shipped twin of powertrain.dbc, and E2E
profiles 2 and 5 checked against frames built with cantools' own ``autosar.end_to_end``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cantools
import numpy as np
import pytest
from cantools.autosar import end_to_end as cantools_e2e

from dls_can.signals.arxml import AutosarE2e, crc8h2f, crc16_ccitt_false
from dls_can.signals.batch.decoder import BatchDecoder
from dls_can.signals.input_decoder import InputDecoder
from dls_can.signals.signal_map import SignalMap, build_signal_map

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
SYSTEM = DATA / "e2e_autosar.arxml"  # scripts/make_powertrain_arxml.py from e2e_autosar.dbc


def _signal_facts(signal: cantools.database.can.Signal) -> tuple:
    choices = {int(k): str(v) for k, v in (signal.choices or {}).items()}
    return (signal.start, signal.length, signal.byte_order, signal.is_signed,
            signal.scale, signal.offset, signal.unit, choices)


def test_shipped_arxml_twin_equals_powertrain_dbc() -> None:
    dbc = cantools.database.load_file(str(ROOT / "dbc" / "powertrain.dbc"))
    arxml = cantools.database.load_file(str(ROOT / "dbc" / "powertrain.arxml"))
    regenerate = "dbc/powertrain.dbc changed: run python scripts/make_powertrain_arxml.py"
    assert sorted(m.name for m in arxml.messages) == sorted(m.name for m in dbc.messages), \
        regenerate
    for message in dbc.messages:
        twin = arxml.get_message_by_name(message.name)
        assert (twin.frame_id, twin.is_extended_frame, twin.length, twin.cycle_time) == (
            message.frame_id, message.is_extended_frame, message.length, message.cycle_time)
        assert sorted(s.name for s in twin.signals) == sorted(s.name for s in message.signals)
        for signal in message.signals:
            other = twin.get_signal_by_name(signal.name)
            assert _signal_facts(other) == _signal_facts(signal), (signal.name, regenerate)
            for a, b in ((other.minimum, signal.minimum), (other.maximum, signal.maximum)):
                assert a == pytest.approx(b, abs=1e-9)
        e2e = twin.autosar.e2e
        assert e2e.data_ids == [message.dbc.attributes["DlsE2eDataId"].value]


def test_signal_map_over_the_twin_equals_the_default_map() -> None:
    default = SignalMap.default()
    twin = build_signal_map({"dbc": "powertrain.arxml"}, base_dir=None, source="twin")
    rows = [{k: v for k, v in r.items() if k not in ("minimum", "maximum")}
            for r in twin.describe()]
    assert rows == default.describe()
    for name, binding in default.inputs.items():
        other = twin.inputs[name]
        assert dataclasses.replace(other.layout, minimum=binding.layout.minimum,
                                   maximum=binding.layout.maximum) == binding.layout
    assert twin.input_messages[0x1A0].e2e == default.input_messages[0x1A0].e2e


def test_crc_engines_match_the_check_values() -> None:
    # CRC-16/CCITT-FALSE and CRC-8H2F check values (AUTOSAR SWS CRC Library)
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc8h2f(b"123456789") ^ 0xFF == 0xDF


def _system_map() -> SignalMap:
    config = {"dbc": str(SYSTEM),
              "inputs": {"engine_speed": {"message": "P05_Speeds", "signal": "EngineSpeed"},
                         "turbine_speed": {"message": "P05_Speeds", "signal": "TurbineSpeed"},
                         "atf_temperature": {"message": "P02_Temps", "signal": "AtfTemp"}},
              "decoder": {"required": ["engine_speed", "turbine_speed", "atf_temperature"]}}
    return build_signal_map(config, base_dir=None, source="system")


def _cantools_frames(count: int) -> tuple[list[tuple[int, bytes]], cantools.database.Database]:
    """Good frames built with cantools: encode, then its apply_profile5/2_crc."""
    db = cantools.database.load_file(str(SYSTEM))
    p05, p02 = db.get_message_by_name("P05_Speeds"), db.get_message_by_name("P02_Temps")
    frames = []
    for k in range(count):
        raw = bytearray(p05.encode({"P05_Speeds_Crc": 0, "P05_Speeds_Counter": k % 256,
                                    "EngineSpeed": 1500 + k, "TurbineSpeed": 1200 + k,
                                    "Gear": 3}))
        frames.append((p05.frame_id, bytes(cantools_e2e.apply_profile5_crc(bytes(raw), p05))))
        raw = bytearray(p02.encode({"P02_Temps_Crc": 0, "P02_Temps_Counter": k % 16,
                                    "AtfTemp": 60 + k % 20}))
        frames.append((p02.frame_id, bytes(cantools_e2e.apply_profile2_crc(bytes(raw), p02))))
    return frames, db


def test_arxml_e2e_settings_come_from_the_arxml() -> None:
    signal_map = _system_map()
    p05 = signal_map.input_messages[0x1A0].e2e
    p02 = signal_map.input_messages[0x3A0].e2e
    assert isinstance(p05, AutosarE2e) and (p05.profile, p05.data_id) == (5, 0x1234)
    assert isinstance(p02, AutosarE2e) and p02.profile == 2
    assert p02.data_ids == tuple(range(0x40, 0x50))
    assert signal_map.input_messages[0x1A0].cycle_time_s == pytest.approx(0.01)


def test_profile5_and_2_frames_accepted_and_bad_ones_rejected() -> None:
    signal_map = _system_map()
    frames, db = _cantools_frames(40)
    decoder = InputDecoder(signal_map)
    t = 0.0
    for frame_id, data in frames:
        assert decoder.feed(t, frame_id, data), (hex(frame_id), data.hex())
        t += 0.005
    assert decoder.values["engine_speed"] == pytest.approx((1500 + 39) * 2 * np.pi / 60)
    # one bit flipped in the data: CRC; a replayed counter: stale; a jump of 10: counter
    p05 = db.get_message_by_name("P05_Speeds")
    last = bytearray(frames[-2][1])
    flipped = bytearray(last)
    flipped[5] ^= 0x01
    assert not decoder.feed(t, p05.frame_id, bytes(flipped))
    assert decoder.rejected["crc"] == 1
    assert not decoder.feed(t + 0.01, p05.frame_id, bytes(last))
    assert decoder.rejected["counter_stale"] == 1
    # a jump of 16: a new counter value modulo 256 (a 4-bit counter would call it stale)
    jumped = bytearray(p05.encode({"P05_Speeds_Crc": 0, "P05_Speeds_Counter": (39 + 16) % 256,
                                   "EngineSpeed": 1600, "TurbineSpeed": 1300, "Gear": 3}))
    jumped = cantools_e2e.apply_profile5_crc(bytes(jumped), p05)
    assert cantools_e2e.check_profile5_crc(bytes(jumped), p05)
    assert not decoder.feed(t + 0.02, p05.frame_id, bytes(jumped))
    assert decoder.rejected["counter"] == 1
    assert decoder.rejected["counter_stale"] == 1


def test_batch_decoder_agrees_with_the_per_frame_decoder_on_autosar_frames() -> None:
    signal_map = _system_map()
    frames, db = _cantools_frames(300)
    rng = np.random.default_rng(7)
    broken = rng.choice(len(frames), 25, replace=False)
    payloads = np.array([list(d) for _, d in frames], dtype=np.uint8)
    payloads[broken, 4] ^= np.uint8(0x10)  # bad CRCs in both profiles
    ids = np.array([f for f, _ in frames], dtype=np.int64)
    t = np.arange(len(frames)) * 0.005
    dlcs = np.full(len(frames), 8, dtype=np.int64)
    batch = BatchDecoder(signal_map).decode(t, ids, payloads, dlcs)
    decoder = InputDecoder(signal_map)
    verdicts = [decoder.feed(float(t[k]), int(ids[k]), bytes(payloads[k]))
                for k in range(len(frames))]
    assert batch.accepted.tolist() == verdicts
    assert batch.rejected_counts() == dict(decoder.rejected)
    assert batch.rejected_counts()["crc"] == 25
