"""Two lanes for the suite on two cores (`pytest -n 2 --dist loadgroup`, the README's test command).

The realtime lane is one xdist group, run by one worker (the first) alone and in order: every test
that runs a fleet in real time (robot processes, routers, containers, network namespaces), whose
verdict depends on the robots keeping their deadlines.  The other worker runs the numeric tests
(simulators, laws, parsers) under SCHED_IDLE, the Linux policy that runs only on CPU time no other
process wants, so that the fleets keep the CPU they ask for and the numeric tests use what is left: the two lanes overlap instead of queueing.  The first
worker, when its lane is done, takes numeric tests too.  Without xdist the suite runs as one lane."""

from __future__ import annotations

import os

import pytest

REALTIME = "realtime"
# modules whose tests start real processes that must hold real time (the `procs` fixture marks the rest)
REALTIME_MODULES = frozenset({
    "test_agent_wire", "test_comm_wire", "test_compose", "test_compose_secure", "test_dashboard",
    "test_durability", "test_fleet", "test_fleet_compose", "test_fleet_fates", "test_fleet_faults",
    "test_fleet_paths", "test_forkserver", "test_hostile", "test_live", "test_netns", "test_realtime",
    "test_secure",
})


def is_realtime(item: pytest.Item) -> bool:
    return item.module.__name__ in REALTIME_MODULES or "procs" in getattr(item, "fixturenames", ())


def mark_lanes(items: list[pytest.Item]) -> None:
    for item in items:
        if is_realtime(item):
            item.add_marker(pytest.mark.xdist_group(REALTIME))


def lower_priority_if_numeric_worker() -> None:
    """In an xdist worker other than the first (it never takes the realtime lane): SCHED_IDLE, inherited
    by its threads and subprocesses (nice 19 where the policy is missing).  A normal task that wakes
    preempts it at once; nice 10 was not enough (fleets missed deadlines beside it)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker and worker != "gw0":
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        except (AttributeError, OSError):  # not Linux
            os.nice(19)


def make_scheduler(config, log):
    """A LoadGroupScheduling whose realtime group goes to the first worker only, before anything else."""
    from xdist.scheduler import LoadGroupScheduling

    class Lanes(LoadGroupScheduling):
        def _lane_node(self):
            """gw0 (the worker that keeps its priority), or after a crash the first worker left."""
            return next((n for n in self.nodes if n.gateway.id == "gw0"), self.nodes[0] if self.nodes else None)

        def _assign_work_unit(self, node) -> None:
            first = self._lane_node()
            if REALTIME in self.workqueue:
                if node is first:
                    self.workqueue.move_to_end(REALTIME, last=False)
                else:
                    self.workqueue.move_to_end(REALTIME)
                    if next(iter(self.workqueue)) == REALTIME:
                        return  # only the realtime lane is left: it is the first worker's
            super()._assign_work_unit(node)

        def _reschedule(self, node) -> None:
            if node is not self._lane_node() and list(self.workqueue) == [REALTIME]:
                if self._pending_of(self.assigned_work.get(node, {})) == 0:
                    node.shutdown()
                return
            super()._reschedule(node)

    return Lanes(config, log)
