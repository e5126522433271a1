"""Topology files: robots and undirected edges, validated.

    robots = ["r1", "r2", "r3", "r4"]
    edges = [["r1", "r2"], ["r2", "r3"], ["r3", "r4"], ["r4", "r1"]]

or, for large fleets, a generated graph:

    generate = { kind = "ring", n = 400, prefix = "r" }   # ring | path | star | complete
"""

from __future__ import annotations

import os
import re

from topology.fields import Errors, InputError, Table, read_toml
from topology.graph import Topology

ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
GENERATORS = ("ring", "path", "star", "complete")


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


def parse_topology(t: Table, *, allow_disconnected: bool = False) -> Topology | None:
    """Read a topology table; problems go to t.errors.  None if it could not be built."""
    errors = t.errors
    before = len(errors.problems)
    if t.has("generate"):
        g = t.table("generate")
        kind = g.string("kind", choices=GENERATORS)
        n = g.integer("n", minimum=1)
        prefix = g.string("prefix", "r")
        g.finish()
        if prefix and not re.fullmatch(r"[A-Za-z0-9_-]{0,50}", prefix):
            errors.add(g.field("prefix"), f"prefix {prefix!r} must be letters, digits, '_' or '-'")
        if isinstance(n, int) and n > 1_000_000:
            errors.add(g.field("n"), f"must be at most 1000000, got {n}")
        t.finish()
        if len(errors.problems) > before:
            return None
        top = generate(kind, n, prefix)
    else:
        robots = _robots(t)
        edges = _edges(t, robots)
        t.finish()
        if len(errors.problems) > before:
            return None
        top = Topology(tuple(robots), tuple(edges))
    if not allow_disconnected and not top.connected:
        comps = top.components
        shown = " and ".join("{" + ", ".join(c[:6]) + (", ..." if len(c) > 6 else "") + "}" for c in comps[:4])
        more = f" and {len(comps) - 4} more" if len(comps) > 4 else ""
        errors.add(t.field("edges"), f"graph is disconnected into {len(comps)} components: {shown}{more}"
                   " (set allow_disconnected = true in the scenario to allow it)")
        return None
    return top


def _robots(t: Table) -> list[str]:
    raw = t.array("robots")
    robots: list[str] = []
    seen: set[str] = set()
    for i, r in enumerate(raw):
        field = f"{t.field('robots')}[{i}]"
        if not isinstance(r, str) or not ROBOT_ID.fullmatch(r):
            shown = repr(r) if isinstance(r, str) else f"a {type(r).__name__}"
            t.errors.add(field, f"robot id {shown} must be 1-64 letters, digits, '_' or '-'")
        elif r in seen:
            t.errors.add(field, f"duplicate robot {r!r}")
        else:
            seen.add(r)
            robots.append(r)
    if t.has("robots") and isinstance(raw, list) and not raw:
        t.errors.add(t.field("robots"), "must list at least one robot")
    return robots


def _edges(t: Table, robots: list[str]) -> list[tuple[str, str]]:
    raw = t.array("edges", [])
    known = set(robots)
    first: dict[frozenset[str], int] = {}
    edges: list[tuple[str, str]] = []
    for i, e in enumerate(raw):
        field = f"{t.field('edges')}[{i}]"
        if not (isinstance(e, list) and len(e) == 2 and all(isinstance(x, str) for x in e)):
            t.errors.add(field, "expected a pair of robot ids, like [\"r1\", \"r2\"]")
            continue
        a, b = e
        unknown = [x for x in (a, b) if x not in known]
        if unknown:
            t.errors.add(field, f"unknown robot {unknown[0]!r}")
            continue
        if a == b:
            t.errors.add(field, f"self-loop on {a!r}")
            continue
        key = frozenset((a, b))
        if key in first:
            t.errors.add(field, f"duplicate edge {a}-{b} (same as edges[{first[key]}])")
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
