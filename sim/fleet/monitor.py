"""What a conductor of a fleet watches and says on the wire: who is alive, the latest telemetry of
each robot, the one start epoch, and its own events.  The local launcher (`pathsync up`) and a
compose fleet's recorder (`pathsync record-run`) share it.

Liveliness changes come on Zenoh's threads and are handed to the event loop
(call_soon_threadsafe), which wakes `wait_alive`; telemetry goes into a ring (the newest samples
only) drained when someone asks.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any, Callable, Iterable

import msgpack
import zenoh

from agent.messages import all_alive_keys, all_telemetry_keys, epoch_key, events_key, robot_of_key
from sim.fleet.supervisor import FleetError

EPOCH_LEAD_S = 0.5  # wall seconds from the announcement to the epoch: every robot hears it before it comes
ANNOUNCE_S = 0.25  # the epoch is said again this often, for robots that start later (late joiners, restarts)
RING_PER_ROBOT = 4  # telemetry samples kept per robot between two drains


class FleetMonitor:
    def __init__(self, session: zenoh.Session, fleet: str, n_robots: int, loop: asyncio.AbstractEventLoop) -> None:
        self.fleet = fleet
        self.alive: set[str] = set()
        self.latest: dict[str, dict[str, Any]] = {}  # robot -> its newest telemetry sample
        self.epoch: float | None = None
        self._loop = loop
        self._alive_changed = asyncio.Event()
        self._telemetry = session.declare_subscriber(all_telemetry_keys(fleet),
                                                     zenoh.handlers.RingChannel(RING_PER_ROBOT * n_robots + 16))
        self._liveliness = session.liveliness().declare_subscriber(all_alive_keys(fleet), self._on_liveliness,
                                                                   history=True)
        self._epoch_pub = session.declare_publisher(epoch_key(fleet))
        self._events_pub = session.declare_publisher(events_key(fleet))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:  # a Zenoh thread: hand over, never block
        self._loop.call_soon_threadsafe(self._set_alive, robot_of_key(str(sample.key_expr)),
                                        sample.kind == zenoh.SampleKind.PUT)

    def _set_alive(self, robot: str, alive: bool) -> None:
        (self.alive.add if alive else self.alive.discard)(robot)
        self._alive_changed.set()

    async def wait_alive(self, robots: Iterable[str], timeout_s: float, *, also: asyncio.Event | None = None,
                         gave_up: Callable[[], str] = lambda: "") -> None:
        """Until every one of `robots` is alive.  FleetError after timeout_s, or as soon as `gave_up()`
        says why not (checked whenever liveliness changes or `also` is set)."""
        want = set(robots)
        try:
            async with asyncio.timeout(timeout_s):
                while not self.alive >= want:
                    why = gave_up()
                    if why:
                        raise FleetError(why)
                    waits = [asyncio.create_task(self._alive_changed.wait())]
                    if also is not None:
                        waits.append(asyncio.create_task(also.wait()))
                    try:
                        await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
                    finally:
                        for w in waits:
                            w.cancel()
                        await asyncio.gather(*waits, return_exceptions=True)
                    self._alive_changed.clear()
                    if also is not None:
                        also.clear()
        except TimeoutError:
            missing = sorted(want - self.alive)
            raise FleetError(f"robots did not come up within {timeout_s:g} s: {', '.join(missing[:10])}") from None

    def announce_epoch(self, lead_s: float = EPOCH_LEAD_S) -> float:
        """The one shared start time, lead_s from now, said on the epoch key."""
        self.epoch = time.time() + lead_s
        self._epoch_pub.put(msgpack.packb({"epoch": self.epoch}))
        return self.epoch

    async def keep_announcing(self, period_s: float = ANNOUNCE_S) -> None:
        """Say the epoch again every period_s, until cancelled."""
        assert self.epoch is not None
        announce = msgpack.packb({"epoch": self.epoch})
        while True:
            await asyncio.sleep(period_s)
            self._epoch_pub.put(announce)

    def sim_time(self, time_scale: float) -> float:
        """Simulated seconds since the epoch, from the wall clock."""
        assert self.epoch is not None
        return (time.time() - self.epoch) * time_scale

    def put_event(self, t: float, kind: str, robot: str, detail: str, by: str) -> None:
        self._events_pub.put(msgpack.packb({"t": t, "kind": kind, "robot": robot, "detail": detail, "by": by}))

    def drain(self) -> dict[str, dict[str, Any]]:
        """Take what telemetry has arrived; the newest sample per robot."""
        while (sample := self._telemetry.try_recv()) is not None:
            try:
                m = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            except Exception:
                continue
            if isinstance(m, dict):
                self.latest[robot_of_key(str(sample.key_expr))] = m
        return self.latest

    def status(self) -> tuple[float, float]:
        """(the furthest simulated time reached, the spread max gamma - min gamma of the latest samples;
        NaN with fewer than two robots)."""
        latest = self.drain().values()
        ts = [m["t"] for m in latest if isinstance(m.get("t"), (int, float))]
        gs = [m["gamma"] for m in latest if isinstance(m.get("gamma"), (int, float))]
        return max(ts, default=0.0), (max(gs) - min(gs)) if len(gs) > 1 else math.nan

    def close(self) -> None:
        for x in (self._telemetry, self._liveliness, self._epoch_pub, self._events_pub):
            x.undeclare()
