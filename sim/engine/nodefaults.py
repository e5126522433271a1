"""Node faults executed: one interface, three back-ends, one order.

The plan's node changes (crash, restart fresh|resume, pause, unpause; `agent.faults.NodeChange`)
are applied in one order (`agent.faults.order_changes`) by whichever back-end runs the fleet:

    virtual time    sim.engine.netsim.NetSim        (a crashed node stops stepping, a restart is a new node)
    signals         sim.fleet.signals.SignalFaults  (SIGKILL, SIGSTOP/SIGCONT, a new agent process)
    docker CLI      sim.docker.hostfaults.DockerFaults (docker kill, pause/unpause, start)

Each back-end method gets the change and the simulated time at which it is applied (the tick, or
wall time since the epoch x K) and returns the detail its event records.
"""

from __future__ import annotations

from typing import Iterable, Protocol

from agent.faults import FaultSchedule, NodeChange, order_changes

DUE_TOL_S = 1e-9  # a change due within this of a tick happens at that tick


class NodeFaultBackend(Protocol):
    def crash(self, ch: NodeChange, t: float) -> str: ...

    def restart(self, ch: NodeChange, t: float) -> str: ...

    def pause(self, ch: NodeChange, t: float) -> str: ...

    def unpause(self, ch: NodeChange, t: float) -> str: ...


def planned_changes(plan: FaultSchedule | None, until_s: float = float("inf"),
                    extra: Iterable[NodeChange] = ()) -> list[NodeChange]:
    """The plan's node changes (and any extra ones) up to `until_s`, in the order they are applied."""
    changes = list(plan.node_changes()) if plan is not None else []
    return order_changes(c for c in [*changes, *extra] if c.t <= until_s)


def apply(backend: NodeFaultBackend, ch: NodeChange, t: float) -> str:
    """Execute one change on the back-end; returns the detail of its event."""
    return getattr(backend, ch.kind)(ch, t)


class NodeFaultQueue:
    """The changes still to come, for a runner that advances in steps (virtual time)."""

    def __init__(self, changes: Iterable[NodeChange]) -> None:
        self._changes = list(changes)
        self._i = 0

    def due(self, t: float) -> list[NodeChange]:
        """The changes due by t (within DUE_TOL_S), each once."""
        start = self._i
        while self._i < len(self._changes) and self._changes[self._i].t <= t + DUE_TOL_S:
            self._i += 1
        return self._changes[start:self._i]
