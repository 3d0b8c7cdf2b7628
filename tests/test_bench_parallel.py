"""dls-can bench --jobs N: the scenario/model runs in N processes give the rows of --jobs 1 (and
of run_in_process called directly), in the same order."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from dls_can.cli import main

pytest.importorskip("virtual_bench.bench_runner")

SCENARIOS = Path(__file__).resolve().parents[1] / "virtual_bench" / "scenarios"


def _short(folder: Path, name: str, seconds: float) -> Path:
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    text = re.sub(r"(?m)^duration = .*$", f"duration = {seconds}", text)
    text = re.sub(r'(?m)^name = ".*"$', f'name = "{name}-short"', text)
    path = folder / f"{name}-short.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _rows(path: Path) -> list[dict]:
    rows = json.loads(path.read_text(encoding="utf-8"))
    for row in rows:
        row.pop("wall_time_s")
    return rows


def test_jobs_2_gives_the_rows_of_jobs_1(tmp_path: Path, capsys) -> None:
    from virtual_bench.bench_runner import run_in_process
    from virtual_bench.scenario import Scenario

    # the second scenario is the longer: it is submitted first, so it finishes out of order
    files = [_short(tmp_path, "grade-step", 3.0), _short(tmp_path, "upshift-1-2", 6.0)]
    common = ["bench", *(a for f in files for a in ("--scenario-file", str(f))),
              "--torque-model", "static", "--torque-model", "lut", "--quiet", "--seed", "3"]
    assert main([*common, "--jobs", "1", "--json", str(tmp_path / "one.json")]) == 0
    assert main([*common, "--jobs", "2", "--json", str(tmp_path / "two.json")]) == 0
    one, two = _rows(tmp_path / "one.json"), _rows(tmp_path / "two.json")
    assert [(r["scenario"], r["torque_model"]) for r in two] == [
        ("grade-step-short", "static"), ("grade-step-short", "lut"),
        ("upshift-1-2-short", "static"), ("upshift-1-2-short", "lut")]
    assert two == one
    direct = run_in_process(Scenario.load(files[1]), torque_model="lut", seed=3).summary()
    direct.pop("wall_time_s")
    assert two[3] == json.loads(json.dumps(direct))
    capsys.readouterr()


def test_jobs_must_be_positive(tmp_path: Path, capsys) -> None:
    path = _short(tmp_path, "grade-step", 1.0)
    assert main(["bench", "--scenario-file", str(path), "--jobs", "0", "--quiet"]) == 1
    assert "Expected --jobs >= 1, but got 0" in capsys.readouterr().err
