"""The brake torque from the brake pressure, with its gain learned from the brakes themselves.

A brake is a load at the wheel that the observer cannot tell from the road. With the brake
pressure on the bus (ESC_Motion's master-cylinder pressure) the brake torque is nearly known:
``T_b = g p``, g [N m/bar] the brakes' gain at the wheels. The estimator then treats it as a
known input (docs/adaptation.md, "Brakes"):

* each tick the observer's T_L state moves by ``g_hat (p_k - p_k-1)`` before its update (the
  brake's change enters at once instead of through the observer's lag), and the reported T_L is
  the state less ``g_hat p_k``: the road load, which keeps being tracked through the brake (the
  grade changes under long brakes: the real trip's 14 s brake at 257-271 s goes from -2.7 % to
  +1.4 %), so no hold is needed;
* only the gain error ``(g - g_hat) p`` reaches the observer, through its lag.

Why learn g: it is the pads' friction coefficient times geometry, and the friction coefficient
moves by +-25 % with temperature, wear and water; a fixed gain 20 % off left 0.22-0.26 s of
recovery after each release on the bench and the same error in T_L through the brake. g is
identifiable from the brakes themselves: the observer is linear, so with a gain error the
observer's T_L state is ``road + g_hat (p - p~) + g p~``, where ``p~`` is the pressure passed
through the observer's own answer to a load step (``1 - F[j][3]`` of
:func:`~dls_can.estimation.load_step.step_signatures`, per gear). So
``y = T_L,state - g_hat (p - p~) - r_t C_a V|V|`` is ``road + g p~``, and over a window of
:attr:`BrakeTorque.window` ticks (the length of the step answer, ~1 s) the road load hardly moves
while the pressure does (a brake applied or released): the increments of y against those of
``p~`` give g by least squares, whatever g_hat was. A scalar recursive least squares with
exponential forgetting (``[brakes] gain_memory`` seconds of informative samples) keeps it current.
Increments are taken only over windows of one fixed gear with valid inputs (a shift holds the
observer's T_L), and g_hat moves only while no brake torque is in the window, so the
superposition above holds.

What the gain absorbs: a mass error of the observer's I_v reads the brake's deceleration as
load, proportional to the brake torque, so the learned gain is the one that makes the observer
see no load change from the brake, which is what the report needs.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

#: The step answer is cut where the observer has taken this much of a load step for good.
ANSWER_SETTLED = 0.99
#: The learned gain stays within these factors of the configured one (a brake gain outside them
#: is a wrong signal or scaling, not pad friction).
GAIN_RANGE = (0.25, 4.0)
#: The configured gain's weight in the least squares, per tick of the window [bar^2]: a tenth of
#: what a 1 bar change contributes (its increments pass ~1 bar for about a window), so the
#: first brake's own evidence outweighs the configured gain, and every later one more so.
PRIOR_WEIGHT = 0.1


def step_answer(load_error: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The observer's T_L answer to a unit load step, tick by tick, from its error ``F[:, 3]``
    (:func:`~dls_can.estimation.load_step.step_signatures`), cut where it stays within
    :data:`ANSWER_SETTLED` of the step."""
    answer = 1.0 - np.asarray(load_error, dtype=float)
    outside = np.nonzero(np.abs(1.0 - answer) > 1.0 - ANSWER_SETTLED)[0]
    end = int(outside[-1]) + 2 if outside.size else 1
    return answer[:min(end, answer.size)]


class BrakeTorque:
    """The brake torque ``g_hat p`` and its learned gain; :meth:`tick` once per estimator tick."""

    __slots__ = ("gain", "_nominal", "_impulse", "window", "_p", "_y", "_pf", "_clean",
                 "_lam", "_sxx", "_sxy", "_aero", "_r", "pressure", "samples", "_idle")

    gain: float
    window: int
    pressure: float
    samples: int

    def __init__(self, gain: float, answers: dict[int, npt.NDArray[np.float64]],
                 memory_ticks: float, tire_radius: float, aero_drag_coefficient: float) -> None:
        """``gain`` the configured g [N m/bar] (the start, and the prior); ``answers`` per gear
        the observer's answer to a unit load step (:func:`step_answer`); ``memory_ticks`` how
        many informative ticks the least squares remembers."""
        self._nominal = gain
        n = max(a.size for a in answers.values())
        #: Per gear: the impulse response of the answer, newest pressure first, n taps.
        self._impulse = {}
        for g, a in answers.items():
            full = np.ones(n)
            full[:a.size] = a
            self._impulse[g] = np.diff(full, prepend=0.0)[::-1].copy()
        #: Ticks of the increments: the longest answer.
        self.window = n
        self._lam = math.exp(-1.0 / memory_ticks)
        self._r = tire_radius
        self._aero = tire_radius * aero_drag_coefficient
        self.gain = gain
        self._sxx = self._sxy = 0.0
        self.samples = 0
        self.reset()

    def reset(self) -> None:
        """Forget the pressures (the gain and what the least squares learned are kept: they
        belong to the brakes, not to the drive)."""
        n = self.window
        self._p = np.zeros(n)  # the last n pressures, oldest first
        self._y: list[float] = [math.nan] * n  # ring of y
        self._pf: list[float] = [math.nan] * n  # ring of p~
        self._clean = 0
        self._idle = 0
        self.pressure = 0.0

    @property
    def active(self) -> bool:
        """A brake's torque is within the observer's memory (braking, or released less than a
        window ago)."""
        return self._idle <= self.window

    def change(self, pressure: float, braking: bool) -> float:
        """The brake torque's change [N m] to add to the observer's T_L state this tick, with
        ``pressure`` [bar] now, taken only while ``braking`` (the sensor's noise around 0 bar is
        no torque; NaN or negative: none)."""
        p = pressure if braking and pressure > 0.0 else 0.0  # NaN compares False
        delta = self.gain * (p - self.pressure)
        self.pressure = p
        return delta

    @property
    def torque(self) -> float:
        """The modelled brake torque ``g_hat p`` [N m] now."""
        return self.gain * self.pressure

    def learn(self, state_load: float, wheel_speed: float, gear: int, fixed: bool) -> None:
        """After the observer's update: take this tick's sample (``state_load`` its T_L state
        [N m], ``fixed`` one designed gear, no shift and valid inputs), and move the gain while
        no brake torque is in the window."""
        buf = self._p
        buf[:-1] = buf[1:]
        buf[-1] = self.pressure
        k = self._idle
        self._idle = k + 1 if self.pressure == 0.0 else 0
        n = self.window
        if self._idle > n:  # no brake in the observer's memory: the gain may move
            if self._sxx > 0.0:
                self._update_gain()
            self._clean = 0
            return
        impulse = self._impulse.get(gear)
        if not fixed or impulse is None:
            self._clean = 0
            return
        filtered = float(np.dot(impulse, buf))
        v = self._r * wheel_speed
        y = state_load - self.gain * (self.pressure - filtered) - self._aero * v * abs(v)
        slot = self.samples % n
        y_old, pf_old = self._y[slot], self._pf[slot]
        self._y[slot], self._pf[slot] = y, filtered
        self.samples += 1
        self._clean += 1
        if self._clean > n:  # the window n ticks back was clean too
            dx, dy = filtered - pf_old, y - y_old
            lam = self._lam
            self._sxx = lam * self._sxx + dx * dx
            self._sxy = lam * self._sxy + dx * dy

    def _update_gain(self) -> None:
        """g_hat from the least squares, the configured gain as its prior (:data:`PRIOR_WEIGHT`)."""
        prior = PRIOR_WEIGHT * self.window
        g = (prior * self._nominal + self._sxy) / (prior + self._sxx)
        low, high = GAIN_RANGE
        self.gain = min(max(g, low * self._nominal), high * self._nominal)
