"""Partitions as cut sets: every directed link between robots that share no group (Jepsen's grudges),
in the shapes the [faults.partition] table names (halves, isolate, bridge, groups)."""

from __future__ import annotations

from typing import Sequence

Link = tuple[str, str]  # (sender, receiver): one directed link


def _between(groups: Sequence[Sequence[str]], robots: Sequence[str]) -> frozenset[Link]:
    """Every directed link between robots not in a common group."""
    home: dict[str, set[int]] = {r: set() for r in robots}
    for g, members in enumerate(groups):
        for r in members:
            home.setdefault(r, set()).add(g)
    return frozenset((a, b) for a in robots for b in robots if a != b and not (home[a] & home[b]))


def halves(robots: Sequence[str]) -> frozenset[Link]:
    """Robots in order, split at N // 2; every link across is cut."""
    k = len(robots) // 2
    return _between([robots[:k], robots[k:]], robots)


def isolate(robots: Sequence[str], robot: str) -> frozenset[Link]:
    return frozenset(l for r in robots if r != robot for l in ((robot, r), (r, robot)))


def bridge(robots: Sequence[str], via: str | None = None) -> frozenset[Link]:
    """Jepsen's bridge: two halves, with one robot linked to both sides (by default the first
    robot of the second half; otherwise the others are split in half around `via`)."""
    if via is None:
        k = len(robots) // 2
        via = robots[k] if robots[k:] else robots[0]
        a, b = list(robots[:k]), list(robots[k:])
    else:
        rest = [r for r in robots if r != via]
        k = len(rest) // 2
        a, b = rest[:k], rest[k:]
    return _between([a + [via], b + [via]], robots)


def groups_cut(robots: Sequence[str], groups: Sequence[Sequence[str]]) -> frozenset[Link]:
    return _between(groups, robots)
