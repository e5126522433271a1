"""Fuzzing the file loaders: whatever the bytes, loading raises InputError or succeeds, never anything else.

Garbage and truncated bytes, random TOML documents built from the scenario's
own vocabulary, and valid scenario and topology files mutated by deleting or
renaming keys or changing values' types.  Every line of an InputError must
start with the name of the file it is about.
"""

from __future__ import annotations

import contextlib
import copy
import datetime as dt
import io
import os
import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.cli import main
from sim.scenario import load_scenario
from topology.fields import InputError, Problem
from topology.load import load_topology

REPO = Path(__file__).resolve().parents[1]
PAPER = (REPO / "scenarios" / "paper.toml").read_bytes()
RING4 = (REPO / "scenarios" / "topologies" / "ring4.toml").read_bytes()

SETTINGS = settings(max_examples=int(os.environ.get("PATHSYNC_FUZZ_EXAMPLES", "150")), deadline=None, suppress_health_check=[HealthCheck.too_slow])

VOCABULARY = (
    "name", "fleet", "seed", "duration_s", "dt_s", "record_rate_hz", "allow_disconnected", "topology", "speed",
    "vmin_mps", "vmax_mps", "va_hat", "vb_hat", "gains", "k0", "epsilon", "k1", "k2", "k3", "k4",
    "robot_defaults", "robots", "r1", "r2", "r3", "r4", "lambda", "phi", "path", "kind", "circle", "line",
    "sine_curvature", "center", "radius_m", "direction", "start_angle_rad", "point", "heading_rad", "start",
    "c0_per_m", "lobes", "amplitude_per_m", "period_m", "initial", "s0", "x1", "y1", "psi1_rad", "x", "y",
    "psi_rad", "v_mps", "r_radps", "edges", "generate", "n", "prefix", "ring", "complete", "star",
)

keys = st.one_of(st.sampled_from(VOCABULARY), st.text(max_size=12))
scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2 ** 63), max_value=2 ** 63 - 1),
    st.integers(min_value=-(10 ** 30), max_value=10 ** 30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, 2, 4, -1, 0.0, 0.01, 1e-300, 1e300, 5.0, 60.0]),
    st.sampled_from(VOCABULARY),
    st.text(max_size=20),
    st.dates(),
    st.times(),
    st.datetimes(timezones=st.just(dt.timezone.utc)),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(keys, inner, max_size=5)),
    max_leaves=25,
)
documents = st.dictionaries(keys, values, max_size=8)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("bad_files")
    (d / "topologies").mkdir()
    (d / "topologies" / "ring4.toml").write_bytes(RING4)
    return d


def _prefixes(path: Path, data: Any = None) -> tuple[str, ...]:
    """The files an InputError about `path` may name: it, and the topology file it refers to."""
    out = [os.fspath(path)]
    if isinstance(data, dict) and isinstance(data.get("topology"), str):
        out.append(os.fspath(path.parent / data["topology"]))
    return tuple(out)


def _shown(files: tuple[str, ...]) -> tuple[str, ...]:
    """How each file name starts a problem line (control characters in it are escaped)."""
    return tuple(str(Problem(f, "", "")) for f in files)


def _assert_only_input_errors(path: Path, prefixes: tuple[str, ...]) -> None:
    """Every loader, and `pathsync check`, either accepts the file or raises InputError naming it."""
    for load in (load_scenario, load_topology):
        try:
            load(path)
        except InputError as exc:
            lines = str(exc).split("\n")
            assert lines and all(line.startswith(_shown(prefixes)) for line in lines), lines
            assert len(lines) == len(exc.problems)
            assert all(p.file in prefixes for p in exc.problems)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["check", os.fspath(path)])
    assert rc in (0, 2)
    if rc == 0:
        assert out.getvalue().startswith(f"{path}: ok: ")
    else:
        lines = err.getvalue().splitlines()
        assert lines and all(line.startswith(_shown(prefixes)) for line in lines), lines


def _data(raw: bytes) -> Any:
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return None


def _check_bytes(work: Path, raw: bytes, name: str = "fuzz.toml") -> None:
    path = work / name
    path.write_bytes(raw)
    _assert_only_input_errors(path, _prefixes(path, _data(raw)))


@SETTINGS
@given(raw=st.binary(max_size=2000))
def test_random_bytes(work: Path, raw: bytes) -> None:
    _check_bytes(work, raw)


@SETTINGS
@given(cut=st.integers(min_value=0, max_value=len(PAPER)), data=st.data())
def test_truncated_and_corrupted_scenario(work: Path, cut: int, data: st.DataObject) -> None:
    raw = bytearray(PAPER[:cut])
    for _ in range(data.draw(st.integers(0, 3), label="flips")):
        if raw:
            i = data.draw(st.integers(0, len(raw) - 1), label="at")
            raw[i] = data.draw(st.integers(0, 255), label="byte")
    _check_bytes(work, bytes(raw))


@SETTINGS
@given(cut=st.integers(min_value=0, max_value=len(RING4)))
def test_truncated_topology(work: Path, cut: int) -> None:
    _check_bytes(work, RING4[:cut])


TOMLISH_TOKENS = list("[]{}=.,\"'#\n \t0123456789-+_eE:TZ") + [
    "r1", "true", "inf", "nan", "edges", "robots", "speed", "gains", "\\u", "[robots.r1]", "path = {", "kind",
    '"circle"', "topology", "generate", "1979-05-27", "[[", "]]", '"""', "'''", "\\x", "\\", "\r",
]
TOMLISH = st.lists(st.sampled_from(TOMLISH_TOKENS), max_size=80).map("".join)


@SETTINGS
@given(text=TOMLISH)
def test_tomlish_text(work: Path, text: str) -> None:
    _check_bytes(work, text.encode("utf-8"))


@SETTINGS
@given(doc=documents)
def test_random_documents(work: Path, doc: dict[str, Any]) -> None:
    _check_bytes(work, tomli_w.dumps(doc).encode("utf-8"))


# --- mutating valid files -----------------------------------------------------------------------------

def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path (and array index) inside obj."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append(prefix + (k,))
            out.extend(_paths(v, prefix + (k,)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.append(prefix + (i,))
            out.extend(_paths(v, prefix + (i,)))
    return out


def _mutate(doc: dict[str, Any], data: st.DataObject) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, 4), label="mutations")):
        paths = _paths(doc)
        if not paths:
            break
        where = data.draw(st.sampled_from(paths), label="where")
        parent = doc
        for k in where[:-1]:
            parent = parent[k]
        last = where[-1]
        action = data.draw(st.sampled_from(["delete", "rename", "retype", "duplicate"]), label="action")
        if isinstance(parent, list):
            if action == "delete":
                del parent[last]
            elif action == "duplicate":
                parent.append(copy.deepcopy(parent[last]))
            else:
                parent[last] = data.draw(values, label="value")
        elif action == "delete":
            del parent[last]
        elif action == "rename":
            new = data.draw(st.one_of(keys, st.just(last[:-1]), st.just(last + "s"), st.just(last.upper())),
                            label="new key")
            parent[new] = parent.pop(last)
        else:
            parent[last] = data.draw(values, label="value")
    return doc


PAPER_DOC = tomllib.loads(PAPER.decode())
RING4_DOC = tomllib.loads(RING4.decode())
EMBEDDED_DOC = {**PAPER_DOC, "topology": RING4_DOC}
SINE_DOC = copy.deepcopy(EMBEDDED_DOC)
SINE_DOC["robot_defaults"]["path"] = {"kind": "sine_curvature", "start": [0.0, 0.0], "heading_rad": 0.0,
                                      "lobes": 3, "period_m": 20.0, "amplitude_per_m": 0.1}
SINE_DOC["robots"]["r2"] = {"lambda": 10.0, "path": {"kind": "line", "point": [0.0, 1.0], "heading_rad": 0.5}}


@pytest.mark.parametrize("base", [PAPER_DOC, EMBEDDED_DOC, SINE_DOC], ids=["file-topology", "embedded", "sine"])
@SETTINGS
@given(data=st.data())
def test_mutated_scenario(work: Path, base: dict[str, Any], data: st.DataObject) -> None:
    doc = _mutate(base, data)
    path = work / "mutated.toml"
    path.write_text(tomli_w.dumps(doc))
    _assert_only_input_errors(path, _prefixes(path, doc))


@SETTINGS
@given(data=st.data())
def test_mutated_topology(work: Path, data: st.DataObject) -> None:
    doc = _mutate(RING4_DOC, data)
    path = work / "topologies" / "mutated.toml"
    path.write_text(tomli_w.dumps(doc))
    _assert_only_input_errors(path, (os.fspath(path),))


@SETTINGS
@given(data=st.data())
def test_mutated_topology_file_of_a_scenario(work: Path, data: st.DataObject) -> None:
    """A scenario whose topology file is broken: the topology file's lines name it, the scenario's name it."""
    doc = _mutate(RING4_DOC, data)
    (work / "topologies" / "ref.toml").write_text(tomli_w.dumps(doc))
    path = work / "ref_scenario.toml"
    scenario = {**PAPER_DOC, "topology": "topologies/ref.toml"}
    path.write_text(tomli_w.dumps(scenario))
    _assert_only_input_errors(path, _prefixes(path, scenario))


def test_valid_bases_load(work: Path) -> None:
    """The mutation bases are themselves valid, so mutations start from a file that loads."""
    for i, base in enumerate([PAPER_DOC, EMBEDDED_DOC, SINE_DOC]):
        path = work / f"base{i}.toml"
        path.write_text(tomli_w.dumps(base))
        load_scenario(path)
