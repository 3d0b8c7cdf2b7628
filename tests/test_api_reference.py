"""The public API: each layer's ``__all__``, its lazy re-exports, and docs/api.md made from it."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SPEC = importlib.util.spec_from_file_location("gen_api", ROOT / "docs" / "gen_api.py")
assert SPEC is not None and SPEC.loader is not None
gen_api = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(gen_api)


def test_api_reference_is_current() -> None:
    assert (ROOT / "docs" / "api.md").read_text() == gen_api.render(), (
        "docs/api.md is stale: run python docs/gen_api.py")


def _type_checking_names(package: str) -> dict[str, str]:
    """Names imported under ``if TYPE_CHECKING:`` in a package's ``__init__`` -> module."""
    path = ROOT / Path(*package.split(".")) / "__init__.py"
    names: dict[str, str] = {}
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) \
                and node.test.id == "TYPE_CHECKING":
            for statement in node.body:
                assert isinstance(statement, ast.ImportFrom) and statement.module
                for alias in statement.names:
                    assert alias.asname == alias.name, f"{package}: re-export as itself"
                    names[alias.name] = statement.module
    return names


@pytest.mark.parametrize("package", gen_api.PACKAGES)
def test_layer_exports_one_list(package: str) -> None:
    """``__all__``, ``_EXPORTS`` and the TYPE_CHECKING imports name the same things."""
    module = importlib.import_module(package)
    assert list(module.__all__) == list(module._EXPORTS)
    assert _type_checking_names(package) == dict(module._EXPORTS)
    for name, defining in module._EXPORTS.items():
        obj = getattr(module, name)
        assert obj is getattr(importlib.import_module(defining), name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert obj.__module__ == defining, f"{package}.{name} is defined elsewhere"
        assert gen_api.one_line(package, name), f"{package}.{name} has no one-line doc"
    with pytest.raises(AttributeError, match="no attribute"):
        _ = module.no_such_name


@pytest.mark.parametrize("package", [p for p in gen_api.PACKAGES if p != "dls_can"])
def test_layer_docstring_says_what_it_owns_and_imports(package: str) -> None:
    doc = inspect.getdoc(importlib.import_module(package)) or ""
    assert "Owns" in doc and "mport" in doc.split("\n\n", 1)[-1], package


def test_importing_the_package_is_light() -> None:
    """``import dls_can`` loads no numpy; the torque protocol loads no onnxruntime nor scipy."""
    heavy = "print(sorted(m for m in ('numpy', 'onnxruntime', 'scipy') if m in sys.modules))"
    for code, expected in (
            ("import sys, dls_can; dls_can.__version__; dls_can.DlsCanError; ", "[]"),
            ("import sys, dls_can.torque; dls_can.torque.TorqueModel; ", "['numpy']")):
        out = subprocess.run([sys.executable, "-c", code + heavy], capture_output=True,
                             text=True, check=True).stdout
        assert out.strip() == expected, code
