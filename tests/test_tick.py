"""The shared tick: encoded sensor frames in, a decodable DLS estimate frame out."""

from __future__ import annotations

import math
from pathlib import Path

import can
import cantools
import pytest

import dbc
from dls_can.core.parameters import load_parameters
from dls_can.core.sample import Sample
from dls_can.core.status import EstimatorStatus, FaultReason
from dls_can.estimation.estimator import Estimator
from dls_can.runtime.tick import EstimatorTick, TickResult
from dls_can.signals.output_encoder import MessageEncoder
from dls_can.signals.signal_map import SignalMap
from dls_can.torque.static_converter import StaticConverterModel

RPM = 2 * math.pi / 60


def _steady_frames(sm: SignalMap, t: float, encoders: dict[str, MessageEncoder]) -> list:
    """Sensor frames of a car cruising in 3rd gear at ~60 km/h (turbine = output speed)."""
    wheel_rpm = 60 / 3.6 / 0.287 / RPM
    output_rpm = wheel_rpm * 3.33
    frames = [
        ("TCU_Speeds", {"TCU_Gear": 3, "TCU_ShiftActive": 0, "TCU_EngineSpeed": 1900,
                        "TCU_TurbineSpeed": output_rpm, "TCU_OutputSpeed": output_rpm,
                        "TCU_Throttle": 20}),
        ("ABS_WheelSpeeds", {f"ABS_WheelSpeed{w}": wheel_rpm for w in ("FL", "FR", "RL", "RR")}),
    ]
    if round(t * 100) % 10 == 0:
        frames.append(("TCU_Temperatures", {"TCU_AtfTemperature": 80.0, "TCU_LinePressure": 6.5}))
    out = []
    for name, values in frames:
        enc = encoders.setdefault(name, MessageEncoder(sm.database, name))
        out.append(can.Message(timestamp=t, arbitration_id=enc.frame_id,
                               is_extended_id=False, data=enc.encode(values)))
    return out


def _run(ticks: int) -> tuple[EstimatorTick, list]:
    sm = SignalMap.default()
    params = load_parameters()
    tick = EstimatorTick(sm, Estimator(params, StaticConverterModel(params.converter)))
    encoders: dict[str, MessageEncoder] = {}
    results = []
    for k in range(ticks):
        now = 0.01 * k
        results.append(tick(_steady_frames(sm, now, encoders), now + 0.005))
    return tick, results


def test_steady_cruise_reaches_ok_and_the_frame_decodes_to_the_estimate() -> None:
    tick, results = _run(300)
    last = results[-1]
    assert last.estimate.status == EstimatorStatus.OK
    assert tick.ticks == 300
    decoded = tick.signal_map.database.decode_message(last.frame_id, last.payload)
    assert decoded["DLS_LoadTorque"] == round(last.estimate.load_torque, 1)
    assert decoded["DLS_Status"] in ("OK", EstimatorStatus.OK)
    # In steady state the observer's shaft torque carries the whole load.
    assert abs(last.estimate.load_torque - last.estimate.shaft_torque) < 5.0
    assert math.isfinite(last.estimate.load_torque)


def test_driver_faults_reach_the_status() -> None:
    tick, results = _run(300)
    result = tick.step(3.005, faults=FaultReason.DEADLINE_MISSED)
    assert result.estimate.faults & FaultReason.DEADLINE_MISSED
    assert result.estimate.status == EstimatorStatus.DEGRADED


def test_inputs_stopping_times_out_to_degraded() -> None:
    tick, results = _run(300)
    statuses = [tick([], 3.0 + 0.01 * k).estimate for k in range(1, 20)]
    assert statuses[-1].status in (EstimatorStatus.DEGRADED, EstimatorStatus.FAULT)
    assert statuses[-1].faults & FaultReason.INPUT_TIMEOUT


@pytest.mark.parametrize("adapt", [False, True])
def test_step_columns_is_step_sample_tick_by_tick(adapt: bool) -> None:
    from dls_can.replay.batch_path import step_columns
    from dls_can.runtime.tick_factory import with_adaptation
    from dls_can.signals.batch.sampler import SampleColumns
    from tests.helpers.closed_loops import varied_samples

    samples = varied_samples()
    driver = [int(FaultReason.DEADLINE_MISSED) if k % 97 == 0 else
              int(FaultReason.BUS_OFF) if 400 <= k < 420 else 0 for k in range(len(samples))]
    sm = SignalMap.default()
    params = with_adaptation(load_parameters(), adapt)
    one = EstimatorTick(sm, Estimator(params, StaticConverterModel(params.converter)))
    many = EstimatorTick(sm, Estimator(params, StaticConverterModel(params.converter)))
    adapted = []
    if adapt:  # the adaptation's values after each per-frame tick, as replay's columns
        assert one.estimator.adaptation is not None
        step_sample = one.step_sample

        def record(sample: Sample, *, faults: FaultReason) -> TickResult:
            result = step_sample(sample, faults=faults)
            adapted.append(list(one.estimator.adaptation.values()))
            return result

        one.step_sample = record  # type: ignore[method-assign]
    many.encoder.message_encoder.counter = one.encoder.message_encoder.counter = 7
    columns = SampleColumns(*([getattr(s, f) for s in samples] for f in (
        "t", "engine_speed", "turbine_speed", "output_speed", "wheel_speed", "atf_temperature",
        "gear", "shift_active", "throttle", "valid")), faults=[int(s.faults) for s in samples],
        **{f: [getattr(s, f) for s in samples] for f in (
            "longitudinal_acceleration", "brake_switch", "brake_pressure")})
    # (step_sample adds the driver's bits to each sample, so the columns are taken first)
    expected = [one.step_sample(s, faults=FaultReason(d)) for s, d in zip(samples, driver,
                                                                           strict=True)]
    half = len(samples) // 2  # two calls: the estimator state and alive counter carry on
    table_a, sent_a = step_columns(many, SampleColumns(*(c[:half] for c in _fields(columns))),
                                        driver[:half])
    table_b, sent_b = step_columns(many, SampleColumns(*(c[half:] for c in _fields(columns))),
                                        driver[half:])
    rows = [*table_a.tolist(), *table_b.tolist()]
    payloads = [bytes(p) for p in (*sent_a, *sent_b)]
    assert payloads == [r.payload for r in expected]
    assert rows == [[r.estimate.load_torque, r.estimate.shaft_torque, r.estimate.turbine_torque,
                     r.estimate.output_speed, r.estimate.wheel_speed, r.estimate.load_torque_std,
                     int(r.estimate.status), int(r.estimate.faults), *extra]
                    for r, extra in zip(expected, adapted or [[]] * len(expected), strict=True)]
    assert {int(r.estimate.status) for r in expected} == {s.value for s in EstimatorStatus}
    assert many.ticks == one.ticks == len(samples)
    assert many.encoder.message_encoder.counter == one.encoder.message_encoder.counter


def _fields(columns: object) -> list[list]:
    names = ("t", "engine_speed", "turbine_speed", "output_speed", "wheel_speed",
             "atf_temperature", "gear", "shift_active", "throttle", "valid", "faults",
             "longitudinal_acceleration", "brake_switch", "brake_pressure")
    return [getattr(columns, n) for n in names]


def test_adaptation_frame_every_100_ms_decodes_with_cantools() -> None:
    """DLS_Adaptation (0x2C1) every 10th tick when the stage runs; cantools as the oracle."""
    from dls_can.runtime.tick_factory import with_adaptation

    sm = SignalMap.default()
    params = with_adaptation(load_parameters(), True)
    tick = EstimatorTick(sm, Estimator(params, StaticConverterModel(params.converter)))
    encoders: dict[str, MessageEncoder] = {}
    results, grades = [], []
    for k in range(50):  # the grade changes every tick (it is read from the road load)
        results.append(tick(_steady_frames(sm, 0.01 * k, encoders), 0.01 * k + 0.005))
        assert tick.estimator.adaptation is not None
        grades.append(tick.estimator.adaptation.grade_pct)
    extra = [r.extra for r in results]
    assert [bool(e) for e in extra] == [k % 10 == 0 for k in range(50)]
    fid, payload, extended = extra[40][0]
    assert (fid, extended) == (0x2C1, False)
    db = cantools.database.load_file(str(Path(dbc.__file__).parent / "powertrain.dbc"))
    decoded = db.decode_message(fid, payload, decode_choices=False)
    a = tick.estimator.adaptation
    assert a is not None
    assert decoded["DLS_MassEstimate"] == pytest.approx(a.mass, abs=0.25)
    assert decoded["DLS_RoadGrade"] == pytest.approx(grades[40], abs=0.005)
    assert decoded["DLS_ConverterFactor"] == pytest.approx(1.0, abs=0.0005)
    assert decoded["DLS_AdaptationMode"] == 1 and decoded["DLS_Braking"] == 0
    assert decoded["DLS_Adaptation_Counter"] == 4  # the fifth frame
    messages = results[40].messages()
    assert [m.arbitration_id for m in messages] == [results[40].frame_id, 0x2C1]


def test_no_adaptation_frame_without_the_stage() -> None:
    tick, results = _run(30)
    assert tick.adaptation_frame is None and all(r.extra == () for r in results)
