"""Fuzz (slow lane): mutated copies of real logs through ``decode`` and ``replay`` (issue 12).

The sources are the recorded logs in ``tests/data`` (BLF, ASC, candump) and a TRC written from
the same frames with python-can's own ``TRCWriter``. Each mutant is a copy cut short,
bit-flipped, spliced (a piece of one file inside another) or zero-filled over a stretch, and
goes through the command-line entry functions in this process (``SystemExit`` caught).
Contract: exit code 0 with outputs free of NaN (strict JSON, CSV without nan/inf), or a
non-zero exit with a one-line error naming the file on stderr; never a traceback; the mutant
is never changed.
"""

from __future__ import annotations

import hashlib
import json
import random
import time
from pathlib import Path

import can
import pytest

from dls_can.cli import main

pytestmark = pytest.mark.slow

DATA = Path(__file__).parent / "data"
MUTANTS_PER_FORMAT = 75  # x 4 formats = 300
KINDS = ("cut", "flip", "splice", "zero")


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("sources")
    trc = out / "powertrain_1s.trc"
    with can.TRCWriter(trc) as writer:
        for msg in can.LogReader(DATA / "powertrain_1s.log"):
            writer.on_message_received(msg)
    files = {".blf": DATA / "powertrain_1s.blf", ".asc": DATA / "powertrain_1s.asc",
             ".log": DATA / "powertrain_1s.log", ".trc": trc}
    return {suffix: path.read_bytes() for suffix, path in files.items()}


def mutate(data: bytes, other: bytes, kind: str, rng: random.Random) -> bytes:
    """One damaged copy of ``data`` (``other`` is spliced in for ``splice``)."""
    if kind == "cut":
        return data[: rng.randrange(len(data) + 1)]
    if kind == "flip":
        buf = bytearray(data)
        for _ in range(rng.choice([1, 2, 8, 64])):
            i = rng.randrange(len(buf))
            buf[i] ^= 1 << rng.randrange(8)
        return bytes(buf)
    if kind == "splice":
        at = rng.randrange(len(data) + 1)
        start = rng.randrange(len(other) + 1)
        piece = other[start: start + rng.randrange(1, 4096)]
        end = at + rng.choice([0, len(piece), rng.randrange(len(data) - at + 1)])
        return data[:at] + piece + data[end:]
    start = rng.randrange(len(data) + 1)
    length = rng.choice([1, 16, 512, 8192, len(data)])
    return data[:start] + bytes(min(length, len(data) - start)) + data[start + length:]


def _no_nan_json(path: Path) -> None:
    def refuse(name: str) -> None:
        raise AssertionError(f"{path}: {name} in JSON")

    json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse and the like
        rc = exc.code if isinstance(exc.code, int) else 1
    return rc, capsys.readouterr().err


def _check(mutant: Path, work: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, int]:
    digest = hashlib.sha256(mutant.read_bytes()).hexdigest()
    codes = {}
    csv_out, json_out, stats = work / "out.csv", work / "replay.json", work / "stats.json"
    for out in (csv_out, json_out, stats):
        out.unlink(missing_ok=True)
    for name, argv in (
        ("decode", ["decode", str(mutant), "--out", str(csv_out), "--stats-json", str(stats)]),
        ("replay", ["replay", str(mutant), "--json", str(json_out)]),
    ):
        rc, err = _run(argv, capsys)
        assert "Traceback" not in err, (name, mutant.name, err)
        if rc == 0:
            if name == "decode":
                text = csv_out.read_text(encoding="utf-8").lower()
                assert "nan" not in text and "inf" not in text, mutant.name
                _no_nan_json(stats)
            else:
                _no_nan_json(json_out)
        else:
            assert err.strip(), (name, mutant.name)  # said why
            assert mutant.name in err, (name, mutant.name, err)
        codes[name] = rc
    assert hashlib.sha256(mutant.read_bytes()).hexdigest() == digest, mutant.name
    return codes


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc"])
def test_mutated_logs_give_results_or_clear_errors(
        suffix: str, sources: dict[str, bytes], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    rng = random.Random(f"fuzz{suffix}")
    work = tmp_path / "work"
    work.mkdir()
    data = sources[suffix]
    others = [v for k, v in sources.items() if k != suffix] + [data]
    tally: dict[tuple[str, str, int], int] = {}
    started = time.perf_counter()
    for k in range(MUTANTS_PER_FORMAT):
        kind = KINDS[k % len(KINDS)]
        mutant = tmp_path / f"m{k:03d}-{kind}{suffix}"
        mutant.write_bytes(mutate(data, rng.choice(others), kind, rng))
        for name, rc in _check(mutant, work, capsys).items():
            tally[(kind, name, rc)] = tally.get((kind, name, rc), 0) + 1
        mutant.unlink()
    with capsys.disabled():
        print(f"\n{suffix}: {MUTANTS_PER_FORMAT} mutants in {time.perf_counter() - started:.1f} "
              f"s; (kind, command, rc): count {dict(sorted(tally.items()))}")


def test_the_unmutated_sources_decode_and_replay(
        sources: dict[str, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for suffix, data in sources.items():
        path = tmp_path / f"clean{suffix}"
        path.write_bytes(data)
        assert _check(path, tmp_path, capsys) == {"decode": 0, "replay": 0}, suffix
