"""FaultyLinks (the fleet's receive path) makes the same decisions as the simulated network, link by link."""

from __future__ import annotations

from agent.faults import Cut, Delay, Duplicate, FaultSchedule, Links, Loss, Reorder, Window
from agent.faultylink import FaultyLinks
from agent.messages import SMessage
from sim.engine.network import SimNetwork
from topology.graph import Topology


class Sink:
    def __init__(self, clock) -> None:
        self.clock = clock
        self.got: list[tuple[float, str, int]] = []

    def on_s(self, sender, payload):
        import msgpack

        self.got.append((round(self.clock[0], 9), sender, msgpack.unpackb(payload)["seq"]))

    def on_alive(self, robot, alive):
        pass

    def on_oversized(self, sender):
        pass

    def on_epoch(self, payload):
        pass


def schedule() -> FaultSchedule:
    return FaultSchedule(delays=(Delay(Window(), Links.all(), 0.03, 0.02, "uniform"),),
                         losses=(Loss(Window(), Links.all(), 0.3),),
                         duplicates_=(Duplicate(Window(), Links.all(), 0.2),),
                         reorders=(Reorder(Window(), Links.all(), 0.1, 0.05),),
                         cuts=(Cut(Window(1.0, 1.5), Links.of("r1->r2")),))


def test_same_fates_as_the_simulated_network():
    topo = Topology(("r1", "r2", "r3"), (("r1", "r2"), ("r2", "r3")))
    sched = schedule()
    dt, steps, seed = 0.01, 300, 7
    # the simulated network: r1 and r3 publish every tick, r2 polls every tick
    clock = [0.0]
    sim_sink = Sink(clock)
    net = SimNetwork(topo, sched, seed)
    for r in topo.robots:
        net.attach(r, sim_sink if r == "r2" else Sink(clock))
    # the fleet: the same messages handed to FaultyLinks of r2 as they arrive (no transport delay)
    fleet_sink = Sink(clock)
    events = []
    links = FaultyLinks(fleet_sink, sched, seed, "r2", ["r1", "r3"], lambda: clock[0],
                        lambda *e: events.append(e))
    for n in range(steps):
        clock[0] = n * dt
        net.advance(clock[0])
        net.endpoints["r2"].poll()
        links.deliver_due()
        for sender in ("r1", "r3"):
            payload = SMessage(sender, n + 1, 0.01 * n, clock[0]).encode()
            net.send(sender, payload)
            links.on_s(sender, payload)
    assert fleet_sink.got == sim_sink.got
    assert len(fleet_sink.got) > 300
    assert links.counts["cut"] == 50 and links.counts["dropped"] > 0 and links.counts["duplicated"] > 0
    links.close()
    kinds = {e[1] for e in events}
    assert {"cut", "uncut", "drop", "delay", "duplicate", "reorder"} <= kinds
    assert all("aggregated" in e[3] for e in events if e[1] in ("drop", "delay", "duplicate", "reorder"))
