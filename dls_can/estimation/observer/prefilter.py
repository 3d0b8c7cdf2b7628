"""The speed prefilter of paper Fig. 2: a steady-state constant-acceleration Kalman filter.

Each measured speed w gets its own 2-state filter, state [w, dw/dt], whose acceleration takes a
random walk (intensity ``acceleration_noise`` [rad/s^2/sqrt(s)]) and whose measurement carries
white noise (``measurement_noise_std`` [rad/s]). The model tracks a constant acceleration without
lag, so a vehicle speeding up is not seen late. The steady-state gain is computed once with
scipy's DARE; the tick path is four multiply-adds in plain floats.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from dls_can.core.parameters import SpeedFilterParameters
from dls_can.errors import ConfigError


class SpeedFilterDesign:
    """Steady-state gain and error covariance of one speed's filter at period ``dt``.

    Parameters
    ----------
    tuning : SpeedFilterParameters
        ``acceleration_noise`` [rad/s^2/sqrt(s)], the random walk of the acceleration, and
        ``measurement_noise_std`` [rad/s], the white noise on the measured speed.
    dt : float
        Sample period [s].
    """

    __slots__ = ("dt", "gain_speed", "gain_acceleration", "speed_std", "acceleration_std",
                 "_closed_loop")

    def __init__(self, tuning: SpeedFilterParameters, dt: float) -> None:
        F = np.array([[1.0, dt], [0.0, 1.0]])
        H = np.array([[1.0, 0.0]])
        q2 = tuning.acceleration_noise**2
        Q = q2 * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
        R = np.array([[tuning.measurement_noise_std**2]])
        P = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
        K = P @ H.T / (H @ P @ H.T + R)[0, 0]
        post = (np.eye(2) - K @ H) @ P
        self.dt = dt
        self.gain_speed = float(K[0, 0])
        self.gain_acceleration = float(K[1, 0])
        self.speed_std = math.sqrt(float(post[0, 0]))
        self.acceleration_std = math.sqrt(float(post[1, 1]))
        self._closed_loop = (np.eye(2) - K @ H) @ F

    def settle_updates(self, tolerance: float) -> int:
        """Updates after an initialisation until its acceleration is the steady filter's.

        The filter starts at the measured speed with acceleration 0, so its acceleration error
        starts as minus the true acceleration (a launch: ~4 m/s^2) and decays through the
        closed loop ``(I - K H) F``, a damped oscillation. Returned: the number of updates
        after the initialising one from which that error stays within ``tolerance`` of its
        start (an initial speed error, the sensor's noise, adds only its steady-state share).

        Parameters
        ----------
        tolerance : float
            The share of the initial acceleration error left (the observer's
            ``convergence_tolerance``, 0.01).

        Returns
        -------
        int
            Updates after the initialising one until the acceleration is within ``tolerance``.
        """
        error = np.array([0.0, 1.0])
        tail: list[float] = []
        for _ in range(10_000):
            tail.append(abs(float(error[1])))
            error = self._closed_loop @ error
            if abs(float(error[1])) < 1e-9 * tolerance:
                break
        last = max((n for n, e in enumerate(tail) if e > tolerance), default=-1)
        return last + 1


class EstimatorPrefilters:
    """The estimator's four speed prefilters (engine, turbine, output, wheel) stepped together.

    Each channel is the filter of Fig. 2 with its own :class:`SpeedFilterDesign`: per period
    ``predicted = speed + dt * acceleration``, ``speed = predicted + k1 * (measured - predicted)``,
    ``acceleration += k2 * (measured - predicted)``; the first measurement initialises it, and
    :meth:`predict` advances it without one. The four are written out in one method because the
    tick calls them every 10 ms and four method calls cost more than the arithmetic (~0.3 us of
    a ~2.3 us tick); a test holds each channel equal, bit for bit, to a one-channel filter
    written out from those equations. The channels
    initialise together: the estimator always updates, predicts or resets all four at once.

    Parameters
    ----------
    engine, turbine, output, wheel : SpeedFilterDesign
        The four channels' designs; they must share one period.

    Raises
    ------
    ConfigError
        If the four designs have different periods.
    """

    __slots__ = ("_designs", "_dt", "_gains", "_state", "initialised")

    def __init__(self, engine: SpeedFilterDesign, turbine: SpeedFilterDesign,
                 output: SpeedFilterDesign, wheel: SpeedFilterDesign) -> None:
        designs = (engine, turbine, output, wheel)
        if len({d.dt for d in designs}) != 1:
            raise ConfigError(f"Expected one period for the four prefilters, but got "
                              f"{[d.dt for d in designs]}")
        self._designs = designs
        self._dt = engine.dt
        self._gains = tuple(g for d in designs for g in (d.gain_speed, d.gain_acceleration))
        self.reset()

    def copy(self) -> EstimatorPrefilters:
        """An independent twin in the same state (``copy.deepcopy`` cannot copy the class
        where it is compiled: docs/architecture.md, "Compiled speed")."""
        twin = EstimatorPrefilters(*self._designs)
        twin._state = self._state
        twin.initialised = self.initialised
        return twin

    def reset(self) -> None:
        """Forget the state; the next measurements initialise the filters."""
        self._state = (0.0,) * 8  # speed, acceleration of each channel
        self.initialised = False

    @property
    def speeds(self) -> tuple[float, float, float, float]:
        """The filtered (or predicted) engine, turbine, output and wheel speeds [rad/s]."""
        s = self._state
        return s[0], s[2], s[4], s[6]

    @property
    def accelerations(self) -> tuple[float, float]:
        """The filtered output and wheel accelerations [rad/s^2] (the adaptation's inputs)."""
        s = self._state
        return s[5], s[7]

    def update(self, engine: float, turbine: float, output: float,
               wheel: float) -> tuple[float, float, float, float]:
        """Predict one period and correct each channel with its measurement; the first call
        initialises the four to the measurements.

        Parameters
        ----------
        engine, turbine, output, wheel : float
            The measured speeds [rad/s].

        Returns
        -------
        tuple of float
            The four filtered speeds (engine, turbine, output, wheel) [rad/s].
        """
        if not self.initialised:
            self._state = (engine, 0.0, turbine, 0.0, output, 0.0, wheel, 0.0)
            self.initialised = True
            return engine, turbine, output, wheel
        dt = self._dt
        k1e, k2e, k1t, k2t, k1o, k2o, k1w, k2w = self._gains
        se, ae, st, at, so, ao, sw, aw = self._state
        predicted = se + dt * ae
        innovation = engine - predicted
        se = predicted + k1e * innovation
        ae += k2e * innovation
        predicted = st + dt * at
        innovation = turbine - predicted
        st = predicted + k1t * innovation
        at += k2t * innovation
        predicted = so + dt * ao
        innovation = output - predicted
        so = predicted + k1o * innovation
        ao += k2o * innovation
        predicted = sw + dt * aw
        innovation = wheel - predicted
        sw = predicted + k1w * innovation
        aw += k2w * innovation
        self._state = (se, ae, st, at, so, ao, sw, aw)
        return se, st, so, sw

    def predict(self) -> tuple[float, float, float, float]:
        """Advance each channel one period without a measurement (inputs stale); returns the four
        predicted speeds."""
        if self.initialised:
            dt = self._dt
            se, ae, st, at, so, ao, sw, aw = self._state
            self._state = (se + dt * ae, ae, st + dt * at, at, so + dt * ao, ao, sw + dt * aw,
                           aw)
        return self.speeds
