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

from dls_can.parameters import SpeedFilterParameters


class SpeedFilterDesign:
    """Steady-state gain and error covariance of one speed's filter at period ``dt``."""

    __slots__ = ("dt", "gain_speed", "gain_acceleration", "speed_std", "acceleration_std")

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


class SpeedPrefilter:
    """One speed channel: ``update(measured)`` per tick, ``predict()`` when the input is stale."""

    __slots__ = ("_dt", "_k1", "_k2", "speed", "acceleration", "initialised")

    def __init__(self, design: SpeedFilterDesign) -> None:
        self._dt = design.dt
        self._k1 = design.gain_speed
        self._k2 = design.gain_acceleration
        self.speed = 0.0
        self.acceleration = 0.0
        self.initialised = False

    def reset(self) -> None:
        """Forget the state; the next measurement initialises the filter."""
        self.speed = 0.0
        self.acceleration = 0.0
        self.initialised = False

    def update(self, measured: float) -> float:
        """Predict one period and correct with ``measured`` [rad/s]; returns the filtered speed."""
        if not self.initialised:
            self.speed = measured
            self.acceleration = 0.0
            self.initialised = True
            return measured
        predicted = self.speed + self._dt * self.acceleration
        innovation = measured - predicted
        self.speed = predicted + self._k1 * innovation
        self.acceleration += self._k2 * innovation
        return self.speed

    def predict(self) -> float:
        """Advance one period without a measurement (input stale); returns the predicted speed."""
        if self.initialised:
            self.speed += self._dt * self.acceleration
        return self.speed
