"""A simulated network in virtual time, with the fault model of `agent.faults` on every directed link.

`SimNetwork` carries the s messages of a fleet.  Each robot gets a `SimTransport`
with the interface of `agent.transport.ZenohTransport` (publish_s, poll,
publish_telemetry, publish_event, close), so a RobotNode runs on it exactly as
it runs on Zenoh.  Whoever drives the fleet sets the virtual time with
`advance(t)`; `publish_s` puts the message on the directed link to each
neighbour, where the fault model decides its fate (cut, lost, duplicated,
delayed, held back); `poll()` hands the receiver every message due at the
current time, in order of arrival, keeping at most RING_CAPACITY per sender as
Zenoh's ring channel does.

A message published at tick n with delay d is due at t_n + d and delivered at
the first poll at or after that time: with a lockstep runner that polls every
robot before stepping any, even d = 0 arrives one tick later, as in the fleet.

Every injected fault is logged as an event (t, kind, robot, detail), robot
being the receiver (the fault sits on its receive path):

    drop       "r1->r2 seq=12 loss" | "... burst"
    delay      "r1->r2 seq=12 0.050000"            (only when the delay is not 0)
    duplicate  "r1->r2 seq=12"
    reorder    "r1->r2 seq=12 held"
    cut        "r1->r2 partition halves" / uncut "r1->r2"   (when a link's state changes)
    overflow   "r1->r2 36"                           (oldest messages lost from a full ring)
"""

from __future__ import annotations

import heapq
from typing import Callable

import msgpack

from agent.faults import FaultSchedule, LinkChannel, link_name, links_of
from agent.messages import MAX_S_BYTES
from agent.transport import RING_CAPACITY, Inbound
from topology.graph import Topology

Event = tuple[float, str, str, str]
DUE_TOL = 1e-9


def _seq(payload: bytes) -> int | None:
    try:
        seq = msgpack.unpackb(payload, raw=False).get("seq")
    except Exception:
        return None
    return seq if isinstance(seq, int) and not isinstance(seq, bool) else None


class SimTransport:
    """One robot's end of the simulated network (the interface of ZenohTransport)."""

    def __init__(self, net: "SimNetwork", robot: str, inbound: Inbound) -> None:
        self.net = net
        self.robot = robot
        self.inbound = inbound
        self.closed = False
        self.telemetry: Callable[[bytes], None] | None = None

    def publish_s(self, payload: bytes) -> None:
        if not self.closed:
            self.net.send(self.robot, payload)

    def poll(self) -> None:
        if not self.closed:
            self.net.deliver(self.robot)

    def publish_telemetry(self, payload: bytes) -> None:
        if not self.closed and self.telemetry is not None:
            self.telemetry(payload)

    def publish_event(self, payload: bytes) -> None:
        if self.closed:
            return
        ev = msgpack.unpackb(payload, raw=False)
        self.net.log(float(ev.get("t", self.net.now_s)), str(ev.get("kind", "")), str(ev.get("robot", self.robot)),
                     str(ev.get("detail", "")))

    def close(self) -> None:
        self.closed = True


class SimNetwork:
    def __init__(self, topology: Topology, schedule: FaultSchedule, seed: int, *,
                 liveliness: bool = True, ring_capacity: int = RING_CAPACITY) -> None:
        self.topology = topology
        self.schedule = schedule
        self.liveliness = liveliness
        self.ring_capacity = ring_capacity
        self.now_s = 0.0
        self.events: list[Event] = []
        self.neighbours = {r: topology.neighbours(r) for r in topology.robots}
        self.channels = {link: LinkChannel(schedule, link, seed) for link in links_of(topology.edges)}
        self._watch_cuts = bool(schedule.cuts or schedule.switching)
        self._cut = {link: False for link in self.channels}
        self._queues: dict[str, list[tuple[float, int, str, bytes]]] = {r: [] for r in topology.robots}
        self._k = 0
        self.up = {r: True for r in topology.robots}
        self.endpoints: dict[str, SimTransport] = {}
        self.sent = 0
        self.delivered = 0

    def log(self, t: float, kind: str, robot: str, detail: str) -> None:
        self.events.append((t, kind, robot, detail))

    def attach(self, robot: str, inbound: Inbound) -> SimTransport:
        """A (new) transport for robot; a restarted robot's process gets a fresh one."""
        old = self.endpoints.get(robot)
        if old is not None:
            old.close()
        tr = SimTransport(self, robot, inbound)
        self.endpoints[robot] = tr
        return tr

    # -- time and node state ------------------------------------------------------------------
    def advance(self, t: float) -> None:
        """Set the virtual time; log every link whose cut state changes at t."""
        self.now_s = t
        if not self._watch_cuts:
            return
        for link in self.channels:
            cut = self.schedule.is_cut(link, t)
            if cut != self._cut[link]:
                self._cut[link] = cut
                if cut:
                    self.log(t, "cut", link[1], f"{link_name(link)} {self.schedule.cut_label(link, t)}")
                else:
                    self.log(t, "uncut", link[1], link_name(link))

    def set_up(self, robot: str, up: bool) -> None:
        """A robot's process stops (crash) or starts again (restart).  What was in flight to a
        stopped process is gone; its neighbours hear of it through liveliness, if enabled."""
        self.up[robot] = up
        if not up:
            self._queues[robot].clear()
            ep = self.endpoints.pop(robot, None)
            if ep is not None:
                ep.close()
        if self.liveliness:
            for j in self.neighbours[robot]:
                ep = self.endpoints.get(j)
                if ep is not None and self.up[j]:
                    ep.inbound.on_alive(robot, up)

    # -- messages ----------------------------------------------------------------------------
    def send(self, sender: str, payload: bytes) -> None:
        t = self.now_s
        self.sent += 1
        seq = _seq(payload)  # the fate is a function of the message's seq (agent.fate)
        shown = "?" if seq is None else seq
        for j in self.neighbours[sender]:
            if not self.up[j]:
                continue  # no process there to receive it
            link = (sender, j)
            fate = self.channels[link].fate(t, seq)
            if fate.cut:
                continue  # the cut itself is logged when it begins
            if fate.dropped:
                self.log(t, "drop", j, f"{link_name(link)} seq={shown} {fate.dropped}")
                continue
            if len(fate.delays_s) > 1:
                self.log(t, "duplicate", j, f"{link_name(link)} seq={shown}")
            for d, held in zip(fate.delays_s, fate.held):
                if held:
                    self.log(t, "reorder", j, f"{link_name(link)} seq={shown} held")
                if d > 0.0:
                    self.log(t, "delay", j, f"{link_name(link)} seq={shown} {d:.6f}")
                self._k += 1
                heapq.heappush(self._queues[j], (t + d, self._k, sender, payload))

    def deliver(self, robot: str) -> None:
        """Hand robot every message due now, in order of arrival (oldest dropped past the ring)."""
        q = self._queues[robot]
        limit = self.now_s + DUE_TOL
        due: list[tuple[str, bytes]] = []
        while q and q[0][0] <= limit:
            _, _, sender, payload = heapq.heappop(q)
            due.append((sender, payload))
        if not due:
            return
        counts: dict[str, int] = {}
        for sender, _ in due:
            counts[sender] = counts.get(sender, 0) + 1
        skip = {s: c - self.ring_capacity for s, c in counts.items() if c > self.ring_capacity}
        for s in sorted(skip):
            self.log(self.now_s, "overflow", robot, f"{s}->{robot} {skip[s]}")
        inbound = self.endpoints[robot].inbound
        for sender, payload in due:
            if skip.get(sender, 0) > 0:
                skip[sender] -= 1
                continue
            self.delivered += 1
            if len(payload) > MAX_S_BYTES:
                inbound.on_oversized(sender)
            else:
                inbound.on_s(sender, payload)

    def pending(self, robot: str) -> int:
        return len(self._queues[robot])
