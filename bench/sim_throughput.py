"""RK4 robot-steps per second of the fleet simulator on a ring, for growing N.

    python bench/sim_throughput.py [--sizes 100,1000,10000,100000] [--steps 200]

Prints one line per size, then one JSON line {"N": robot-steps/s, ...}.  The laws are the
ones of agent/ (the same functions the robot process calls); nothing here is a second copy.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from sim.fleet import simulate  # noqa: E402
from sim.scenario import load_scenario_dict  # noqa: E402


def ring_scenario(n: int, steps: int, dt: float) -> object:
    return load_scenario_dict({
        "name": f"ring{n}", "duration_s": steps * dt, "dt_s": dt, "record_rate_hz": 1.0 / dt,
        "topology": {"generate": {"kind": "ring", "n": n}},
        "speed": {"vmin_mps": 0.1, "vmax_mps": 6.0, "va_hat": 0.2, "vb_hat": 0.1},
        "gains": {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0},
        "robot_defaults": {"lambda": 10.0, "path": {"kind": "circle", "center": [0.0, 0.0], "radius_m": 10.0,
                                                    "start_angle_rad": -math.pi / 2},
                           "initial": {"s0": 0.0, "x1": 1.0, "y1": 1.0, "psi1_rad": 0.3, "v_mps": 2.0}},
    })


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="100,1000,10000,100000")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--dt", type=float, default=0.01)
    args = ap.parse_args()
    out = {}
    for n in (int(x) for x in args.sizes.split(",")):
        sc = ring_scenario(n, args.steps, args.dt)
        t0 = time.perf_counter()
        res = simulate(sc, record=False)
        wall = time.perf_counter() - t0
        rate = n * res.steps / wall
        out[str(n)] = round(rate)
        print(f"N = {n:>6}: {res.steps} RK4 steps in {wall:7.3f} s = {rate / 1e6:7.3f} M robot-steps/s", flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
