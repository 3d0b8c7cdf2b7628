"""kappa across daemon restarts: the state file, read at start and written atomically at stop."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dls_can.cli import main
from dls_can.errors import ConfigError
from dls_can.runtime.adaptation_state import read_kappa, write_kappa


def test_round_trip_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    assert read_kappa(path) == 1.0
    write_kappa(path, 0.913, learned=True)
    assert read_kappa(path) == 0.913
    data = json.loads(path.read_text())
    assert data["learned"] is True and data["converter_factor"] == 0.913
    assert [p.name for p in tmp_path.iterdir()] == ["state.json"]  # no temporary left


@pytest.mark.parametrize("text", ["{", '{"converter_factor": "x"}', '{"converter_factor": 3.0}',
                                  "[1]", '{"converter_factor": NaN}'])
def test_bad_state_file_is_refused_with_its_name(tmp_path: Path, text: str) -> None:
    path = tmp_path / "state.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match="state.json"):
        read_kappa(path)
    assert path.read_text() == text  # never changed


def test_non_finite_kappa_keeps_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    write_kappa(path, 0.95, learned=False)
    write_kappa(path, float("nan"), learned=True)
    assert read_kappa(path) == 0.95


def test_daemon_reads_and_writes_the_state(tmp_path: Path) -> None:
    """A short daemon run on an idle virtual bus: the stored kappa is applied and stored back."""
    path = tmp_path / "state.json"
    write_kappa(path, 0.9, learned=True)
    params = tmp_path / "p.toml"
    params.write_text("[adaptation]\nenabled = true\nmass_known = true\n")
    code = main(["daemon", "-i", "virtual", "-c", "dls-adapt-state", "--params", str(params),
                 "--adaptation-state", str(path), "--duration", "0.3", "--no-fast-exit",
                 "--priority", "0"])
    assert code == 0
    data = json.loads(path.read_text())
    assert data["converter_factor"] == pytest.approx(0.9)  # nothing to learn from: held
    assert data["learned"] is True
