"""The compiled modules and their Python source give the same simulation, bit for bit, and the
package says which of the two runs (dls_can/speedups.py, docs/architecture.md "Compiled speed").

The in-process runs use whichever path this test process runs (compiled where the package was
built with a C compiler, as CI's editable install is); the pure path runs in a subprocess with
``DLS_CAN_PURE_PYTHON=1``. The reference digests of every built-in scenario
(``tests/test_builtin_reference.py``) hold on the in-process path; the slow test here holds
them on the pure path too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dls_can import speedups
from dls_can.speedups import COMPILED_MODULES, ENV_PURE
from virtual_bench.population.drive import draw_drive
from virtual_bench.scenario import Scenario
from virtual_bench.simulator import Simulator

ROOT = Path(__file__).resolve().parent.parent

#: (scenario, seconds): a real trip's launch and shifts; a drawn drive with every plant feature
#: (thermal oil, tyre slip, driver events, headwind, a road by distance).
RUNS = (("real-trip", 20.0), ("population:1000", 60.0))


def _scenario(spec: str, seconds: float) -> Scenario:
    if spec.startswith("population:"):
        scenario = draw_drive(int(spec.split(":")[1])).scenario()
    else:
        scenario = Scenario.load(spec)
    return dataclasses.replace(scenario, duration=min(seconds, scenario.duration))


def column_digests(spec: str, seconds: float) -> dict[str, str]:
    """SHA-256 of each trace column (float64 bytes), recorded every 1 ms step."""
    trace = Simulator(_scenario(spec, seconds)).run(record_every=0.001)
    return {name: hashlib.sha256(np.ascontiguousarray(col, dtype=np.float64).tobytes())
            .hexdigest() for name, col in trace.columns.items()}


def _in_subprocess(code: str, *, pure: bool) -> Any:
    env = {k: v for k, v in os.environ.items() if k != ENV_PURE}
    if pure:
        env[ENV_PURE] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    try:  # the whole output (an indented report), else its last line (after other prints)
        return json.loads(out.stdout)
    except ValueError:
        return json.loads(out.stdout.strip().splitlines()[-1])


def _pure_digests() -> dict[str, dict[str, str]]:
    code = ("import json; from tests.test_speedups import RUNS, column_digests; "
            "from dls_can.speedups import status; assert not status().compiled; "
            "print(json.dumps({s: column_digests(s, t) for s, t in RUNS}))")
    result: dict[str, dict[str, str]] = _in_subprocess(code, pure=True)
    return result


def test_compiled_and_pure_paths_give_the_same_trajectories_bit_for_bit() -> None:
    here = speedups.status()
    if not here.compiled:
        pytest.skip(f"the compiled modules do not run here: {here.reason}")
    pure = _pure_digests()
    for spec, seconds in RUNS:
        compiled = column_digests(spec, seconds)
        assert set(compiled) == set(pure[spec])
        differ = [name for name in compiled if compiled[name] != pure[spec][name]]
        assert not differ, f"{spec}: the compiled path departs from the source in {differ}"


#: (scenario, seconds, torque model, adaptation on) for the estimator's tick: a launch and
#: shifts with the stage on (the mass, grade and kappa moving; the load-step test armed), a
#: drawn drive with the network and the table, and the stop and pull-away of the real trip.
TICK_RUNS = (("upshift-1-2", 20.0, "truth", True), ("population:1001", 40.0, "nn", True),
             ("population:1001", 40.0, "lut", False), ("real-trip", 60.0, "truth", False))
#: The estimate's columns the digests cover (each tick's T_L, T_s, T_t, std, status, faults
#: and the stage's mass, grade and kappa).
TICK_COLUMNS = ("tl_est", "ts_est", "tt_est", "tl_std", "status", "faults", "mass_est",
                "grade_est", "kappa_est")


def tick_digests(spec: str, seconds: float, model: str, adapt: bool) -> dict[str, str]:
    """SHA-256 of each estimate column of a bench run (simulated time, frames handed over)."""
    from dls_can.core.parameters import load_parameters
    from virtual_bench.bench_runner import run_in_process

    params = load_parameters()
    params = dataclasses.replace(params, adaptation=dataclasses.replace(params.adaptation,
                                                                        enabled=adapt))
    result = run_in_process(_scenario(spec, seconds), torque_model=model, params=params,
                            transport="direct")
    return {name: hashlib.sha256(np.ascontiguousarray(result.columns[name], dtype=np.float64)
                                 .tobytes()).hexdigest() for name in TICK_COLUMNS}


def test_the_compiled_tick_equals_its_python_source_bit_for_bit() -> None:
    here = speedups.status()
    if not here.compiled:
        pytest.skip(f"the compiled modules do not run here: {here.reason}")
    code = ("import json; from tests.test_speedups import TICK_RUNS, tick_digests; "
            "from dls_can.speedups import status; assert not status().compiled; "
            "print(json.dumps([tick_digests(*run) for run in TICK_RUNS]))")
    pure = _in_subprocess(code, pure=True)
    for run, reference in zip(TICK_RUNS, pure, strict=True):
        compiled = tick_digests(*run)
        differ = [name for name in TICK_COLUMNS if compiled[name] != reference[name]]
        assert not differ, f"{run}: the compiled tick departs from the source in {differ}"


def test_the_environment_variable_forces_the_pure_path() -> None:
    report = _in_subprocess("from dls_can.speedups import main; main(['--json'])", pure=True)
    assert report["compiled"] is False
    assert ENV_PURE in report["reason"]
    assert set(report["modules"]) == set(COMPILED_MODULES)
    assert all(path.endswith(".py") for path in report["modules"].values()), report["modules"]


def test_without_the_variable_the_build_decides() -> None:
    report = _in_subprocess("from dls_can.speedups import main; main(['--json'])", pure=False)
    built = speedups._read_manifest() != {}
    suffixes = {Path(p).suffix for p in report["modules"].values()}
    if report["compiled"]:
        assert built and suffixes == {".so"}, report
    else:
        assert suffixes == {".py"} and report["reason"], report


def test_a_source_changed_since_the_build_runs_the_pure_path(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_PURE, raising=False)  # the sources decide here, not the variable
    sources = {m: speedups.source_path(m) for m in COMPILED_MODULES}
    manifest = {"modules": {m: speedups.source_digest(p) for m, p in sources.items()
                            if p is not None}}
    assert speedups._why_not_compiled(manifest) in (
        None, *[f"the compiled {m} is missing (the C build failed or was removed)"
                for m in COMPILED_MODULES[:1]])
    # the first module (checked before any extension is looked for, so this holds where the
    # package was installed without the compiled part too)
    first = COMPILED_MODULES[0]
    edited = dict(manifest["modules"], **{first: "0" * 64})
    reason = speedups._why_not_compiled({"modules": edited})
    assert reason is not None and f"{first} changed since the build" in reason
    assert "different" not in (speedups._why_not_compiled({}) or "different")
    fewer = {m: d for m, d in manifest["modules"].items() if m != "virtual_bench.tcu"}
    assert "module list differs" in (speedups._why_not_compiled({"modules": fewer}) or "")


def test_the_source_finder_loads_only_the_listed_modules_from_their_py() -> None:
    finder = speedups._SourceFinder(COMPILED_MODULES)
    import virtual_bench.plant

    spec = finder.find_spec("virtual_bench.plant.dynamics", list(virtual_bench.plant.__path__))
    assert spec is not None and spec.origin is not None and spec.origin.endswith("dynamics.py")
    assert finder.find_spec("virtual_bench.scenario", None) is None
    assert finder.find_spec("json", None) is None


def test_check_exits_nonzero_on_the_pure_path() -> None:
    env = dict(os.environ, **{ENV_PURE: "1"})
    out = subprocess.run([sys.executable, "-m", "dls_can.speedups", "--check"], env=env,
                         cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 1
    assert out.stdout.startswith("speed-ups: pure Python (DLS_CAN_PURE_PYTHON=1 is set)")


@pytest.mark.slow
def test_every_builtin_matches_its_reference_on_the_pure_path() -> None:
    code = ("import json; from tests.helpers.builtin_reference import digest, head_seconds; "
            "from virtual_bench.scenario import builtin_names; "
            "print(json.dumps({n: digest(n, head_seconds(n))['sha256'] "
            "for n in builtin_names()}))")
    pure = _in_subprocess(code, pure=True)
    reference = json.loads((ROOT / "tests" / "data" / "builtin_reference.json").read_text())
    assert pure == {name: ref["head"]["sha256"] for name, ref in reference.items()}


def test_scenarios_survive_the_pickle_a_pool_worker_receives() -> None:
    """``--jobs`` workers get their scenario pickled; a compiled class whose ``__new__`` runs
    ``__init__`` (Profile) must reduce to its constructor's arguments, and the scenario that
    arrives must simulate exactly as the one sent."""
    import pickle

    from virtual_bench.scenario import builtin_names

    for spec in (*builtin_names(), "population:3", "population:1000"):
        scenario = _scenario(spec, 0.5)
        arrived = pickle.loads(pickle.dumps(scenario))
        sent = Simulator(scenario).run(record_every=0.01).columns
        got = Simulator(arrived).run(record_every=0.01).columns
        assert set(got) == set(sent), spec
        for name, column in sent.items():
            assert np.array_equal(column, got[name], equal_nan=True), (spec, name)
