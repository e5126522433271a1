"""Robot-steps per second of the two networked simulators on a faulty ring, for growing N.

    python bench/netsim_throughput.py [--sizes 16,64,256] [--compiled-only 1024] [--duration 10]
                                      [--repeat 1] [--quick]

Each size is a ring of N robots on circles (bench/sim_throughput.py's), every directed link
with 20 % Bernoulli loss and a delay of 50 ms with uniform jitter of +-10 ms, for --duration
simulated seconds at dt = 0.01 s.  Both engines run it: the RobotNode netsim
(sim/engine/netsim.py, one Python object per robot and per message) and the compiled one
(sim/engine/netcompiled.py); sizes in --compiled-only run the compiled engine alone.  The
figure is N * steps / wall time of the whole simulation, setting up its arrays and turning the
events into text included: for the compiled engine, the bytes of its run directory's events.csv
(`CompiledResult.events_csv`, what `pathsync netsim` writes), for the RobotNode one its list of
events (the file itself is written by neither), best of --compiled-repeat (3) runs of the compiled
engine and --repeat (1) of the RobotNode one; a warm-up run of 0.05 s first
keeps numba's compile (or cache load) out of it.  The compiled engine's time is split, in
microseconds per robot-step, into the kernel (netkernel.run_ticks), the decoding of its events
(producing events.csv's bytes) and the setup (the rest: arrays in and out); the process's CPU
time (both cores' when the kernel runs on both) is printed next to the wall time, as the machine
is shared.  Prints one line
per size and ends with one JSON line {"N": {"compiled": robot_steps_per_s, "nodes": ...}}.

On a shared machine, run it alone (under the heavy-run lock, `flock`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import NamedTuple

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agent.faults import Delay, FaultSchedule, Links, Loss, Window  # noqa: E402
from sim.scenario import load_scenario_dict  # noqa: E402

FAULTS = FaultSchedule(delays=(Delay(Window(), Links.all(), 0.05, 0.01, "uniform"),),
                       losses=(Loss(Window(), Links.all(), 0.2),))


def ring_scenario(n: int, duration_s: float, dt: float = 0.01):
    return load_scenario_dict({
        "name": f"ring{n}", "duration_s": duration_s, "dt_s": dt, "record_rate_hz": 10.0, "seed": 1,
        "topology": {"generate": {"kind": "ring", "n": n}},
        "speed": {"vmin_mps": 0.1, "vmax_mps": 6.0, "va_hat": 0.2, "vb_hat": 0.1},
        "gains": {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0},
        "robot_defaults": {"lambda": 10.0, "path": {"kind": "circle", "center": [0.0, 0.0], "radius_m": 10.0,
                                                    "start_angle_rad": -math.pi / 2},
                           "initial": {"s0": 0.0, "x1": 1.0, "y1": 1.0, "psi1_rad": 0.3, "v_mps": 2.0}},
    })


class Timing(NamedTuple):
    wall_s: float  # the whole simulation: setup, kernel, decoding
    cpu_s: float  # this process's CPU time over the same span (the machine is shared)
    kernel_s: float  # in the compiled kernel (netkernel.run_ticks)
    decode_s: float  # turning its event records into the events' text
    events: int

    @property
    def setup_s(self) -> float:
        """Arrays in and out: the scenario's, the fault plan's, the buffers, the timeseries."""
        return self.wall_s - self.kernel_s - self.decode_s


class _TimedKernel:
    """sim.engine.netkernel with its run_ticks timed."""

    def __init__(self, module) -> None:
        self._module = module
        self.elapsed_s = 0.0

    def __getattr__(self, name: str):
        return getattr(self._module, name)

    def run_ticks(self, *args):
        t0 = time.perf_counter()
        try:
            return self._module.run_ticks(*args)
        finally:
            self.elapsed_s += time.perf_counter() - t0


def run_compiled(sc) -> Timing:
    from sim.engine import netcompiled, netkernel

    t0, c0 = time.perf_counter(), time.process_time()
    sim = netcompiled.CompiledNetSim(sc, FAULTS)
    sim.K = kernel = _TimedKernel(netkernel)
    res = sim.run()
    t1 = time.perf_counter()
    data = res.events_csv()  # events.csv's bytes, produced here, inside the timed span
    t2, c2 = time.perf_counter(), time.process_time()
    return Timing(t2 - t0, c2 - c0, kernel.elapsed_s, t2 - t1, bytes(data).count(b"\n") - 1)


def run_nodes(sc) -> Timing:
    from sim.engine.netsim import simulate_network

    t0, c0 = time.perf_counter(), time.process_time()
    res = simulate_network(sc, FAULTS)
    wall = time.perf_counter() - t0
    return Timing(wall, time.process_time() - c0, 0.0, 0.0, len(res.events))


def best(fn, sc, repeat: int) -> Timing:
    return min((fn(sc) for _ in range(repeat)), key=lambda r: r.wall_s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="16,64,256", help="sizes both engines run")
    ap.add_argument("--compiled-only", default="1024", help="sizes only the compiled engine runs")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    ap.add_argument("--repeat", type=int, default=1, help="runs of the RobotNode engine per size (the best is kept)")
    ap.add_argument("--compiled-repeat", type=int, default=3,
                    help="runs of the compiled engine per size, the best kept (a run at N = 256 is 0.3 s, and "
                         "single runs on this shared VM spread by +-20 %%)")
    ap.add_argument("--quick", action="store_true", help="N = 16 only, 1 s (CI)")
    args = ap.parse_args()
    sizes = [(int(x), True) for x in args.sizes.split(",") if x]
    sizes += [(int(x), False) for x in args.compiled_only.split(",") if x]
    if args.quick:
        sizes, args.duration = [(16, True)], 1.0
    print(f"networked simulators, ring of N robots, 20 % loss and 50 +- 10 ms on every link, "
          f"{args.duration:g} s at dt = 0.01 s; {os.cpu_count()} cores", flush=True)
    t0 = time.perf_counter()
    run_compiled(ring_scenario(4, 0.05))
    print(f"warm-up (compile or cache load) {time.perf_counter() - t0:.2f} s", flush=True)
    out: dict[str, dict[str, float]] = {}
    for n, both in sizes:
        sc = ring_scenario(n, args.duration)
        steps = int(round(args.duration / sc.dt_s))
        c = best(run_compiled, sc, max(args.repeat, args.compiled_repeat))
        per = 1e6 / (n * steps)  # seconds -> microseconds per robot-step
        row = {"compiled": n * steps / c.wall_s}
        line = (f"N = {n:5d}: compiled {row['compiled']:12.0f} robot-steps/s ({c.wall_s:.3f} s, cpu {c.cpu_s:.3f} s; "
                f"us per robot-step: kernel {c.kernel_s * per:.2f}, decoding {c.events} events {c.decode_s * per:.2f}, "
                f"setup {c.setup_s * per:.2f})")
        if both:
            r = best(run_nodes, sc, args.repeat)
            row["nodes"] = n * steps / r.wall_s
            line += f"; nodes {row['nodes']:10.0f} ({r.wall_s:.2f} s); x{row['compiled'] / row['nodes']:.1f}"
            assert r.events == c.events, (r.events, c.events)
        print(line, flush=True)
        out[str(n)] = {k: round(v) for k, v in row.items()}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
