"""The `pathsync` command."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

from topology.fields import InputError


def _progress_line(label: str, total: float):
    interactive = sys.stderr.isatty()
    last = [0.0]

    def show(t: float) -> None:
        now = time.monotonic()
        if not interactive or now - last[0] < 0.2:
            return
        last[0] = now
        frac = min(1.0, t / total) if total > 0 else 1.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{label} [{bar:<30}] t = {t:7.2f} / {total:g} s")
        sys.stderr.flush()

    def done() -> None:
        if interactive:
            sys.stderr.write("\n")

    return show, done


def cmd_check(args: argparse.Namespace) -> int:
    from sim.scenario import is_scenario_data, load_scenario
    from topology.fields import read_toml
    from topology.load import load_topology

    data = read_toml(args.file)
    if is_scenario_data(data):
        sc = load_scenario(args.file)
        print(f"{args.file}: ok: scenario {sc.name!r}, {len(sc.robots)} robots, {len(sc.topology.edges)} edges")
    else:
        top = load_topology(args.file)
        print(f"{args.file}: ok: topology, {len(top.robots)} robots, {len(top.edges)} edges")
    return 0


def cmd_sim(args: argparse.Namespace) -> int:
    from sim.runs import run_simulation
    from sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    if args.seed is not None:
        sc = sc.replace(seed=args.seed)
    duration = args.duration if args.duration is not None else sc.duration_s
    show, done = _progress_line("sim", duration)
    d, metrics = run_simulation(sc, args.out, duration_s=args.duration, progress=show)
    done()
    print(f"wrote {d}: final spread {metrics['final_spread']:.3g}, speeds "
          + ", ".join(f"{r}={v:.4f}" for r, v in metrics["final_speed_mps"].items()))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from sim.report import write_report

    for p in write_report(args.run_dir):
        print(f"wrote {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pathsync", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("check", help="validate a scenario or topology file")
    c.add_argument("file")
    c.set_defaults(func=cmd_check)

    s = sub.add_parser("sim", help="run the deterministic in-process fleet simulator")
    s.add_argument("scenario")
    s.add_argument("--out", required=True, help="run directory to write")
    s.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    s.add_argument("--seed", type=int, help="root seed (default: the scenario's)")
    s.set_defaults(func=cmd_sim)

    r = sub.add_parser("report", help="draw the figures of a run directory")
    r.add_argument("run_dir")
    r.set_defaults(func=cmd_report)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        for problem in exc.problems:
            print(str(problem), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
