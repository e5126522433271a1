"""A fleet across hosts (`pathsync up --hosts K --netns`): where each robot runs, one router per host in
a mesh, and the s messages that crossed between hosts.

- placement: robot -> host (1..K), round-robin in the topology's order, or the scenario's own;
- each host's router listens on the host's address (`sim.fleet.netns`) and links to the routers of
  the hosts before it (each link of the mesh once); every agent connects only to its own host's
  router, and its process runs inside its host's namespace (`ip netns exec`);
- the recorder runs on host 1; the launcher's monitor reaches host 1's router over the launcher's
  one veth into the bridge namespace (the test subnet only, nothing else routed): the monitor stays
  the launcher's own session, restarts and signals need no extra process, and host 1's router sees
  the whole fleet through the mesh.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from agent.messages import s_key
from sim.fleet.netns import MONITOR_ADDR, Host, HostNet

if TYPE_CHECKING:
    from sim.fleet.supervisor import Supervisor

ROUTER_PORT = 7447  # every host has its own port space
ROUTER_LEASE_MS = 2000  # a router link silent this long is lost (a partition takes the other side out)
TRANSPORTS = ("tcp", "udp")


def round_robin(robots: Sequence[str], n_hosts: int) -> dict[str, int]:
    """Robot i (in order) on host 1 + i mod K."""
    return {r: 1 + i % n_hosts for i, r in enumerate(robots)}


@dataclass(frozen=True)
class HostsPlan:
    """The placement and the network of one run across hosts."""

    net: HostNet
    placement: dict[str, int]  # robot -> host index (from 1)
    transport: str = "tcp"  # the agents' and the router mesh's links

    def host(self, i: int) -> Host:
        return self.net.hosts[i - 1]

    def router_endpoint(self, i: int, scheme: str | None = None) -> str:
        return f"{scheme or self.transport}/{self.host(i).addr}:{ROUTER_PORT}"

    def prefix(self, i: int) -> list[str]:
        """The argv prefix that runs a command inside host i."""
        return ["ip", "netns", "exec", self.host(i).netns]

    def router_args(self, i: int) -> list[str]:
        """Host i's router: it listens on tcp (and udp), and links to the routers of the hosts before it.
        With udp, each router link is one Zenoh transport of two links, tcp (reliable: declarations,
        liveliness, telemetry) and udp (best effort: the s messages), so that loss on udp stays loss."""
        schemes = ("tcp", "udp") if self.transport == "udp" else ("tcp",)
        args = ["router", "--lease-ms", str(ROUTER_LEASE_MS)]
        if self.transport == "udp":
            args += ["--max-links", str(len(schemes))]
        for scheme in schemes:
            args += ["--listen", self.router_endpoint(i, scheme)]
        for j in range(1, i):
            for scheme in schemes:
                args += ["--connect", self.router_endpoint(j, scheme)]
        return args

    def agent_connect(self, robot: str) -> list[str]:
        return [self.router_endpoint(self.placement[robot], "tcp")]  # inside its host: no kernel fault there

    def agent_extra(self, fleet: str) -> dict[str, Any]:
        """The agents' own Zenoh entries: with udp, their s messages are published best effort (Zenoh
        then routes them over the udp links between the routers)."""
        if self.transport != "udp":
            return {}
        return {"qos/publication": [{"key_exprs": [s_key(fleet, "*")], "config": {"reliability": "best_effort"}}]}

    def monitor_endpoint(self) -> str:
        return self.router_endpoint(1, "tcp")

    def where(self, role: str, name: str) -> dict[str, Any]:
        """meta.json's host, namespace and address of one process."""
        i = self.placement[name] if role == "agent" else (int(name[1:]) if role == "router" else 1)
        h = self.host(i)
        return {"host": h.index, "netns": h.netns, "address": h.addr}

    def summary(self) -> dict[str, Any]:
        return {"transport": self.transport, "subnet_only_in_namespaces": True,
                "bridge_netns": self.net.bridge_ns, "launcher_address": MONITOR_ADDR,
                "hosts": [{"host": h.index, "netns": h.netns, "address": h.addr,
                           "robots": [r for r, i in self.placement.items() if i == h.index]} for h in self.net.hosts]}


def cross_host_links(robots: Mapping[str, Mapping[str, Any]], placement: Mapping[str, int],
                     neighbours: Mapping[str, Sequence[str]]) -> dict[str, dict[str, Any]]:
    """Per directed host link 'h<a>->h<b>': the s messages sent over it (each publication of a robot on
    host a counts once per neighbour on host b), those received (the receivers' rx counts) and the
    fraction lost.  `robots` is metrics.json's per-robot telemetry (published, rx)."""
    sent: dict[str, int] = defaultdict(int)
    got: dict[str, int] = defaultdict(int)
    for r, info in robots.items():
        a = placement[r]
        for j in neighbours[r]:
            b = placement[j]
            if a != b:
                sent[f"h{a}->h{b}"] += int(info.get("published") or 0)
        for sender, n in (info.get("rx") or {}).items():
            if sender in placement and placement[sender] != a:
                got[f"h{placement[sender]}->h{a}"] += int(n)
    return {k: {"sent": sent[k], "received": got[k], "lost_fraction": 1 - got[k] / sent[k] if sent[k] else None}
            for k in sorted(set(sent) | set(got))}


async def start_hosts(sup: Supervisor, plan: HostsPlan, logs: Path, fleet: str, recording: Path,
                      ready_timeout_s: float) -> None:
    """Every host's router, each listening, then the recorder on host 1, ready."""
    from sim.fleet.supervisor import cli_command, wait_for_log_line, wait_for_port

    for h in plan.net.hosts:
        await sup.spawn("router", f"h{h.index}", plan.prefix(h.index) + cli_command(*plan.router_args(h.index)),
                        logs / f"router-h{h.index}.log")
        await wait_for_port(ROUTER_PORT, ready_timeout_s, host=h.addr)
    recorder = await sup.spawn("recorder", "recorder", plan.prefix(1) + cli_command(
        "record", "--fleet", fleet, "--out", str(recording), "--connect", plan.router_endpoint(1, "tcp")),
        logs / "recorder.log")
    await wait_for_log_line(logs / "recorder.log", "recorder ready", recorder, ready_timeout_s)


def age_percentiles(histograms: Sequence[Mapping[str, int]], dt_s: float) -> dict[str, float | None]:
    """p50 and p99 (seconds) of the age of a neighbour's s at its use in (13), over every robot's
    histogram (ticks -> count, the telemetry's age_ticks)."""
    total: dict[int, int] = defaultdict(int)
    for h in histograms:
        for k, n in (h or {}).items():
            total[int(k)] += int(n)
    n = sum(total.values())
    out: dict[str, float | None] = {}
    for name, q in (("p50_s", 0.5), ("p99_s", 0.99)):
        acc, val = 0, None
        for k in sorted(total):
            acc += total[k]
            if acc >= q * n:
                val = k * dt_s
                break
        out[name] = val
    return out
