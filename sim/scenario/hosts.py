"""The scenario's [hosts] table: which host each robot runs on (`pathsync up --netns`).

    [hosts]
    h1 = ["r1", "r3"]      # hosts h1 .. hK, each a list of robots; every robot on exactly one
    h2 = ["r2", "r4"]

Without it, `pathsync up --hosts K --netns` places the robots round-robin.
"""

from __future__ import annotations

import re
from typing import Sequence

from topology.fields import Table, short_repr

HOST_NAME = re.compile(r"h([1-9][0-9]*)")


def parse_hosts(t: Table, robots: Sequence[str]) -> dict[str, int] | None:
    """robot -> host number (from 1); problems go to t.errors, one line each.  None if wrong."""
    n0 = t.errors.count
    if not t.ok:
        return None
    placement: dict[str, int] = {}
    numbers = []
    known = set(robots)
    for key in list(t.data):
        m = HOST_NAME.fullmatch(key)
        t.used.add(key)
        if m is None:
            t.errors.add(t.field(key), "a host is named h1, h2, ... (h and its number from 1)")
            continue
        numbers.append(int(m.group(1)))
        value = t.data[key]
        if not (isinstance(value, list) and all(isinstance(r, str) for r in value)):
            t.errors.add(t.field(key), f"expected a list of robot ids, got {short_repr(value)}")
            continue
        for r in value:
            if r not in known:
                t.errors.add(t.field(key), f"no robot {r!r} in this scenario (robots: {', '.join(robots)})")
            elif r in placement:
                t.errors.add(t.field(key), f"robot {r!r} is already on h{placement[r]}")
            else:
                placement[r] = int(m.group(1))
    if numbers and sorted(numbers) != list(range(1, len(numbers) + 1)):
        t.errors.add(t.where, f"hosts must be h1 .. h{len(numbers)} without gaps, got "
                     f"{', '.join(f'h{n}' for n in sorted(numbers))}")
    missing = [r for r in robots if r not in placement]
    if not numbers and t.errors.count == n0:
        t.errors.add(t.where, "names no host (give h1 = [robots], h2 = ...)")
    elif missing and t.errors.count == n0:
        t.errors.add(t.where, f"robot {missing[0]!r} is on no host")
    return placement if t.errors.count == n0 else None
