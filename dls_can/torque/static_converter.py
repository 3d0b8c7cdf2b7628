"""The static torque-converter model of paper eq. 20, with its validity limits handled.

``T_p = C_p(r) w_e^2`` and ``T_t = T_r(r) T_p`` with r = w_t / w_e and speeds in rad/s (read in
rpm the regression would give absurd torques). Three places where eq. 20 cannot be used as is:

* Coupling region: C_p(1) = 0.47e-3 != 0, so eq. 20 would transmit torque at zero slip. Above
  ``coupling_blend_start`` r_c the pump torque is multiplied by a C1 smoothstep that falls from 1
  at r_c to 0 at r = 1 (a fluid coupling transmits nothing without slip). This is a fix of the
  model, inside its speed range, so it is not flagged.
* Overrun, r > 1 (coasting, the wheels drive the engine): the turbine acts as the pump. The same
  curves are used with the roles swapped, ``T_t = -C_p(1/r) s(1/r) w_t^2``, T_r = 1. Eq. 20 was not
  fitted there, so the result is flagged clamped.
* w_e near 0 or outside [min_engine_speed, max_engine_speed], w_t negative or above
  max_engine_speed, non-finite speeds: speeds are clamped into range (no division by zero, no
  overflow, no NaN) and the result is flagged; except a turbine speed less than 1e-3 rad/s below
  zero, a stopped turbine as the speed prefilter rings around it, which is taken as 0 unflagged.

The ATF temperature is accepted and ignored: the static curves have no temperature term, which is
exactly the error the neural model corrects (paper section 4.2).
"""

from __future__ import annotations

import math

import numpy as np

from dls_can.core.parameters import ConverterParameters
from dls_can.torque.protocol import BoolArray, FloatArray

#: Below this engine speed [rad/s] the speed ratio is meaningless; torque is 0.
_STOPPED = 1e-3


class StaticConverterModel:
    """Paper eq. 20 as a :class:`~dls_can.torque.protocol.TorqueModel` (name ``static``).

    Parameters
    ----------
    params : ConverterParameters
        The C_p(r) and T_r(r) regressions, ``coupling_blend_start`` and the engine-speed range
        [rad/s] inside which the curves are used unflagged.
    """

    name = "static"
    #: Paper eq. 20 has no temperature term: the ATF message is not an input.
    uses_temperature = False

    def __init__(self, params: ConverterParameters) -> None:
        self.params = params
        self._c2, self._c1, self._c0 = params.capacity_factor_coefficients
        self._slope = params.torque_ratio_slope
        self._intercept = params.torque_ratio_intercept
        self._r_tr = params.torque_ratio_coupling_point
        self._r_c = params.coupling_blend_start
        self._span = 1.0 - params.coupling_blend_start
        self._we_min = params.min_engine_speed
        self._we_max = params.max_engine_speed

    def turbine_torque(
        self, engine_speed: float, turbine_speed: float, atf_temperature: float
    ) -> tuple[float, bool]:
        """(T_t [N m], clamped) from engine and turbine speed [rad/s]; no numpy.

        C_p(r) s(r) and T_r(r) are written out here rather than called (each call would cost
        ~70 ns of a ~2 us tick); :meth:`_capacity_array` is the same capacity on arrays.

        Parameters
        ----------
        engine_speed : float
            Pump (engine) speed w_e [rad/s].
        turbine_speed : float
            Turbine speed w_t [rad/s].
        atf_temperature : float
            ATF temperature [degC]; accepted and ignored (eq. 20 has no temperature term).

        Returns
        -------
        torque : float
            Turbine torque T_t [N m].
        clamped : bool
            True when the result is outside eq. 20's fitted range (overrun, clamped speeds).
        """
        we, wt = engine_speed, turbine_speed
        if not (math.isfinite(we) and math.isfinite(wt)):
            return 0.0, True
        clamped = False
        if we > self._we_max:
            we, clamped = self._we_max, True
        elif we < self._we_min:
            clamped = True
            if we < _STOPPED:
                return 0.0, True
        if wt < 0.0:  # a stopped turbine the prefilter puts a hair below zero is no fault
            wt, clamped = 0.0, clamped or not wt >= -_STOPPED
        elif wt > self._we_max:
            wt, clamped = self._we_max, True
        overrun = wt > we
        r = we / wt if overrun else wt / we
        capacity = (self._c2 * r + self._c1) * r + self._c0  # C_p(r), then the blend s(r)
        if r > self._r_c:
            x = (r - self._r_c) / self._span
            capacity = 0.0 if x >= 1.0 else capacity * (1.0 - x * x * (3.0 - 2.0 * x))
        if overrun:
            return -capacity * (wt * wt), True
        ratio = self._slope * r + self._intercept if r < self._r_tr else 1.0  # T_r(r)
        return ratio * capacity * (we * we), clamped

    def turbine_torque_batch(
        self, engine_speed: FloatArray, turbine_speed: FloatArray, atf_temperature: FloatArray
    ) -> tuple[FloatArray, BoolArray]:
        """Vectorised :meth:`turbine_torque`: the same operations, element by element.

        Parameters
        ----------
        engine_speed : ndarray
            Pump (engine) speeds w_e [rad/s].
        turbine_speed : ndarray
            Turbine speeds w_t [rad/s], the same shape.
        atf_temperature : ndarray
            ATF temperatures [degC]; ignored.

        Returns
        -------
        torque : ndarray
            Turbine torques T_t [N m].
        clamped : ndarray of bool
            Per element, as in :meth:`turbine_torque`.
        """
        we_in = np.asarray(engine_speed, dtype=float)
        wt_in = np.asarray(turbine_speed, dtype=float)
        finite = np.isfinite(we_in) & np.isfinite(wt_in)
        we = np.where(finite, we_in, 1.0)
        wt = np.where(finite, wt_in, 0.0)
        clamped = ~finite | (we > self._we_max) | (we < self._we_min) | (wt < -_STOPPED)
        clamped |= wt > self._we_max
        we = np.minimum(we, self._we_max)
        stopped = we < _STOPPED
        we = np.where(stopped, 1.0, we)
        wt = np.minimum(np.maximum(wt, 0.0), self._we_max)
        overrun = wt > we
        safe_wt = np.where(overrun, wt, 1.0)
        r = np.where(overrun, we / safe_wt, wt / we)
        cap = self._capacity_array(r)
        tr = np.where(r < self._r_tr, self._slope * r + self._intercept, 1.0)
        drive = tr * cap * (we * we)
        coast = -cap * (wt * wt)
        torque = np.where(overrun, coast, drive)
        torque = np.where(stopped | ~finite, 0.0, torque)
        return torque, clamped | overrun | stopped

    def _capacity_array(self, r: FloatArray) -> FloatArray:
        cp = (self._c2 * r + self._c1) * r + self._c0
        x = (r - self._r_c) / self._span
        blend = np.where(x >= 1.0, 0.0, cp * (1.0 - x * x * (3.0 - 2.0 * x)))
        return np.where(r <= self._r_c, cp, blend)
