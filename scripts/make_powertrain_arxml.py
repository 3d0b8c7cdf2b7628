"""Generate dbc/powertrain.arxml, the AUTOSAR 4 twin of dbc/powertrain.dbc.

    python scripts/make_powertrain_arxml.py          # rewrites dbc/powertrain.arxml
    python scripts/make_powertrain_arxml.py tests/data/e2e_p05.dbc tests/data/e2e_p05.arxml \
        P05_Speeds=PROFILE_05:0x1234 P02_Temps=PROFILE_02:0x10,0x11,...   # E2E test systems

canmatrix (a dependency of asammdf, ``pip install dls-can[mdf]``) writes the frames, PDUs,
signals, scaling, ranges, units and cycle times; two things it leaves out are added here with
ElementTree: the frames' names as the DBC's (canmatrix prefixes FRAME_), the base types'
BASE-TYPE-ENCODING (cantools needs it for signedness) and the E2E
protection of each message that has it in the DBC, as an END-TO-END-PROTECTION-SET (category
``DLS_CRC8_SAE_J1850``, the DBC's DlsE2eDataId as DATA-ID; see dls_can/signals/arxml.py).
tests/test_arxml.py checks the result equal to the DBC through cantools.
"""

from __future__ import annotations

import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import canmatrix.formats
import cantools

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "dbc" / "powertrain.dbc"
OUT = ROOT / "dbc" / "powertrain.arxml"
NS = "http://autosar.org/schema/r4.0"
CATEGORY = "DLS_CRC8_SAE_J1850"


def _q(tag: str) -> str:
    return f"{{{NS}}}{tag}"


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    element = ET.SubElement(parent, _q(tag), attrib)
    if text is not None:
        element.text = text
    return element


def _pdu_paths(root: ET.Element) -> dict[str, str]:
    """PDU short name -> its AUTOSAR path, read from the canmatrix output."""
    paths = {}
    for package in root.iter(_q("AR-PACKAGE")):
        package_name = package.findtext(_q("SHORT-NAME"))
        for pdu in package.iter(_q("I-SIGNAL-I-PDU")):
            name = pdu.findtext(_q("SHORT-NAME"))
            if name:
                paths[name] = f"/{package_name}/{name}"
    return paths


def _num(value: float) -> str:
    return repr(int(value)) if float(value).is_integer() else repr(float(value))


def _compu_method(parent: ET.Element, name: str, signal: cantools.database.can.Signal) -> None:
    """SCALE_LINEAR_AND_TEXTTABLE (or LINEAR): scale, offset, raw limits, value table."""
    method = _sub(parent, "COMPU-METHOD")
    _sub(method, "SHORT-NAME", name)
    choices = dict(signal.choices or {})
    _sub(method, "CATEGORY", "SCALE_LINEAR_AND_TEXTTABLE" if choices else "LINEAR")
    scales = _sub(_sub(method, "COMPU-INTERNAL-TO-PHYS"), "COMPU-SCALES")
    linear = _sub(scales, "COMPU-SCALE")
    if signal.minimum is not None:
        _sub(linear, "LOWER-LIMIT", _num(round((signal.minimum - signal.offset) / signal.scale)))
    if signal.maximum is not None:
        _sub(linear, "UPPER-LIMIT", _num(round((signal.maximum - signal.offset) / signal.scale)))
    coeffs = _sub(linear, "COMPU-RATIONAL-COEFFS")
    numerator = _sub(coeffs, "COMPU-NUMERATOR")
    _sub(numerator, "V", _num(signal.offset))
    _sub(numerator, "V", _num(signal.scale))
    _sub(_sub(coeffs, "COMPU-DENOMINATOR"), "V", "1")
    for raw, label in sorted(choices.items()):
        scale = _sub(scales, "COMPU-SCALE")
        _sub(scale, "LOWER-LIMIT", str(int(raw)))
        _sub(scale, "UPPER-LIMIT", str(int(raw)))
        _sub(_sub(scale, "COMPU-CONST"), "VT", str(label))


def _add_semantics(root: ET.Element, source: cantools.database.can.Database) -> None:
    """Scaling, ranges, value tables and units on the system signals (where cantools reads
    them), and each PDU's cycle time."""
    packages = root.find(_q("AR-PACKAGES"))
    assert packages is not None
    package = _sub(packages, "AR-PACKAGE")
    _sub(package, "SHORT-NAME", "DlsSemantics")
    elements = _sub(package, "ELEMENTS")
    signals = {s.name: s for m in source.messages for s in m.signals}
    for system_signal in root.iter(_q("SYSTEM-SIGNAL")):
        name = system_signal.findtext(_q("SHORT-NAME"))
        signal = signals.get(name or "")
        if signal is None:
            continue
        _compu_method(elements, f"CM_{name}", signal)
        conditional = _sub(_sub(_sub(system_signal, "PHYSICAL-PROPS"),
                                "SW-DATA-DEF-PROPS-VARIANTS"), "SW-DATA-DEF-PROPS-CONDITIONAL")
        _sub(conditional, "COMPU-METHOD-REF", f"/DlsSemantics/CM_{name}", DEST="COMPU-METHOD")
        if signal.unit:
            unit = _sub(elements, "UNIT")
            _sub(unit, "SHORT-NAME", f"U_{name}")
            _sub(unit, "DISPLAY-NAME", signal.unit)
            _sub(conditional, "UNIT-REF", f"/DlsSemantics/U_{name}", DEST="UNIT")
    for pdu in root.iter(_q("I-SIGNAL-I-PDU")):
        name = (pdu.findtext(_q("SHORT-NAME")) or "").removeprefix("PDU_")
        cycle = next((m.cycle_time for m in source.messages if m.name == name), None)
        if cycle:
            timing = pdu
            for tag in ("I-PDU-TIMING-SPECIFICATIONS", "I-PDU-TIMING",
                        "TRANSMISSION-MODE-DECLARATION", "TRANSMISSION-MODE-TRUE-TIMING",
                        "CYCLIC-TIMING", "TIME-PERIOD"):
                timing = _sub(timing, tag)
            _sub(timing, "VALUE", repr(cycle / 1000.0))


def generate(dbc: Path = DBC, profiles: dict[str, tuple[str, list[int]]] | None = None) -> str:
    """The twin's text; ``profiles`` gives AUTOSAR E2E (category, data IDs) per message
    instead of the DBC's DlsE2e attributes (for test systems with profile 2 or 5 frames)."""
    with tempfile.TemporaryDirectory() as folder:
        raw = Path(folder) / "raw.arxml"
        canmatrix.formats.dumpp({"": canmatrix.formats.loadp_flat(str(dbc))}, str(raw))
        ET.register_namespace("", NS)
        tree = ET.parse(raw)
    root = tree.getroot()
    for element in root.iter():  # frames named as the DBC's messages (canmatrix adds FRAME_)
        text = element.text or ""
        if element.tag == _q("SHORT-NAME") and text.startswith("FRAME_"):
            element.text = text.removeprefix("FRAME_")
        elif element.tag.endswith("-REF") and "/FRAME_" in text:
            element.text = text.replace("/FRAME_", "/")
    for base in root.iter(_q("SW-BASE-TYPE")):
        name = base.findtext(_q("SHORT-NAME")) or ""
        if base.find(_q("BASE-TYPE-ENCODING")) is None:
            size = base.find(_q("BASE-TYPE-SIZE"))
            encoding = ET.Element(_q("BASE-TYPE-ENCODING"))
            encoding.text = "NONE" if name.startswith("u") else "2C"
            children = list(base)
            base.insert(children.index(size) + 1 if size is not None else len(children),
                        encoding)
    source = cantools.database.load_file(str(dbc))
    _add_semantics(root, source)
    pdus = _pdu_paths(root)
    packages = root.find(_q("AR-PACKAGES"))
    assert packages is not None
    package = _sub(packages, "AR-PACKAGE")
    _sub(package, "SHORT-NAME", "E2E")
    elements = _sub(package, "ELEMENTS")
    protection_set = _sub(elements, "END-TO-END-PROTECTION-SET")
    _sub(protection_set, "SHORT-NAME", "DlsE2e")
    protections = _sub(protection_set, "END-TO-END-PROTECTIONS")
    for message in source.messages:
        attributes = message.dbc.attributes if message.dbc else {}
        if profiles is not None:
            if message.name not in profiles:
                continue
            category, data_ids = profiles[message.name]
        elif "DlsE2eDataId" in attributes:
            category, data_ids = CATEGORY, [int(attributes["DlsE2eDataId"].value)]
        else:
            continue
        protection = _sub(protections, "END-TO-END-PROTECTION")
        _sub(protection, "SHORT-NAME", f"{message.name}_E2e")
        profile = _sub(protection, "END-TO-END-PROFILE")
        _sub(profile, "CATEGORY", category)
        ids = _sub(profile, "DATA-IDS")
        for data_id in data_ids:
            _sub(ids, "DATA-ID", str(data_id))
        refs = _sub(protection, "END-TO-END-PROTECTION-I-SIGNAL-I-PDUS")
        ref = _sub(refs, "END-TO-END-PROTECTION-I-SIGNAL-I-PDU")
        path = pdus.get(f"PDU_{message.name}") or pdus[message.name]
        _sub(ref, "I-SIGNAL-I-PDU-REF", path, DEST="I-SIGNAL-I-PDU")
    ET.indent(tree, space="  ")
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def main(argv: list[str]) -> int:
    """``[DBC OUT [MESSAGE=CATEGORY:ID[,ID...] ...]]``; no arguments: the powertrain twin."""
    dbc, out = (Path(argv[0]), Path(argv[1])) if len(argv) >= 2 else (DBC, OUT)
    profiles = None
    if len(argv) > 2:
        profiles = {}
        for spec in argv[2:]:
            name, _, rest = spec.partition("=")
            category, _, ids = rest.partition(":")
            profiles[name] = (category, [int(i, 0) for i in ids.split(",")])
    out.write_text(generate(dbc, profiles), encoding="utf-8")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
