"""Microseconds per control tick of one robot (agent.node.RobotNode.step), in-process.

    python bench/agent_tick.py [--scenario scenarios/paper.toml] [--robot r1] [--ticks 5000] [--quick]

A tick is one RK4 step of the robot's closed loop on floats (four evaluations of
agent.closedloop.closed_loop through `rates_one`, as RobotNode.step calls it), the vd-range check, the s message
encoded and handed to the publish function, and every `telemetry_every` ticks a
telemetry sample.  The publish functions here only count bytes: no Zenoh, no asyncio,
so this is the controller's own cost per tick.  The robot holds one fresh message from
each neighbour, as in a running fleet.  Prints the figures, then one JSON line
{"tick_us": ..., "rates_us": ..., "compiled": ...} (rates_us: one `rates_one`, the closed loop alone;
compiled: whether the tick was agent.jittick's, which PATHSYNC_JIT_TICK=1 asks for).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agent import jittick  # noqa: E402
from agent.closedloop import rates_one  # noqa: E402
from agent.messages import SMessage  # noqa: E402
from agent.node import RobotNode  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402


def best_of(fn, reps: int, inner: int) -> float:
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(inner)
        best = min(best, (time.perf_counter() - t0) / inner)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--robot", default=None, help="default: the scenario's first robot")
    ap.add_argument("--ticks", type=int, default=2000, help="ticks per repetition (best of 5)")
    ap.add_argument("--quick", "--smallest", action="store_true", help="200 ticks, for CI")
    args = ap.parse_args()
    ticks = 200 if args.quick else args.ticks
    sc = load_scenario(args.scenario)
    rid = args.robot or sc.robot_ids[0]
    sent = [0]
    jittick.prepare([sc.robot_config(rid)])  # only with PATHSYNC_JIT_TICK=1, as the fork server does
    node = RobotNode(sc.robot_config(rid), lambda b: sent.__setitem__(0, sent[0] + len(b)), lambda b: None)
    for j in sc.topology.neighbours(rid):
        node.receive(j, SMessage(j, 1, sc.robot(j).initial.s0, 0.0).encode(), 0.0)
    n = [0]

    def run_ticks(k: int) -> None:
        for _ in range(k):
            node.step(n[0])
            n[0] += 1

    run_ticks(50)
    tick = best_of(run_ticks, 5, ticks)
    deg, nsum = node.neighbour_information(n[0] * sc.dt_s)
    y = tuple(node.state.tolist())

    def run_evals(k: int) -> None:
        for _ in range(k):
            rates_one(y, node.path, sc.gains, node.coord, float(deg), nsum)

    ev = best_of(run_evals, 5, 4 * ticks)
    print(f"robot {rid} of {sc.name}: {tick * 1e6:.1f} us per control tick, {ev * 1e6:.1f} us per rates_one "
          f"(4 per tick); path {type(node.path.path).__name__}, {deg} neighbours; "
          f"{'compiled' if node.compiled is not None else 'float'} tick")
    print(json.dumps({"tick_us": round(tick * 1e6, 2), "rates_us": round(ev * 1e6, 2),
                      "compiled": node.compiled is not None}))


if __name__ == "__main__":
    main()
