"""Kernel-level network faults between emulated hosts: the scenario's `[[faults.net]]` entries as
nftables rules in each host's namespace (table `inet pathsync`), applied by the launcher at wall time
epoch + t / K and logged in events.csv with by = "kernel".

    [[faults.net]]
    kind = "loss"            # an nftables random drop: `numgen random mod 10000 < 10000 p drop`
    p = 0.3                  # per direction: from host `from` to host `to` (default: every pair)
    from = 1
    to = 2
    start_s = 0.0            # window [start_s, end_s) of simulated time; defaults 0 and forever

    [[faults.net]]
    kind = "partition"       # drop everything between the groups (Jepsen's grudge), both ways
    groups = [[1], [2]]
    start_s = 20.0
    end_s = 40.0

    [[faults.net]]
    kind = "link_down"       # the host's veth on the bridge goes down
    host = 2

Only `pathsync up --netns` reads them (the simulators and the agents ignore them: they act between
hosts, below the transport).  tc netem is not in this kernel: there is no kernel delay.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass
from typing import Any, Callable

from sim.fleet.netns import NFT_TABLE, HostNet, host_addr
from topology.fields import Errors, InputError, Table

KINDS = ("loss", "partition", "link_down")
LOSS_SCALE = 10000  # numgen's modulus: p to 1e-4


@dataclass(frozen=True)
class NetFault:
    kind: str
    start_s: float
    end_s: float
    p: float = 0.0
    pairs: tuple[tuple[int, int], ...] = ()  # directed (from, to) host pairs the fault drops on
    host: int = 0  # link_down

    def label(self) -> str:
        if self.kind == "link_down":
            return f"h{self.host} veth down"
        links = ",".join(f"h{a}->h{b}" for a, b in self.pairs)
        return f"{self.kind} {links}" + (f" p={self.p:g}" if self.kind == "loss" else "")


def _host(t: Table, key: str, n_hosts: int, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= n_hosts:
        t.errors.add(t.field(key), f"expected a host number 1..{n_hosts}, got {value!r}")
        return 0
    return value


def _one(t: Table, n_hosts: int) -> NetFault | None:
    kind = t.string("kind")
    start = t.number("start_s", 0.0, nonnegative=True)
    end = t.number("end_s", math.inf, nonnegative=True)
    if isinstance(start, float) and isinstance(end, float) and not end > start:
        t.errors.add(t.field("end_s"), f"must be after start_s = {start:g}, got {end:g}")
    every = tuple((a, b) for a in range(1, n_hosts + 1) for b in range(1, n_hosts + 1) if a != b)
    if kind == "loss":
        p = t.number("p")
        if isinstance(p, float) and not 0.0 <= p <= 1.0:
            t.errors.add(t.field("p"), f"must be a probability in [0, 1], got {p:g}")
        a = _host(t, "from", n_hosts, t.raw("from")) if t.has("from") else None
        b = _host(t, "to", n_hosts, t.raw("to")) if t.has("to") else None
        pairs = tuple((x, y) for x, y in every if a in (None, x) and b in (None, y))
        t.finish()
        return NetFault(kind, start, end, p=p if isinstance(p, float) else 0.0, pairs=pairs)
    if kind == "partition":
        groups = t.raw("groups")
        if not (isinstance(groups, list) and len(groups) >= 2 and all(isinstance(g, list) for g in groups)):
            t.errors.add(t.field("groups"), "expected two or more lists of host numbers, e.g. [[1], [2]]")
            t.finish()
            return None
        side = {}
        for gi, g in enumerate(groups):
            for h in g:
                side[_host(t, "groups", n_hosts, h)] = gi
        pairs = tuple((x, y) for x, y in every if x in side and y in side and side[x] != side[y])
        t.finish()
        return NetFault(kind, start, end, pairs=pairs)
    if kind == "link_down":
        h = _host(t, "host", n_hosts, t.raw("host"))
        t.finish()
        return NetFault(kind, start, end, host=h)
    if isinstance(kind, str):
        t.errors.add(t.field("kind"), f"expected one of {', '.join(KINDS)}, got {kind!r}")
    t.finish()
    return None


def parse_net_faults(raw: Any, file: str, n_hosts: int) -> tuple[NetFault, ...]:
    """The [[faults.net]] entries of a [faults] table; InputError, one line each, if any is wrong."""
    entries = raw.get("net", []) if isinstance(raw, dict) else []
    if isinstance(entries, dict):
        entries = [entries]
    errors = Errors(file)
    if not isinstance(entries, list):
        errors.add("faults.net", "expected an array of tables ([[faults.net]])")
        raise InputError(errors.problems)
    out = [_one(Table(e, f"faults.net[{i}]", errors), n_hosts) for i, e in enumerate(entries)]
    if errors.problems:
        raise InputError(errors.problems)
    return tuple(f for f in out if f is not None)


def ruleset(host: int, active: list[NetFault]) -> str:
    """The nft script that makes host's table say exactly what the active faults drop."""
    out_rules, in_rules = [], []
    for f in active:
        for a, b in f.pairs:
            if f.kind == "loss" and a == host:
                out_rules.append(f"ip daddr {host_addr(b)} numgen random mod {LOSS_SCALE} < "
                                 f"{round(f.p * LOSS_SCALE)} drop")
            elif f.kind == "partition" and a == host:
                out_rules.append(f"ip daddr {host_addr(b)} drop")
                in_rules.append(f"ip saddr {host_addr(b)} drop")
    def chain(name: str, hook: str, rules: list[str]) -> str:
        body = "".join(f"    {r}\n" for r in rules)
        return f"  chain {name} {{\n    type filter hook {hook} priority 0; policy accept;\n{body}  }}\n"

    return (f"table inet {NFT_TABLE}\ndelete table inet {NFT_TABLE}\n"
            f"table inet {NFT_TABLE} {{\n{chain('out', 'output', out_rules)}{chain('in', 'input', in_rules)}}}\n")


def changes(faults: tuple[NetFault, ...]) -> list[tuple[float, str, NetFault]]:
    """Each fault's start and end, in time order."""
    out = [(f.start_s, "start", f) for f in faults] + [(f.end_s, "end", f) for f in faults if math.isfinite(f.end_s)]
    return sorted(out, key=lambda c: (c[0], c[1] == "start"))


def apply(net: HostNet, active: list[NetFault]) -> None:
    for h in net.hosts:
        net.nft(h, ruleset(h.index, active))
    down = {f.host for f in active if f.kind == "link_down"}
    for h in net.hosts:
        net.link(h, h.index not in down)


async def play(net: HostNet, faults: tuple[NetFault, ...], epoch_unix: float, time_scale: float,
               on_event: Callable[[str, str, str], None]) -> None:
    """Each start and end at wall time epoch + t / K; on_event(kind, host, detail) after each."""
    active: list[NetFault] = []
    for t, what, f in changes(faults):
        await asyncio.sleep(max(0.0, epoch_unix + t / time_scale - time.time()))
        (active.append if what == "start" else active.remove)(f)
        await asyncio.to_thread(apply, net, list(active))
        hosts = f"h{f.host}" if f.kind == "link_down" else "+".join(sorted({f"h{a}" for a, _ in f.pairs}))
        on_event(f"net_{f.kind}" if what == "start" else f"net_{f.kind}_end", hosts, f.label())
