"""pytest plugin: the virtual bench as a hardware-in-the-loop harness for a device under test.

Installed with dls-can (entry point ``pytest11``), it adds the fixture :func:`hil_bench` and
the options ``--hil-interface``, ``--hil-channel``, ``--hil-bus-kwargs KEY=VALUE ...`` and
``--hil-record DIR``. A test runs a scenario in real time against whatever estimates driving
load on that bus (``dls-can daemon``, or an ECU on ``can0``) and asserts on the metrics::

    def test_grade_step(hil_bench):
        metrics = hil_bench.run("grade-step")
        assert metrics.tl_rms_error_nm < 10
        assert metrics.settling_time_s < 0.5

Run it as ``pytest --hil-interface socketcan --hil-channel can0``. Without ``--hil-interface``
the fixture skips its test, saying why. The bench sends the car's frames and the truth frames
and listens for the estimate frame of the signal map (``--hil-signals F`` for a user's DBC map).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from collections.abc import Iterator

    from virtual_bench.bench_runner import BenchResult


def pytest_addoption(parser: pytest.Parser) -> None:
    """The bus of the device under test, a signal map, and where to record."""
    group = parser.getgroup("dls-can HIL", "dls-can hardware-in-the-loop bench")
    group.addoption("--hil-interface", help="python-can interface of the device under test")
    group.addoption("--hil-channel", help="python-can channel, e.g. can0 or vcan0")
    group.addoption("--hil-bus-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                    help="extra python-can bus arguments")
    group.addoption("--hil-signals", type=Path, help="signal-map config (TOML) of the DUT")
    group.addoption("--hil-record", type=Path, metavar="DIR",
                    help="record every run's frames to DIR/<scenario>.blf")


@dataclass(frozen=True)
class HilMetrics:
    """The accuracy of the device under test over one scenario (see docs/bench.md)."""

    scenario: str
    tl_rms_error_nm: float | None
    tl_max_abs_error_nm: float | None
    tl_steady_error_pct: float | None
    settling_time_s: float | None
    ticks: int
    late_ticks: int
    estimates_received: int
    result: BenchResult


class HilBench:
    """Runs scenarios in real time on the DUT's bus; one bus for the whole session."""

    def __init__(self, bus: Any, signals: Path | None, record: Path | None) -> None:
        self._bus = bus
        self._signals = signals
        self._record = record

    def run(self, scenario: str | Path, *, seed: int | None = None) -> HilMetrics:
        """Run a built-in scenario name or a scenario file and return the DUT's metrics."""
        from dls_can.signals.signal_map import SignalMap
        from virtual_bench.bench_runner import run_realtime
        from virtual_bench.scenario import Scenario

        loaded = Scenario.load(scenario)
        signal_map = SignalMap.from_toml(self._signals) if self._signals else SignalMap.default()
        record = [self._record / f"{loaded.name}.blf"] if self._record else []
        result = run_realtime(loaded, self._bus, seed=seed, record=record,
                              signal_map=signal_map, label="dut")
        row = result.summary()
        return HilMetrics(
            scenario=loaded.name,
            tl_rms_error_nm=row["tl_rms_error_nm"],
            tl_max_abs_error_nm=row["tl_max_abs_error_nm"],
            tl_steady_error_pct=row["tl_steady_error_pct"],
            settling_time_s=row["settling_time_s"],
            ticks=result.ticks,
            late_ticks=result.late_ticks,
            estimates_received=result.estimates_received,
            result=result,
        )


def _bus_kwargs(items: list[str]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise pytest.UsageError(f"--hil-bus-kwargs: Expected KEY=VALUE, but got {item!r}")
        kwargs[key] = value
    return kwargs


@pytest.fixture(scope="session")
def hil_bench(pytestconfig: pytest.Config) -> Iterator[HilBench]:
    """The bench on the device under test's bus (skips without ``--hil-interface``)."""
    interface = pytestconfig.getoption("--hil-interface")
    if not interface:
        pytest.skip("no device under test: give --hil-interface (and --hil-channel)")
    import can

    bus = can.Bus(interface=interface, channel=pytestconfig.getoption("--hil-channel"),
                  **_bus_kwargs(pytestconfig.getoption("--hil-bus-kwargs")))
    try:
        yield HilBench(bus, pytestconfig.getoption("--hil-signals"),
                       pytestconfig.getoption("--hil-record"))
    finally:
        bus.shutdown()
