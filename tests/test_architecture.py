"""The package's shape: dependency direction, documented public API, module size."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("dls_can", "firmware_model", "virtual_bench")
#: Third-party imports firmware_model may use (it models integer ECU code).
FIRMWARE_ALLOWED_THIRD_PARTY = {"numpy"}


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _imported_top_levels(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("path", _modules("dls_can"), ids=lambda p: p.name)
def test_dls_can_imports_neither_bench_nor_firmware(path: Path) -> None:
    forbidden = _imported_top_levels(path) & {"virtual_bench", "firmware_model"}
    assert not forbidden, f"{path} imports {forbidden}; dls_can must stand alone"


@pytest.mark.parametrize("path", _modules("firmware_model"), ids=lambda p: p.name)
def test_firmware_model_imports_only_numpy_and_dls_can(path: Path) -> None:
    import sys

    third_party = {
        name
        for name in _imported_top_levels(path)
        if name not in sys.stdlib_module_names and name not in {"firmware_model", "dls_can"}
    }
    assert third_party <= FIRMWARE_ALLOWED_THIRD_PARTY, f"{path} imports {third_party}"
    assert "virtual_bench" not in _imported_top_levels(path)


@pytest.mark.parametrize(
    "path", [p for pkg in PACKAGES for p in _modules(pkg)], ids=lambda p: str(p.relative_to(ROOT))
)
def test_module_is_short(path: Path) -> None:
    lines = len(path.read_text().splitlines())
    assert lines <= 650, f"{path} has {lines} lines; split it by concept"


def _public_callables() -> list[tuple[str, object]]:
    found: list[tuple[str, object]] = []
    for package in PACKAGES:
        pkg = importlib.import_module(package)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{package}."):
            if info.name.rsplit(".", 1)[-1].startswith("_"):
                continue
            module = importlib.import_module(info.name)
            found.append((info.name, module))
            for name, obj in vars(module).items():
                if name.startswith("_") or getattr(obj, "__module__", None) != info.name:
                    continue
                if inspect.isfunction(obj) or inspect.isclass(obj):
                    found.append((f"{info.name}.{name}", obj))
    return found


def test_every_public_module_function_and_class_is_documented() -> None:
    missing = [name for name, obj in _public_callables() if not inspect.getdoc(obj)]
    assert not missing, f"undocumented: {missing}"
