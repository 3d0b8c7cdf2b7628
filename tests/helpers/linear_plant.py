"""Test helper: the observer's own linear model (paper eq. 18) as a plant, RK4 at 1 ms.

Independent of :mod:`dls_can.estimation.observer_design`: it integrates the differential equations
directly, with T_L an external input that the tests step, and the turbine torque held over each 10
ms period like a real CAN input.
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

    def derivative(
        self, x: tuple[float, float, float], u: float, load: float
    ) -> tuple[float, float, float]:
        """dx/dt of eq. 18 in the current gear."""
        d, v = self.params.driveline, self.params.vehicle
        r_i = d.gears[self.gear].speed_ratio
        r_d = d.final_drive_speed_ratio
        i_cr = d.carrier_inertia_in_gear(self.gear)
        w_cr, w_w, t_s = x
        return (
            (u / r_i - r_d * t_s) / i_cr,
            (t_s - load) / v.wheel_inertia,
            v.shaft_stiffness * (r_d * w_cr - w_w),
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
        """Put the plant in cruise equilibrium at ``wheel_speed``; returns the T_t that holds it."""
        d = self.params.driveline
        r_d = d.final_drive_speed_ratio
        self.wheel_speed = wheel_speed
        self.output_speed = wheel_speed / r_d
        self.shaft_torque = load
        return d.gears[self.gear].speed_ratio * r_d * load

    def settle_accelerating(self, load: float, u: float, wheel_speed: float) -> None:
        """Put the plant in its constant-acceleration equilibrium under ``u`` and ``load``: the
        shaft untwisted and carrier and wheel accelerating together, so nothing oscillates."""
        d, v = self.params.driveline, self.params.vehicle
        r_i, r_d = d.gears[self.gear].speed_ratio, d.final_drive_speed_ratio
        i_cr = d.carrier_inertia_in_gear(self.gear)
        self.wheel_speed = wheel_speed
        self.output_speed = wheel_speed / r_d
        self.shaft_torque = (r_d * u / (r_i * i_cr) + load / v.wheel_inertia) / (
            r_d * r_d / i_cr + 1.0 / v.wheel_inertia
        )
