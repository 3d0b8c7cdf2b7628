"""The operating range a learned turbine-torque model is valid in, and clamping to it.

A converter's dyno data cover a box in (engine speed, speed ratio r = w_t / w_e, ATF
temperature), not in (engine speed, turbine speed): the turbine runs at most a little above the
pump. So both the network and its table are limited to that box; an input outside is clamped
to its edge and the model reports ``clamped=True`` so the estimator can flag it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dls_can.errors import ModelError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _ratio(engine_speed: float, turbine_speed: float, low: float, high: float) -> float:
    """r = w_t / w_e, with a stopped or reversed engine mapped to the nearest edge."""
    if engine_speed > 0.0:
        return turbine_speed / engine_speed
    return high if turbine_speed > 0.0 else low


@dataclass(frozen=True)
class ModelDomain:
    """Inclusive ranges: engine speed [rad/s], speed ratio [-], ATF temperature [degC]."""

    engine_speed: tuple[float, float]
    speed_ratio: tuple[float, float]
    atf_temperature: tuple[float, float]

    def __post_init__(self) -> None:
        """Refuse empty or inverted ranges."""
        for name, (low, high) in self.as_dict().items():
            if not (np.isfinite(low) and np.isfinite(high) and high > low):
                raise ModelError(
                    f'Expected range "{name}" with low < high, but got [{low}, {high}]'
                )
        if self.engine_speed[0] <= 0.0:
            raise ModelError(
                f'Expected range "engine_speed" low > 0, but got {self.engine_speed[0]}'
            )

    @classmethod
    def from_samples(cls, engine_speed: npt.ArrayLike, turbine_speed: npt.ArrayLike,
                     atf_temperature: npt.ArrayLike) -> ModelDomain:
        """The bounding box of operating points in (w_e, r = w_t / w_e, T_oil).

        Parameters
        ----------
        engine_speed, turbine_speed : array_like
            Engine (pump) and turbine speed of each point [rad/s].
        atf_temperature : array_like
            ATF temperature of each point [degC].

        Returns
        -------
        ModelDomain
            The smallest box holding every point (speed ratio floored at 0).
        """
        w_e = np.asarray(engine_speed, dtype=np.float64)
        ratio = np.asarray(turbine_speed, dtype=np.float64) / w_e
        temp = np.asarray(atf_temperature, dtype=np.float64)
        return cls(
            (float(w_e.min()), float(w_e.max())),
            (max(0.0, float(ratio.min())), float(ratio.max())),
            (float(temp.min()), float(temp.max())),
        )

    @classmethod
    def from_dict(cls, ranges: dict[str, list[float]]) -> ModelDomain:
        """Inverse of :meth:`as_dict` (manifest form)."""
        try:
            return cls(
                (float(ranges["engine_speed"][0]), float(ranges["engine_speed"][1])),
                (float(ranges["speed_ratio"][0]), float(ranges["speed_ratio"][1])),
                (float(ranges["atf_temperature"][0]), float(ranges["atf_temperature"][1])),
            )
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise ModelError(
                "Expected ranges engine_speed, speed_ratio, atf_temperature as [low, high], "
                f"but got {ranges!r}"
            ) from exc

    def as_dict(self) -> dict[str, list[float]]:
        """Plain dict for the manifest."""
        return {
            "engine_speed": list(self.engine_speed),
            "speed_ratio": list(self.speed_ratio),
            "atf_temperature": list(self.atf_temperature),
        }

    def clamp(
        self, engine_speed: float, turbine_speed: float, atf_temperature: float
    ) -> tuple[float, float, float, float, bool]:
        """One sample into the box: (w_e, w_t, T_oil, r, clamped), plain floats.

        When nothing is clamped the inputs come back unchanged; otherwise w_t = r * w_e. A NaN
        input stays NaN and counts as clamped.
        """
        e_low, e_high = self.engine_speed
        r_low, r_high = self.speed_ratio
        t_low, t_high = self.atf_temperature
        ratio = _ratio(engine_speed, turbine_speed, r_low, r_high)
        speeds_clamped = False
        if engine_speed < e_low:
            engine_speed, speeds_clamped = e_low, True
        elif engine_speed > e_high:
            engine_speed, speeds_clamped = e_high, True
        if ratio < r_low:
            ratio, speeds_clamped = r_low, True
        elif ratio > r_high:
            ratio, speeds_clamped = r_high, True
        clamped = speeds_clamped
        if atf_temperature < t_low:
            atf_temperature, clamped = t_low, True
        elif atf_temperature > t_high:
            atf_temperature, clamped = t_high, True
        if speeds_clamped:
            turbine_speed = ratio * engine_speed
        if engine_speed != engine_speed or ratio != ratio or atf_temperature != atf_temperature:
            clamped = True  # NaN in: nothing to clamp to, but never report it as in range
        return engine_speed, turbine_speed, atf_temperature, ratio, clamped

    def clamp_batch(
        self, engine_speed: FloatArray, turbine_speed: FloatArray, atf_temperature: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
        """Vectorised :meth:`clamp`; same numbers."""
        w_e = np.asarray(engine_speed, np.float64)
        w_t = np.asarray(turbine_speed, np.float64)
        temp = np.asarray(atf_temperature, np.float64)
        r_low, r_high = self.speed_ratio
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ratio = np.where(
                w_e > 0.0, w_t / np.where(w_e > 0.0, w_e, 1.0), np.where(w_t > 0.0, r_high, r_low)
            )
        w_e_c = np.clip(w_e, *self.engine_speed)
        ratio_c = np.clip(ratio, r_low, r_high)
        temp_c = np.clip(temp, *self.atf_temperature)
        speeds_clamped = (w_e_c != w_e) | (ratio_c != ratio)
        clamped = speeds_clamped | (temp_c != temp)
        w_t_c = np.where(speeds_clamped, ratio_c * w_e_c, w_t)
        return w_e_c, w_t_c, temp_c, ratio_c, clamped
