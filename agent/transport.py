"""The robot's transport: publish its own s and telemetry, hear its neighbours' s and liveliness.

Two implementations share this interface: `ZenohTransport` (real time, here)
and the simulated network of `sim` (virtual time).  The node cannot tell which
it runs on: both call `Inbound.on_s(sender, payload)` and
`Inbound.on_alive(robot, alive)` on the thread that runs the node.

s messages are what a control tick consumes, so they are delivered when the
runner calls `poll()` at the start of each tick: Zenoh queues them in a bounded
ring per neighbour and no Python callback runs for them at all (a callback per
message costs a thread wake-up and a GIL hand-off: a third of an agent's CPU at
1 kHz).  Liveliness and the start epoch, rare and awaited, go through callbacks
that hand them to the event loop with call_soon_threadsafe.
"""

from __future__ import annotations

import asyncio
from typing import Protocol, Sequence

import zenoh

from agent.messages import MAX_S_BYTES, alive_key, epoch_key, events_key, robot_of_key, s_key, telemetry_key


RING_CAPACITY = 64  # s messages held per neighbour between two control ticks (the oldest go first)


class Inbound(Protocol):
    def on_s(self, sender: str, payload: bytes) -> None: ...

    def on_alive(self, robot: str, alive: bool) -> None: ...

    def on_oversized(self, sender: str) -> None: ...

    def on_epoch(self, payload: bytes) -> None: ...


class Transport(Protocol):
    """A robot's end of the network: ZenohTransport in real time, sim.engine.network.SimTransport in
    virtual time.  The robot process and the networked simulator hold their robot's transport as one."""

    def publish_s(self, payload: bytes) -> None: ...

    def poll(self) -> None:
        """Deliver the s messages that have arrived since the last poll, in order."""

    def publish_telemetry(self, payload: bytes) -> None: ...

    def publish_event(self, payload: bytes) -> None: ...

    def close(self) -> None: ...


class ZenohTransport:
    """Zenoh pub/sub for one robot.  Callbacks run on Zenoh's threads: they copy the bytes out,
    never block and never call Zenoh, and hand each sample to the event loop."""

    def __init__(self, session: zenoh.Session, fleet: str, robot: str, neighbours: Sequence[str],
                 loop: asyncio.AbstractEventLoop, inbound: Inbound, *, express_s: bool = True) -> None:
        self._loop = loop
        self._inbound = inbound
        self.closed = False
        # set (after the hand-over) by Zenoh's threads when a callback awaits the event loop: the robot's
        # tick loop, which turns the loop only when needed, then turns it at its next tick
        self.handed_over = False
        self._neighbours = frozenset(neighbours)
        self.subscribed = tuple(s_key(fleet, j) for j in sorted(neighbours))
        # s is what the neighbours' next tick needs: sent at once (express: not held for a batch) and
        # ahead of telemetry (priority); bench/latency.py
        self._pub_s = session.declare_publisher(s_key(fleet, robot), express=express_s,
                                                priority=zenoh.Priority.REAL_TIME if express_s else zenoh.Priority.DATA)
        # Zenoh's default congestion control (drop) for everything: a BLOCKing telemetry put stalled
        # the control loop whenever the router or the recorder fell behind, and the stall became
        # a coordination error at the neighbours.  Recordings count what they miss instead.
        self._pub_tel = session.declare_publisher(telemetry_key(fleet, robot))
        self._pub_ev = session.declare_publisher(events_key(fleet))
        # exactly the neighbours' s keys: no wildcard, so nothing else can reach the controller
        self._subs = [(robot_of_key(key), session.declare_subscriber(key, zenoh.handlers.RingChannel(RING_CAPACITY)))
                      for key in self.subscribed]
        # one liveliness subscriber per neighbour, not alive/*: with a wildcard, N robots starting
        # together cost the router and every robot N^2 token deliveries (most of a 64-robot start)
        self._live = [session.liveliness().declare_subscriber(alive_key(fleet, j), self._on_liveliness, history=True)
                      for j in sorted(neighbours)]
        self._epoch = session.declare_subscriber(
            epoch_key(fleet), lambda sample: self._hand_over(inbound.on_epoch, sample.payload.to_bytes()[:64]))
        # last: once others see this robot alive, everything it listens to is in place
        self._token = session.liveliness().declare_token(alive_key(fleet, robot))

    def _hand_over(self, fn, *args) -> None:
        try:
            self._loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # the loop has closed: the process is exiting
            return
        self.handed_over = True

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        robot = robot_of_key(str(sample.key_expr))
        if robot in self._neighbours and not self.closed:
            self._hand_over(self._inbound.on_alive, robot, sample.kind == zenoh.SampleKind.PUT)

    def publish_s(self, payload: bytes) -> None:
        if not self.closed:
            self._pub_s.put(payload)

    def poll(self) -> None:
        if self.closed:
            return
        inbound = self._inbound
        for sender, sub in self._subs:
            while (sample := sub.try_recv()) is not None:
                payload = sample.payload
                if len(payload) > MAX_S_BYTES:
                    inbound.on_oversized(sender)
                else:
                    inbound.on_s(sender, payload.to_bytes())

    def publish_telemetry(self, payload: bytes) -> None:
        if not self.closed:
            self._pub_tel.put(payload)

    def publish_event(self, payload: bytes) -> None:
        if not self.closed:
            self._pub_ev.put(payload)

    def close(self) -> None:
        self.closed = True
        for _, sub in self._subs:
            sub.undeclare()
        for live in self._live:
            live.undeclare()
        self._epoch.undeclare()
        self._token.undeclare()
        for pub in (self._pub_s, self._pub_tel, self._pub_ev):
            pub.undeclare()
