"""Re-encode a bench log (powertrain.dbc frames) into the Opel Omega 2001's frames (opendbc).

    python scripts/bench_log_as_opel.py bench.blf opel.blf [--dbc opel_omega_2001.dbc]

A stand-in for a recording from the real car, for the walkthrough in docs/config.md: every
powertrain.dbc input frame is decoded with cantools and its values written, at the same
timestamp, into the Omega's messages (ECU_Data1.RPM, TCU_Data2.InputShaftSpeed and TOT,
TCU_Data1.OutputShaftSpeed, ABS_WheelSpeed in km/h with the bench's 0.287 m tire,
TCU_Data3.CurrentGear with the DBC's value table, ECU_Data2.TPS). The estimate and truth frames
are dropped. Needs opendbc (``pip install opendbc``) unless --dbc is given.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import can
import cantools

TIRE_RADIUS_M = 0.287  # the bench's vehicle.tire_radius_m


def _opel_dbc() -> Path:
    import opendbc

    return Path(opendbc.__file__).parent / "dbc" / "opel_omega_2001.dbc"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source")
    parser.add_argument("out")
    parser.add_argument("--dbc", type=Path, default=None)
    args = parser.parse_args()
    root = Path(__file__).resolve().parents[1]
    ours = cantools.database.load_file(str(root / "dbc" / "powertrain.dbc"))
    opel = cantools.database.load_file(str(args.dbc or _opel_dbc()), strict=False)
    gear_raw = {int(str(name)): raw for raw, name in
                opel.get_message_by_name("TCU_Data3").get_signal_by_name("CurrentGear")
                .choices.items() if str(name).isdigit()}
    by_id = {m.frame_id: m for m in ours.messages if not m.name.startswith("DLS_")}
    state = {"TOT": 80.0, "InputShaftSpeed": 0.0}
    written = 0
    with can.LogReader(args.source) as reader, can.Logger(args.out) as writer:
        for frame in reader:
            message = by_id.get(frame.arbitration_id)
            if message is None or frame.is_error_frame:
                continue
            values = message.decode(bytes(frame.data), decode_choices=False)
            out: list[tuple[str, dict[str, float]]] = []
            if message.name == "TCU_Speeds":
                gear = int(values["TCU_Gear"])
                out.append(("ECU_Data1", {"RPM": round(values["TCU_EngineSpeed"]),
                                          "TorqueResponse": 0, "TorqueLost": 0, "APP": 0,
                                          "TorqueRequest": 0}))
                out.append(("ECU_Data2", {"TPS": round(values["TCU_Throttle"])}))
                out.append(("TCU_Data1", {"TorqueRequest1": 0, "TorqueRequest2": 0,
                                          "OutputShaftSpeed": round(values["TCU_OutputSpeed"])}))
                state["InputShaftSpeed"] = round(values["TCU_TurbineSpeed"])
                out.append(("TCU_Data2", dict(state)))
                out.append(("TCU_Data3", {"CurrentGear": gear_raw.get(gear, 0),
                                          "SelectorPosition": 4, "AutoNeutralActive": 0,
                                          "WinterModeActive": 0, "SportModeActive": 0,
                                          "TCC_State": 0}))
            elif message.name == "ABS_WheelSpeeds":
                kmh = {corner: values[f"ABS_WheelSpeed{corner}"] * 2 * math.pi / 60
                       * TIRE_RADIUS_M * 3.6 for corner in ("FL", "FR", "RL", "RR")}
                out.append(("ABS_WheelSpeed", {
                    "FrontLeftWheelSpeed": kmh["FL"], "FrontRightWheelSpeed": kmh["FR"],
                    "RearLeftWheelSpeed": kmh["RL"], "RearRightWheelSpeed": kmh["RR"],
                    "FrontLeftWheelErrorFlag": 0, "FrontRightWheelErrorFlag": 0,
                    "RearLeftWheelErrorFlag": 0, "RearRightWheelErrorFlag": 0}))
            elif message.name == "TCU_Temperatures":
                state["TOT"] = round(values["TCU_AtfTemperature"])
                continue  # carried with the next TCU_Data2
            for name, signals in out:
                target = opel.get_message_by_name(name)
                data = target.encode(signals, scaling=True, strict=False)
                writer.on_message_received(can.Message(
                    timestamp=frame.timestamp, arbitration_id=target.frame_id,
                    is_extended_id=False, data=data))
                written += 1
    print(f"wrote {written} Opel Omega frames to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
