"""``dls-can daemon``: estimate the driving load live, one estimate frame every 10 ms.

Opens the bus (python-can's options: ``-i socketcan -c vcan0``, ``-i udp_multicast -c
239.74.163.2``, ...), receives only the input messages of the signal map (kernel filters on
SocketCAN), and sends the DLS estimate frame each period on absolute monotonic deadlines.
Status INIT until the inputs are valid and the observer has converged, DEGRADED on timeouts or
E2E errors (with the decoder's hysteresis), FAULT while the bus is gone (it reconnects).
SIGTERM or SIGINT stop it within one period, logs flushed. See docs/daemon.md.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from dls_can.cli.bus_options import add_bus_options, open_bus
from dls_can.cli.input_files import sniff_tick_inputs
from dls_can.core.output_files import check_outputs, write_json
from dls_can.errors import ConfigError, require_extra
from dls_can.runtime.adaptation_state import read_kappa, write_kappa
from dls_can.runtime.tick_plugins import arithmetic_names

if TYPE_CHECKING:
    from dls_can.runtime.tick_factory import TickSpec

#: The one-line help ``dls-can --help`` lists.
HELP = "run the 10 ms estimator on a CAN bus"

#: Size at which the daemon's log files rotate by default [bytes].
DEFAULT_LOG_MAX_BYTES = 64 * 1024 * 1024

#: Seconds after a recording failure (full disk, folder deleted) before a new part is tried;
#: doubled after each failed try, up to ``log_parts.RETRY_MAX_S``.
LOG_RETRY_S = 1.0

#: The names the recording gives its files in the --log folder (parts and temporary ones).
LOG_STEM = "dls-can-"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``daemon`` subcommand."""
    from dls_can.logs.log_formats import RECORDABLE_SUFFIXES

    parser = subparsers.add_parser(
        "daemon", help=HELP, description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bus_options(parser)
    add_tick_options(parser)
    parser.add_argument("--log", metavar="DIR", type=Path,
                        help="record inputs and estimate frames as python-can logs in DIR")
    parser.add_argument("--log-format", default="blf", choices=[s[1:] for s in
                                                                 RECORDABLE_SUFFIXES],
                        help="log file format (default: blf)")
    parser.add_argument("--log-max-bytes", type=int, metavar="N",
                        help="rotate log files at this size (0: never; default 64 MiB, and "
                             "never for mf4, which is written whole at stop)")
    parser.add_argument("--metrics-port", type=int, metavar="N",
                        help="serve Prometheus metrics on 127.0.0.1:N")
    parser.add_argument("--summary-interval", type=float, default=5.0, metavar="S",
                        help="seconds between summary log lines (default 5)")
    parser.add_argument("--priority", type=int, default=50, metavar="P",
                        help="SCHED_FIFO priority to request (default 50; 0: do not ask)")
    parser.add_argument("--spin-us", type=float, default=500.0, metavar="US",
                        help="wake this long before each deadline and busy-wait, draining the "
                             "bus, so the timer's wake-up latency is spent early (default 500; "
                             "0: sleep to the deadline)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--stats-json", type=Path, metavar="F",
                        help="write the final metrics summary as JSON")
    parser.add_argument("--check-config", action="store_true",
                        help="load config, parameters and model, check every option, print "
                             "them, and exit")
    parser.add_argument("--adaptation-state", type=Path, metavar="F",
                        help="JSON file keeping the converter factor kappa across restarts "
                             "(read at start, written atomically at stop; needs the adaptation "
                             "stage on; docs/adaptation.md)")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--no-fast-exit", dest="fast_exit", action="store_false",
                        help="return to the caller when stopped instead of ending the process "
                             "at once (for running the command in-process)")
    parser.set_defaults(func=run)


def add_tick_options(parser: argparse.ArgumentParser) -> None:
    """Options that choose the tick: signal map, parameters, torque model, arithmetic."""
    from dls_can.torque.registry import TORQUE_MODEL_NAMES

    parser.add_argument("--config", metavar="F", help="signal-map TOML (default: powertrain.dbc)")
    parser.add_argument("--params", metavar="F",
                        help="estimator-parameter TOML (default: the shipped parameters)")
    parser.add_argument("--torque-model", default=None, choices=TORQUE_MODEL_NAMES,
                        help="turbine-torque model (default: static, paper eq. 20; with "
                             "--arith fixed: lut, the table export-c puts in the C code)")
    parser.add_argument("--model", metavar="DIR",
                        help="torque-model folder for nn/lut (default: the shipped model)")
    parser.add_argument("--arith", default="float",
                        help=f"tick arithmetic: {' | '.join(arithmetic_names())} (default float)")
    parser.add_argument("--adapt", action=argparse.BooleanOptionalAction, default=None,
                        help="run the adaptation stage (mass, grade, kappa; docs/adaptation.md) "
                             "or not (--no-adapt: the paper's observer alone); default: the "
                             "parameters' [adaptation] enabled")


def tick_spec(args: argparse.Namespace) -> TickSpec:
    """The :class:`TickSpec` the options describe."""
    from dls_can.runtime.tick_factory import TickSpec

    return TickSpec(config=args.config, params=args.params,
                    torque_model=args.torque_model or default_torque_model(args.arith),
                    model_dir=args.model, arith=args.arith, adapt=args.adapt)


def default_torque_model(arith: str) -> str:
    """``lut`` for the fixed-point tick (what ``export-c`` generates, so replay's test vectors
    match the C code), ``static`` otherwise."""
    return "lut" if arith == "fixed" else "static"


def _check_options(args: argparse.Namespace, period_s: float,
                   sources: tuple[str, ...] = ()) -> None:
    """Refuse, before the loop starts, every option that would fail later or mean nothing."""
    if args.metrics_port is not None and not 0 <= args.metrics_port <= 65535:
        raise ConfigError(f"Expected --metrics-port in 0..65535, but got {args.metrics_port}")
    if not 0.0 <= args.spin_us * 1e-6 < period_s:
        raise ConfigError(f"Expected --spin-us in [0, {period_s * 1e6:g}) us (the "
                          f"tick period), but got {args.spin_us:g}")
    if not (math.isfinite(args.summary_interval) and args.summary_interval > 0):
        raise ConfigError(f"Expected --summary-interval > 0 s, but got {args.summary_interval:g}")
    low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if args.priority != 0 and not low <= args.priority <= high:
        raise ConfigError(f"Expected --priority 0 (do not ask) or a SCHED_FIFO priority in "
                          f"{low}..{high}, but got {args.priority}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"Expected --duration > 0 s, but got {args.duration:g}")
    if args.log_max_bytes is None:
        args.log_max_bytes = 0 if args.log_format == "mf4" else DEFAULT_LOG_MAX_BYTES
    if args.log_max_bytes < 0:
        raise ConfigError(f"Expected --log-max-bytes >= 0, but got {args.log_max_bytes}")
    if args.metrics_port is not None:
        require_extra("metrics")
    outputs = {"--stats-json": args.stats_json, "--adaptation-state": args.adaptation_state}
    check_outputs(outputs, _input_files(args, sources))
    if args.log is not None:
        _check_outside_the_log(args.log, args.log_format, outputs)


def _input_files(args: argparse.Namespace, sources: tuple[str, ...]) -> list[Path]:
    """The files the daemon reads: signal map, its DBC files, parameters, the model folder's."""
    files = [Path(f) for f in (args.config, args.params, *sources) if f and Path(f).is_file()]
    if args.model and Path(args.model).is_dir():
        files += [f for f in Path(args.model).iterdir() if f.is_file()]
    return files


def _check_outside_the_log(folder: Path, log_format: str,
                           outputs: dict[str, Path | None]) -> None:
    """Refuse an output named like the recording's files in the --log folder (writing it at
    stop would replace a recorded part)."""
    pattern = f"{LOG_STEM}*.{log_format}"
    for what, path in outputs.items():
        if path is None or path.resolve().parent != folder.resolve():
            continue
        if fnmatch.fnmatch(path.name, pattern) or fnmatch.fnmatch(path.name, f".{pattern}"):
            raise ConfigError(f"Expected {what} {path} to be a file of its own, but it is named "
                              f"like the recording's files in --log {folder} ({pattern}); "
                              "refusing to write over a recording")


def _adaptation_off(args: argparse.Namespace, spec: TickSpec, params_enabled: bool) -> str:
    """Why the tick has no adaptation stage (for the message refusing --adaptation-state)."""
    if params_enabled:
        return f"the {spec.arith} tick has no adaptation stage"
    if args.adapt is False:
        return "--no-adapt turns it off"
    return (f"[adaptation] enabled = false in {args.params or 'the shipped parameters'} and no "
            "--adapt")


def _log_folder(folder: Path) -> Path:
    """The ``--log`` folder, created if only its last part is missing; else ConfigError."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"Expected --log to be a folder, but {folder} is a file")
    if not folder.exists():
        if not folder.parent.is_dir():
            raise ConfigError(f"Expected the parent folder of --log {folder} to exist, but "
                              f"{folder.parent} does not")
        folder.mkdir()
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"Expected --log folder {folder} to be writable, but it is not")
    return folder


def run(args: argparse.Namespace) -> int:
    """Build the tick, open the bus and run until stopped."""
    sniff_tick_inputs(args)  # before the estimator, the model and python-can are loaded
    from dls_can.logs.frame_log import FrameRecorder
    from dls_can.runtime.daemon import Daemon, DaemonSettings
    from dls_can.runtime.daemon_metrics import DaemonMetrics
    from dls_can.signals.signal_map import format_frame_id

    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    spec = tick_spec(args)
    signal_map = spec.signal_map()
    signal_map.require_cycle_times("daemon (on a live bus the timeouts need them)")
    params = spec.parameters()
    tick = spec.build(signal_map)
    adaptation = getattr(getattr(tick, "estimator", None), "adaptation", None)
    # Whether the stage runs decides, whatever turned it on or off (parameters, --adapt, tick).
    if args.adaptation_state is not None and adaptation is None:
        raise ConfigError(
            f"Expected the adaptation stage on with --adaptation-state "
            f"{args.adaptation_state} (the file keeps the converter factor kappa that "
            f"stage learns), but it is off: "
            f"{_adaptation_off(args, spec, params.adaptation.enabled)}")
    _check_options(args, params.observer.dt, signal_map.sources)
    if args.adaptation_state is not None and adaptation is not None:
        adaptation.set_kappa(read_kappa(args.adaptation_state))
    if args.check_config:
        out = signal_map.output_message
        print(json.dumps({
            "signal_map": list(signal_map.sources),
            "inputs": {format_frame_id(m.frame_id, m.is_extended): m.name
                       for m in signal_map.input_messages.values()},
            "output": f"{format_frame_id(out.frame_id, out.is_extended)} {out.name}",
            "period_s": params.observer.dt,
            "torque_model": spec.torque_model,
            "arith": spec.arith,
        }, indent=2))
        return 0
    recorder = None
    if args.log is not None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        recorder = FrameRecorder([_log_folder(args.log) / f"{LOG_STEM}{stamp}.{args.log_format}"],
                                 max_bytes=args.log_max_bytes, retry_s=LOG_RETRY_S,
                                 deferred=True)
    metrics = DaemonMetrics()
    if args.metrics_port is not None:
        try:
            port = metrics.serve(args.metrics_port)
        except OSError as exc:
            if recorder is not None:
                recorder.close()
            raise ConfigError(f"Expected --metrics-port {args.metrics_port} to be free on "
                              f"127.0.0.1, but it cannot be bound: {exc.strerror or exc}") from exc
        logging.getLogger("dls_can.runtime.daemon").info("metrics on http://127.0.0.1:%d/", port)
    settings = DaemonSettings(period_s=params.observer.dt, spin_s=args.spin_us * 1e-6,
                              summary_interval_s=args.summary_interval,
                              realtime_priority=args.priority or None)
    daemon = Daemon(tick, lambda: open_bus(args), settings=settings, recorder=recorder,
                    metrics=metrics, input_frame_ids=signal_map.input_frame_ids)
    daemon.install_signal_handlers()
    try:
        summary = daemon.run(duration_s=args.duration)
    finally:
        metrics.close()
        failed: list[str] = []
        if args.adaptation_state is not None and adaptation is not None:
            state, adapted = args.adaptation_state, adaptation
            failed += _write_at_stop("--adaptation-state", state, lambda: write_kappa(
                state, adapted.kappa, learned=adapted.mass_known))
    if args.stats_json:
        failed += _write_at_stop("--stats-json", args.stats_json,
                                 lambda: write_json(args.stats_json, summary))
    for message in failed:
        print(f"dls-can daemon: error: {message}", file=sys.stderr)
    code = 1 if failed else 0
    if args.fast_exit:
        # Everything is flushed and closed; skip the interpreter's teardown of the numeric
        # libraries (about 0.25 s), so that a stop request ends the process within 100 ms.
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _write_at_stop(what: str, path: Path, write: Callable[[], None]) -> list[str]:
    """Write one output at stop; the error message if it cannot be (a full disk, the folder
    gone): the other outputs are still written, and the exit code says it."""
    try:
        write()
    except OSError as exc:
        return [f"Expected to write {what} {path}, but got: {exc.strerror or exc} (the previous "
                "file, if any, is unchanged)"]
    return []
