"""Every integer constant of the fixed-point estimator, derived once from the float design.

:func:`build_design` takes what the float estimator takes (signal map, parameters, the torque
table) and produces a :class:`FixedDesign`: the Q formats (from the signal ranges), the raw-to-SI
input conversions, the gear and shift-flag tables over the raw values, the quantised prefilter
and observer gains, the table, the status thresholds in ticks, and the SI-to-raw output
conversions. The Python model (:mod:`firmware_model.fixed_estimator`) and the C generator
(:mod:`firmware_model.c_codegen`) both read only this, so they cannot disagree on a constant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from dls_can.core.parameters import EstimatorParameters, load_parameters
from dls_can.errors import ConfigError
from dls_can.estimation.estimator import estimator_design
from dls_can.estimation.input_stage import DEFAULT_ATF, MAX_PLAUSIBLE_SPEED
from dls_can.estimation.observer.design import design_shift_observer
from dls_can.estimation.observer.prefilter import SpeedFilterDesign
from dls_can.signals.signal_map import SignalBinding, SignalMap
from dls_can.torque.table import TorqueLut
from firmware_model.fixed_brake import FixedBrake, brake_design
from firmware_model.fixed_brake_torque import FixedBrakeTorque, brake_torque_design
from firmware_model.fixed_load_step import FixedLoadStep, load_step_design
from firmware_model.fixed_lut import FixedLut
from firmware_model.fixed_observer import (
    FixedAero,
    FixedGearGains,
    FixedShiftGains,
    quantise_aero,
    quantise_gear,
    quantise_shift,
)
from firmware_model.fixed_prefilter import FixedFilterGains, quantise_filter
from firmware_model.fixed_restart import FixedRestart, restart_design
from firmware_model.q_formats import Affine, FixedFormats, affine, derive_formats

#: The speed inputs in prefilter order (wheel: the driven axle's two wheels, summed).
SPEED_INPUTS = ("engine_speed", "turbine_speed", "output_speed", "wheel_speed")
#: Largest raw table the gear and shift-flag lookups are built over (8-bit signals).
MAX_ENUM_BITS = 8
#: Initial ATF temperature before the first valid sample [degC]: the float estimator's.
INITIAL_ATF = DEFAULT_ATF


@dataclass(frozen=True)
class RawOutput:
    """SI (torque format) to the raw value of one estimate-frame signal, saturated."""

    signal: str
    scale: Affine
    raw_low: int
    raw_high: int


@dataclass(frozen=True)
class FixedDesign:
    """All constants of the fixed-point estimator."""

    formats: FixedFormats
    inputs: dict[str, Affine]  # raw (wheel: sum of two raws) -> speed/temperature format
    plausible_speed: int  # |speed| above this (speed format) is an implausible input
    min_wheel_speed: int  # |prefiltered wheel speed| below this (speed format): LOW_SPEED
    gear_table: tuple[int, ...]  # raw gear -> designed gear number, 0 = unsupported
    shift_table: tuple[int, ...]  # raw shift flag -> 0/1
    filters: tuple[FixedFilterGains, FixedFilterGains, FixedFilterGains, FixedFilterGains]
    gears: dict[int, FixedGearGains]
    shift: FixedShiftGains
    aero: FixedAero | None  # the observer's aero feedforward, None with it off
    brake: FixedBrake  # the braking decision, and the hold ([brakes] hold_load_torque)
    brake_torque: FixedBrakeTorque | None  # from the pressure ([brakes] pressure_gain > 0)
    load_step: FixedLoadStep | None  # the load-step test ([load_step] enabled)
    restart: FixedRestart | None  # the restart after a stop ([observer] restart_after_stop)
    lut: FixedLut
    convergence_ticks: int
    max_hold_ticks: int  # invalid ticks after which the float rule says FAULT
    initial_atf: int
    first_gear: int
    outputs: dict[str, RawOutput]  # load_torque, shaft_torque, turbine_torque
    status_signal: str
    faults_signal: str | None
    wheel_signals: tuple[str, str]


def _si_limit(binding: SignalBinding) -> float:
    """Largest |SI value| the signal's DBC range (else its raw range) allows."""
    lay, conv = binding.layout, binding.conversion
    low = lay.minimum if lay.minimum is not None else lay.physical(lay.raw_min)
    high = lay.maximum if lay.maximum is not None else lay.physical(lay.raw_max)
    return max(abs(conv.to_si(low)), abs(conv.to_si(high)))


def _input_affine(binding: SignalBinding, frac: int, factor: float = 1.0) -> Affine:
    lay, conv = binding.layout, binding.conversion
    return affine(lay.scale * conv.scale * factor, lay.offset * conv.scale + conv.offset, 0, frac)


def _enum_table(binding: SignalBinding, what: str) -> list[float]:
    lay = binding.layout
    if lay.length > MAX_ENUM_BITS or lay.signed:
        raise ConfigError(
            f'Expected signal "{lay.name}" ({what}) unsigned with <= {MAX_ENUM_BITS} bits for the '
            f"fixed-point model, but got {lay.length} bits{' signed' if lay.signed else ''}"
        )
    return [binding.conversion.to_si(lay.physical(raw)) for raw in range(1 << lay.length)]


def _gear_table(binding: SignalBinding, gears: set[int]) -> tuple[int, ...]:
    values = _enum_table(binding, "gear")
    mapping = binding.gear_values
    out = []
    for raw, value in enumerate(values):
        gear = mapping.get(raw, 0) if mapping is not None else int(value)
        out.append(gear if gear in gears else 0)
    return tuple(out)


def _output(binding: SignalBinding, torque_frac: int) -> RawOutput:
    lay, conv = binding.layout, binding.conversion
    scale = 1.0 / (conv.scale * lay.scale)
    offset = -(conv.offset / conv.scale + lay.offset) / lay.scale
    low = lay.raw_min if lay.minimum is None else max(lay.raw_min, round(
        (lay.minimum - lay.offset) / lay.scale))
    high = lay.raw_max if lay.maximum is None else min(lay.raw_max, round(
        (lay.maximum - lay.offset) / lay.scale))
    return RawOutput(lay.name, affine(scale, offset, torque_frac, 0), low, high)


def hold_ticks(dt: float, max_hold: float) -> int:
    """Invalid ticks n at which the float estimator's summed ``n * dt`` first exceeds
    ``max_hold`` (summed in float, as it does, so the integer rule flips on the same tick)."""
    total, n = 0.0, 0
    while total <= max_hold:
        total += dt
        n += 1
    return n


def unported(params: EstimatorParameters) -> list[str]:
    """What of ``params`` the fixed-point model does not compute (each with the reason); empty
    when the port is the float estimator with these parameters."""
    reasons = []
    if params.adaptation.enabled:
        reasons.append(
            "[adaptation] enabled = true: the adaptation stage (mass, grade, kappa, the "
            "mass-scheduled gains, the kinematic grade) is not in the firmware yet; give "
            "--no-adapt (export-c, bench, daemon) or set [adaptation] enabled = false in --params")
    return reasons


def firmware_parameters(path: Path | None = None) -> EstimatorParameters:
    """The estimator parameters (the file at ``path``, else the shipped ones) with the
    adaptation stage off: what the firmware's own paths (the MISRA check, the benchmark, the
    firmware tests) build, so they do not depend on the shipped ``[adaptation] enabled`` (the
    stage is not ported: :func:`unported`)."""
    params = load_parameters(path)
    return replace(params, adaptation=replace(params.adaptation, enabled=False))


def check_ported(params: EstimatorParameters, what: str) -> None:
    """Refuse parameters the port would drop (:func:`unported`): a :class:`ConfigError`."""
    reasons = unported(params)
    if reasons:
        raise ConfigError(f"{what}: Expected estimator parameters the fixed-point model "
                          f"computes, but got {'; '.join(reasons)}")


def build_design(signal_map: SignalMap, params: EstimatorParameters, lut: TorqueLut) -> FixedDesign:
    """Derive the formats and quantise every constant (see module doc); parameters the port
    does not compute are refused (:func:`check_ported`)."""
    check_ported(params, "fixed-point model")
    inputs = signal_map.inputs
    left, right = signal_map.vehicle.driven_wheels
    missing = [n for n in ("engine_speed", "turbine_speed", "output_speed", left, right,
                           "atf_temperature", "gear", "shift_active") if n not in inputs]
    if missing:
        raise ConfigError(f"Expected the signal map to bind {missing} for the fixed-point model")
    wl, wr = inputs[left], inputs[right]
    if (wl.layout.scale, wl.layout.offset, wl.conversion) != (
            wr.layout.scale, wr.layout.offset, wr.conversion):
        raise ConfigError(
            f'Expected wheel signals "{wl.signal}" and "{wr.signal}" with equal scaling for the '
            "fixed-point model (it converts their raw sum), but they differ"
        )
    dt = params.observer.dt
    pf = params.prefilter
    vehicle = params.vehicle
    filters = [SpeedFilterDesign(getattr(pf, name), dt) for name in SPEED_INPUTS]
    max_speed = max(_si_limit(inputs[n]) for n in ("engine_speed", "turbine_speed",
                                                   "output_speed", left))
    outputs = signal_map.outputs
    formats = derive_formats(
        max_speed=max_speed,
        max_output_torque=max(_si_limit(outputs[n]) for n in ("load_torque", "shaft_torque")),
        max_temperature=_si_limit(inputs["atf_temperature"]),
        max_speed_gain_per_s=max(f.gain_acceleration for f in filters),
        max_table_torque=float(abs(lut.values).max()),
    )
    s, t = formats.speed.frac_bits, formats.temperature.frac_bits
    float_design = estimator_design(params)
    designs = float_design.gears
    rho = max(d.spectral_radius for d in designs.values())
    plausible = min(MAX_PLAUSIBLE_SPEED * formats.speed.one, formats.speed.int_max)
    status = outputs.get("estimator_status")
    if status is None:
        raise ConfigError("Expected the signal map to bind estimator_status")
    faults = outputs.get("estimator_faults")
    return FixedDesign(
        formats=formats,
        inputs={
            "engine_speed": _input_affine(inputs["engine_speed"], s),
            "turbine_speed": _input_affine(inputs["turbine_speed"], s),
            "output_speed": _input_affine(inputs["output_speed"], s),
            "wheel_speed": _input_affine(wl, s, 0.5),
            "atf_temperature": _input_affine(inputs["atf_temperature"], t),
        },
        plausible_speed=int(plausible),
        min_wheel_speed=formats.speed.quantise(params.observer.min_speed / vehicle.tire_radius),
        gear_table=_gear_table(inputs["gear"], set(designs)),
        shift_table=tuple(int(v != 0.0) for v in _enum_table(inputs["shift_active"], "shift")),
        filters=tuple(quantise_filter(f, formats) for f in filters),  # type: ignore[arg-type]
        gears={g: quantise_gear(d, formats) for g, d in designs.items()},
        shift=quantise_shift(design_shift_observer(params), formats),
        aero=quantise_aero(vehicle.tire_radius**3 * vehicle.aero_drag_coefficient, formats)
        if params.observer.aero_feedforward else None,
        brake=brake_design(signal_map, params, formats),
        brake_torque=brake_torque_design(
            signal_map, params, formats, float_design.load_answers,
            quantise_aero(vehicle.tire_radius**3 * vehicle.aero_drag_coefficient, formats)),
        load_step=load_step_design(designs, float_design.filters[2], float_design.filters[3],
                                   params.load_step, dt, formats),
        restart=restart_design(params, formats),
        lut=FixedLut(lut, formats),
        convergence_ticks=math.ceil(
            math.log(params.observer.convergence_tolerance) / math.log(rho)),
        max_hold_ticks=hold_ticks(dt, params.observer.max_hold_time),
        initial_atf=formats.temperature.quantise(INITIAL_ATF),
        first_gear=min(designs),
        outputs={n: _output(outputs[n], formats.torque.frac_bits)
                 for n in ("load_torque", "shaft_torque", "turbine_torque")},
        status_signal=status.signal,
        faults_signal=None if faults is None else faults.signal,
        wheel_signals=(wl.signal, wr.signal),
    )
