"""RK4 robot-steps per second of the fleet simulator on a ring, for growing N.

    python bench/sim_throughput.py [--sizes 100,1000,10000,100000] [--steps 200] [--repeat 3]
                                   [--engine auto|numba|numpy] [--compare] [--quick]

Each size runs `sim.engine.ideal.simulate` (the whole simulator: RK4, neighbour sums, the
vd-range check; no recording) on a ring of N robots on circles, `--repeat` times, and
keeps the best wall time.  The engine is what `simulate` would pick (auto: the compiled
kernel for N >= 64 when numba is installed), or the one forced; one warm-up run of two
steps first keeps numba's compile (or cache load) out of the figure, and is reported.
`--compare` also runs the numpy path.  `--quick` (for CI) runs the smallest size only,
briefly.  Prints one line per size, then one JSON line {"N": robot-steps/s, ...} for the
chosen engine.

The laws are the ones of agent/ (the same functions the robot process calls); nothing here
is a second copy.  On a shared machine, run it alone (under the heavy-run lock, `flock`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from sim.engine.ideal import simulate, use_kernel  # noqa: E402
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


def measure(n: int, steps: int, dt: float, repeat: int, accelerate: bool | None) -> tuple[float, float, str]:
    """(best robot-steps/s, warm-up seconds, engine)."""
    t0 = time.perf_counter()
    simulate(ring_scenario(n, 2, dt), record=False, accelerate=accelerate)
    warm = time.perf_counter() - t0
    sc = ring_scenario(n, steps, dt)
    best, engine = math.inf, ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = simulate(sc, record=False, accelerate=accelerate)
        best = min(best, time.perf_counter() - t0)
        engine = res.engine
    return n * res.steps / best, warm, engine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="100,1000,10000,100000")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--engine", choices=("auto", "numba", "numpy"), default="auto")
    ap.add_argument("--compare", action="store_true", help="also run the numpy path")
    ap.add_argument("--quick", "--smallest", action="store_true", help="smallest size, 20 steps, once (CI)")
    args = ap.parse_args()
    if args.quick:
        args.sizes, args.steps, args.repeat = "100", 20, 1
    accelerate = {"auto": None, "numba": True, "numpy": False}[args.engine]
    cores = os.cpu_count()
    print(f"fleet simulator, ring of N robots on circles, {args.steps} RK4 steps of {args.dt} s, best of "
          f"{args.repeat}; {cores} cores", flush=True)
    out = {}
    for n in (int(x) for x in args.sizes.split(",")):
        if accelerate is not False and use_kernel(n, accelerate):
            from sim.engine.kernel import threads_for

            extra = f", {threads_for(n)} thread{'s' if threads_for(n) > 1 else ''}"
        else:
            extra = ""
        rate, warm, engine = measure(n, args.steps, args.dt, args.repeat, accelerate)
        out[str(n)] = round(rate)
        line = f"N = {n:>6}: {rate / 1e6:7.3f} M robot-steps/s  [{engine}{extra}; warm-up {warm:.2f} s]"
        if args.compare and engine != "numpy":
            base, _, _ = measure(n, args.steps, args.dt, args.repeat, False)
            line += f"   numpy: {base / 1e6:6.3f} M  (x{rate / base:.1f})"
        print(line, flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
