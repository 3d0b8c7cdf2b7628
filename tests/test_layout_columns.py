"""SignalLayout.extract_array (replay's and the truth sources' column reads) equals extract."""

from __future__ import annotations

import numpy as np
import pytest

from dls_can.signals.dbc_files import load_shipped_dbc
from dls_can.signals.layout import layout_of

CASES = [(name, message.name, signal.name)
         for name in ("powertrain.dbc", "bench.dbc")
         for message in load_shipped_dbc(name).messages
         for signal in message.signals if not signal.is_float]


@pytest.mark.parametrize(("dbc", "message_name", "signal_name"), CASES,
                         ids=[f"{m}.{s}" for _, m, s in CASES])
def test_extract_array_equals_extract_and_cantools(dbc: str, message_name: str,
                                                   signal_name: str) -> None:
    message = load_shipped_dbc(dbc).get_message_by_name(message_name)
    layout = layout_of(message, message.get_signal_by_name(signal_name))
    rng = np.random.default_rng(len(signal_name))
    payloads = np.zeros((300, 8), dtype=np.uint8)
    payloads[:, : message.length] = rng.integers(0, 256, (300, message.length), dtype=np.uint8)
    got = layout.extract_array(payloads)
    for row, value in zip(payloads, got.tolist(), strict=True):
        data = bytes(row[: message.length])
        one = layout.extract(int.from_bytes(data, "little"), int.from_bytes(data, "big"))
        assert value == one
        # oracle: cantools' own raw decode of the same bytes
        raw = message.decode(data, decode_choices=False, scaling=False)[signal_name]
        assert value == raw
    assert layout.extract_array(np.zeros((0, 8), dtype=np.uint8)).shape == (0,)


SHORT_DBC = """VERSION ""
BU_: ECU
BO_ 256 SHORT: 4 ECU
 SG_ MOTO_S : 7|12@0- (1,0) [-2048|2047] "" ECU
 SG_ MOTO_U : 19|9@0+ (1,0) [0|511] "" ECU
 SG_ INTEL : 20|3@1+ (1,0) [0|7] "" ECU
"""


@pytest.mark.parametrize("signal_name", ["MOTO_S", "MOTO_U", "INTEL"])
def test_extract_array_on_a_short_big_endian_message(signal_name: str) -> None:
    """A 4-byte message: the big-endian word of its zero-padded 8 bytes is shifted back."""
    import cantools

    message = cantools.database.load_string(SHORT_DBC, database_format="dbc").messages[0]
    layout = layout_of(message, message.get_signal_by_name(signal_name))
    rng = np.random.default_rng(7)
    payloads = np.zeros((200, 8), dtype=np.uint8)
    payloads[:, :4] = rng.integers(0, 256, (200, 4), dtype=np.uint8)
    expected = [message.decode(bytes(row[:4]), decode_choices=False, scaling=False)[signal_name]
                for row in payloads]
    assert layout.extract_array(payloads).tolist() == expected
