"""The fault model on a fleet robot's receive path: between ZenohTransport.poll() and the node.

`FaultyLinks` is an `agent.transport.Inbound` that wraps another one (the
AgentProcess).  Every s message the transport hands over from sender j is put
through the fate of the directed link j -> me, asked of the very
`agent.faults.LinkChannel` that `sim.engine.network.SimNetwork` uses, with the same
per-link generator (`link_rng(seed, (j, me))`), in the robot's own simulated
time (its injected clock): cut and lost messages go no further, each delivered
copy (two when duplicated) waits in a heap until its delay (plus any reorder
hold) has passed, and `deliver_due()`, called right after the transport's poll
at each control tick, hands the node every copy that is due, in order of due
time and then of arrival.  The node's code is the same with or without it.

Differences from the simulated network, by construction: the fate is drawn when
the message reaches this process (at the receiver's simulated time), not when
it was sent, and a restarted process starts its links' generators afresh.

Events.  A message-level event for every drop, delay, duplicate and reorder
would flood the events topic (at 50 Hz per link and time scale 10, hundreds of
events per wall second per robot), so they are aggregated: per link and kind
(and drop reason), one event per AGGREGATE_S simulated seconds, with the count,
the first and last sequence numbers and, for delays, the mean and largest delay.
The detail says so ("aggregated over 1 s").  A link's cut and uncut are logged
once each, when its state changes, as the simulated network does.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Callable, Sequence

import msgpack

from agent.faults import FaultSchedule, LinkChannel, link_name

AGGREGATE_S = 1.0  # simulated seconds per aggregated fault event
DUE_TOL = 1e-9


def _seq(payload: bytes) -> int | None:
    try:
        seq = msgpack.unpackb(payload, raw=False).get("seq")
    except Exception:
        return None
    return seq if isinstance(seq, int) and not isinstance(seq, bool) else None


@dataclass
class _Tally:
    """Faults of one kind on one link since `since`."""

    since: float
    count: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    total_s: float = 0.0
    max_s: float = 0.0

    def add(self, seq: int | None, value_s: float = 0.0) -> None:
        self.count += 1
        if seq is not None:
            self.first_seq = seq if self.first_seq is None else self.first_seq
            self.last_seq = seq
        self.total_s += value_s
        self.max_s = max(self.max_s, value_s)


class FaultyLinks:
    """The receive side of every directed link sender -> `robot`, faults applied (an Inbound)."""

    def __init__(self, inner, schedule: FaultSchedule, seed: int, robot: str, neighbours: Sequence[str],
                 now_s: Callable[[], float | None], emit: Callable[[float, str, str, str], None]) -> None:
        self.inner = inner
        self.schedule = schedule
        self.robot = robot
        self.now_s = now_s  # the robot's simulated time; None before the epoch is known
        self.emit = emit  # (t, kind, robot, detail) -> an event on pathsync/<fleet>/events
        self.channels = {j: LinkChannel(schedule, (j, robot), seed) for j in sorted(neighbours)}
        self._cut = {j: False for j in self.channels}
        self._watch_cuts = bool(schedule.cuts or schedule.switching)
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._k = 0
        self._tallies: dict[tuple[str, str, str], _Tally] = {}
        self.counts = {"received": 0, "cut": 0, "dropped": 0, "duplicated": 0, "delayed": 0, "held": 0,
                       "delivered": 0}

    # -- Inbound -------------------------------------------------------------------------------
    def on_s(self, sender: str, payload: bytes) -> None:
        now = self.now_s()
        ch = self.channels.get(sender)
        if now is None or ch is None:  # before the epoch, or not a neighbour: the node decides
            self.inner.on_s(sender, payload)
            return
        self.counts["received"] += 1
        self._watch(now)
        fate = ch.fate(now, _seq(payload))
        if fate.cut:
            self.counts["cut"] += 1  # the cut itself is logged when it begins
            return
        seq = _seq(payload)
        if fate.dropped:
            self.counts["dropped"] += 1
            self._tally(now, sender, "drop", fate.dropped, seq)
            return
        if len(fate.delays_s) > 1:
            self.counts["duplicated"] += 1
            self._tally(now, sender, "duplicate", "", seq)
        for d, held in zip(fate.delays_s, fate.held):
            if held:
                self.counts["held"] += 1
                self._tally(now, sender, "reorder", "held", seq)
            if d > 0.0:
                self.counts["delayed"] += 1
                self._tally(now, sender, "delay", "", seq, d)
            self._k += 1
            heapq.heappush(self._heap, (now + d, self._k, sender, payload))

    def on_alive(self, robot: str, alive: bool) -> None:
        self.inner.on_alive(robot, alive)

    def on_oversized(self, sender: str) -> None:
        self.inner.on_oversized(sender)

    def on_epoch(self, payload: bytes) -> None:
        self.inner.on_epoch(payload)

    # -- once per control tick, after the transport's poll -------------------------------------
    def deliver_due(self) -> None:
        now = self.now_s()
        if now is None:
            return
        self._watch(now)
        limit = now + DUE_TOL
        q = self._heap
        while q and q[0][0] <= limit:
            _, _, sender, payload = heapq.heappop(q)
            self.counts["delivered"] += 1
            self.inner.on_s(sender, payload)
        self._flush(now)

    def pending(self) -> int:
        return len(self._heap)

    def close(self) -> None:
        """Emit what the tallies still hold."""
        now = self.now_s()
        if now is not None:
            self._flush(now, force=True)

    # -- events ----------------------------------------------------------------------------------
    def _watch(self, now: float) -> None:
        if not self._watch_cuts:
            return
        for j in self._cut:
            link = (j, self.robot)
            cut = self.schedule.is_cut(link, now)
            if cut != self._cut[j]:
                self._cut[j] = cut
                if cut:
                    self.emit(now, "cut", self.robot, f"{link_name(link)} {self.schedule.cut_label(link, now)}")
                else:
                    self.emit(now, "uncut", self.robot, link_name(link))

    def _tally(self, now: float, sender: str, kind: str, reason: str, seq: int | None, value_s: float = 0.0) -> None:
        key = (sender, kind, reason)
        t = self._tallies.get(key)
        if t is None:
            t = self._tallies[key] = _Tally(now)
        t.add(seq, value_s)

    def _flush(self, now: float, force: bool = False) -> None:
        for key in [k for k, t in self._tallies.items() if force or now - t.since >= AGGREGATE_S]:
            t = self._tallies.pop(key)
            sender, kind, reason = key
            link = link_name((sender, self.robot))
            seqs = f"seq={t.first_seq}..{t.last_seq}" if t.first_seq is not None else "seq=?"
            detail = f"{link} {seqs} x{t.count}"
            if kind == "drop":
                detail += f" {reason}"
            elif kind == "delay":
                detail += f" mean {t.total_s / t.count:.6f} max {t.max_s:.6f}"
            elif kind == "reorder":
                detail += " held"
            detail += f" (aggregated over {now - t.since:.3g} s from t = {t.since:.3f})"
            self.emit(t.since, kind, self.robot, detail)


def schedule_of(sc) -> FaultSchedule | None:
    """The scenario's [faults] table, parsed against its robots (None if it has none)."""
    if not sc.faults:
        return None
    from agent.faults import parse_faults
    from topology.fields import Errors, Table

    errors = Errors(sc.source or sc.name)
    sched = parse_faults(Table(sc.faults, "faults", errors), sc.topology.robots)
    errors.raise_if_any()
    return sched


