"""Four-speed automatic: shift schedule, clutch torque (eq. 9), pressure profiles, shift phases.

The two-state model (paper eqs. 4-8) is integrated by the simulator; this module holds what
decides and shapes a shift:

- :class:`ShiftSchedule`: up- and downshift lines in mph against throttle (sldemo_autotrans); the
  downshift lines lie below the upshift lines, which is the hysteresis, and a shift is only
  started ``min_time_between_shifts`` after the last one ended.
- :func:`clutch_torque`: eq. 9, ``T_c = A_c (mu_s + mu_d |slip|) P_c sgn(slip)``.
- :class:`Shift`: one shift in progress. Upshift a -> b: the oncoming clutch fills
  (``fill_time``, no torque), then its pressure ramps over ``ramp_time`` to the shift pressure
  (a throttle-dependent share of line pressure, :func:`shift_pressure`);
  while the off-going element still holds (w_t = w_cr / R_a) this is the *torque phase*; when the
  torque it carries falls to zero it releases (one-way-clutch behaviour, i.e. ideal
  clutch-to-clutch timing) and the *inertia phase* starts, in which the oncoming clutch slips the
  turbine down to the new gear's speed and locks when its slip crosses zero. Downshift a -> b:
  the off-going clutch's pressure ramps down over ``release_time`` while the oncoming one fills
  and ramps; the off-going clutch slips once the torque it must carry exceeds its capacity, the
  turbine flares up to the lower gear's speed (inertia phase) and the oncoming clutch locks at
  zero slip.
"""

from __future__ import annotations

import bisect
import enum
from dataclasses import dataclass

from virtual_bench.plant.parameters import ShiftScheduleParameters, TransmissionParameters

MPS_PER_MPH = 0.44704
PA_PER_BAR = 1e5


class ShiftPhase(enum.IntEnum):
    """Where the transmission is: locked in a gear, or in a shift's torque or inertia phase."""

    LOCKED = 0
    TORQUE = 1
    INERTIA = 2


def clutch_torque(
    pressure: float, slip: float, sign: float, params: TransmissionParameters
) -> float:
    """Eq. 9: clutch torque [N m] at pressure [Pa] and slip [rad/s]; ``sign`` is sgn(slip).

    The sign is passed separately so a caller can hold it through a zero crossing of the slip
    within one step (the lock-up is detected after the step).
    """
    mu = params.clutch_mu_static + params.clutch_mu_slip * abs(slip)
    return params.clutch_area_radius * mu * pressure * sign


def _interp(x: float, xs: tuple[float, ...], ys: tuple[float, ...]) -> float:
    """Piecewise-linear interpolation, clamped at the ends."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, x) - 1
    f = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + (ys[i + 1] - ys[i]) * f


class ShiftSchedule:
    """Which gear the controller wants, from vehicle speed and throttle, with hysteresis."""

    def __init__(self, params: ShiftScheduleParameters, gears: int = 4) -> None:
        """Convert the mph shift lines to m/s."""
        self.params = params
        self.gears = gears
        p = params
        self._up = [
            tuple(v * MPS_PER_MPH for v in line) for line in (p.up_12_mph, p.up_23_mph, p.up_34_mph)
        ]
        self._down = [
            tuple(v * MPS_PER_MPH for v in line)
            for line in (p.down_21_mph, p.down_32_mph, p.down_43_mph)
        ]

    def upshift_speed(self, gear: int, throttle: float) -> float:
        """Vehicle speed [m/s] above which gear -> gear + 1 is commanded."""
        return _interp(throttle, self.params.up_throttle, self._up[gear - 1])

    def downshift_speed(self, gear: int, throttle: float) -> float:
        """Vehicle speed [m/s] below which gear -> gear - 1 is commanded."""
        return _interp(throttle, self.params.down_throttle, self._down[gear - 2])

    def target(self, gear: int, speed: float, throttle: float) -> int:
        """The gear to shift to from ``gear`` (one step at a time), or ``gear`` to stay."""
        if gear < self.gears and speed > self.upshift_speed(gear, throttle):
            return gear + 1
        if gear > 1 and speed < self.downshift_speed(gear, throttle):
            return gear - 1
        return gear

    def initial_gear(self, speed: float, throttle: float) -> int:
        """A gear consistent with the schedule at a speed: between its down and up lines."""
        gear = 1
        while gear < self.gears and speed > self.upshift_speed(gear, throttle):
            gear += 1
        return gear


def line_pressure(throttle: float, params: TransmissionParameters) -> float:
    """Regulated line pressure [Pa]: base plus a throttle-proportional rise."""
    return (
        params.line_pressure_base_bar + params.line_pressure_gain_bar * throttle / 100.0
    ) * PA_PER_BAR


def shift_pressure(throttle: float, p_line: float, params: TransmissionParameters) -> float:
    """Oncoming clutch target pressure [Pa]: a throttle-dependent share of line pressure."""
    base = params.shift_pressure_base_fraction
    share = base + (1.0 - base) * min(max(throttle, 0.0), 100.0) / 100.0
    return p_line * share


@dataclass
class Shift:
    """One shift in progress: gears, start time, phase and the clutch pressure profiles."""

    from_gear: int
    to_gear: int
    start: float
    params: TransmissionParameters
    phase: ShiftPhase = ShiftPhase.TORQUE
    #: sgn of the off-going clutch's slip once it slips (downshifts).
    offgoing_sign: float = 1.0
    #: sgn of the oncoming clutch's slip when the inertia phase began.
    oncoming_sign: float = 1.0
    #: When the oncoming clutch starts to fill: at the start of an upshift, at the off-going
    #: clutch's release in a downshift (None until then).
    oncoming_start: float | None = None

    def __post_init__(self) -> None:
        """Upshifts fill the oncoming clutch at once."""
        if self.upshift:
            self.oncoming_start = self.start

    @property
    def upshift(self) -> bool:
        """True for an upshift (to a higher gear, a smaller ratio)."""
        return self.to_gear > self.from_gear

    def oncoming_pressure(self, t: float, p_target: float) -> float:
        """Oncoming clutch pressure [Pa]: zero while filling, then a ramp to ``p_target``."""
        if self.oncoming_start is None:
            return 0.0
        x = (t - self.oncoming_start - self.params.fill_time) / self.params.ramp_time
        if x <= 0.0:
            return 0.0
        return p_target if x >= 1.0 else p_target * x

    def offgoing_pressure(self, t: float, p_line: float) -> float:
        """Off-going clutch pressure [Pa] in a downshift: a ramp from line pressure to zero."""
        if self.upshift:
            return 0.0
        x = (t - self.start) / self.params.release_time
        if x >= 1.0:
            return 0.0
        return p_line if x <= 0.0 else p_line * (1.0 - x)
