"""The per-frame decoder: SI values, each malformed frame under its reason, timeouts, recovery."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dls_can.core.status import FaultReason
from dls_can.signals.input_decoder import REJECT_REASONS, InputDecoder
from dls_can.signals.signal_map import SignalMap
from tests.helpers.signal_frames import SPEEDS, TEMPS, WHEELS, PowertrainFrames

RPM = 2 * math.pi / 60


def _warm(decoder: InputDecoder, frames: PowertrainFrames, seconds: float = 0.5) -> float:
    last = 0.0
    for t, fid, data in frames.stream(seconds):
        assert decoder.feed(t, fid, data), (t, hex(fid), decoder.rejected)
        last = t
    return last


def _with_raw(frames: PowertrainFrames, message: str, signal: str, raw: int) -> bytes:
    """A TCU/ABS frame with one field forced to ``raw``, counter and CRC still right."""
    encoder = {"TCU_Speeds": frames.speeds, "ABS_WheelSpeeds": frames.wheels,
               "TCU_Temperatures": frames.temps}[message]
    values = {"TCU_Speeds": SPEEDS, "ABS_WheelSpeeds": WHEELS, "TCU_Temperatures": TEMPS}[message]
    counter = encoder.counter
    data = bytearray(encoder.encode(values))
    layout = encoder.layouts[signal]
    little, big = layout.insert(raw)
    word = int.from_bytes(data, "little") & ~(layout.mask << layout.lsb if not layout.big_endian
                                              else 0)
    if layout.big_endian:
        big_word = int.from_bytes(data, "big") & ~(layout.mask << layout.lsb)
        word = int.from_bytes((big_word | big).to_bytes(8, "big"), "little")
    data = bytearray((word | little).to_bytes(8, "little"))
    assert encoder.e2e is not None
    encoder.e2e.fill(data, counter)
    return bytes(data)


def test_values_arrive_in_si_and_sample_is_valid() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    last = _warm(decoder, frames)
    sample = decoder.sample(last + 0.005)
    assert sample.valid and sample.faults == FaultReason.NONE
    assert sample.engine_speed == pytest.approx(2100 * RPM)
    assert sample.turbine_speed == pytest.approx(1900.5 * RPM)
    assert sample.output_speed == pytest.approx(1211.5 * RPM)
    assert sample.wheel_speed == pytest.approx((363.75 + 364.0) / 2 * RPM)
    assert sample.atf_temperature == pytest.approx(72.5)
    assert sample.gear == 2 and sample.shift_active is False
    assert sample.throttle == pytest.approx(35.0)
    assert decoder.rejected == {} and decoder.accepted == decoder.frames


def test_rear_axle_averages_rear_wheels(tmp_path) -> None:  # type: ignore[no-untyped-def]
    config = tmp_path / "rear.toml"
    config.write_text('[vehicle]\ndriven_axle = "rear"\n')
    signal_map = SignalMap.from_toml(config)
    decoder = InputDecoder(signal_map)
    last = _warm(decoder, PowertrainFrames(signal_map))
    assert decoder.sample(last).wheel_speed == pytest.approx((363.5 + 363.25) / 2 * RPM)


@pytest.mark.parametrize(("gear_raw", "gear"), [(0, 0), (1, 1), (4, 4), (5, 0), (6, -1)])
def test_gear_mapping(gear_raw: int, gear: int) -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    decoder.feed(0.0, 0x1A0, frames.speeds.encode({**SPEEDS, "TCU_Gear": gear_raw}))
    assert decoder.values["gear"] == gear


def _malformed(reason: str, frames: PowertrainFrames) -> list[tuple[int, bytes, dict[str, Any]]]:
    good = frames.speeds.encode(SPEEDS)
    if reason == "error_frame":
        return [(0x1A0, good, {"is_error_frame": True})]
    if reason == "remote_frame":
        return [(0x1A0, b"", {"is_remote_frame": True})]
    if reason == "bad_timestamp":
        return [(0x1A0, good, {"timestamp": math.nan})]
    if reason == "unknown_id":
        return [(0x123, good, {})]
    if reason == "dlc":
        return [(0x1A0, good[:7], {})]
    if reason == "crc":
        return [(0x1A0, bytes([good[0] ^ 0x01]) + good[1:], {})]
    if reason == "counter_stale":
        return [(0x1A0, good, {}), (0x1A0, good, {})]
    if reason == "counter":
        later = frames.speeds.encode(SPEEDS, counter=(frames.speeds.counter + 5) % 16)
        return [(0x1A0, good, {}), (0x1A0, later, {})]
    if reason == "not_available":
        return [(0x1A0, frames.speeds.encode({**SPEEDS, "TCU_EngineSpeed": None}), {})]
    if reason == "range":
        return [(0x3A0, _with_raw(frames, "TCU_Temperatures", "TCU_AtfTemperature", 2040), {})]
    raise AssertionError(reason)


@pytest.mark.parametrize("reason", REJECT_REASONS)
def test_each_malformed_frame_is_counted_under_its_reason(reason: str) -> None:
    decoder = InputDecoder(SignalMap.default())
    cases = _malformed(reason, PowertrainFrames())
    verdicts = [decoder.feed(flags.pop("timestamp", 0.01 * k), fid, data, **flags)
                for k, (fid, data, flags) in enumerate(cases)]
    assert verdicts[-1] is False
    assert decoder.rejected == {reason: 1}


@pytest.mark.parametrize("stamp", [math.nan, math.inf, -math.inf])
def test_non_finite_timestamps_are_rejected_without_touching_health(stamp: float) -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    assert decoder.feed(stamp, 0x1A0, frames.speeds.encode(SPEEDS)) is False
    assert decoder.rejected == {"bad_timestamp": 1}
    assert decoder.message_states()["TCU_Speeds"].accepted == 0


def test_a_29_bit_frame_is_not_the_11_bit_message_of_the_same_number() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    good = frames.speeds.encode(SPEEDS)
    assert decoder.feed(0.0, 0x1A0, good, is_extended_id=True) is False
    assert decoder.rejected == {"unknown_id": 1}
    assert math.isnan(decoder.values["engine_speed"])
    assert decoder.feed(0.01, 0x1A0, good, is_extended_id=False) is True


def test_out_of_range_and_sna_raw_on_signed_big_endian_signal() -> None:
    frames = PowertrainFrames()
    decoder = InputDecoder(SignalMap.default())
    assert decoder.feed(0.0, 0x3A0, _with_raw(frames, "TCU_Temperatures",
                                               "TCU_AtfTemperature", -2048)) is False
    assert decoder.feed(0.1, 0x3A0, _with_raw(frames, "TCU_Temperatures",
                                               "TCU_AtfTemperature", -401)) is False
    assert decoder.feed(0.2, 0x3A0, _with_raw(frames, "TCU_Temperatures",
                                               "TCU_AtfTemperature", -400)) is True
    assert decoder.rejected == {"not_available": 1, "range": 1}
    assert decoder.values["atf_temperature"] == pytest.approx(-40.0)


def test_optional_signal_not_available_keeps_frame() -> None:
    frames = PowertrainFrames()
    decoder = InputDecoder(SignalMap.default())
    assert decoder.feed(0.0, 0x1A0, frames.speeds.encode({**SPEEDS, "TCU_Throttle": None}))
    assert math.isnan(decoder.values["throttle"])
    assert decoder.values["engine_speed"] == pytest.approx(2100 * RPM)


def test_counter_wrap_is_accepted() -> None:
    frames = PowertrainFrames()
    decoder = InputDecoder(SignalMap.default())
    verdicts = [decoder.feed(0.01 * k, 0x1A0, frames.speeds.encode(SPEEDS)) for k in range(40)]
    assert all(verdicts) and frames.speeds.counter == 40 % 16


def test_lost_frames_within_max_skips_are_tolerated() -> None:
    frames = PowertrainFrames()
    decoder = InputDecoder(SignalMap.default())  # max_counter_skips = 2
    sent = [frames.speeds.encode(SPEEDS) for _ in range(8)]
    assert decoder.feed(0.00, 0x1A0, sent[0])
    assert decoder.feed(0.03, 0x1A0, sent[3])  # two lost
    assert not decoder.feed(0.04, 0x1A0, sent[7])  # three skipped within the timeout: a jump
    assert decoder.feed(0.05, 0x1A0, frames.speeds.encode(SPEEDS))  # resynchronised
    assert decoder.rejected == {"counter": 1}


def test_counter_reference_resets_after_a_timeout() -> None:
    frames = PowertrainFrames()
    decoder = InputDecoder(SignalMap.default())
    sent = [frames.speeds.encode(SPEEDS) for _ in range(8)]
    assert decoder.feed(0.00, 0x1A0, sent[0])
    assert decoder.feed(0.04, 0x1A0, sent[4])  # 40 ms gap > 30 ms timeout: fresh start


def test_startup_needs_recovery_frames_of_every_required_message() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    valid_from = None
    for t, fid, data in frames.stream(0.4):
        decoder.feed(t, fid, data)
        if valid_from is None and decoder.sample(t).valid:
            valid_from = t
    # TCU_Temperatures (100 ms) arrives at 0.002, 0.102, 0.202: valid on the third frame.
    assert valid_from == pytest.approx(0.202)


def test_timeout_after_k_cycles_then_recovery_after_n_frames() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    wheel_valid: dict[float, bool] = {}
    faults: dict[float, FaultReason] = {}
    for t, fid, data in frames.stream(1.5):
        if fid == 0x1B0 and 1.0 <= t < 1.2:
            continue  # ABS silent; its last frame before the gap is at 0.991 s
        decoder.feed(t, fid, data)
        key = round(t, 3)
        wheel_valid[key] = decoder.input_valid("wheel_speed_fl", t)
        faults[key] = decoder.sample(t).faults
    assert wheel_valid[1.02]  # 29 ms since the last frame: within 3 x 10 ms
    assert not wheel_valid[1.03]
    assert faults[1.1] == FaultReason.INPUT_TIMEOUT
    assert decoder.message_states()["TCU_Speeds"].valid
    # frames again from 1.201: valid on the third consecutive good one
    assert [wheel_valid[1.201], wheel_valid[1.211], wheel_valid[1.221]] == [False, False, True]
    assert decoder.rejected == {}  # the counter jump across the gap is not an error


def test_timeout_of_a_slow_message_uses_its_own_cycle_time() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    _warm(decoder, frames, 1.0)
    last_temp = 0.902
    assert decoder.input_valid("atf_temperature", last_temp + 0.29)
    assert not decoder.input_valid("atf_temperature", last_temp + 0.31)


def test_repeated_crc_errors_invalidate_with_e2e_fault() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    last = _warm(decoder, frames)
    bad = bytearray(frames.speeds.encode(SPEEDS))
    bad[3] ^= 0x40
    decoder.feed(last + 0.004, 0x1A0, bytes(bad))
    assert decoder.sample(last + 0.004).valid  # one bad frame is within the error budget
    decoder.feed(last + 0.008, 0x1A0, bytes(bad))
    decoder.feed(last + 0.012, 0x1A0, bytes(bad))
    sample = decoder.sample(last + 0.012)
    assert not sample.valid and sample.faults == FaultReason.E2E_ERROR
    assert decoder.message_states()["TCU_Speeds"].last_reject_reason == "crc"


def test_persistent_sna_invalidates_with_signal_fault() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    last = _warm(decoder, frames)
    for k in range(3):
        decoder.feed(last + 0.004 * (k + 1), 0x1B0,
                     frames.wheels.encode({**WHEELS, "ABS_WheelSpeedFL": None}))
    sample = decoder.sample(last + 0.012)
    assert sample.faults == FaultReason.SIGNAL_INVALID and decoder.rejected == {
        "not_available": 3}


def test_message_states_report_counts() -> None:
    decoder = InputDecoder(SignalMap.default())
    _warm(decoder, PowertrainFrames(), 0.1)
    states = decoder.message_states()
    assert states["TCU_Speeds"].accepted == 10 and states["TCU_Temperatures"].accepted == 1
    assert states["TCU_Speeds"].valid and not states["TCU_Temperatures"].valid


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0x1A0, 0x1B0, 0x3A0, 0x2C0, 0x7FF]),
                          st.binary(max_size=9), st.booleans(), st.booleans()), max_size=30))
def test_garbage_never_raises(frames: list[tuple[int, bytes, bool, bool]]) -> None:
    decoder = InputDecoder(SignalMap.default())
    for k, (fid, data, error, remote) in enumerate(frames):
        decoder.feed(0.01 * k, fid, data, is_error_frame=error and remote,
                     is_remote_frame=remote and not error)
    assert decoder.frames == len(frames)
    decoder.sample(1.0)


def test_recovery_after_e2e_invalidation_needs_n_good_frames() -> None:
    decoder = InputDecoder(SignalMap.default())
    frames = PowertrainFrames()
    last = _warm(decoder, frames)
    bad = bytes([frames.speeds.encode(SPEEDS)[0] ^ 0xFF]) + bytes(7)
    for k in range(3):
        decoder.feed(last + 0.002 * (k + 1), 0x1A0, bad)
    assert not decoder.input_valid("output_speed", last + 0.006)
    verdicts = []
    for k in range(3):
        t = last + 0.007 + 0.002 * k
        assert decoder.feed(t, 0x1A0, frames.speeds.encode(SPEEDS))
        verdicts.append(decoder.input_valid("output_speed", t))
    assert verdicts == [False, False, True]


def test_config_gear_values_and_e2e_override(tmp_path) -> None:  # type: ignore[no-untyped-def]
    config = tmp_path / "gears.toml"
    config.write_text('[inputs.gear]\nmessage = "TCU_Speeds"\nsignal = "TCU_Gear"\n'
                      'gear_values = { "0" = 0, "1" = 1, "2" = 2, "3" = 3, "5" = 0, "6" = -1 }\n'
                      '[messages.TCU_Temperatures]\ne2e = false\n')
    signal_map = SignalMap.from_toml(config)
    assert signal_map.input_messages[0x3A0].e2e is None
    decoder = InputDecoder(signal_map)
    frames = PowertrainFrames()
    assert decoder.feed(0.0, 0x1A0, frames.speeds.encode({**SPEEDS, "TCU_Gear": 3}))
    assert decoder.values["gear"] == 3
    assert not decoder.feed(0.01, 0x1A0, frames.speeds.encode({**SPEEDS, "TCU_Gear": 4}))
    assert decoder.rejected == {"range": 1}  # raw 4 is not in the configured gear map
    assert decoder.feed(0.1, 0x3A0, bytes(8))  # no CRC checked: an all-zero frame is fine
    assert decoder.values["atf_temperature"] == 0.0
