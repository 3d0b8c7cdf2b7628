"""Fleet replay on Dask: frames per second per worker against a plain replay on one core (goal:
Dask's overhead <= 10 %), the speed-up from 1 to 2 workers (goal >= 1.7x on a 2-core machine),
and the projected time for 1,000 hours of traffic on 16 workers.

The fleet (made once into ``--fleet DIR``, reused when it is there): ``--logs`` logs of
``--minutes`` of bench traffic each. Log i is the built-in scenario ``i mod 11`` with sensor
seed i, simulated in-process by the bench (``run_in_process``, at most ``--base-s`` seconds of
its own length) and its frames tiled to the log's length (the simulation of 40 x 15 minutes would
take ~25 CPU minutes; the replay work per frame is the same either way, and each tile boundary
costs the alive counters one rejected frame per message).

Three timed passes over the same logs, each writing the same Parquet dataset (a fresh folder
per pass, checked equal), the cluster started before and closed after the timing:

1. plain: ``run_fleet`` in this process, one log after the other (``dls-can replay --jobs 1
   --out DIR/``);
2. Dask, a LocalCluster of 1 single-threaded worker process;
3. Dask, a LocalCluster of 2.

Run: ``.venv/bin/python benchmarks/bench_fleet.py [--fleet DIR]`` (default: a folder in the
system's temporary directory). Prints figures and the load average (the machine may be shared:
say so with the figures); asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import can

from dls_can.logs.blf_columns import read_columns
from dls_can.replay.fleet import expand_inputs, run_fleet
from dls_can.runtime.tick_factory import TickSpec

GOAL_OVERHEAD = 0.10
GOAL_SPEEDUP = 1.7


def generate(folder: Path, logs: int, minutes: float, base_s: float) -> list[Path]:
    """The fleet's logs (existing ones are kept: delete the folder to regenerate)."""
    from virtual_bench.bench_runner import run_in_process
    from virtual_bench.scenario import Scenario, builtin_names

    folder.mkdir(parents=True, exist_ok=True)
    names = builtin_names()
    paths = []
    for i in range(logs):
        name = names[i % len(names)]
        path = folder / f"car{i % 8:02d}" / f"log-{i:03d}-{name}-seed{i}.blf"
        paths.append(path)
        if path.exists():
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        scenario = Scenario.load(name)
        scenario = dataclasses.replace(scenario, duration=min(scenario.duration, base_s))
        with tempfile.TemporaryDirectory() as tmp:
            base = Path(tmp) / "base.blf"
            run_in_process(scenario, seed=i, record=[base])
            _tile(base, path.with_suffix(".part"), minutes * 60.0)
        path.with_suffix(".part").rename(path)
        print(f"  {path} ({path.stat().st_size / 1e6:.1f} MB)", flush=True)
    return paths


def _tile(base: Path, target: Path, length_s: float) -> None:
    columns = read_columns(base)
    t0 = float(columns.timestamps[0])
    span = float(columns.timestamps[-1]) - t0 + 0.001
    rows = list(zip((columns.timestamps - t0).tolist(), columns.ids.tolist(),
                    [bytes(p) for p in columns.payloads], columns.dlcs.tolist(), strict=True))
    with can.BLFWriter(str(target)) as writer:
        for k in range(math.ceil(length_s / span)):
            for t, fid, data, dlc in rows:
                stamp = t + k * span
                if stamp >= length_s:
                    break
                writer.on_message_received(can.Message(
                    timestamp=t0 + stamp, arbitration_id=fid, is_extended_id=fid > 0x7FF,
                    data=data[:dlc]))


def _cpu(client: Any) -> float:
    """CPU seconds used so far by this process (client, and a LocalCluster's scheduler) and by
    every worker process."""
    own = time.process_time()
    if client is None:
        return own
    return own + sum(client.run(time.process_time).values())


def _timed(label: str, logs: list, spec: TickSpec, out: Path,
           client: Any | None) -> tuple[float, float]:
    """(wall, CPU) seconds of one pass."""
    cpu0 = _cpu(client)
    start = time.perf_counter()
    report = run_fleet(logs, spec, out_dir=out, dask=client is not None, client=client)
    elapsed = time.perf_counter() - start
    cpu = _cpu(client) - cpu0
    failed = report.failed
    if failed:
        raise SystemExit(f"{label}: {len(failed)} logs failed: {failed[0]['error']}")
    print(f"  {label}: {elapsed:.1f} s wall, {cpu:.1f} s CPU, load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    return elapsed, cpu


def _same_dataset(a: Path, b: Path) -> bool:
    import pyarrow.parquet as pq

    names = sorted(p.name for p in a.iterdir())
    if names != sorted(p.name for p in b.iterdir()):
        return False
    return all(pq.read_table(a / n).equals(pq.read_table(b / n)) for n in names)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fleet", type=Path,
                        default=Path(tempfile.gettempdir()) / "dls-can-bench-fleet",
                        help="folder of the generated fleet (made when absent, then reused)")
    parser.add_argument("--logs", type=int, default=40)
    parser.add_argument("--minutes", type=float, default=15.0)
    parser.add_argument("--base-s", type=float, default=120.0)
    parser.add_argument("--torque-model", default="static")
    args = parser.parse_args()
    from distributed import Client, LocalCluster

    print(f"fleet: {args.logs} logs of {args.minutes:g} min in {args.fleet}", flush=True)
    generate(args.fleet, args.logs, args.minutes, args.base_s)
    logs = expand_inputs([str(args.fleet)])[: args.logs]
    frames = sum(len(read_columns(log.path)) for log in logs)
    hours = args.logs * args.minutes / 60.0
    spec = TickSpec(torque_model=args.torque_model)
    print(f"{len(logs)} logs, {frames:,} frames, {hours:g} h; load average before "
          f"{os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs", flush=True)
    work = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    try:
        plain, plain_cpu = _timed("plain", logs, spec, work / "plain", None)
        times, cpus = {}, {}
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              host="127.0.0.1", dashboard_address=None,
                              silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
                client.run(lambda: __import__("dls_can.replay.fleet"))  # imports not timed
                times[workers], cpus[workers] = _timed(f"dask {workers}", logs, spec,
                                                       work / f"dask{workers}", client)
            if not _same_dataset(work / "plain", work / f"dask{workers}"):
                raise SystemExit(f"dask {workers}: the Parquet dataset differs from plain")
        load = os.getloadavg()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    rate_plain = frames / plain
    rate = {w: frames / t / w for w, t in times.items()}
    overhead = 1.0 - rate[1] / rate_plain
    speedup = times[1] / times[2]
    fleet_rate = frames / hours  # frames per hour of traffic
    efficiency = speedup / 2.0
    projected = 1000.0 * fleet_rate / (rate[1] * 16 * efficiency)
    print(f"plain replay, one core:       {plain:7.1f} s  {rate_plain / 1e6:6.2f} M frames/s")
    for w, t in times.items():
        print(f"dask LocalCluster, {w} worker(s): {t:6.1f} s  {rate[w] / 1e6:6.2f} M frames/s "
              "per worker")
    print(f"Dask overhead (1 worker vs plain): {100 * overhead:5.1f} % in wall time, "
          f"{100 * (cpus[1] / plain_cpu - 1):5.1f} % in CPU time (client + scheduler + worker "
          f"against plain); goal <= {100 * GOAL_OVERHEAD:g} %")
    print(f"CPU time 2 workers vs 1: {100 * (cpus[2] / cpus[1] - 1):+.1f} %")
    print(f"speed-up 1 -> 2 workers:           {speedup:5.2f}x  (goal >= {GOAL_SPEEDUP}x)")
    print(f"projected 1,000 h on 16 workers:   {projected / 60:5.1f} min (the 1-worker rate x 16 "
          f"x the 2-worker efficiency {efficiency:.2f}; reading the logs from a shared "
          "filesystem not included)")
    print(f"the Parquet datasets of the three passes are equal; load average after "
          f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min)")
    print(f"command: {sys.executable} {' '.join(sys.argv)}")


if __name__ == "__main__":
    main()
