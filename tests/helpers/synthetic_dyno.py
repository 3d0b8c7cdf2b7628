"""A smooth, converter-like synthetic dyno data set for the torque-model tests.

Eq. 20 (paper) with a coupling region where the pump torque falls to zero at r = 1, a capacity
factor that drops as the oil cools and a speed-dependent drag loss: the shape a real converter
has, so the network has something real to learn.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from dls_can.training.dyno_data import RPM_TO_RAD_S, DynoData

FloatArray = npt.NDArray[np.float64]


def converter_torque(
    engine_speed: FloatArray, turbine_speed: FloatArray, atf_temperature: FloatArray
) -> FloatArray:
    """Turbine torque [N m] of the synthetic converter; speeds rad/s, ATF degC."""
    r = turbine_speed / engine_speed
    c_p = 1e-3 * (-1.695 * r**2 + 0.2946 * r + 1.874)
    fall = np.clip((r - 0.85) / 0.15, 0.0, 1.0)
    coupling = 0.5 * (1.0 + np.cos(np.pi * fall))
    t_r = np.where(r < 0.85, -1.412 * r + 2.2, 1.0)
    drive = t_r * c_p * coupling * engine_speed**2
    cold = 80.0 - atf_temperature
    return drive * (1.0 - 0.0025 * cold) - 1e-3 * cold * turbine_speed


def synthetic_dyno(
    samples: int = 300, seed: int = 1, noise_nm: float = 0.5, ratio_max: float = 0.95
) -> DynoData:
    """Random operating points over 800-3000 rpm, r 0-``ratio_max``, 30-80 degC, with noise."""
    rng = np.random.default_rng(seed)
    engine = rng.uniform(800.0, 3000.0, samples) * RPM_TO_RAD_S
    ratio = rng.uniform(0.0, ratio_max, samples)
    temperature = rng.uniform(30.0, 80.0, samples)
    turbine = ratio * engine
    torque = converter_torque(engine, turbine, temperature) + rng.normal(0.0, noise_nm, samples)
    return DynoData(engine, turbine, temperature, torque)
