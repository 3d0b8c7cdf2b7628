"""The batch estimate-frame encoder gives exactly the per-frame encoder's payloads and counter.

Checked on the default map, the example user car, and three generated user DBCs: an 8-byte
big-endian estimate frame without E2E (offsets, kNm and lb ft units, a torque without a DBC
range, no fault signal, spare signals), a 12-byte and a 16-byte CAN FD frame with E2E (fields
across the 64-bit word boundary in either byte order, a 56-bit field, the CRC mid-frame).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dls_can.signals.batch.encoder as batch_encoder
from dls_can.core.sample import Estimate
from dls_can.errors import EncodeError
from dls_can.signals.batch.encoder import BatchOutputEncoder
from dls_can.signals.output_encoder import OutputEncoder
from dls_can.signals.signal_map import SignalMap

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "configs"
_ESTIMATE_BLOCK = re.compile(r"BO_ 752 LoadEst_Out: 8 LOADEST\n(?: SG_ .*\n)+")

#: User estimate messages replacing LoadEst_Out in user_car.dbc: (message block, extra DBC lines,
#: config lines appended to user_car.toml).
USER_MESSAGES: dict[str, tuple[str, str, str]] = {
    "big_endian_no_e2e": (
        """BO_ 752 LoadEst_Out: 8 LOADEST
 SG_ LE_DriveLoad : 7|16@0- (0.05,-100) [-1500|1500] "Nm" TCM
 SG_ LE_AxleTorque : 23|20@0- (0.01,0) [0|0] "kNm" TCM
 SG_ LE_TurbTorque : 35|12@0+ (0.5,-1000) [-1000|1000] "lb ft" TCM
 SG_ LE_State : 55|2@0+ (1,0) [0|3] "" TCM
 SG_ LE_Spare : 53|4@0+ (1,0) [0|15] "" TCM
 SG_ LE_Reserved : 56|8@1+ (1,0) [0|255] "" TCM
""",
        'VAL_ 752 LE_Spare 15 "SNA" ;\nVAL_ 752 LE_TurbTorque 4095 "SNA" ;\n',
        "[messages.LoadEst_Out]\ne2e = false\n",
    ),
    "fd12_e2e_le_across_words": (
        """BO_ 752 LoadEst_Out: 12 LOADEST
 SG_ LE_AxleTorque : 7|16@0- (0.1,0) [-3276.7|3276.7] "Nm" TCM
 SG_ LE_TurbTorque : 19|12@0+ (0.25,-500) [-500|523.75] "Nm" TCM
 SG_ LE_State : 20|2@1+ (1,0) [0|3] "" TCM
 SG_ LE_Faults : 39|8@0+ (1,0) [0|255] "" TCM
 SG_ LE_Crc : 40|8@1+ (1,0) [0|255] "" TCM
 SG_ LE_Alive : 48|4@1+ (1,0) [0|15] "" TCM
 SG_ LE_DriveLoad : 52|24@1- (0.01,0) [-50000|50000] "Nm" TCM
 SG_ LE_Spare : 76|4@1+ (1,0) [0|15] "" TCM
 SG_ LE_Pad : 87|16@0- (1,0) [-32768|32767] "" TCM
""",
        'VAL_ 752 LE_Spare 15 "SNA" ;\nVAL_ 752 LE_Pad -1 "SNA" ;\n',
        "[messages.LoadEst_Out]\ne2e_data_id = 48879\n",
    ),
    "fd16_e2e_56bit_be_across_words": (
        """BO_ 752 LoadEst_Out: 16 LOADEST
 SG_ LE_DriveLoad : 0|16@1- (0.001,0) [0|0] "Nm" TCM
 SG_ LE_Crc : 16|8@1+ (1,0) [0|255] "" TCM
 SG_ LE_Alive : 24|4@1+ (1,0) [0|15] "" TCM
 SG_ LE_State : 28|2@1+ (1,0) [0|3] "" TCM
 SG_ LE_TurbTorque : 39|10@0- (0.5,-20) [-200|200] "lb ft" TCM
 SG_ LE_Faults : 48|8@1+ (1,0) [0|255] "" TCM
 SG_ LE_Spare : 60|4@1+ (1,0) [0|15] "" TCM
 SG_ LE_AxleTorque : 59|56@0- (1e-06,0) [0|0] "kNm" TCM
""",
        "",
        "",
    ),
}
MAP_NAMES = ("default", "user_car", *USER_MESSAGES)


def _user_map(directory: Path, name: str) -> SignalMap:
    block, values, config = USER_MESSAGES[name]
    text = (EXAMPLES / "user_car.dbc").read_text()
    text = _ESTIMATE_BLOCK.sub(block, text)
    text = re.sub(r'VAL_ 752 .*\n', "", text) + values
    (directory / "user_car.dbc").write_text(text)
    toml = (EXAMPLES / "user_car.toml").read_text()
    if name == "big_endian_no_e2e":
        toml = toml.replace('[outputs.estimator_faults]\nmessage = "LoadEst_Out"\n'
                            'signal = "LE_Faults"\n', "")
    (directory / "map.toml").write_text(toml + "\n" + config)
    return SignalMap.from_toml(directory / "map.toml")


@pytest.fixture(scope="module")
def signal_maps(tmp_path_factory: pytest.TempPathFactory) -> dict[str, SignalMap]:
    maps = {"default": SignalMap.default(),
            "user_car": SignalMap.from_toml(EXAMPLES / "user_car.toml")}
    for name in USER_MESSAGES:
        maps[name] = _user_map(tmp_path_factory.mktemp(name), name)
    return maps


def test_generated_maps_have_the_layouts_they_claim(signal_maps: dict[str, SignalMap]) -> None:
    big = OutputEncoder(signal_maps["big_endian_no_e2e"]).message_encoder
    assert big.e2e is None and all(big.layouts[s].big_endian for s in ("LE_DriveLoad",
                                                                      "LE_AxleTorque"))
    assert "estimator_faults" not in signal_maps["big_endian_no_e2e"].outputs
    fd12 = OutputEncoder(signal_maps["fd12_e2e_le_across_words"]).message_encoder
    load = fd12.layouts["LE_DriveLoad"]
    assert fd12.length == 12 and fd12.e2e is not None and fd12.e2e.data_id == 48879
    assert load.lsb < 64 < load.lsb + load.length and not load.big_endian
    fd16 = OutputEncoder(signal_maps["fd16_e2e_56bit_be_across_words"]).message_encoder
    axle = fd16.layouts["LE_AxleTorque"]
    assert fd16.length == 16 and axle.big_endian and axle.length == 56
    assert axle.lsb < 64 < axle.lsb + axle.length


def _per_frame(encoder: OutputEncoder, load: list[float], shaft: list[float],
               turbine: list[float], status: list[int], faults: list[int]) -> list[bytes]:
    return [encoder.encode(Estimate(0.0, tl, ts, tt, 0.0, 0.0, 0.0, st_, fr))[1]  # type: ignore[arg-type]
            for tl, ts, tt, st_, fr in zip(load, shaft, turbine, status, faults, strict=True)]


def _batch(encoder: BatchOutputEncoder, load: list[float], shaft: list[float],
           turbine: list[float], status: list[int], faults: list[int]) -> list[bytes]:
    return encoder.encode(np.array(load, dtype=np.float64), np.array(shaft, dtype=np.float64),
                          np.array(turbine, dtype=np.float64), np.array(status, dtype=np.int64),
                          np.array(faults, dtype=np.int64))


def _si_values(encoder: OutputEncoder, index: int) -> st.SearchStrategy[float]:
    """Floats that probe torque signal ``index``: anything, NaN/inf/huge, half-LSB boundaries
    (raw k + 0.5 in SI), the DBC range edges and their neighbours."""
    slot, _, scale, offset = encoder.torque_slots[index]
    _, _, _, _, dbc_scale, dbc_offset, low, high, raw_min, raw_max, _ = (
        encoder.message_encoder.plan[slot])

    def si(can: float) -> float:
        return can * scale + offset

    span = min(raw_max - raw_min, 1 << 20)
    half = st.integers(-span - 3, span + 3).map(lambda k: si((k + 0.5) * dbc_scale + dbc_offset))
    edges = [v for v in (low, high, raw_min * dbc_scale + dbc_offset,
                         raw_max * dbc_scale + dbc_offset) if math.isfinite(v)]
    near = [si(float(x)) for v in edges for x in (np.nextafter(v, -np.inf), v,
                                                   np.nextafter(v, np.inf))]
    special = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 0.0, 0.5, -0.5,
               1.5, -2.5, *near]
    return st.one_of(st.floats(), st.floats(-1e4, 1e4), half, st.sampled_from(special),
                     st.integers(-5000, 5000).map(lambda k: k + 0.5))


@pytest.mark.parametrize("map_name", MAP_NAMES)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_batch_equals_per_frame(signal_maps: dict[str, SignalMap], map_name: str,
                                data: st.DataObject) -> None:
    signal_map = signal_maps[map_name]
    reference = OutputEncoder(signal_map)
    wrapped = OutputEncoder(signal_map)
    count = data.draw(st.integers(0, 40), label="frames")
    load, shaft, turbine = (data.draw(st.lists(_si_values(reference, index), min_size=count,
                                               max_size=count), label=name)
                            for index, name in enumerate(("load", "shaft", "turbine")))
    status = data.draw(st.lists(st.integers(0, 3), min_size=count, max_size=count))
    faults = data.draw(st.lists(st.integers(0, 255), min_size=count, max_size=count))
    start = data.draw(st.integers(0, 40), label="start counter")
    reference.message_encoder.counter = start
    wrapped.message_encoder.counter = start
    expected = _per_frame(reference, load, shaft, turbine, status, faults)
    batch = BatchOutputEncoder(wrapped)
    assert _batch(batch, load, shaft, turbine, status, faults) == expected
    assert wrapped.message_encoder.counter == reference.message_encoder.counter


@pytest.mark.parametrize("map_name", MAP_NAMES)
def test_many_chunks_and_mixed_calls_share_the_counter(signal_maps: dict[str, SignalMap],
                                                       map_name: str) -> None:
    rng = np.random.default_rng(6)
    count = 2 * batch_encoder._CHUNK + 123 if map_name == "default" else 3_001
    load, shaft = rng.normal(0.0, 3000.0, (2, count))
    turbine = rng.uniform(-150.0, 150.0, count)
    load[::17] = np.nan
    status = rng.integers(0, 4, count)
    faults = rng.integers(0, 256, count)
    signal_map = signal_maps[map_name]
    reference = OutputEncoder(signal_map)
    mixed = OutputEncoder(signal_map)
    batch = BatchOutputEncoder(mixed)
    expected = _per_frame(reference, load.tolist(), shaft.tolist(), turbine.tolist(),
                          status.tolist(), faults.tolist())
    head = _per_frame(mixed, load[:5].tolist(), shaft[:5].tolist(), turbine[:5].tolist(),
                      status[:5].tolist(), faults[:5].tolist())
    body = batch.encode(load[5:-3], shaft[5:-3], turbine[5:-3], status[5:-3], faults[5:-3])
    tail = _per_frame(mixed, load[-3:].tolist(), shaft[-3:].tolist(), turbine[-3:].tolist(),
                      status[-3:].tolist(), faults[-3:].tolist())
    assert head + body + tail == expected
    assert mixed.message_encoder.counter == reference.message_encoder.counter


@pytest.mark.parametrize("map_name", MAP_NAMES)
def test_status_and_faults_beyond_their_fields_are_masked_alike(
        signal_maps: dict[str, SignalMap], map_name: str) -> None:
    status = [7, -1, 4, 2**40 + 1]
    faults = [-1, 256, 1000, -(2**40)]
    zeros = [0.0] * 4
    signal_map = signal_maps[map_name]
    expected = _per_frame(OutputEncoder(signal_map), zeros, zeros, zeros, status, faults)
    assert _batch(BatchOutputEncoder(OutputEncoder(signal_map)), zeros, zeros, zeros, status,
                  faults) == expected


@pytest.mark.parametrize("map_name", MAP_NAMES)
def test_no_frames(signal_maps: dict[str, SignalMap], map_name: str) -> None:
    encoder = OutputEncoder(signal_maps[map_name])
    encoder.message_encoder.counter = 9
    empty = np.zeros(0)
    assert BatchOutputEncoder(encoder).encode(empty, empty, empty, empty.astype(np.int64),
                                              empty.astype(np.int64)) == []
    assert encoder.message_encoder.counter == 9


@pytest.mark.parametrize("map_name", ["user_car", *USER_MESSAGES])
def test_cantools_reads_the_batch_frames(signal_maps: dict[str, SignalMap], map_name: str) -> None:
    signal_map = signal_maps[map_name]
    encoder = OutputEncoder(signal_map)
    load = np.array([-12.3, 0.0, 23.4])  # within every map's range
    shaft = np.array([-0.5, 2000.0, 1.0])
    turbine = np.array([-90.0, 88.5, 150.0])
    status = np.array([0, 1, 2])
    faults = np.array([0, 9, 255])
    frames = BatchOutputEncoder(encoder).encode(load, shaft, turbine, status, faults)
    outputs = signal_map.outputs
    for k, data in enumerate(frames):
        decoded: dict[str, Any] = dict(signal_map.database.decode_message(  # type: ignore[arg-type]
            encoder.frame_id, data, decode_choices=False))
        for name, values in (("load_torque", load), ("shaft_torque", shaft),
                             ("turbine_torque", turbine)):
            binding = outputs[name]
            si = binding.conversion.to_si(float(decoded[binding.signal]))
            assert si == pytest.approx(values[k], abs=abs(binding.layout.scale
                                                          * binding.conversion.scale))
        assert decoded[outputs["estimator_status"].signal] == status[k]
        if "estimator_faults" in outputs:
            assert decoded[outputs["estimator_faults"].signal] == faults[k]
        e2e = signal_map.output_message.e2e
        if e2e is not None:
            assert e2e.crc_ok(data) and e2e.counter_of(data) == k


def test_bad_inputs_are_named() -> None:
    batch = BatchOutputEncoder(OutputEncoder(SignalMap.default()))
    two = np.zeros(2)
    ints = np.zeros(2, dtype=np.int64)
    with pytest.raises(EncodeError, match='"shaft_torque" of length 2 .*but got 3'):
        batch.encode(two, np.zeros(3), two, ints, ints)
    with pytest.raises(EncodeError, match='"estimator_status" as a 1-D array of integers, but '
                                          "got a 1-D array of float64"):
        batch.encode(two, two, two, two, ints)
    with pytest.raises(EncodeError, match='"load_torque" as a 1-D array of numbers, but got a '
                                          "2-D"):
        batch.encode(np.zeros((2, 1)), two, two, ints, ints)


def test_infinite_torque_without_a_range_saturates_to_the_raw_limits(
        signal_maps: dict[str, SignalMap]) -> None:
    encoder = OutputEncoder(signal_maps["big_endian_no_e2e"])
    shaft = np.array([1.0, math.inf, -math.inf])
    ints = np.zeros(3, dtype=np.int64)
    batch = BatchOutputEncoder(encoder).encode(np.zeros(3), shaft, np.zeros(3), ints, ints)
    per_frame = [encoder.encode(Estimate(0.0, 0.0, v, 0.0, 0.0, 0.0, 0.0, 0, 0))[1]  # type: ignore[arg-type]
                 for v in shaft.tolist()]
    assert batch == per_frame
    layout = encoder.message_encoder.layouts["LE_AxleTorque"]
    database = signal_maps["big_endian_no_e2e"].database
    raws = [database.decode_message(encoder.frame_id, frame, scaling=False)["LE_AxleTorque"]
            for frame in batch]
    assert raws[1:] == [layout.raw_max, layout.raw_min]
