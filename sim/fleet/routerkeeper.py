"""The fleet's router, kept: the schedule's outages ([[faults.router]]) played on the real process, and a
router that dies unplanned started again at once, on the same endpoint.

A planned outage is SIGKILL of the router's process group at epoch + at_s / K and, unless the
schedule keeps it down, a new router on the same endpoint at epoch + (at_s + down_s) / K.  The new
router's process is started RESTART_LEAD_S of wall time ahead with `--start-at` (Python and Zenoh
take most of a second to import), so that it listens when the schedule says and the outage lasts
what the schedule says, not that plus a start-up.  Every client (agents, recorder, live view, the
launcher's monitor) reconnects by itself (`agent.zconfig.RECONNECT`).

Each outage is kept as an `Outage` (simulated times of down and up, planned or not, how the router
ended) for metrics.json and the verdict, and said as events `router_down` and `router_up`.
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from agent.faults import RouterOutage
from sim.fleet.supervisor import Child, FleetError, Supervisor, cli_command, wait_for_port

RESTART_LEAD_S = 1.5  # wall seconds: a scheduled restart's process starts this far ahead of its time
READY_TIMEOUT_S = 15.0  # wall seconds for a restarted router to listen


@dataclass
class Outage:
    """One time the router was down, in simulated seconds."""

    down_t_s: float
    up_t_s: float | None  # None: down to the end of the run
    planned: bool
    how: str  # "SIGKILL by the schedule", or how an unplanned router ended ("signal SIGKILL", "exit status 1")

    def as_dict(self) -> dict[str, object]:
        return {"down_t_s": self.down_t_s, "up_t_s": self.up_t_s, "planned": self.planned, "how": self.how,
                "down_s": None if self.up_t_s is None else self.up_t_s - self.down_t_s}


class RouterKeeper:
    """The router child of a client-mode fleet: started, killed and restarted on one endpoint."""

    def __init__(self, sup: Supervisor, endpoint: str, port: int, logs: Path,
                 sim_time: Callable[[], float] = lambda: 0.0,
                 on_event: Callable[[float, str, str], None] | None = None,
                 also_listen: tuple[str, ...] = ()) -> None:
        self.sup, self.endpoint, self.port, self.logs = sup, endpoint, port, logs
        self.also_listen = also_listen  # `pathsync up --router-listen`: for robots and bridges off this host
        self.sim_time = sim_time  # simulated seconds since the epoch, now
        self.on_event = on_event  # (t, kind, detail): said as an event by the launcher
        self.current: Child | None = None
        self.outages: list[Outage] = []
        self._starts = 0
        self._replaced = asyncio.Event()
        self.down = False  # between a router's end and the next one listening
        self.on_change: Callable[[bool], None] | None = None  # called with `down` whenever it changes

    def _args(self, start_at_unix: float | None = None) -> list[str]:
        extra = ["--start-at", repr(start_at_unix)] if start_at_unix is not None else []
        listen = [a for ep in self.also_listen for a in ("--listen", ep)]
        return cli_command("router", "--listen", self.endpoint, *listen, *extra)

    async def _spawn(self, start_at_unix: float | None = None) -> Child:
        self._starts += 1
        log = self.logs / ("router.log" if self._starts == 1 else f"router.restart{self._starts - 1}.log")
        return await self.sup.spawn("router", "router", self._args(start_at_unix), log)

    async def start(self, timeout_s: float = READY_TIMEOUT_S) -> Child:
        """The first router, listening."""
        self.current = await self._spawn()
        await wait_for_port(self.port, timeout_s)
        return self.current

    def _say(self, kind: str, detail: str) -> float:
        t = self.sim_time()
        if self.on_event is not None:
            self.on_event(t, kind, detail)
        return t

    def _set_down(self, down: bool) -> None:
        self.down = down
        if self.on_change is not None:
            self.on_change(down)

    async def _take_over(self, new: Child, down_at: float) -> None:
        """`new` replaces the router that went down at down_at (simulated s): once it listens, say so."""
        self.current = new
        self._replaced.set()
        try:
            await wait_for_port(self.port, READY_TIMEOUT_S)
        except FleetError as exc:  # the run goes on without a router: the verdict says it was down
            self._say("router_failed", f"pid={new.pid}: {exc}")
            return
        t = self._say("router_up", f"pid={new.pid} on {self.endpoint}, down {self.sim_time() - down_at:.2f} s")
        self.outages[-1].up_t_s = t
        self._set_down(False)

    def _kill(self, child: Child) -> None:
        self.sup.expect_exit(child)
        try:
            os.killpg(child.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    async def play(self, outages: tuple[RouterOutage, ...], epoch: float, time_scale: float) -> None:
        """The schedule's outages, each at its wall time."""
        for o in sorted(outages, key=lambda o: o.at_s):
            up_wall = epoch + (o.at_s + o.down_s) / time_scale if o.restarts else None
            await asyncio.sleep(max(0.0, epoch + o.at_s / time_scale - time.time()))
            new = None
            if up_wall is not None and up_wall - RESTART_LEAD_S <= time.time():
                new = await self._spawn(up_wall)  # its imports run while the old one dies
            old = self.current
            if old is not None:
                self._kill(old)
                await old.proc.wait()
            t = self._say("router_down", f"SIGKILL by the schedule pid={old.pid if old else None}"
                          + (f"; back at t = {o.at_s + o.down_s:g} s" if o.restarts else "; it stays down"))
            self.outages.append(Outage(t, None, True, "SIGKILL by the schedule"))
            self._set_down(True)
            if up_wall is None:
                return
            if new is None:
                await asyncio.sleep(max(0.0, up_wall - RESTART_LEAD_S - time.time()))
                new = await self._spawn(up_wall)
            await self._take_over(new, t)

    async def supervise(self) -> None:
        """A router that ends unplanned is started again at once; a planned end waits for play()'s next."""
        while True:
            child = self.current
            if child is None:
                await self._replaced.wait()
                self._replaced.clear()
                continue
            await child.proc.wait()
            if child.expected or child is not self.current:
                if child is self.current:
                    self._replaced.clear()
                    await self._replaced.wait()
                continue
            t = self._say("router_down", f"unplanned: {child.status()} pid={child.pid}; restarting it")
            self.outages.append(Outage(t, None, False, child.status()))
            self._set_down(True)
            await self._take_over(await self._spawn(), t)
