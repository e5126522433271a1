"""Topology files: robots and undirected edges, validated.

    robots = ["r1", "r2", "r3", "r4"]
    edges = [["r1", "r2"], ["r2", "r3"], ["r3", "r4"], ["r4", "r1"]]

or, for large fleets, a generated graph:

    generate = { kind = "ring", n = 400, prefix = "r" }   # ring | path | star | complete
"""

from __future__ import annotations

import os
import re

from topology.fields import Errors, InputError, Table, describe, read_toml, short_repr
from topology.graph import Topology

ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
PREFIX = re.compile(r"[A-Za-z0-9_-]{0,50}")
GENERATORS = ("ring", "path", "star", "complete")
MAX_GENERATED = 1_000_000
MAX_COMPLETE = 1000  # a complete graph has n (n - 1) / 2 edges
SCENARIO_ONLY = {"allow_disconnected": "allow_disconnected belongs in the scenario file, not the topology"}


def generate(kind: str, n: int, prefix: str = "r") -> Topology:
    robots = tuple(f"{prefix}{i + 1}" for i in range(n))
    if kind == "ring":
        pairs = [(i, (i + 1) % n) for i in range(n)] if n > 2 else [(0, 1)] if n == 2 else []
    elif kind == "path":
        pairs = [(i, i + 1) for i in range(n - 1)]
    elif kind == "star":
        pairs = [(0, i) for i in range(1, n)]
    elif kind == "complete":
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    else:
        raise ValueError(f"unknown graph kind {kind!r}")
    return Topology(robots, tuple((robots[i], robots[j]) for i, j in pairs))


def _components_text(comps: list[list[str]]) -> str:
    shown = " and ".join("{" + ", ".join(c[:6]) + (", ..." if len(c) > 6 else "") + "}" for c in comps[:4])
    more = f" and {len(comps) - 4} more" if len(comps) > 4 else ""
    return shown + more


def parse_topology(t: Table, *, allow_disconnected: bool = False) -> Topology | None:
    """Read a topology table; problems go to t.errors.  None if it could not be built."""
    errors = t.errors
    before = errors.count
    if not t.ok:
        return None
    if t.has("generate"):
        if t.has("robots") or t.has("edges"):
            given = " and ".join(k for k in ("robots", "edges") if t.has(k))
            errors.add(t.field("generate"), f"give either generate or robots and edges, not both (got {given} too)")
            t.used.update(("robots", "edges"))
        g = t.table("generate")
        if g.ok:
            kind = g.string("kind", choices=GENERATORS)
            n = g.integer("n", minimum=1)
            prefix = g.string("prefix", "r")
            g.finish()
            if not PREFIX.fullmatch(prefix):
                errors.add(g.field("prefix"), f"must be at most 50 letters, digits, '_' or '-', got {short_repr(prefix)}")
            if n > MAX_GENERATED:
                errors.add(g.field("n"), f"must be at most {MAX_GENERATED}, got {n}")
            elif kind == "complete" and n > MAX_COMPLETE:
                errors.add(g.field("n"), f"must be at most {MAX_COMPLETE} for a complete graph, got {n}")
        t.finish(SCENARIO_ONLY)
        if errors.count > before:
            return None
        top = generate(kind, n, prefix)
    else:
        robots, listed, invalid = _robots(t)
        edges = _edges(t, robots, listed, invalid)
        t.finish(SCENARIO_ONLY)
        if errors.count > before:
            return None
        top = Topology(tuple(robots), tuple(edges))
    if not allow_disconnected and not top.connected:
        comps = top.components
        errors.add(t.field("edges"), f"graph is disconnected into {len(comps)} components: {_components_text(comps)}"
                   " (set allow_disconnected = true in the scenario to allow it)")
        return None
    return top


def _robots(t: Table) -> tuple[list[str], bool, set[str]]:
    """The valid robot ids; whether `robots` was a usable list; the ill-formed ids (already reported)."""
    listed = t.has("robots") and isinstance(t.data["robots"], list)
    raw = t.array("robots")
    robots: list[str] = []
    invalid: set[str] = set()
    seen: dict[str, int] = {}
    for i, r in enumerate(raw):
        field = f"{t.field('robots')}[{i}]"
        if not isinstance(r, str):
            t.errors.add(field, f"robot id must be a string, got {describe(r)}")
        elif not ROBOT_ID.fullmatch(r):
            t.errors.add(field, f"robot id {short_repr(r)} must be 1-64 letters, digits, '_' or '-'")
            invalid.add(r)
        elif r in seen:
            t.errors.add(field, f"duplicate robot {r!r} (same as {t.field('robots')}[{seen[r]}])")
        else:
            seen[r] = i
            robots.append(r)
    if listed and not raw:
        t.errors.add(t.field("robots"), "must list at least one robot")
    return robots, listed, invalid


def _edges(t: Table, robots: list[str], listed: bool, invalid: set[str]) -> list[tuple[str, str]]:
    raw = t.array("edges", [])
    known = set(robots)
    first: dict[frozenset[str], int] = {}
    edges: list[tuple[str, str]] = []
    for i, e in enumerate(raw):
        field = f"{t.field('edges')}[{i}]"
        if not (isinstance(e, list) and len(e) == 2 and all(isinstance(x, str) for x in e)):
            t.errors.add(field, f"expected a pair of robot ids, like [\"r1\", \"r2\"], got {describe(e)}")
            continue
        a, b = e
        unknown = list(dict.fromkeys(x for x in (a, b) if x not in known))
        if unknown:
            # an id already reported as ill-formed, or robots itself unusable: nothing more to say
            if listed and not any(x in invalid for x in unknown):
                names = " and ".join(short_repr(x) for x in unknown)
                t.errors.add(field, f"unknown robot{'s' if len(unknown) > 1 else ''} {names} (not in "
                             f"{t.field('robots')})")
            continue
        if a == b:
            t.errors.add(field, f"self-loop on {a!r}")
            continue
        key = frozenset((a, b))
        if key in first:
            t.errors.add(field, f"duplicate edge {a}-{b} (same as {t.field('edges')}[{first[key]}])")
            continue
        first[key] = i
        edges.append((a, b))
    return edges


def load_topology(path: str | os.PathLike[str], *, allow_disconnected: bool = False) -> Topology:
    """Read and validate a topology file; raises InputError naming the file and the field."""
    name = os.fspath(path)
    errors = Errors(name)
    top = parse_topology(Table(read_toml(name), "", errors), allow_disconnected=allow_disconnected)
    errors.raise_if_any()
    assert top is not None
    return top


__all__ = ["InputError", "generate", "load_topology", "parse_topology"]
