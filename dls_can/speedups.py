"""Which implementation of the hot modules runs: the compiled one (mypyc) or the Python reference.

The estimator's tick and the simulator's per-step modules (:data:`COMPILED_MODULES`) are
compiled with mypyc when the package is built where a C compiler is (the Linux x86-64 and
aarch64 wheels are; see docs/architecture.md, "Compiled speed"). A compiled module is a C
extension built from the very same ``.py`` file, which stays beside it and stays the reference:
the arithmetic is the same IEEE double operations in the same order (built with
``-ffp-contract=off`` so no fused multiply-add changes a rounding), so both give the same results
bit for bit (``tests/test_speedups.py``).

The pure-Python path runs instead, with the same results and more slowly, when

- the package was built without the compiled part (no compiler, ``DLS_CAN_COMPILE=0``),
- the compiled part cannot be loaded (another platform's build, a broken file),
- a module's source changed since the build (an editable install being edited: rebuild with
  ``pip install -e .`` to compile the change), or
- the environment variable ``DLS_CAN_PURE_PYTHON`` is set to anything but ``""`` or ``0``
  (tests, or to rule the compiled part out when chasing a difference).

It is all or nothing: compiled modules call each other natively, so a mix would not be either
implementation. :func:`activate` decides once per process, before the first of these modules
is imported (``dls_can/estimation/__init__.py`` and ``virtual_bench/__init__.py`` call it),
and for the pure path puts a finder in front of ``sys.meta_path`` that loads each listed
module from its ``.py``. ``python -m dls_can.speedups`` (and ``dls-can --version``) says which
path runs and why.

This module imports only the standard library: ``setup.py`` reads :data:`COMPILED_MODULES`
from it without importing the package.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

__all__ = [
    "COMPILED_MODULES",
    "ENV_PURE",
    "GROUP_NAME",
    "MANIFEST_NAME",
    "SpeedupStatus",
    "activate",
    "report",
    "status",
    "summary",
]

#: The modules compiled together, dotted names (their sources are the reference).
COMPILED_MODULES: tuple[str, ...] = (
    # the estimator's tick (replay, the bench, the fleet and the daemon all drive it)
    "dls_can.estimation.adaptation.ekf",
    "dls_can.estimation.adaptation.event",
    "dls_can.estimation.adaptation.excitation",
    "dls_can.estimation.adaptation.kinematic_grade",
    "dls_can.estimation.adaptation.mass_schedule",
    "dls_can.estimation.adaptation.stage",
    "dls_can.estimation.brakes.hold",
    "dls_can.estimation.brakes.pressure_model",
    "dls_can.estimation.estimator",
    "dls_can.estimation.input_stage",
    "dls_can.estimation.observer.gear_scheduled",
    "dls_can.estimation.observer.load_step",
    "dls_can.estimation.observer.prefilter",
    # the simulator's 1 ms plant step, its driver and sensors
    "virtual_bench.driver",
    "virtual_bench.driver_events",
    "virtual_bench.esc_sensors",
    "virtual_bench.plant.driveline",
    "virtual_bench.plant.dynamics",
    "virtual_bench.plant.engine",
    "virtual_bench.plant.road_load",
    "virtual_bench.plant.thermal",
    "virtual_bench.plant.torque_converter",
    "virtual_bench.plant.transmission",
    "virtual_bench.plant.tyre",
    "virtual_bench.profile",
    "virtual_bench.sensors",
    "virtual_bench.simulator",
    "virtual_bench.step_inputs",
    "virtual_bench.tcu",
    "virtual_bench.trace",
)
#: The mypyc group: the shared library ``dls_can_speedups__mypyc`` holds the compiled code.
GROUP_NAME = "dls_can_speedups"
#: The build's record beside this file: compiler, versions and each module's source SHA-256.
MANIFEST_NAME = "_compiled_manifest.json"
#: Set to anything but "" or "0" to run the pure-Python path.
ENV_PURE = "DLS_CAN_PURE_PYTHON"

@dataclass(frozen=True)
class SpeedupStatus:
    """What runs: ``compiled`` True for the compiled modules, with ``reason`` saying why not
    otherwise (or what built them), and the build's ``manifest`` (empty without one)."""

    compiled: bool
    reason: str
    modules: tuple[str, ...]
    manifest: dict[str, object]


class _SourceFinder(importlib.abc.MetaPathFinder):
    """Finds the listed modules' ``.py`` files, so their compiled extensions are not loaded."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = frozenset(names)

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        """The source's spec for a listed module, None for any other."""
        if fullname not in self.names:
            return None
        leaf = fullname.rpartition(".")[2] + ".py"
        for entry in path if path is not None else sys.path:
            candidate = Path(entry) / leaf
            if candidate.is_file():
                return importlib.util.spec_from_file_location(fullname, candidate)
        return None


_decided: SpeedupStatus | None = None


def source_path(module: str) -> Path | None:
    """The ``.py`` file of a listed module in this installation (found without importing it:
    its top package's folder, as installed or as an editable install maps it); None where its
    package is not installed."""
    top, _, rest = module.partition(".")
    spec = importlib.util.find_spec(top)
    folders = spec.submodule_search_locations if spec is not None else None
    if not folders:
        return None
    return Path(next(iter(folders))).joinpath(*rest.split(".")).with_suffix(".py")


def source_digest(path: Path) -> str:
    """SHA-256 of a source file (what the manifest records at build time)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_manifest() -> dict[str, object]:
    path = Path(__file__).with_name(MANIFEST_NAME)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _extension_exists(base: Path) -> bool:
    """Whether a compiled extension lies beside the source ``base``."""
    return any(base.with_name(base.stem + suffix).is_file()
               for suffix in importlib.machinery.EXTENSION_SUFFIXES)


def _why_not_compiled(manifest: dict[str, object]) -> str | None:
    """None if the compiled modules can run, else the reason they cannot."""
    flag = os.environ.get(ENV_PURE, "")
    if flag not in ("", "0"):
        return f"{ENV_PURE}={flag} is set"
    if not manifest:
        return "not built (installed without a C compiler, or with DLS_CAN_COMPILE=0)"
    recorded = manifest.get("modules")
    if not isinstance(recorded, dict) or set(recorded) != set(COMPILED_MODULES):
        return "the build's module list differs from this source's (rebuild: pip install .)"
    for module in COMPILED_MODULES:
        source = source_path(module)
        if source is None:
            return f"the package of {module} is not installed"
        try:
            digest = source_digest(source)
        except OSError as exc:
            return f"the source of {module} does not read: {exc}"
        if digest != recorded[module]:
            return (f"{module} changed since the build "
                    "(rebuild: pip install -e . to compile the change)")
        if not _extension_exists(source):
            return f"the compiled {module} is missing (the C build failed or was removed)"
    try:
        importlib.import_module(f"{GROUP_NAME}__mypyc")
    except ImportError as exc:
        return f"the compiled library does not load: {exc}"
    return None


def status() -> SpeedupStatus:
    """What runs in this process (decided by :func:`activate`, or now if it has not run)."""
    if _decided is not None:
        return _decided
    manifest = _read_manifest()
    why = _why_not_compiled(manifest)
    if why is None:
        built = f"compiled with mypyc {manifest.get('mypy_version', '?')}"
        return SpeedupStatus(True, built, COMPILED_MODULES, manifest)
    return SpeedupStatus(False, why, COMPILED_MODULES, manifest)


def activate() -> SpeedupStatus:
    """Decide once which path runs; for the pure path, load the listed modules from source.

    Call before the first listed module is imported (later calls return the same decision).
    """
    global _decided
    if _decided is None:
        _decided = status()
        if not _decided.compiled:
            sys.meta_path.insert(0, _SourceFinder(COMPILED_MODULES))
    return _decided


def summary() -> str:
    """One line: which path runs and why (for ``dls-can --version``)."""
    s = status()
    if s.compiled:
        return f"speed-ups: {len(s.modules)} modules {s.reason}"
    return f"speed-ups: pure Python ({s.reason})"


def report() -> str:
    """Several lines: the path, the reason, the build and each module's file."""
    s = status()
    lines = [summary()]
    for key in ("mypy_version", "python", "platform", "compile_args"):
        if key in s.manifest:
            lines.append(f"  build {key}: {s.manifest[key]}")
    for module in s.modules:
        loaded = sys.modules.get(module)
        where = getattr(loaded, "__file__", None) if loaded is not None else None
        lines.append(f"  {module}: {Path(where).name if where else 'not imported yet'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dls_can.speedups [--json | --check]``: print :func:`report` (or the status
    as JSON); ``--check`` exits 1 unless the compiled modules run (for CI and wheel builds)."""
    args = list(sys.argv[1:] if argv is None else argv)
    activate()
    for module in COMPILED_MODULES:
        importlib.import_module(module)
    if args == ["--check"]:
        print(report())
        return 0 if status().compiled else 1
    if args == ["--json"]:
        s = status()
        print(json.dumps({"compiled": s.compiled, "reason": s.reason,
                          "modules": {m: getattr(sys.modules[m], "__file__", None)
                                      for m in s.modules}}, indent=1))
        return 0
    if args:
        print(f"Expected no argument, --json or --check, but got {' '.join(args)}",
              file=sys.stderr)
        return 2
    print(report())
    return 0


if __name__ == "__main__":  # run the package's own module (``-m`` runs a second copy)
    from dls_can.speedups import main as installed_main

    sys.exit(installed_main())
