"""The signal map: fixed logical names of dls-can bound to signals of a DBC.

The estimator speaks only logical names (``output_speed``, ``wheel_speed_fl``, ``load_torque``
...) in SI units. A :class:`SignalMap` binds each to a DBC message and signal, with the unit
conversion, cycle time and E2E settings that go with it. :meth:`SignalMap.default` uses the
shipped ``powertrain.dbc``; :meth:`SignalMap.from_toml` reads a user's config (see
``docs/config.md``), which may point at the user's own DBC and map names and units without code
changes. Mistakes raise :class:`~dls_can.errors.ConfigError` naming the key, message or signal and
suggesting close matches.
"""

from __future__ import annotations

import difflib
import functools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cantools.database.can import Database, Message

from dls_can.core.toml_files import load_toml
from dls_can.errors import ConfigError, DbcError
from dls_can.signals.arxml import AutosarE2e, e2e_settings_from_arxml
from dls_can.signals.dbc_catalogue import DbcCatalogue
from dls_can.signals.dbc_files import POWERTRAIN_DBC
from dls_can.signals.e2e import E2eSettings, e2e_settings_from_dbc
from dls_can.signals.frame_ids import CAN_EFF_FLAG as CAN_EFF_FLAG  # (re-exports)
from dls_can.signals.frame_ids import format_frame_id as format_frame_id
from dls_can.signals.frame_ids import frame_key as frame_key
from dls_can.signals.gear_values import GEAR_RANGE as GEAR_RANGE  # (re-export)
from dls_can.signals.gear_values import gear_values
from dls_can.signals.layout import SignalLayout, layout_of
from dls_can.signals.units import SignalKind, UnitConversion, conversion_for

#: Logical input names and what they measure.
INPUT_KINDS: dict[str, SignalKind] = {
    "engine_speed": SignalKind.SHAFT_SPEED,
    "turbine_speed": SignalKind.SHAFT_SPEED,
    "output_speed": SignalKind.SHAFT_SPEED,
    "wheel_speed_fl": SignalKind.WHEEL_SPEED,
    "wheel_speed_fr": SignalKind.WHEEL_SPEED,
    "wheel_speed_rl": SignalKind.WHEEL_SPEED,
    "wheel_speed_rr": SignalKind.WHEEL_SPEED,
    "atf_temperature": SignalKind.TEMPERATURE,
    "gear": SignalKind.ENUM,
    "shift_active": SignalKind.ENUM,
    "throttle": SignalKind.PERCENT,
    "longitudinal_acceleration": SignalKind.ACCELERATION,
    "brake_switch": SignalKind.ENUM,
    "brake_pressure": SignalKind.PRESSURE,
}
#: Logical output names (all in one message, the estimate frame) and what they carry.
OUTPUT_KINDS: dict[str, SignalKind] = {
    "load_torque": SignalKind.TORQUE,
    "shaft_torque": SignalKind.TORQUE,
    "turbine_torque": SignalKind.TORQUE,
    "estimator_status": SignalKind.ENUM,
    "estimator_faults": SignalKind.ENUM,
}
INPUT_NAMES = tuple(INPUT_KINDS)
OUTPUT_NAMES = tuple(OUTPUT_KINDS)

#: The default binding: logical name -> (message, signal) in powertrain.dbc.
DEFAULT_BINDINGS: dict[str, tuple[str, str]] = {
    "engine_speed": ("TCU_Speeds", "TCU_EngineSpeed"),
    "turbine_speed": ("TCU_Speeds", "TCU_TurbineSpeed"),
    "output_speed": ("TCU_Speeds", "TCU_OutputSpeed"),
    "gear": ("TCU_Speeds", "TCU_Gear"),
    "shift_active": ("TCU_Speeds", "TCU_ShiftActive"),
    "throttle": ("TCU_Speeds", "TCU_Throttle"),
    "wheel_speed_fl": ("ABS_WheelSpeeds", "ABS_WheelSpeedFL"),
    "wheel_speed_fr": ("ABS_WheelSpeeds", "ABS_WheelSpeedFR"),
    "wheel_speed_rl": ("ABS_WheelSpeeds", "ABS_WheelSpeedRL"),
    "wheel_speed_rr": ("ABS_WheelSpeeds", "ABS_WheelSpeedRR"),
    "atf_temperature": ("TCU_Temperatures", "TCU_AtfTemperature"),
    "longitudinal_acceleration": ("ESC_Motion", "ESC_LongAccel"),
    "brake_switch": ("ESC_Motion", "ESC_BrakeSwitch"),
    "brake_pressure": ("ESC_Motion", "ESC_BrakePressure"),
    "load_torque": ("DLS_Estimate", "DLS_LoadTorque"),
    "shaft_torque": ("DLS_Estimate", "DLS_ShaftTorque"),
    "turbine_torque": ("DLS_Estimate", "DLS_TurbineTorque"),
    "estimator_status": ("DLS_Estimate", "DLS_Status"),
    "estimator_faults": ("DLS_Estimate", "DLS_FaultReason"),
}
#: Inputs not needed by the estimator; they may be left unmapped.
OPTIONAL_INPUTS = ("throttle", "longitudinal_acceleration", "brake_switch", "brake_pressure")
#: Optional inputs the estimator uses when they are mapped, and what for (``dls-can signals``).
#: Their values count only while their message is valid (a stale brake switch or accelerometer
#: reads as not available).
USED_OPTIONAL_INPUTS: dict[str, str] = {
    "longitudinal_acceleration": "adaptation: the grade from the accelerometer (a_x = V' + g sin)",
    "brake_switch": "brakes: adaptation frozen while the pedal is pressed; T_L held through "
                    "the brake without a pressure",
    "brake_pressure": "brakes: braking above [brakes] pressure_threshold (with or without the "
                      "switch); the brake torque from it, with a learned gain, kept out of T_L",
}

#: Cycle times accepted [ms]: timeouts are derived from them, so NaN, inf or 0 would switch
#: timeout detection off. 1 ms is the fastest cyclic CAN message in use; real cars' DBCs have
#: slow status messages at 100 s (opendbc's SelectDriveModeData2), and 10 min bounds those.
CYCLE_TIME_MS = (1.0, 600_000.0)

#: Why an input cannot be left out, added to the error when it is missing.
_WHY_NEEDED = {
    "output_speed": (
        ". The observer needs the transmission output-shaft speed (rpm or rad/s) beside the "
        "wheel speeds: the drive-shaft twist between its two ends is what gives the shaft "
        "torque, and a vehicle speed (km/h) is the wheel end only. Map an output-shaft or "
        "transmission-output speed signal, or compute it from the wheel speeds upstream"),
    "turbine_speed": (". The turbine torque model needs the turbine (input-shaft) speed with the "
                      "engine speed: their ratio is the converter's speed ratio"),
}


@dataclass(frozen=True, slots=True)
class VehicleSettings:
    """Vehicle facts the signal layer needs: tire radius (km/h wheel speeds) and driven axle.

    The tire radius is the estimator parameters' ``vehicle.tire_radius`` (one source): the map
    is built with it, and a map file may repeat it under ``[vehicle] tire_radius_m`` only if
    the two agree (see :func:`build_signal_map`).
    """

    tire_radius_m: float
    driven_axle: str = "front"

    @property
    def driven_wheels(self) -> tuple[str, str]:
        """The two logical wheel-speed names averaged into ``Sample.wheel_speed``."""
        return ("wheel_speed_fl", "wheel_speed_fr") if self.driven_axle == "front" else (
            "wheel_speed_rl", "wheel_speed_rr")


@dataclass(frozen=True, slots=True)
class DecoderSettings:
    """Validation settings: timeouts, recovery hysteresis, counter tolerance, required inputs."""

    timeout_cycles: float = 3.0
    recovery_frames: int = 3
    max_counter_skips: int = 2
    error_limit: int = 3
    required: tuple[str, ...] = ()
    #: How long the newest valid ATF temperature is held once its message is stale [s]
    #: (TEMPERATURE_HELD; INPUT_TIMEOUT beside it after this). See docs/estimator.md.
    temperature_hold_s: float = 30.0


@dataclass(frozen=True, slots=True)
class SignalBinding:
    """One logical name bound to one DBC signal, with the conversion to SI."""

    logical: str
    kind: SignalKind
    message: str
    frame_id: int
    layout: SignalLayout
    conversion: UnitConversion
    required: bool
    gear_values: Mapping[int, int] | None = None
    is_extended: bool = False  # the message has a 29-bit ID

    @property
    def key(self) -> int:
        """The message's :func:`frame_key`."""
        return frame_key(self.frame_id, self.is_extended)

    @property
    def signal(self) -> str:
        """The DBC signal name."""
        return self.layout.name

    @property
    def unit(self) -> str:
        """The CAN-side unit (DBC unit or the config's override)."""
        return self.conversion.unit

    @property
    def si_unit(self) -> str:
        """The unit of the value dls-can uses."""
        return self.kind.si_unit


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """A message the signal layer decodes or encodes: its timing, E2E and bound signals."""

    name: str
    frame_id: int
    length: int
    cycle_time_s: float | None
    e2e: E2eSettings | None
    bindings: tuple[SignalBinding, ...]
    cycle_source: str = "dbc"  # "dbc", "config", "log" (measured) or "none"
    is_extended: bool = False  # a 29-bit ID

    @property
    def key(self) -> int:
        """The message's :func:`frame_key` (how :attr:`SignalMap.input_messages` is keyed)."""
        return frame_key(self.frame_id, self.is_extended)


@dataclass(frozen=True)
class SignalMap:
    """Logical names bound to DBC signals, plus vehicle and decoder settings."""

    inputs: dict[str, SignalBinding]
    outputs: dict[str, SignalBinding]
    input_messages: dict[int, MessageSpec]  # by frame_key (ID, extended flag)
    output_message: MessageSpec
    vehicle: VehicleSettings
    decoder: DecoderSettings
    database: Database = field(repr=False)
    sources: tuple[str, ...] = ()
    #: What the loader skipped, assumed or supplied, and why (shown by signals and decode).
    notes: tuple[str, ...] = ()

    @property
    def input_frame_ids(self) -> frozenset[int]:
        """Frame keys (:func:`frame_key`) of every input message (for kernel receive filters)."""
        return frozenset(self.input_messages)

    @property
    def required_inputs(self) -> tuple[str, ...]:
        """Logical inputs the estimator cannot do without."""
        return self.decoder.required

    @classmethod
    def default(cls, *, tire_radius_m: float | None = None) -> SignalMap:
        """The default map onto the shipped ``powertrain.dbc``.

        ``tire_radius_m``: the estimator parameters' ``vehicle.tire_radius`` (default: the
        shipped parameters').
        """
        return build_signal_map({}, base_dir=None, source="default", tire_radius_m=tire_radius_m)

    @classmethod
    def from_toml(cls, path: str | Path, *, tire_radius_m: float | None = None) -> SignalMap:
        """Read a signal-map config (TOML); ConfigError names the file and the bad key.

        ``tire_radius_m``: the estimator parameters' ``vehicle.tire_radius``; a file that
        states ``[vehicle] tire_radius_m`` too must agree with it (ConfigError otherwise).
        """
        file = Path(path)
        config = load_toml(file, "signal-map config")
        try:
            return build_signal_map(config, base_dir=file.parent, source=str(file),
                                    tire_radius_m=tire_radius_m)
        except ConfigError as exc:
            raise ConfigError(f"{file}: {exc}") from exc

    def missing_cycle_times(self) -> list[MessageSpec]:
        """Input messages without a cycle time (neither the DBC nor the config gives one)."""
        return [spec for spec in self.input_messages.values() if spec.cycle_time_s is None]

    def require_cycle_times(self, why: str) -> None:
        """ConfigError naming every input message without a cycle time (``why`` needs them)."""
        missing = self.missing_cycle_times()
        if missing:
            names = ", ".join(f'"{m.name}" (0x{m.frame_id:X})' for m in missing)
            first = missing[0].name
            raise ConfigError(
                f"{why}: Expected a cycle time for every input message (GenMsgCycleTime in the "
                f"DBC or [messages.{first}] cycle_time_ms), but got none for {names}")

    def describe(self) -> list[dict[str, Any]]:
        """One row per logical name: message, frame ID, signal, units, scaling, timing, E2E."""
        rows = []
        for direction, bindings in (("input", self.inputs), ("output", self.outputs)):
            for binding in bindings.values():
                spec = (self.input_messages.get(binding.key) if direction == "input"
                        else self.output_message)
                assert spec is not None
                e2e = spec.e2e
                rows.append({
                    "name": binding.logical,
                    "direction": direction,
                    "required": binding.required,
                    "message": binding.message,
                    "frame_id": binding.frame_id,
                    "extended": binding.is_extended,
                    "signal": binding.signal,
                    "unit": binding.unit,
                    "si_unit": binding.si_unit,
                    "scale": binding.layout.scale,
                    "offset": binding.layout.offset,
                    "to_si_scale": binding.conversion.scale,
                    "to_si_offset": binding.conversion.offset,
                    "cycle_time_ms": None if spec.cycle_time_s is None
                    else round(spec.cycle_time_s * 1000.0, 3),
                    "cycle_source": spec.cycle_source,
                    "unit_assumed": binding.conversion.assumed,
                    "crc_signal": e2e.crc_signal if e2e else None,
                    "counter_signal": e2e.counter_signal if e2e else None,
                    "data_id": e2e.data_id if e2e else None,
                })
        return rows


_TOP_KEYS = {"dbc", "vehicle", "decoder", "inputs", "outputs", "messages"}
_VEHICLE_KEYS = {"tire_radius_m", "driven_axle"}
_DECODER_KEYS = {"timeout_cycles", "recovery_frames", "max_counter_skips", "error_limit",
                 "required", "temperature_hold_s"}
_BINDING_KEYS = {"message", "signal", "unit", "gear_values"}
_MESSAGE_KEYS = {"cycle_time_ms", "e2e", "e2e_data_id", "crc_signal", "counter_signal"}


def _suggest(name: str, candidates: Iterable[str]) -> str:
    matches = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.5)
    return f"; did you mean {', '.join(repr(m) for m in matches)}?" if matches else ""


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigError(
                f"unknown key {where}{key!r}, expected one of {sorted(allowed)}"
                f"{_suggest(key, allowed)}"
            )


def _table(config: Mapping[str, Any], key: str) -> dict[str, Any]:
    value = config.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"Expected [{key}] to be a table, but got {type(value).__name__}")
    return value


def _find_message(db: DbcCatalogue, name: str, what: str) -> Message:
    try:
        return db.get_message_by_name(name)
    except KeyError:
        skipped = db.skipped_reason(name)
        if skipped is not None:
            raise ConfigError(f'{what}: Expected message "{name}" in the DBC, but cantools '
                              f"cannot read it: {skipped}") from None
        names = [m.name for m in db.messages]
        raise ConfigError(
            f'{what}: Expected message "{name}" in the DBC, but it has none of that name'
            f"{_suggest(name, names)}"
        ) from None


def _binding(logical: str, kind: SignalKind, cfg: Mapping[str, Any], db: DbcCatalogue,
             vehicle: VehicleSettings, required: bool, what: str) -> SignalBinding:
    _check_keys(cfg, _BINDING_KEYS, f"in {what}: ")
    if "message" not in cfg or "signal" not in cfg:
        raise ConfigError(f"{what}: Expected keys `message` and `signal`, but got {sorted(cfg)}")
    message = _find_message(db, str(cfg["message"]), what)
    try:
        signal = message.get_signal_by_name(str(cfg["signal"]))
    except KeyError:
        elsewhere = [m.name for m in db.messages
                     if any(s.name == cfg["signal"] for s in m.signals)]
        hint = f"; it is in message {elsewhere}" if elsewhere else _suggest(
            str(cfg["signal"]), [s.name for s in message.signals])
        raise ConfigError(
            f'{what}: Expected signal "{cfg["signal"]}" in message "{message.name}" '
            f"(0x{message.frame_id:X}), but it has none of that name{hint}"
        ) from None
    try:
        layout = layout_of(message, signal)
    except DbcError as exc:
        raise ConfigError(f"{what}: {exc}") from exc
    unit = str(cfg.get("unit", signal.unit or ""))
    conversion = conversion_for(unit, kind, tire_radius_m=vehicle.tire_radius_m,
                                what=f'{what} (signal "{signal.name}")')
    gears = gear_values(cfg, signal.choices, what) if logical == "gear" else None
    return SignalBinding(logical, kind, message.name, message.frame_id, layout, conversion,
                         required, gears, bool(message.is_extended_frame))


@functools.cache
def _shipped_tire_radius() -> float:
    """The shipped estimator parameters' ``vehicle.tire_radius`` [m]."""
    from dls_can.core.parameters import load_parameters

    return float(load_parameters().vehicle.tire_radius)


def _vehicle(config: Mapping[str, Any], tire_radius_m: float | None) -> VehicleSettings:
    table = _table(config, "vehicle")
    _check_keys(table, _VEHICLE_KEYS, "in [vehicle]: ")
    radius = table.get("tire_radius_m")
    if radius is not None and (isinstance(radius, bool) or not isinstance(radius, int | float)
                               or not 0.1 <= radius <= 1.5):
        raise ConfigError(f"Expected [vehicle] tire_radius_m in 0.1..1.5 m, but got {radius!r}")
    if tire_radius_m is not None:
        if radius is not None and abs(radius - tire_radius_m) > 1e-9:
            raise ConfigError(
                f"Expected [vehicle] tire_radius_m to equal the estimator parameters' "
                f"vehicle.tire_radius ({tire_radius_m:g} m), but got {radius:g} m: the tire "
                f"radius is one parameter; give it once, in the estimator parameters (--params)")
        radius = tire_radius_m
    elif radius is None:
        radius = _shipped_tire_radius()
    axle = table.get("driven_axle", "front")
    if axle not in ("front", "rear"):
        raise ConfigError(f'Expected [vehicle] driven_axle "front" or "rear", but got {axle!r}')
    return VehicleSettings(float(radius), axle)


def _number(table: Mapping[str, Any], key: str, default: float, where: str) -> float:
    """A finite number (int or float, not a bool or a string) from ``table``."""
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"Expected {where} {key} to be a finite number, but got {value!r}")
    return float(value)


def _integer(table: Mapping[str, Any], key: str, default: int, where: str) -> int:
    """An integer (not a bool, not a float such as 2.7) from ``table``."""
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"Expected {where} {key} to be an integer, but got {value!r}")
    return value


def _decoder(config: Mapping[str, Any], vehicle: VehicleSettings) -> DecoderSettings:
    table = _table(config, "decoder")
    _check_keys(table, _DECODER_KEYS, "in [decoder]: ")
    default_required = ("engine_speed", "turbine_speed", "output_speed", *vehicle.driven_wheels,
                        "atf_temperature", "gear", "shift_active")
    required = tuple(table.get("required", default_required))
    for name in required:
        if name not in INPUT_KINDS:
            raise ConfigError(f"[decoder] required: unknown input {name!r}"
                              f"{_suggest(name, INPUT_KINDS)}")
    settings = DecoderSettings(
        timeout_cycles=_number(table, "timeout_cycles", 3.0, "[decoder]"),
        recovery_frames=_integer(table, "recovery_frames", 3, "[decoder]"),
        max_counter_skips=_integer(table, "max_counter_skips", 2, "[decoder]"),
        error_limit=_integer(table, "error_limit", 3, "[decoder]"),
        required=required,
        temperature_hold_s=_number(table, "temperature_hold_s", 30.0, "[decoder]"),
    )
    checks = [("timeout_cycles", settings.timeout_cycles, 1.0, 100.0),
              ("recovery_frames", settings.recovery_frames, 1, 1000),
              ("max_counter_skips", settings.max_counter_skips, 0, 14),
              ("error_limit", settings.error_limit, 1, 1000),
              ("temperature_hold_s", settings.temperature_hold_s, 0.0, 600.0)]
    for key, value, low, high in checks:
        if not low <= value <= high:
            raise ConfigError(f"Expected [decoder] {key} in {low}..{high}, but got {value}")
    return settings


def _message_spec(message: Message, bindings: tuple[SignalBinding, ...],
                  overrides: Mapping[str, Any]) -> MessageSpec:
    where = f"[messages.{message.name}]"
    _check_keys(overrides, _MESSAGE_KEYS, f"in {where}: ")
    cycle_ms = overrides.get("cycle_time_ms", message.cycle_time)
    source = "config" if "cycle_time_ms" in overrides else ("dbc" if cycle_ms else "none")
    invalid = (isinstance(cycle_ms, bool) or not isinstance(cycle_ms, int | float)
               or not (cycle_ms == 0 or CYCLE_TIME_MS[0] <= cycle_ms <= CYCLE_TIME_MS[1]))
    if source != "none" and invalid:
        given = f"{where} cycle_time_ms" if source == "config" else "GenMsgCycleTime"
        raise ConfigError(
            f'message "{message.name}" (0x{message.frame_id:X}): Expected {given} in '
            f"{CYCLE_TIME_MS[0]:g}..{CYCLE_TIME_MS[1]:g} ms (or 0: none, measured from the log),"
            f" but got {cycle_ms!r}")
    if overrides.get("e2e", True) is False:
        e2e = None
    else:
        try:
            e2e = e2e_settings_from_dbc(
                message,
                data_id=overrides.get("e2e_data_id"),
                crc_signal=overrides.get("crc_signal"),
                counter_signal=overrides.get("counter_signal"),
            )
            if e2e is None and overrides.get("crc_signal") is None:
                e2e = e2e_settings_from_arxml(message)
        except DbcError as exc:
            raise ConfigError(str(exc)) from exc
    return MessageSpec(message.name, message.frame_id, message.length,
                       float(cycle_ms) / 1000.0 if cycle_ms else None, e2e, bindings, source,
                       bool(message.is_extended_frame))


def _check_bindings(inputs: Mapping[str, SignalBinding],
                    outputs: Mapping[str, SignalBinding]) -> None:
    """One DBC signal feeds one logical input; no signal has scale 0; outputs scale upwards."""
    seen: dict[tuple[str, str], str] = {}
    for name, binding in inputs.items():
        other = seen.setdefault((binding.message, binding.signal), name)
        if other != name:
            raise ConfigError(f"[inputs.{name}]: Expected its own DBC signal, but "
                              f"{binding.message}.{binding.signal} is also [inputs.{other}]")
    for section, bindings in (("inputs", inputs), ("outputs", outputs)):
        for name, binding in bindings.items():
            scale = binding.layout.scale
            if scale == 0 or (section == "outputs" and scale < 0):
                raise ConfigError(
                    f'[{section}.{name}]: Expected signal "{binding.signal}" to have a '
                    f"{'positive' if section == 'outputs' else 'non-zero'} DBC scale, but got "
                    f"{scale:g}")


def build_signal_map(config: Mapping[str, Any], *, base_dir: Path | None, source: str,
                     tire_radius_m: float | None = None) -> SignalMap:
    """Build a SignalMap from a parsed config (``{}`` gives the default map).

    The tire radius (km/h, m/s or mph wheel speeds to rad/s) is ``tire_radius_m``, the estimator
    parameters' ``vehicle.tire_radius``, when given; ``[vehicle] tire_radius_m`` in the config
    must then agree with it. Without it (commands that take no estimator parameters, such as
    ``dls-can decode``) the config's value is used, else the shipped parameters'.
    """
    _check_keys(config, _TOP_KEYS, "")
    db = DbcCatalogue.from_config(config.get("dbc", POWERTRAIN_DBC), base_dir)
    notes: list[str] = []
    vehicle = _vehicle(config, tire_radius_m)
    decoder = _decoder(config, vehicle)
    message_cfg = _table(config, "messages")
    for name, entry in message_cfg.items():
        _find_message(db, name, f"[messages.{name}]")
        if not isinstance(entry, dict):
            raise ConfigError(f"[messages.{name}]: Expected a table of the message's settings, "
                              f"but got {type(entry).__name__} {entry!r}")
    out_message, out_signal = DEFAULT_BINDINGS["load_torque"]
    if not _table(config, "outputs") and not db.has(out_message, out_signal):
        notes.append(db.add_shipped_outputs())
    bound: dict[str, dict[str, SignalBinding]] = {}
    for section, kinds in (("inputs", INPUT_KINDS), ("outputs", OUTPUT_KINDS)):
        table = _table(config, section)
        for key in table:
            if key not in kinds:
                raise ConfigError(f"unknown logical name [{section}.{key}], expected one of "
                                  f"{list(kinds)}{_suggest(key, kinds)}")
        result: dict[str, SignalBinding] = {}
        for logical, kind in kinds.items():
            cfg = table.get(logical)
            if cfg is False:  # an optional input left out on purpose (e.g. a bench comparison)
                if section == "inputs" and logical not in decoder.required:
                    continue
                raise ConfigError(f"[{section}.{logical}]: Expected a mapping table (false "
                                  f"leaves out only an optional input), but got false for a "
                                  f"required {section[:-1]}")
            if cfg is None:
                message, signal = DEFAULT_BINDINGS[logical]
                present = any(m.name == message and any(s.name == signal for s in m.signals)
                              for m in db.messages)
                if not present:
                    if section == "outputs" and logical in ("estimator_faults",):
                        continue
                    if section == "inputs" and logical not in decoder.required:
                        continue
                    why = _WHY_NEEDED.get(logical, "")
                    raise ConfigError(f"[{section}.{logical}]: Expected a mapping (message, "
                                      f"signal), since the DBC has no {message}.{signal}{why}")
                cfg = {"message": message, "signal": signal}
            if not isinstance(cfg, dict):
                raise ConfigError(f"[{section}.{logical}]: Expected a table, got {cfg!r}")
            required = section == "outputs" or logical in decoder.required
            result[logical] = _binding(logical, kind, cfg, db, vehicle, required,
                                       f"[{section}.{logical}]")
        bound[section] = result
    inputs, outputs = bound["inputs"], bound["outputs"]
    _check_bindings(inputs, outputs)
    used = [db.get_message_by_name(b.message) for b in (*inputs.values(), *outputs.values())]
    sent = db.get_message_by_name(next(iter(outputs.values())).message) if outputs else None
    merged, skipped = db.resolve(used, sent)
    notes.extend(skipped)
    notes.extend(f"[inputs.{b.logical}] {b.message}.{b.signal}: {b.conversion.assumed}"
                 for b in inputs.values() if b.conversion.assumed)
    input_messages: dict[int, MessageSpec] = {}
    for frame in sorted({b.key for b in inputs.values()}):
        members = tuple(b for b in inputs.values() if b.key == frame)
        in_message = merged.get_message_by_name(members[0].message)
        input_messages[frame] = _message_spec(in_message, members,
                                              message_cfg.get(in_message.name, {}))
    output_ids = {b.message for b in outputs.values()}
    if len(output_ids) != 1:
        names = {b.logical: b.message for b in outputs.values()}
        raise ConfigError(f"Expected every output in one message (one estimate frame), "
                          f"but got {names}")
    out_spec_message = merged.get_message_by_name(output_ids.pop())
    if frame_key(out_spec_message.frame_id, out_spec_message.is_extended_frame) in input_messages:
        raise ConfigError(f'message "{out_spec_message.name}" is both an input and the output')
    output_spec = _message_spec(out_spec_message, tuple(outputs.values()),
                                message_cfg.get(out_spec_message.name, {}))
    if isinstance(output_spec.e2e, AutosarE2e):
        raise ConfigError(
            f'message "{output_spec.name}": Expected the estimate frame under dls-can\'s CRC-8 '
            f"E2E (the encoders write no AUTOSAR profile yet), but the ARXML declares profile "
            f"{output_spec.e2e.profile} (set [messages.{output_spec.name}] e2e = false)")
    sources = tuple(entry.source for entry in db.loaded)
    return SignalMap(inputs, outputs, input_messages, output_spec, vehicle, decoder, merged,
                     sources or (source,), tuple(notes))
