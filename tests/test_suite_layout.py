"""The suite's own rule for sharing code: helpers come from ``tests.helpers`` only.

Read with ``ast``: no test file or helper imports a ``test_*`` module (a test's private helpers
are not an API), imports a helper by its bare name (which works only through ``sys.path``
games), or touches ``sys.path``; and no source names a machine's own path.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
HELPERS = {p.stem for p in (TESTS / "helpers").glob("*.py") if p.stem != "__init__"}
SOURCES = sorted(p for p in TESTS.rglob("*.py") if "data" not in p.relative_to(TESTS).parts)


def _imports(path: Path) -> list[str]:
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(TESTS)))
def test_helpers_are_imported_one_way(path: Path) -> None:
    for name in _imports(path):
        parts = name.split(".")
        assert not any(part.startswith("test_") for part in parts), f"imports a test: {name}"
        assert parts[0] not in HELPERS, f"bare helper import {name}: use tests.helpers.{name}"
    source = path.read_text(encoding="utf-8")
    assert not any(isinstance(n, ast.Attribute) and n.attr == "path"
                   and isinstance(n.value, ast.Name) and n.value.id == "sys"
                   for n in ast.walk(ast.parse(source))), "edits sys.path"
    for machine_path in ("/tmp/" + "venv", "/" + "home/", "/work/" + "wt/"):
        assert machine_path not in source, f"a machine's own path: {machine_path}"


def test_the_scan_sees_the_helpers() -> None:
    assert {"signal_frames", "linear_plant", "closed_loops", "daemon_harness"} <= HELPERS
    assert len(SOURCES) > 50
