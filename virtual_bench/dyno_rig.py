"""The virtual bench as the paper's torque-converter test rig (section 6, Fig. 12).

A speed-controlled drive motor stands in for the engine and turns the pump; a load motor holds
the turbine at a set speed; a torque transducer on the turbine shaft measures T_t, and the ATF
is conditioned to a set temperature. At each operating point the rig holds both speeds until
the converter's fluid lag has settled (five time constants), then averages the transducer over
``average_s`` at 100 Hz, as a rig's logger would. The converter is the bench's truth model
(:mod:`virtual_bench.plant.torque_converter`) with any plant overrides applied, so a degraded
plant (``converter.torque_loss_factor``) can be swept, trained on and rerun.

Operating points are a seeded Latin hypercube (``scipy.stats.qmc``) over engine speed, speed
ratio and ATF temperature: every range is covered evenly, which a random draw does not do with
a few hundred points. Points whose pump torque the engine could not deliver (above its full-load
curve) or absorb (below its closed-throttle drag) are dropped, as the car can never run there
and a rig's drive motor, sized like the engine, cannot hold them: the network's few weights
then go where the car operates, not to a 900 N m stall corner at 4500 rpm.

A :class:`DenseRegion` draws a share of the points from a second hypercube inside the ranges
(by default the coupling region r 0.8-1.0 below 3000 rpm, over the whole ATF range): where a car
cruises at light load, 10-40 N m of turbine torque, and a small absolute error of the model is a
large relative error of the load estimate after the gear's reduction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.stats import qmc

from dls_can.errors import ConfigError
from virtual_bench.plant.engine import EngineMap
from virtual_bench.plant.parameters import PlantParameters
from virtual_bench.plant.torque_converter import make_converter

RPM = 2.0 * math.pi / 60.0
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SweepRanges:
    """What the rig sweeps: engine speed [rpm], speed ratio w_t/w_e, ATF temperature [degC].

    The speed ratio reaches above 1 so the overrun (coasting) side, where the turbine drives the
    pump, is in the training data too. Engine speed starts below the bench engine's 750 rpm idle
    and the ATF range goes past its ~80 degC running temperature: a learned model flags every
    input outside its data (MODEL_CLAMPED), and a car spends much of its time idling or warm.
    """

    engine_speed_rpm: tuple[float, float] = (600.0, 4500.0)
    speed_ratio: tuple[float, float] = (0.0, 1.08)
    atf_temperature_degc: tuple[float, float] = (25.0, 95.0)

    def __post_init__(self) -> None:
        for name in ("engine_speed_rpm", "speed_ratio", "atf_temperature_degc"):
            low, high = getattr(self, name)
            if not low < high:
                raise ConfigError(
                    f'Expected sweep range "{name}" low < high, but got {low}, {high}'
                )


@dataclass(frozen=True, slots=True)
class DenseRegion:
    """A sub-box of the sweep drawn more densely: ``fraction`` of the points fall inside it."""

    engine_speed_rpm: tuple[float, float] = (600.0, 3000.0)
    speed_ratio: tuple[float, float] = (0.8, 1.0)
    fraction: float = 0.5

    def __post_init__(self) -> None:
        for name in ("engine_speed_rpm", "speed_ratio"):
            low, high = getattr(self, name)
            if not low < high:
                raise ConfigError(
                    f'Expected dense region "{name}" low < high, but got {low}, {high}'
                )
        if not 0.0 < self.fraction < 1.0:
            raise ConfigError(
                f"Expected the dense region's fraction in (0, 1), but got {self.fraction}"
            )


@dataclass(frozen=True, slots=True)
class TransducerSettings:
    """The torque transducer: white noise per sample, sample rate, averaging window."""

    noise_nm: float = 1.0
    noise_fraction: float = 0.005
    sample_rate_hz: float = 100.0
    average_s: float = 0.5


@dataclass(frozen=True)
class SweepResult:
    """The rig's log: one row per operating point, SI units."""

    engine_speed: FloatArray
    turbine_speed: FloatArray
    atf_temperature: FloatArray
    turbine_torque: FloatArray
    true_turbine_torque: FloatArray


def dyno_sweep(
    points: int,
    *,
    seed: int = 0,
    ranges: SweepRanges | None = None,
    overrides: Mapping[str, Any] | None = None,
    transducer: TransducerSettings | None = None,
    dense: DenseRegion | None = None,
) -> SweepResult:
    """Measure the plant's converter at ``points`` operating points (see the module docstring).

    With ``dense``, ``round(dense.fraction * points)`` of them come from the dense region
    (clipped to ``ranges``), drawn after the others from their own seeded hypercube.
    """
    if points < 10:
        raise ConfigError(f"Expected at least 10 sweep points, but got {points}")
    ranges = ranges or SweepRanges()
    transducer = transducer or TransducerSettings()
    params = PlantParameters().with_overrides(dict(overrides or {}), source="dyno-sweep --set")
    converter = make_converter(params.converter)
    engine = EngineMap(params.engine)
    boxes = [(ranges.engine_speed_rpm, ranges.speed_ratio, points)]
    if dense is not None:
        inside = round(dense.fraction * points)
        clip = [
            (max(lo, dense_lo), min(hi, dense_hi))
            for (lo, hi), (dense_lo, dense_hi) in (
                (ranges.engine_speed_rpm, dense.engine_speed_rpm),
                (ranges.speed_ratio, dense.speed_ratio),
            )
        ]
        if any(not lo < hi for lo, hi in clip):
            raise ConfigError(
                f"Expected the dense region to overlap the sweep ranges, but got {dense} "
                f"outside {ranges}"
            )
        boxes = [(ranges.engine_speed_rpm, ranges.speed_ratio, points - inside),
                 (clip[0], clip[1], inside)]
    rows: list[tuple[float, float, float, float]] = []
    for number, (speed_range, ratio_range, count) in enumerate(boxes):
        rows += _draw(converter, engine, speed_range, ratio_range, ranges.atf_temperature_degc,
                      count, [seed, number] if number else seed)
    w_e_col, w_t_col, oil_col, true_tt = (np.array(c) for c in zip(*rows, strict=True))
    rng = np.random.default_rng(seed)
    samples = max(1, round(transducer.average_s * transducer.sample_rate_hz))
    sigma = transducer.noise_nm + transducer.noise_fraction * np.abs(true_tt)
    measured = true_tt + rng.standard_normal((samples, points)).mean(axis=0) * sigma
    return SweepResult(w_e_col, w_t_col, oil_col, measured, true_tt)


def _draw(
    converter: Any,
    engine: EngineMap,
    speed_range: tuple[float, float],
    ratio_range: tuple[float, float],
    oil_range: tuple[float, float],
    points: int,
    seed: int | list[int],
) -> list[tuple[float, float, float, float]]:
    """``points`` rows (w_e, w_t, T_oil, true T_t) from a seeded hypercube, drivable only."""
    if points <= 0:
        return []
    lows = [speed_range[0], ratio_range[0], oil_range[0]]
    highs = [speed_range[1], ratio_range[1], oil_range[1]]
    sampler = qmc.LatinHypercube(d=3, seed=np.random.default_rng(seed) if isinstance(seed, list)
                                 else seed)
    rows: list[tuple[float, float, float, float]] = []
    for _ in range(100):
        for rpm, ratio, oil in qmc.scale(sampler.random(points), lows, highs):
            w_e, w_t = rpm * RPM, rpm * ratio * RPM
            t_p, t_t = converter.steady_torques(w_e, w_t, oil)
            if engine.torque(w_e, 0.0) <= t_p <= engine.torque(w_e, 100.0):
                rows.append((w_e, w_t, oil, t_t))
        if len(rows) >= points:
            return rows[:points]
    raise ConfigError(
        f"Expected the sweep ranges to hold operating points the engine can drive, but "
        f"only {len(rows)} of {100 * points} drawn were within its torque range"
    )
