"""The optional compiled part: the estimator's tick and the simulator's hot modules, built with
mypyc from their own source.

Everything else (metadata, dependencies, packages) is in pyproject.toml. The list of modules is
``dls_can.speedups.COMPILED_MODULES`` (read from the file, not imported). Each module becomes a
C extension beside its ``.py``; the extensions are optional: without a C compiler, or with
``DLS_CAN_COMPILE=0``, the package installs as pure Python and runs the same code, slower
(docs/architecture.md, "Compiled speed"). ``DLS_CAN_COMPILE=1`` makes a failed compilation an
error (CI and the wheel builds, so a broken build is not shipped as a slow one).

``-ffp-contract=off``: CPython evaluates ``a * b + c`` as two roundings; a C compiler may fuse
it into one (an FMA, always available on aarch64), which would change results in the last bit.
With contraction off the compiled arithmetic is CPython's, bit for bit.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import platform
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
SPEEDUPS = ROOT / "dls_can" / "speedups.py"
MANIFEST_NAME = "_compiled_manifest.json"
COMPILE_ARGS = ["-ffp-contract=off"]


def _constant(name: str) -> object:
    """A literal assigned at the top level of dls_can/speedups.py."""
    for node in ast.parse(SPEEDUPS.read_text()).body:
        target = node.target if isinstance(node, ast.AnnAssign) else (
            node.targets[0] if isinstance(node, ast.Assign) else None)
        if isinstance(target, ast.Name) and target.id == name and node.value is not None:
            return ast.literal_eval(node.value)
    raise SystemExit(f"setup.py: Expected {name} in {SPEEDUPS}, but found none")


MODULES: tuple[str, ...] = tuple(_constant("COMPILED_MODULES"))  # type: ignore[arg-type]
GROUP: str = str(_constant("GROUP_NAME"))
MODE = os.environ.get("DLS_CAN_COMPILE", "auto")


def _sources() -> list[str]:
    return [str(Path(*m.split(".")).with_suffix(".py")) for m in MODULES]


def _manifest() -> dict[str, object]:
    import mypy.version

    return {
        "compiler": "mypyc",
        "mypy_version": mypy.version.__version__,
        "python": f"{sys.implementation.name}-{sys.version_info[0]}.{sys.version_info[1]}",
        "platform": platform.machine(),
        "group": GROUP,
        "compile_args": COMPILE_ARGS,
        "modules": {m: hashlib.sha256((ROOT / s).read_bytes()).hexdigest()
                    for m, s in zip(MODULES, _sources(), strict=True)},
    }


class BuildCompiled(build_ext):
    """build_ext that runs mypyc when it builds (not each time setup.py is read: pip reads it
    for metadata too) and writes the manifest once every compiled module is built, and only
    then: without it (a failed or skipped build) the package runs its pure-Python path."""

    def finalize_options(self) -> None:
        self.distribution.ext_modules = compiled_extensions()
        super().finalize_options()

    def run(self) -> None:
        if not self.extensions:
            return
        super().run()
        built = [ext for ext in self.extensions
                 if Path(self.get_ext_fullpath(ext.name)).is_file()]
        if len(built) != len(self.extensions):
            print("dls-can: the compiled modules were not all built; the pure-Python path "
                  "will run", file=sys.stderr)
            return
        out = Path(self.get_ext_fullpath("dls_can.x")).with_name(MANIFEST_NAME)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(_manifest(), indent=1) + "\n")


def compiled_extensions() -> list[Extension]:
    """The mypyc extensions, or none (pure Python) where they cannot or should not be built."""
    try:
        from mypyc.build import mypycify
    except ImportError:
        if MODE == "1":
            raise
        print("dls-can: mypyc is not available; installing the pure-Python path",
              file=sys.stderr)
        return []
    # The build checks the types of the compiled modules only; imports outside them (numpy,
    # scipy, python-can: absent from the isolated build environment) are Any.
    options = ["--follow-imports=silent", "--ignore-missing-imports",
               "--no-warn-unused-ignores", "--python-version",
               f"{sys.version_info[0]}.{sys.version_info[1]}"]
    try:
        extensions = mypycify([*options, *_sources()], opt_level="3", group_name=GROUP)
    except (Exception, SystemExit) as exc:
        if MODE == "1":
            raise
        print(f"dls-can: mypyc failed ({exc}); installing the pure-Python path", file=sys.stderr)
        return []
    for ext in extensions:
        ext.extra_compile_args = [*ext.extra_compile_args, *COMPILE_ARGS]
        ext.optional = MODE != "1"  # no compiler: a warning, and the pure-Python path
    return list(extensions)


# A stand-in so setuptools builds a platform wheel and runs build_ext; BuildCompiled replaces
# it with mypyc's extensions (none with DLS_CAN_COMPILE=0: a pure-Python wheel).
PLACEHOLDER = [] if MODE == "0" else [Extension(f"{GROUP}__mypyc", sources=[])]
setup(ext_modules=PLACEHOLDER, cmdclass={"build_ext": BuildCompiled})
