"""Regenerate the small recorded logs in ``tests/data``: ``python -m tests.helpers.make_logs``.

One second of powertrain input frames at their cycle times, plus one of each damaged kind the
decoder must reject (bad CRC, replayed frame, short DLC, unknown ID). Written with python-can's
own writers so the files are what a real logger produces.
"""

from __future__ import annotations

from pathlib import Path

import can

from tests.helpers.signal_frames import PowertrainFrames

#: The folder the logs are written to (and read from by the tests).
DATA = Path(__file__).resolve().parent.parent / "data"

#: Expected stats of every log written here (checked by tests/test_cli_signals_decode.py).
EXPECTED = {"frames": 214, "accepted": 210, "rejected": {"crc": 1, "counter_stale": 1, "dlc": 1,
                                                         "unknown_id": 1}}


def messages(start: float = 1_700_000_000.0) -> list[can.Message]:
    """The frames of the sample log, in time order."""
    frames = PowertrainFrames()
    out = [can.Message(timestamp=start + t, arbitration_id=fid, data=data, is_extended_id=False,
                       channel=0) for t, fid, data in frames.stream(1.0)]
    bad_crc = bytearray(out[50].data)
    bad_crc[0] ^= 0xFF
    extra = [
        can.Message(timestamp=out[50].timestamp + 0.0005, arbitration_id=0x1A0,
                    data=bytes(bad_crc), is_extended_id=False, channel=0),
        can.Message(timestamp=out[80].timestamp + 0.0005, arbitration_id=out[80].arbitration_id,
                    data=out[80].data, is_extended_id=False, channel=0),
        can.Message(timestamp=out[120].timestamp + 0.0005, arbitration_id=0x1B0,
                    data=out[121].data[:5], is_extended_id=False, channel=0),
        can.Message(timestamp=out[150].timestamp + 0.0005, arbitration_id=0x555,
                    data=b"\x01\x02", is_extended_id=False, channel=0),
    ]
    return sorted(out + extra, key=lambda m: m.timestamp)


def write(path: Path) -> None:
    """Write the sample log in the format ``path``'s suffix names."""
    with can.Logger(str(path)) as logger:
        for message in messages():
            logger.on_message_received(message)


if __name__ == "__main__":
    for name in ("powertrain_1s.blf", "powertrain_1s.asc", "powertrain_1s.log"):
        write(DATA / name)
        print("wrote", DATA / name)
