"""Shift schedule with hysteresis, clutch torque (eq. 9) and pressure profiles."""

from __future__ import annotations

import pytest

from virtual_bench.plant.parameters import ShiftScheduleParameters, TransmissionParameters
from virtual_bench.plant.transmission import (
    MPS_PER_MPH,
    Shift,
    ShiftSchedule,
    clutch_torque,
    line_pressure,
    shift_pressure,
)


@pytest.fixture
def schedule() -> ShiftSchedule:
    return ShiftSchedule(ShiftScheduleParameters())


@pytest.mark.parametrize("throttle", [0.0, 20.0, 45.0, 80.0, 100.0])
def test_downshift_lines_below_upshift_lines(schedule: ShiftSchedule, throttle: float) -> None:
    for gear in (2, 3, 4):
        assert schedule.downshift_speed(gear, throttle) < schedule.upshift_speed(gear - 1, throttle)


def test_schedule_targets_and_hysteresis(schedule: ShiftSchedule) -> None:
    assert schedule.upshift_speed(1, 0.0) == pytest.approx(10 * MPS_PER_MPH)
    assert schedule.target(1, 11 * MPS_PER_MPH, 0.0) == 2
    # Between the 2-1 and the 1-2 line the gear holds either way.
    assert schedule.target(2, 7 * MPS_PER_MPH, 0.0) == 2
    assert schedule.target(1, 7 * MPS_PER_MPH, 0.0) == 1
    assert schedule.target(2, 4 * MPS_PER_MPH, 0.0) == 1
    assert schedule.initial_gear(60 / 3.6, 15.0) == 3


def test_clutch_torque_eq9() -> None:
    p = TransmissionParameters()
    t = clutch_torque(5e5, 50.0, 1.0, p)
    assert t == pytest.approx(4e-3 * (0.12 + 2e-4 * 50.0) * 5e5)
    assert clutch_torque(5e5, -50.0, -1.0, p) == pytest.approx(-t)


def test_pressure_profiles() -> None:
    p = TransmissionParameters()
    p_line = line_pressure(25.0, p)
    assert p_line == pytest.approx(6.5e5)
    up = Shift(1, 2, 10.0, p)
    assert up.oncoming_pressure(10.05, p_line) == 0.0  # filling
    assert up.oncoming_pressure(10.1 + 0.25, p_line) == pytest.approx(0.5 * p_line)
    assert up.oncoming_pressure(12.0, p_line) == p_line
    down = Shift(3, 2, 10.0, p)
    assert down.oncoming_pressure(10.5, p_line) == 0.0  # waits for the off-going release
    assert down.offgoing_pressure(10.15, p_line) == pytest.approx(0.5 * p_line)
    assert down.offgoing_pressure(10.5, p_line) == 0.0


def test_shift_pressure_rises_with_throttle() -> None:
    p = TransmissionParameters()
    assert shift_pressure(0.0, 6e5, p) == pytest.approx(0.3 * 6e5)
    assert shift_pressure(100.0, 6e5, p) == pytest.approx(6e5)
    assert shift_pressure(50.0, 6e5, p) == pytest.approx(0.65 * 6e5)
