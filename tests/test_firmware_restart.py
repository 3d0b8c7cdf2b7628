"""The observer's restart after a stop (``[observer] restart_after_stop``) in the fixed-point port.

The oracle is the float estimator (dls_can.estimation.estimator, docs/estimator.md "Stops and
launches") fed the same frames with the same table: both must restart on the same ticks, the
fixed frame's T_L stay within the project's 1 N m of the float's (the mutation "no restart in
the fixed model" costs far more); the carrier equation's integer row is checked against the
closed form; the C (host gcc with sanitizers) reproduces the Python twin byte for byte on the
scripted drive, which starts below min_speed and launches, and on the bench's launch.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dls_can.estimation.estimator import Estimator
from dls_can.runtime.tick import EstimatorTick
from dls_can.signals.signal_map import SignalMap
from dls_can.torque.table_model import TableTorqueModel
from firmware_model.c_codegen import write_c
from firmware_model.fixed_design import build_design, firmware_parameters
from firmware_model.fixed_estimator import FixedEstimator
from firmware_model.fixed_tick import FixedPointTick
from tests.helpers.firmware_support import (
    build_harness,
    converter_lut,
    drive_frames,
    gcc,
    run_harness,
)

#: The firmware's parameters with the restart on (the shipped default is still off:
#: docs/fixed-point.md, "What is ported").
PARAMS = dataclasses.replace(firmware_parameters(), observer=dataclasses.replace(
    firmware_parameters().observer, restart_after_stop=True))
LUT = converter_lut()
#: The scripted drive up to after its launch (wheel speed above min_speed at ~1.4 s).
LAUNCH_S = 4.0


def _restarts(obj: object, ticks: list[int], now: list[int]) -> None:
    """Record the tick index of every call of the fixed model's ``_restart_from_stop``."""
    inner = obj._restart_from_stop  # type: ignore[attr-defined]

    def watched(*args: object) -> None:
        ticks.append(now[0])
        inner(*args)

    obj._restart_from_stop = watched  # type: ignore[attr-defined]


def _side_by_side(frames_of, params=PARAMS):  # type: ignore[no-untyped-def]
    """(|T_L fixed frame - T_L float frame| per tick, fixed restarts, float restarts, tick)."""
    sm = SignalMap.default()
    fixed = FixedPointTick(sm, params, LUT, record=True)
    float_ = EstimatorTick(sm, Estimator(params, TableTorqueModel(LUT)))
    message = sm.database.get_message_by_name("DLS_Estimate")
    now = [0]
    fx: list[int] = []
    fl: list[int] = []
    _restarts(fixed.model, fx, now)
    estimator = float_.estimator  # (compiled: its methods cannot be wrapped; it counts them)
    diff = []
    for t, frames in frames_of:
        a = fixed(frames, t)
        before = estimator.restarts_after_stop
        b = float_(frames, t)
        fl += [now[0]] * (estimator.restarts_after_stop - before)
        diff.append(abs(a.estimate.load_torque
                        - message.decode(b.payload)["DLS_LoadTorque"]))
        now[0] += 1
    return np.asarray(diff), fx, fl, fixed


def test_the_restart_is_ported_not_refused() -> None:
    """restart_after_stop = true builds (before: refused by check_ported); off, no constants."""
    assert build_design(SignalMap.default(), PARAMS, LUT).restart is not None
    off = dataclasses.replace(PARAMS, observer=dataclasses.replace(
        PARAMS.observer, restart_after_stop=False))
    assert build_design(SignalMap.default(), off, LUT).restart is None


def test_the_carrier_equation_row_is_the_closed_form() -> None:
    """T_s = (T_t / R_i - I_cr,i w_cr') / R_d from the integer row, within its rounding."""
    d = build_design(SignalMap.default(), PARAMS, LUT)
    f = d.formats
    line = PARAMS.driveline
    rng = np.random.default_rng(0)
    for gear, row in d.restart.shaft.items():  # type: ignore[union-attr]
        ratio, final = line.gears[gear].speed_ratio, line.final_drive_speed_ratio
        inertia = line.carrier_inertia_in_gear(gear)
        for tt, acc in zip(rng.uniform(-400, 600, 50), rng.uniform(-300, 300, 50), strict=True):
            q_tt, q_acc = f.torque.quantise(tt), f.acceleration.quantise(acc)
            exact = (q_tt / f.torque.one / ratio - inertia * q_acc / f.acceleration.one) / final
            assert row.apply((q_tt, q_acc)) / f.torque.one == pytest.approx(
                exact, abs=2.0 / f.torque.one)
    assert d.restart.flat_load == f.torque.quantise(  # type: ignore[union-attr]
        PARAMS.vehicle.mass * 9.80665 * PARAMS.vehicle.tire_radius
        * PARAMS.adaptation.rolling_resistance)


def test_on_the_scripted_launch_both_restart_on_the_same_tick_and_agree() -> None:
    """The drive starts at 2 rad/s of wheel speed (below min_speed) and launches: one restart in
    each, on the same tick, and T_L within 1 N m of the float's on every tick."""
    diff, fx, fl, _ = _side_by_side(drive_frames(LAUNCH_S))
    assert fx == fl and len(fx) >= 1
    assert diff.max() <= 1.0, f"max |T_L fixed - float| = {diff.max():.3f} N m"


def test_without_the_fixed_restart_the_float_one_is_not_matched(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The mutation the test above guards against: the fixed model skipping its restart (as it
    did before the port) while the float restarts: T_L differs by far more than 1 N m."""
    monkeypatch.setattr(FixedEstimator, "_restart_from_stop", lambda self, *args: None)
    diff, _, fl, _ = _side_by_side(drive_frames(LAUNCH_S))
    assert len(fl) >= 1 and diff.max() > 5.0


def _c_against_python(params, work: Path) -> tuple[str, int]:  # type: ignore[no-untyped-def]
    """(the C harness's outputs, restarts) on the launch, checked equal to the Python twin's."""
    _, fx, _, fixed = _side_by_side(drive_frames(LAUNCH_S), params)
    write_c(fixed.design, work)
    inputs, outputs = fixed.dump_vectors(work / "vectors")
    c = run_harness(build_harness(work), inputs, work / "c.csv")
    assert c == outputs.read_text("ascii")
    return c, len(fx)


@pytest.mark.skipif(gcc() is None, reason="gcc is not installed")
def test_the_c_restarts_as_the_python_twin(tmp_path: Path) -> None:
    """Byte-identical outputs of the C harness on the scripted drive with its launch."""
    _, restarts = _c_against_python(PARAMS, tmp_path)
    assert restarts >= 1


@pytest.mark.slow
@pytest.mark.skipif(gcc() is None, reason="gcc is not installed")
def test_the_c_without_the_restart_is_the_python_twin_too(tmp_path: Path) -> None:
    """restart_after_stop = false: the C's RESTART_AFTER_STOP 0 branch, byte-identical to the
    Python model without the restart, and other outputs than with it."""
    off = dataclasses.replace(PARAMS, observer=dataclasses.replace(
        PARAMS.observer, restart_after_stop=False))
    c_off, restarts = _c_against_python(off, tmp_path / "off")
    assert restarts == 0
    assert c_off != _c_against_python(PARAMS, tmp_path / "on")[0]
