"""Start-up time of the fleet: from `pathsync up` to every agent in its control loop.

    python bench/startup.py [--sizes 4,16,64]

For each N, a ring of N robots (bench/ringfleet.py) is started with `pathsync up --duration 2`
and PATHSYNC_TRACE_DIR set: each agent logs the wall time of its first control tick.  The
figure is  max over agents (first tick) - the moment the `pathsync up` process was started;
it includes the launcher's own start, the router and the recorder, N Python interpreters
importing the agent and opening a Zenoh session, every liveliness token seen, and the epoch
the launcher announces 0.5 s after that.  Also reported: the launcher's startup_s (meta.json:
until every token was up), and the CPU and wall time of one agent's imports on an idle fleet.
Prints one line per N, then one JSON line.  The smallest size for CI: --sizes 4.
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from ringfleet import REPO, write_ring_scenario  # noqa: E402


def import_time_s(repeat: int = 3) -> dict[str, float]:
    """Wall seconds of `python -c 'import agent.process'` (the agent's imports), best of repeat,
    and of a bare interpreter start."""
    def best(code: str) -> float:
        ts = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)
            ts.append(time.perf_counter() - t0)
        return round(min(ts), 3)
    return {"python_bare_s": best("pass"), "agent_imports_s": best("import agent.process, sim.cli")}


def run_one(n: int, work: Path, extra: list[str] = ()) -> dict:
    scen = write_ring_scenario(work / f"ring{n}.toml", n, duration_s=2.0)
    trace = work / f"trace{n}"
    trace.mkdir(exist_ok=True)
    out = work / f"run{n}"
    env = dict(os.environ, PATHSYNC_TRACE_DIR=str(trace))
    t0 = time.time()
    p = subprocess.Popen([sys.executable, "-m", "sim.cli", "up", str(scen), "--out", str(out), "--no-compare",
                          *extra],
                         cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        log = p.communicate(timeout=180)[0].decode(errors="replace")
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    first: dict[str, int] = {}
    for f in trace.glob("*.trace.csv"):
        with open(f) as fh:
            fh.readline()
            for line in fh:
                kind, robot, _, t = line.rstrip().split(",")
                if kind == "loop":
                    first[robot] = int(t)
                    break
    if len(first) < n:
        return {"n": n, "error": f"{len(first)} of {n} agents reached their loop: {log[-300:]}"}
    meta = json.loads((out / "meta.json").read_text())
    last = max(first.values()) / 1e9
    return {"n": n, "up_to_all_in_loop_s": round(last - t0, 3),
            "up_to_first_in_loop_s": round(min(first.values()) / 1e9 - t0, 3),
            "launcher_startup_s": round(meta["startup_s"], 3), "epoch_after_up_s": round(meta["epoch_unix"] - t0, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="4,16,64")
    ap.add_argument("--workdir")
    ap.add_argument("--up-arg", action="append", default=[], help="extra argument for pathsync up (repeatable), "
                    "e.g. --up-arg=--fork-server")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="startup_") if not args.workdir else None
    work = Path(args.workdir or tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    imports = import_time_s()
    print(f"python start {imports['python_bare_s']} s, agent imports (python -c 'import agent.process') "
          f"{imports['agent_imports_s']} s", flush=True)
    runs = {}
    for n in (int(x) for x in args.sizes.split(",")):
        r = run_one(n, work, args.up_arg)
        runs[str(n)] = r
        if "error" in r:
            print(f"N = {n:>3}: {r['error']}", flush=True)
        else:
            print(f"N = {n:>3}: every agent in its control loop {r['up_to_all_in_loop_s']:6.2f} s after pathsync up "
                  f"(tokens all up at {r['launcher_startup_s']:.2f} s of the launcher, epoch at "
                  f"{r['epoch_after_up_s']:.2f} s)", flush=True)
    print(json.dumps({**imports, "up_args": args.up_arg, "runs": runs}))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
