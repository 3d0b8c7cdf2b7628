"""Fuzz (slow lane): random TOML documents against the three schemas (issue 12).

The signal map (``--config``), the estimator parameters (``--params``) and the bench scenario
(``--scenario-file``) are each fed documents that hypothesis derives from a real file: values
replaced by values of any TOML type (NaN, inf, huge, negative, strings, arrays, tables), keys
deleted or added, or the text cut, or made non-UTF-8. Contract: the loader returns a valid
object or raises a :class:`~dls_can.errors.DlsCanError` whose message names the file; any other
exception is a failure; the file is never changed.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dls_can.core.parameters import load_parameters
from dls_can.errors import DlsCanError
from dls_can.signals.signal_map import SignalMap

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {
    "signal map": ROOT / "examples" / "configs" / "user_car.toml",
    "parameters": ROOT / "dls_can" / "data" / "estimator.toml",
    "scenario": ROOT / "virtual_bench" / "scenarios" / "real-trip.toml",
}
EXAMPLES = 300  # per schema


def _load_scenario(path: Path) -> object:
    from virtual_bench.scenario import Scenario

    return Scenario.load(path)


LOADERS = {"signal map": SignalMap.from_toml, "parameters": load_parameters,
           "scenario": _load_scenario}


def _key(name: str) -> str:
    return json.dumps(name)  # a TOML basic string is a JSON string for these characters


def toml_value(value: Any) -> str:
    """``value`` as TOML text; tables as inline tables, so any nesting is one line."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def toml_document(doc: dict[str, Any]) -> str:
    """A whole document: one ``key = value`` line per top-level key."""
    return "".join(f"{_key(k)} = {toml_value(v)}\n" for k, v in doc.items())


_SCALARS = st.one_of(
    st.integers(-(1 << 63), (1 << 63) - 1),
    st.sampled_from([0, -1, 1, 2, 7, 1000, 10**12]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e200, 0.5, 2.7]),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(["", "front", "rear", "TCU_Speeds", "nope.dbc", "../x", "rpm", "km/h"]),
)
_VALUES = st.recursive(_SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=3)),
    max_leaves=6)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a parsed document (into tables and arrays)."""
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((*prefix, k))
            out.extend(_paths(v, (*prefix, k)))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.append((*prefix, i))
            out.extend(_paths(v, (*prefix, i)))
    return out


@st.composite
def _mutated(draw: st.DrawFn, source: Path) -> bytes:
    doc = tomllib.loads(source.read_text(encoding="utf-8"))
    paths = _paths(doc)
    for _ in range(draw(st.integers(1, 4))):
        path = draw(st.sampled_from(paths))
        parent: Any = doc
        try:
            for step in path[:-1]:
                parent = parent[step]
            action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
            if action == "replace":
                parent[path[-1]] = draw(_VALUES)
            elif action == "delete":
                del parent[path[-1]]
            elif isinstance(parent, dict):
                parent[draw(st.text(min_size=1, max_size=10))] = draw(_VALUES)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation removed or retyped this path
    text = toml_document(doc).encode("utf-8")
    damage = draw(st.sampled_from(["none", "none", "none", "cut", "latin1", "bytes"]))
    if damage == "cut":
        text = text[: draw(st.integers(0, len(text)))]
    elif damage == "latin1":
        text = text.decode("utf-8").encode("latin-1", errors="replace") + b"# \xe9\xff\n"
    elif damage == "bytes":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.binary(min_size=1, max_size=8)) + text[at:]
    return text


def _check(kind: str, text: bytes, tmp: Path) -> None:
    path = tmp / f"fuzz-{kind.replace(' ', '-')}.toml"
    path.write_bytes(text)
    before = hashlib.sha256(text).hexdigest()
    try:
        LOADERS[kind](path)
    except DlsCanError as exc:
        assert str(path) in str(exc) or path.name in str(exc), (kind, str(exc))
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


@pytest.mark.parametrize("kind", list(SOURCES))
def test_random_documents_give_a_valid_object_or_a_named_error(
        kind: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    tmp = tmp_path_factory.mktemp("toml")
    (tmp / "user_car.dbc").write_bytes((ROOT / "examples" / "configs" / "user_car.dbc")
                                       .read_bytes())  # the signal map's DBC, beside it

    @settings(max_examples=EXAMPLES, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_mutated(SOURCES[kind]))
    def run(text: bytes) -> None:
        _check(kind, text, tmp)

    run()


def test_the_serialiser_round_trips_the_real_files() -> None:
    for source in SOURCES.values():
        doc = tomllib.loads(source.read_text(encoding="utf-8"))
        assert tomllib.loads(toml_document(doc)) == doc
