"""Test helper: the paper's linear driveline (eqs. 13-15) as a plant, RK4 at 1 ms.

An independent oracle for the observer: every coefficient is written out again here from the
paper and the raw parameter values, not taken from the observer's functions
(:meth:`~dls_can.core.parameters.DrivelineParameters.carrier_inertia_in_gear`,
:attr:`~dls_can.core.parameters.GearParameters.speed_ratio`, ``observer_design``). The gear is
the data-sheet ratio N_i = input/output speed, so the paper's R_i = 1/N_i and:

* carrier inertia in gear i: the turbine and the members turning at turbine speed reflect to the
  carrier by the square of the speed reduction, ``I_cr,i = I_cr + (I_t + I_ts,i) N_i^2 +
  I_cs,i`` (paper eq. 4's I_t1 = I_t + I_si + R_1^2 I_cr + ..., turbine-referred, divided by R_1^2);
* carrier torque from the turbine ``T_t N_i`` (eq. 13's T_t / R_i), from the axle ``T_s / N_d``;
* ``I_w dw_w/dt = T_s - T_L`` (eq. 14), ``dT_s/dt = K_s (w_cr / N_d - w_w)`` (eq. 15).

T_L is an external input that the tests step; the turbine torque is held over each 10 ms period
like a real CAN input.
"""

from __future__ import annotations

from dataclasses import dataclass

from dls_can.core.parameters import EstimatorParameters


@dataclass
class LinearPlant:
    """x = [w_cr, w_w, T_s]; ``advance(u, load, dt)`` integrates with RK4 at ``substep``."""

    params: EstimatorParameters
    gear: int
    output_speed: float = 0.0
    wheel_speed: float = 0.0
    shaft_torque: float = 0.0
    substep: float = 1e-3

    def constants(self) -> tuple[float, float, float, float, float]:
        """(N_i, N_d, I_cr,i, I_w, K_s) from the raw parameter values (module docstring)."""
        d, v = self.params.driveline, self.params.vehicle
        g = d.gears[self.gear]
        n_i = g.ratio_input_over_output
        n_d = d.final_drive_ratio_input_over_output
        turbine_side = d.turbine_inertia + g.turbine_speed_inertia
        i_cr = d.carrier_inertia + turbine_side * n_i * n_i + g.carrier_speed_inertia
        return n_i, n_d, i_cr, v.wheel_inertia, v.shaft_stiffness

    def derivative(
        self, x: tuple[float, float, float], u: float, load: float
    ) -> tuple[float, float, float]:
        """dx/dt of eqs. 13-15 in the current gear."""
        n_i, n_d, i_cr, i_w, k_s = self.constants()
        w_cr, w_w, t_s = x
        return (
            (u * n_i - t_s / n_d) / i_cr,
            (t_s - load) / i_w,
            k_s * (w_cr / n_d - w_w),
        )

    def advance(self, u: float, load: float, dt: float) -> None:
        """Integrate over ``dt`` with u and load held (classical RK4 at ``substep``)."""
        n = round(dt / self.substep)
        h = dt / n
        f = self.derivative
        x0, x1, x2 = self.output_speed, self.wheel_speed, self.shaft_torque
        for _ in range(n):
            a0, a1, a2 = f((x0, x1, x2), u, load)
            b0, b1, b2 = f((x0 + 0.5 * h * a0, x1 + 0.5 * h * a1, x2 + 0.5 * h * a2), u, load)
            c0, c1, c2 = f((x0 + 0.5 * h * b0, x1 + 0.5 * h * b1, x2 + 0.5 * h * b2), u, load)
            d0, d1, d2 = f((x0 + h * c0, x1 + h * c1, x2 + h * c2), u, load)
            x0 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
            x1 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            x2 += h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        self.output_speed, self.wheel_speed, self.shaft_torque = x0, x1, x2

    def settle(self, load: float, wheel_speed: float) -> float:
        """Put the plant in cruise equilibrium at ``wheel_speed``; returns the T_t that holds it
        (T_s = T_L, and the carrier balance T_t N_i = T_s / N_d)."""
        n_i, n_d, _, _, _ = self.constants()
        self.wheel_speed = wheel_speed
        self.output_speed = wheel_speed * n_d
        self.shaft_torque = load
        return load / (n_i * n_d)

    def settle_accelerating(self, load: float, u: float, wheel_speed: float) -> None:
        """Put the plant in its constant-acceleration equilibrium under ``u`` and ``load``: the
        shaft untwisted and carrier and wheel accelerating together (dw_cr/dt = N_d dw_w/dt),
        so nothing oscillates. Solving (u N_i - T_s / N_d) / I_cr = N_d (T_s - T_L) / I_w."""
        n_i, n_d, i_cr, i_w, _ = self.constants()
        self.wheel_speed = wheel_speed
        self.output_speed = wheel_speed * n_d
        self.shaft_torque = (u * n_i / i_cr + n_d * load / i_w) / (1.0 / (n_d * i_cr) + n_d / i_w)
