"""CPU of a control loop's wait, per tick: what a robot pays to wake up 50 times a second.

    python bench/wakeup.py [--ticks 500] [--dt 0.02] [--repeat 3]

Each mode waits for N ticks of dt wall seconds and does nothing else; the CPU is the main
thread's own (sum_exec_runtime in /proc/thread-self/schedstat, kernel time included):

* asyncio:  what agent.process did at every tick before: asyncio.sleep to 1.5 ms before the
            due time, then a blocking sleep for the rest (agent.clock.PRECISE_S);
* blocking: what it does now: a blocking sleep (Clock.wait_until), and asyncio.sleep(0) once
            every `--yield-every` ticks for the event loop's callbacks;
* sleep:    a bare time.sleep loop, no event loop at all: the floor.

Prints one line per mode (the best of --repeat), then one JSON line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time


def thread_cpu_s() -> float:
    with open("/proc/thread-self/schedstat") as fh:
        return int(fh.read().split()[0]) / 1e9


async def run(mode: str, ticks: int, dt: float, yield_every: int) -> float:
    t0 = time.time() + 0.05
    c0 = thread_cpu_s()
    for n in range(ticks):
        due = t0 + n * dt
        if mode == "asyncio":
            await asyncio.sleep(max(0.0, due - time.time() - 0.0015))
        rest = due - time.time()
        if rest > 0:
            time.sleep(rest)
        if mode == "blocking" and n % yield_every == 0:
            await asyncio.sleep(0)
    return (thread_cpu_s() - c0) / ticks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=int, default=500)
    ap.add_argument("--dt", type=float, default=0.02, help="wall seconds per tick (default 0.02: 50 Hz)")
    ap.add_argument("--yield-every", type=int, default=3, help="ticks per event-loop turn in 'blocking' "
                    "(agent.process: 0.05 s of simulated time, 3 ticks at dt = 0.02 s)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    out = {}
    for mode in ("asyncio", "blocking", "sleep"):
        best = min(asyncio.run(run(mode, args.ticks, args.dt, args.yield_every)) for _ in range(args.repeat))
        out[mode] = round(best * 1e6, 1)
        print(f"{mode:>8}: {out[mode]:6.1f} us of CPU per tick ({1 / args.dt:g} Hz)")
    print(json.dumps({"cpu_us_per_tick": out}))


if __name__ == "__main__":
    main()
