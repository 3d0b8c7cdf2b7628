"""Compliant axle (eq. 10, with damping) and the wheel/vehicle inertia (eq. 11).

The spring torque T_k integrates ``dT_k/dt = K_s (R_d w_cr - w_w)`` (eq. 10); the shaft torque
adds viscous damping, ``T_s = T_k + c (R_d w_cr - w_w)``, which a real axle and tyre carcass have
and the estimator's model does not. With c = 0 it is exactly the paper's model. The wheel obeys
``I_v dw_w/dt = T_s - T_L - T_b`` (eq. 11 plus the brake), I_v = M r_t^2 + wheel inertia.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from virtual_bench.plant.parameters import DrivelineParameters, VehicleParameters


@dataclass(frozen=True)
class Driveline:
    """Axle spring and damper between the final drive and the driven wheels."""

    stiffness: float
    damping: float
    final_reduction: float

    @classmethod
    def from_parameters(cls, params: DrivelineParameters, final_reduction: float) -> Driveline:
        """Build from the plant parameters and the final-drive reduction R_d."""
        return cls(params.shaft_stiffness, params.shaft_damping, final_reduction)

    def twist_rate(self, w_cr: float, w_w: float) -> float:
        """Axle twist rate R_d w_cr - w_w [rad/s]."""
        return self.final_reduction * w_cr - w_w

    def spring_torque_rate(self, w_cr: float, w_w: float) -> float:
        """dT_k/dt [N m/s] (eq. 10)."""
        return self.stiffness * self.twist_rate(w_cr, w_w)

    def shaft_torque(self, spring_torque: float, w_cr: float, w_w: float) -> float:
        """T_s [N m]: spring plus damper torque."""
        return spring_torque + self.damping * self.twist_rate(w_cr, w_w)

    def natural_frequency(self, carrier_inertia: float, vehicle_inertia: float) -> float:
        """Undamped axle mode [Hz] for an inertia I_cr,i at the carrier and I_v at the wheel."""
        j_in = carrier_inertia / self.final_reduction**2
        return math.sqrt(self.stiffness * (1.0 / j_in + 1.0 / vehicle_inertia)) / (2.0 * math.pi)


def wheel_acceleration(
    shaft_torque: float, load_torque: float, brake_torque: float, vehicle: VehicleParameters
) -> float:
    """dw_w/dt [rad/s^2] (eq. 11 with the brake)."""
    return (shaft_torque - load_torque - brake_torque) / vehicle.equivalent_inertia
