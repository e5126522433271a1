"""Kernel loss against simulated loss: one table row per run (docs/robustness.md, "Across hosts").

    python bench/kernel_loss.py RUN_DIR ...            # fleet runs of `pathsync up --netns`
    python bench/kernel_loss.py --netsim SCENARIO      # the networked simulator, in-process

For each: the per-link message loss (s messages sent over a directed host link, or a robot link in
the netsim, that never reached the receiver), the age of a neighbour's s at its use in (13) (p50,
p99), the final spread and the final speeds.  Prints markdown rows, then one JSON line per run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from sim.fleet.hosts import age_percentiles, cross_host_links  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402


def _row(label: str, links: dict, age: dict, spread: float, speeds: dict) -> dict:
    lost = {k: v["lost_fraction"] for k, v in links.items()}
    return {"run": label, "lost_per_link": lost, "age_p50_s": age["p50_s"], "age_p99_s": age["p99_s"],
            "final_spread": spread, "final_speeds": speeds}


def from_run(d: Path) -> dict:
    m = json.loads((d / "metrics.json").read_text())
    meta = json.loads((d / "meta.json").read_text())
    transport = (meta.get("hosts") or {}).get("transport", "?")
    return _row(f"kernel, {transport} ({d.name})", m["s_across_hosts"], m["s_age_at_use"], m["final_spread"],
                m["final_speed_mps"])


def from_netsim(path: str) -> dict:
    from sim.engine.netsim import simulate_network
    from sim.fleet.hosts import round_robin
    from sim.results.metrics import spread

    sc = load_scenario(path)
    res = simulate_network(sc)
    robots = {r: {"published": n.count.published, "rx": dict(n.count.rx)} for r, n in res.nodes.items()}
    placement = round_robin(sc.robot_ids, 2)
    links = cross_host_links(robots, placement, {r: sc.topology.neighbours(r) for r in sc.robot_ids})
    age = age_percentiles([{str(k): v for k, v in n.count.age.items()} for n in res.nodes.values()], sc.dt_s)
    ts = res.timeseries
    speeds = dict(zip(ts.robots, map(float, ts["v"][-1])))
    return _row(f"netsim ({Path(path).name})", links, age, float(spread(ts)[-1]), speeds)


def markdown(row: dict) -> str:
    lost = ", ".join(f"{k} {v:.1%}" for k, v in row["lost_per_link"].items() if v is not None)
    fmt = lambda x: "—" if x is None else f"{x * 1000:.0f} ms"  # noqa: E731
    speeds = ", ".join(f"{v:.4f}" for v in row["final_speeds"].values())
    return (f"| {row['run']} | {lost} | {fmt(row['age_p50_s'])} / {fmt(row['age_p99_s'])} | "
            f"{row['final_spread']:.2g} | {speeds} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--netsim", action="append", default=[], metavar="SCENARIO")
    args = ap.parse_args()
    rows = [from_run(d) for d in args.runs] + [from_netsim(p) for p in args.netsim]
    print("| run | s lost per link | s age at use p50 / p99 | final spread | final speeds r1..r4 (m/s) |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(markdown(r))
    for r in rows:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
