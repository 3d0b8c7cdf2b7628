"""The HTML report and its plots are written from run columns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from virtual_bench.report import plot_run, write_index


def _columns() -> dict[str, np.ndarray]:
    t = np.arange(0.0, 5.0, 0.01)
    tl = np.where(t < 2.5, 60.0, 236.0)
    return {
        "t": t,
        "tl_true": tl,
        "tl_est": tl + np.sin(t),
        "tt_true": np.full(t.size, 80.0),
        "tt_est": np.full(t.size, 82.0),
        "vehicle_speed": np.linspace(5.0, 10.0, t.size),
        "throttle": np.full(t.size, 30.0),
        "grade": np.where(t < 2.5, 0.0, 0.05),
        "gear": np.where(t < 1.0, 1, 2),
    }


def test_plot_and_index(tmp_path: Path) -> None:
    png = plot_run(_columns(), "grade-step / static", tmp_path / "grade-step-static.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = [{"scenario": "grade-step", "torque_model": "static", "tl_rms_error_nm": 1.25,
             "settling_time_s": None, "ticks": 500}]
    index = write_index(rows, [png], tmp_path)
    page = index.read_text()
    assert "grade-step-static.png" in page
    assert "<td>grade-step</td>" in page and "<td>1.25</td>" in page and "&ndash;" in page
    assert json.loads((tmp_path / "metrics.json").read_text()) == rows


def test_plot_with_the_adaptation_panel(tmp_path: Path) -> None:
    cols = _columns()
    n = cols["t"].size
    cols.update(mass_true=np.full(n, 1650.0), mass_est=np.linspace(1250.0, 1640.0, n),
                grade_est=100.0 * cols["grade"] + 0.1)
    plain = plot_run(_columns(), "four panels", tmp_path / "four.png")
    adapted = plot_run(cols, "five panels", tmp_path / "five.png")
    # the fifth panel makes the figure taller (PNG height at bytes 20..24)
    height = int.from_bytes(adapted.read_bytes()[20:24], "big")
    assert height > int.from_bytes(plain.read_bytes()[20:24], "big")
