"""Soak: a 4-robot fleet at time scale 20 for a long time; RSS and open files of every process.

    python bench/soak.py [--minutes 10] [--time-scale 20] [--dt-s 0.02] [--sample-s 5] [--scenario scenarios/paper.toml]

It runs `pathsync up` (launcher, router, recorder, one agent per robot) for the
given wall time and samples, for every process, its resident memory (VmRSS), its
open file descriptors, its threads and its CPU time, from /proc, for as long as
the agents run (not while the launcher writes the run directory afterwards).  After a
warm-up (the first fifth of the run, at least 10 s) it reports each process's
RSS growth (last sample less the first after the warm-up), the slope of a line
fitted to its RSS in MiB per hour, and the range of its open file descriptors.
Growth is "flat" when no process grows by more than FLAT_GROWTH_MIB and none
gains file descriptors after the warm-up; over a short run the slope is noise.

Prints one line per sample, a summary table, then one JSON line.  It asserts
nothing: CI runs it for a minute so that it does not rot.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ringfleet import children  # bench/ is this script's folder

REPO = Path(__file__).resolve().parent.parent
PAGE = os.sysconf("SC_PAGE_SIZE")
TICK = os.sysconf("SC_CLK_TCK")
FLAT_GROWTH_MIB = 4.0  # after the warm-up: allocator noise and caches, not a leak


def name_of(pid: int) -> tuple[str, str]:
    """(role, name): ("agent", robot id), ("router", "router"), ("recorder", "recorder")..."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            args = fh.read().decode(errors="replace").split("\0")
    except OSError:
        return "?", "?"
    if "sim.cli" in args:
        i = args.index("sim.cli")
        role = {"record": "recorder", "up": "launcher"}.get(args[i + 1], args[i + 1]) if i + 1 < len(args) else "?"
        if role == "agent" and "--robot" in args:
            return role, args[args.index("--robot") + 1]
        return role, role
    return "?", "?"


def sample(pid: int) -> dict[str, float] | None:
    try:
        with open(f"/proc/{pid}/statm") as fh:
            rss = int(fh.read().split()[1]) * PAGE
        fds = len(os.listdir(f"/proc/{pid}/fd"))
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / TICK
        threads = int(fields[17])
    except (OSError, IndexError, ValueError):
        return None
    return {"rss_mib": rss / 2**20, "fds": fds, "cpu_s": cpu, "threads": threads}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="wall time of the soak (default 10)")
    ap.add_argument("--time-scale", type=float, default=20.0)
    ap.add_argument("--sample-s", type=float, default=5.0, help="wall seconds between samples")
    ap.add_argument("--scenario", default="scenarios/paper.toml")
    ap.add_argument("--dt-s", type=float, default=0.02,
                    help="control step (default 0.02 s: at time scale 20 the paper's 0.01 s is 2000 ticks per second "
                         "per robot, more than four agents, a router and a recorder can run on 2 cores)")
    ap.add_argument("--out", help="run directory (default: a temporary one, removed at the end)")
    args = ap.parse_args(argv)

    wall_s = args.minutes * 60.0
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="pathsync-soak-")
    out = Path(args.out) if args.out else Path(tmp.name) / "run"
    sys.path.insert(0, str(REPO))
    import tomli_w

    from sim.scenario import load_scenario

    sc = load_scenario(REPO / args.scenario)
    sc = sc.replace(dt_s=args.dt_s, record_rate_hz=min(sc.record_rate_hz, 1.0 / args.dt_s))
    scenario_file = Path(tempfile.mkdtemp(prefix="pathsync-soak-sc-")) / "soak.toml"
    scenario_file.write_text(tomli_w.dumps(sc.to_dict()))
    cmd = [sys.executable, "-m", "sim.cli", "up", str(scenario_file), "--out", str(out),
           "--time-scale", repr(args.time_scale), "--duration", repr(wall_s * args.time_scale), "--no-compare",
           "--allow-lag"]  # it measures leaks, not real time: at time scale 20 the fleet does not hold it (exit 3)
    print("soak:", " ".join(cmd[2:]), flush=True)
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    series: dict[str, list[tuple[float, dict[str, float]]]] = {}
    t0 = time.monotonic()
    seen_agents = False
    last_round = -1.0
    try:
        while p.poll() is None:
            now = time.monotonic() - t0
            pids = {p.pid: ("launcher", "launcher")} | {c: name_of(c) for c in children(p.pid)}
            agents_now = any(role == "agent" for role, _ in pids.values())
            seen_agents |= agents_now
            if seen_agents and not agents_now:
                # the agents are done: what follows is the launcher writing the run directory
                # (reading the recording, comparing with the simulator), which is not the soak.
                # The round before may have caught them exiting (closing files, freeing memory):
                # it is not the steady state either
                for pts in series.values():
                    if pts and pts[-1][0] == last_round:
                        pts.pop()
                break
            last_round = now
            line = []
            for pid, (_, name) in sorted(pids.items(), key=lambda kv: kv[1]):
                s = sample(pid)
                if s is None:
                    continue
                key = f"{name}:{pid}"  # a restarted process is a new series
                series.setdefault(key, []).append((now, s))
                line.append(f"{name} {s['rss_mib']:.0f}M/{s['fds']}fd")
            print(f"t = {now:6.0f} s  " + "  ".join(line), flush=True)
            deadline = time.monotonic() + args.sample_s
            while p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
        output = p.communicate(timeout=600)[0].decode(errors="replace")
    except KeyboardInterrupt:
        p.send_signal(signal.SIGINT)
        output = p.communicate(timeout=60)[0].decode(errors="replace")
    finally:
        if p.poll() is None:
            p.kill()
    elapsed = time.monotonic() - t0
    warm = max(10.0, elapsed / 5.0)

    summary: dict[str, dict[str, float | int | None]] = {}
    print(f"\n{'process':<16}{'RSS start':>10}{'RSS end':>9}{'growth':>8}{'MiB/h':>8}{'fds':>9}{'threads':>8}{'CPU %':>7}")
    for key, pts in sorted(series.items()):
        if not pts:
            continue
        t = np.array([a for a, _ in pts])
        after = t >= warm
        rss = np.array([s["rss_mib"] for _, s in pts])
        fds = np.array([s["fds"] for _, s in pts])
        slope = float(np.polyfit(t[after], rss[after], 1)[0] * 3600.0) if after.sum() >= 3 else None
        cpu = (pts[-1][1]["cpu_s"] - pts[0][1]["cpu_s"]) / max(1e-9, t[-1] - t[0]) * 100 if len(pts) > 1 else None
        summary[key] = {
            "rss_mib_start": round(float(rss[after][0] if after.any() else rss[0]), 1),
            "rss_mib_end": round(float(rss[-1]), 1),
            "rss_growth_mib": round(float(rss[-1] - (rss[after][0] if after.any() else rss[0])), 1),
            "rss_slope_mib_per_h": None if slope is None else round(slope, 2),
            "fds_min": int(fds[after].min()) if after.any() else int(fds.min()),
            "fds_max": int(fds[after].max()) if after.any() else int(fds.max()),
            "threads_max": int(max(s["threads"] for _, s in pts)),
            "cpu_pct": None if cpu is None else round(cpu, 1),
            "samples": int(len(pts)),
        }
        m = summary[key]
        print(f"{key:<16}{m['rss_mib_start']:>10}{m['rss_mib_end']:>9}{m['rss_growth_mib']:>8}{str(m['rss_slope_mib_per_h']):>8}"
              f"{m['fds_min']:>4}-{m['fds_max']:<4}{m['threads_max']:>8}{str(m['cpu_pct']):>7}")
    flat = bool(summary) and all(m["rss_growth_mib"] <= FLAT_GROWTH_MIB and m["fds_max"] == m["fds_min"]
                                 for m in summary.values())
    metrics = {}
    if (out / "metrics.json").exists():
        metrics = json.loads((out / "metrics.json").read_text())
    result = {
        "wall_s": round(elapsed, 1), "time_scale": args.time_scale, "dt_s": args.dt_s, "exit_code": p.returncode,
        "flat": flat, "warmup_s": round(warm, 1),
        "final_spread": metrics.get("final_spread"), "final_speed_error_max_mps": metrics.get("final_speed_error_max_mps"),
        "deadline_miss_fraction": metrics.get("deadline_miss_fraction"),
        "recording_mib": round((out / "recording.mcap").stat().st_size / 2**20, 1) if (out / "recording.mcap").exists() else None,
        "processes": summary,
    }
    if p.returncode != 0:
        print(output[-2000:], file=sys.stderr)
    print(f"\nflat: {flat} (no process grew by more than {FLAT_GROWTH_MIB:g} MiB or opened file descriptors "
          f"after the first {warm:.0f} s)")
    print(json.dumps(result))
    if tmp is not None:
        tmp.cleanup()
    scenario_file.unlink()
    scenario_file.parent.rmdir()
    return 0 if p.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
