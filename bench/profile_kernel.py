"""Run the compiled fleet kernel alone for a while, to be profiled from outside (perf, py-spy --native).

    perf record -F 999 -o perf.data python bench/profile_kernel.py [--n 10000] [--steps 2000]
    perf report -i perf.data --sort dso,symbol --stdio

Set-up (scenario, compile or cache load) is done first, then `--steps` RK4 steps of a ring
of `--n` robots, so that the kernel dominates the samples.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from sim_throughput import ring_scenario  # noqa: E402

from sim.engine.kernel import FleetKernel, fleet_arrays  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    sc = ring_scenario(args.n, args.steps, 0.01)
    k = FleetKernel(fleet_arrays(sc.path_set(), sc.topology.adjacency, sc.topology.degree, sc.coordination(),
                                 sc.gains, sc.speed.vmin_mps, sc.speed.vmax_mps), sc.dt_s)
    y = np.array(sc.initial_state(), order="C")
    k.start(y)
    k.advance(y, 1, False)
    t0 = time.perf_counter()
    k.advance(y, args.steps, False)
    wall = time.perf_counter() - t0
    print(f"{args.n} robots x {args.steps} steps in {wall:.2f} s: {args.n * args.steps / wall / 1e6:.2f} M robot-steps/s,"
          f" {k.threads} threads")


if __name__ == "__main__":
    main()
