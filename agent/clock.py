"""Clocks, injected into whatever runs a node: the only place that reads the wall clock."""

from __future__ import annotations

import asyncio
import time
from typing import Protocol


class Clock(Protocol):
    def now_s(self) -> float:
        """Simulated time, s."""

    async def sleep_until(self, t_s: float) -> None:
        """Return at simulated time t_s (at once if it has passed)."""


class ScaledWallClock:
    """Simulated time = (wall time - epoch) * time_scale: real time, or real time x K."""

    def __init__(self, epoch_unix: float, time_scale: float = 1.0) -> None:
        self.epoch_unix = epoch_unix
        self.time_scale = time_scale

    def now_s(self) -> float:
        return (time.time() - self.epoch_unix) * self.time_scale

    def wall_of(self, t_s: float) -> float:
        return self.epoch_unix + t_s / self.time_scale

    async def sleep_until(self, t_s: float) -> None:
        # always yields, so that a loop running behind still hears its neighbours and its signals
        await asyncio.sleep(max(0.0, self.wall_of(t_s) - time.time()))


def wall_ns() -> int:
    """Unix time in ns: only for traces that benchmarks read (agent.process TRACE_ENV), never for control."""
    return time.time_ns()
