"""The pytest HIL plugin: a user's test runs a scenario in real time against a live estimator.

The device under test here is our own daemon (``dls_can.runtime.daemon.Daemon``) in a thread on a
python-can virtual bus; a user points the same fixture at ``can0`` and an ECU.
"""

from __future__ import annotations

import uuid

import pytest

pytest_plugins = ["pytester"]

SCENARIO = """
name = "hil-short"
description = "5 s at 60 km/h in 3rd, a 5 % grade step at 2.5 s."
duration = 5.0
seed = 5

[initial]
speed_kph = 60.0
gear = 3

[driver]
speed_kph = 60.0

[road]
grade_pct = { steps = [[0.0, 0.0], [2.5, 5.0]], transition = 0.2 }
"""

USER_TEST = '''
import threading

import can
import pytest

from dls_can.runtime.daemon import Daemon, DaemonSettings
from dls_can.estimation.estimator import Estimator
from dls_can.core.parameters import load_parameters
from dls_can.signals.signal_map import SignalMap
from dls_can.torque.static_converter import StaticConverterModel
from dls_can.runtime.tick import EstimatorTick

CHANNEL = "{channel}"


@pytest.fixture
def daemon():
    params = load_parameters()
    signal_map = SignalMap.default()
    tick = EstimatorTick(signal_map, Estimator(params, StaticConverterModel(params.converter)))
    dut = Daemon(tick, lambda: can.Bus(interface="virtual", channel=CHANNEL),
                 settings=DaemonSettings(realtime_priority=None),
                 input_frame_ids=signal_map.input_frame_ids)
    thread = threading.Thread(target=dut.run, kwargs={{"duration_s": 8.0}}, daemon=True)
    thread.start()
    yield dut
    dut.request_stop()
    thread.join(5.0)


def test_the_estimator_on_the_bus_tracks_the_grade_step(hil_bench, daemon):
    metrics = hil_bench.run("{scenario}")
    # Real time on a shared machine: the daemon may miss a deadline now and then (and say so
    # with DEGRADED for that tick), so ask for most estimates and for OK in the last second.
    assert metrics.estimates_received > 0.8 * metrics.ticks
    assert metrics.tl_rms_error_nm is not None and metrics.tl_rms_error_nm < 60
    assert (metrics.result.columns["status"][-100:] == 1).any()  # OK
'''


def test_hil_fixture_runs_a_scenario_against_a_daemon(pytester: pytest.Pytester) -> None:
    scenario = pytester.path / "hil-short.toml"
    scenario.write_text(SCENARIO)
    channel = f"hil-{uuid.uuid4().hex}"
    pytester.makepyfile(test_user=USER_TEST.format(channel=channel, scenario=scenario))
    result = pytester.runpytest_inprocess(
        "-p", "no:cacheprovider", "--hil-interface", "virtual", "--hil-channel", channel,
        "--hil-record", str(pytester.path / "rec"),
    )
    result.assert_outcomes(passed=1)
    assert (pytester.path / "rec" / "hil-short.blf").stat().st_size > 0


def test_hil_fixture_skips_without_a_bus(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user="def test_x(hil_bench):\n    raise AssertionError\n")
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-rs")
    result.assert_outcomes(skipped=1)
    result.stdout.fnmatch_lines(["*no device under test*--hil-interface*"])
