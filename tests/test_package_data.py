"""Package data ships: the DBC files (found via importlib.resources, also from a built wheel)
and the PEP 561 ``py.typed`` marker that tells type checkers dls_can's hints are for them."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile
from importlib import resources
from pathlib import Path

import pytest

from dls_can.signals.dbc_files import DBC_PACKAGE, load_shipped_dbc, shipped_dbc_names

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("dls_can", "firmware_model", "virtual_bench")


def test_dbcs_found_through_importlib_resources() -> None:
    names = {entry.name for entry in resources.files(DBC_PACKAGE).iterdir()}
    assert {"powertrain.dbc", "bench.dbc"} <= names
    assert set(shipped_dbc_names()) == {n for n in names if n.endswith((".dbc", ".arxml"))}


def test_editable_install_maps_package_to_the_dbc_folder() -> None:
    folder = Path(str(resources.files(DBC_PACKAGE)))
    assert (folder / "powertrain.dbc").read_text() == (ROOT / "dbc" / "powertrain.dbc").read_text()


def test_py_typed_marker_is_package_data() -> None:
    """The fast half of the wheel check below: the marker exists and setuptools is told to ship
    it (the slow test builds the wheel and finds it inside)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "py.typed" in config["tool"]["setuptools"]["package-data"]["dls_can"]
    assert resources.files("dls_can").joinpath("py.typed").is_file()


@pytest.mark.slow
def test_wheel_contains_dbcs_and_loads_them_when_installed(tmp_path: Path) -> None:
    source = tmp_path / "src"  # build from a copy: the shared working tree stays untouched
    source.mkdir()
    for name in ("pyproject.toml", "README.md", "dbc", *PACKAGES):
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        elif (ROOT / name).exists():
            shutil.copy2(ROOT / name, source / name)
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(wheels), str(source)], check=True, cwd=tmp_path)
    (wheel,) = wheels.glob("dls_can-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    assert {"dls_can/dbc/powertrain.dbc", "dls_can/dbc/bench.dbc"} <= names
    assert "dls_can/py.typed" in names  # PEP 561: the installed package declares its types
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                    "--target", str(target), str(wheel)], check=True, cwd=tmp_path)
    probe = ("import dls_can, dls_can.signals.dbc_files as f; print(dls_can.__file__); "
             "print(sorted(m.name for m in f.load_shipped_dbc().messages))")
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                         text=True, cwd=tmp_path, env={"PYTHONPATH": str(target)}).stdout
    location, messages = out.strip().splitlines()
    assert location.startswith(str(target))
    assert messages == str(sorted(m.name for m in load_shipped_dbc().messages))
