"""The two checkers that need a robot's inside: run on the RobotNode engine (sim.engine.netsim).

The compiled kernel keeps each neighbour's last accepted message inside numba arrays and reports
only counts (rx by sender, drops by reason), so a run of the compiled engine can show that no robot
accepted a stranger's s (`checkers._neighbours`), but not the order in which it accepted its
neighbours' messages.  Here every robot is the `agent.node.RobotNode` a robot process runs, watched:

  seq_increasing  each accepted message's seq is above the last accepted from the same sender (per
                  robot life: a restarted robot is a new process that knows nothing of the old one)
  neighbour_only  at every law evaluation, each neighbour the law sums over is a topology neighbour,
                  and the value it uses is that neighbour's own message (its id is the sender's)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agent.node import RobotNode
from sim.chaos.checkers import Failure
from sim.engine.netsim import NetSim, _Inbound
from sim.scenario import Scenario


class WatchedNode(RobotNode):
    """A RobotNode whose accepted messages and law inputs are checked as it runs."""

    def __init__(self, *args: Any, allowed: frozenset[str], found: list[Failure], **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.allowed, self.found = allowed, found
        self.accepted: dict[str, int] = {}
        self.now_s = 0.0

    def _fail(self, checker: str, t: float, detail: str) -> None:
        if not any(f.checker == checker for f in self.found):
            self.found.append(Failure(checker, t, self.id, detail))

    def receive(self, sender: str, payload: bytes, now_s: float):
        drop = super().receive(sender, payload, now_s)
        if drop is None:
            seq = self.neighbours[sender].last.seq  # type: ignore[union-attr]
            if sender not in self.allowed:
                self._fail("neighbour_only", now_s, f"accepted s from {sender}, not a neighbour")
            prev = self.accepted.get(sender)
            if prev is not None and seq <= prev:
                self._fail("seq_increasing", now_s, f"accepted seq {seq} from {sender} after seq {prev}")
            self.accepted[sender] = seq
        return drop

    def neighbour_information(self, t: float) -> tuple[int, float]:
        for nb in self.neighbours.values():
            if nb.last is None:
                continue
            if nb.robot not in self.allowed:
                self._fail("neighbour_only", t, f"the law holds s of {nb.robot}, not a neighbour")
            elif nb.last.robot != nb.robot:
                self._fail("neighbour_only", t, f"the value held for {nb.robot} is {nb.last.robot}'s message")
        return super().neighbour_information(t)


class WatchedNetSim(NetSim):
    def __init__(self, sc: Scenario, **kw: Any) -> None:
        self.found: list[Failure] = []
        super().__init__(sc, sc.faults, **kw)

    def _start(self, robot: str, state: np.ndarray | None) -> None:
        tr = self.net.attach(robot, _Inbound(self, robot))
        node = WatchedNode(self.configs[robot], tr.publish_s, tr.publish_telemetry, self.opts, on_event=self.net.log,
                           allowed=frozenset(self.sc.topology.neighbours(robot)), found=self.found)
        if state is not None:
            node.state = state.copy()
        self.nodes[robot] = node


def watch(sc: Scenario) -> tuple[Any, list[Failure]]:
    """Run `sc` on the watched RobotNode engine: (its NetSimResult, the seq and neighbour failures)."""
    sim = WatchedNetSim(sc)
    return sim.run(), sim.found
