"""One-way latency of s messages in a running fleet: on the wire, and until the controller uses them.

    python bench/latency.py [--n 16] [--duration 20] [--stagger]

A ring of --n robots (bench/ringfleet.py: 50 Hz control at time scale 1, an s message at
every tick) runs under `pathsync up` with PATHSYNC_TRACE_DIR set, so that every agent logs the
wall time (CLOCK_REALTIME, one clock for all processes of this machine) just before each put of
its s and whenever it hands a neighbour's s to its controller.  Two figures, per message:

  wire     put -> arrival at a subscriber: a probe process, one more Zenoh client of the same
           router (client mode) or a peer linked to every robot (peer mode), subscribed to every
           robot's s key with a callback on Zenoh's receive thread that reads the clock first.
           This is the path a neighbour's subscription takes (publisher -> router -> subscriber).
  use      put -> the neighbour's controller taking the value: the agents drain their
           subscriptions at the start of each control tick (RingChannel, no Python callback per
           message), so this includes waiting for the receiver's next tick -- up to one control
           step, 20 ms, and about one step when the robots' ticks are aligned on the shared epoch.
           It is the age of the neighbour information each tick uses.

The first 2 s are skipped (start-up).  Prints p50, p99, max of both, then one JSON line.
The smallest size for CI: --n 4 --duration 4.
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

from ringfleet import REPO, stop_group, write_ring_scenario  # noqa: E402

SKIP_S = 2.0


def probe(endpoint: str, mode: str, fleet: str, out: str, listen: str | None) -> int:
    """A subscriber to every robot's s: (robot, seq, arrival wall ns) into out, until SIGTERM."""
    import msgpack
    import zenoh

    sys.path.insert(0, str(REPO))
    from agent.messages import all_s_keys
    from agent.zconfig import zenoh_config

    rows: list[tuple[str, int, int]] = []

    def on_sample(sample: zenoh.Sample) -> None:
        t_ns = time.time_ns()
        try:
            m = msgpack.unpackb(sample.payload.to_bytes())
            rows.append((m["id"], m["seq"], t_ns))
        except Exception:
            pass

    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    conf = zenoh_config(mode, connect=[endpoint] if endpoint else [], listen=[listen] if listen else [])
    with zenoh.open(conf) as session:
        # on the receive thread itself (indirect=False): no hand-off to a Python thread in between
        sub = session.declare_subscriber(all_s_keys(fleet), zenoh.handlers.Callback(on_sample, indirect=False))
        print("probe ready", flush=True)
        while not stop:
            time.sleep(0.05)
        sub.undeclare()
    with open(out, "w") as fh:
        fh.writelines(f"{r},{q},{t}\n" for r, q, t in rows)
    return 0


def pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def summary(xs_ms: list[float]) -> dict[str, float]:
    return {"n": len(xs_ms), "p50_ms": round(pct(xs_ms, 0.5), 4), "p99_ms": round(pct(xs_ms, 0.99), 4),
            "max_ms": round(max(xs_ms), 4) if xs_ms else None, "mean_ms": round(sum(xs_ms) / len(xs_ms), 4)
            if xs_ms else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--mode", choices=("client", "peer"), default="client")
    ap.add_argument("--stagger", action="store_true", help="pathsync up --stagger: robots tick at different offsets")
    ap.add_argument("--workdir")
    ap.add_argument("--probe", nargs=4, metavar=("ENDPOINT", "MODE", "FLEET", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--probe-listen", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.probe:
        ep, mode, fleet, out = args.probe
        sys.exit(probe(ep if ep != "-" else "", mode, fleet, out, args.probe_listen))
    sys.path.insert(0, str(REPO))
    from sim.fleet.supervisor import free_port

    tmp = tempfile.TemporaryDirectory(prefix="latency_") if not args.workdir else None
    work = Path(args.workdir or tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    trace = work / "trace"
    trace.mkdir(exist_ok=True)
    for f in trace.glob("*.trace.csv"):
        f.unlink()
    n = args.n
    scen = write_ring_scenario(work / f"ring{n}.toml", n, duration_s=args.duration)
    fleet = f"bench{n}"
    port = free_port()
    env = dict(os.environ, PATHSYNC_TRACE_DIR=str(trace))
    probe_out = work / "probe.csv"
    if args.mode == "client":
        probe_cmd = ["--probe", f"tcp/127.0.0.1:{port}", "client", fleet, str(probe_out)]
        up_extra = ["--port", str(port)]
    else:
        # peer mode: the robots connect to the endpoints the launcher gives them (the recorder's
        # and its monitor's); a probe peer listening on its own port is reached by nobody, so it
        # is not supported here
        sys.exit("bench/latency.py: --mode peer is not supported (the robots link only to endpoints the "
                 "launcher names)")
    up = subprocess.Popen([sys.executable, "-m", "sim.cli", "up", str(scen), "--out", str(work / "run"),
                           "--no-compare", *up_extra, *(["--stagger"] if args.stagger else [])], cwd=REPO, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, start_new_session=True)
    pr = None
    try:
        # the probe connects once the router listens
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            import socket
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                time.sleep(0.05)
        pr = subprocess.Popen([sys.executable, os.path.abspath(__file__), *probe_cmd], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        up.wait(timeout=args.duration + 120)
    finally:
        for p in (up, pr):
            stop_group(p)
    meta = json.loads((work / "run" / "meta.json").read_text())
    epoch_ns = int(meta["epoch_unix"] * 1e9)
    skip_ns = epoch_ns + int(SKIP_S * 1e9)
    pub: dict[tuple[str, int], int] = {}
    uses: list[tuple[str, int, int]] = []
    for f in sorted(trace.glob("*.trace.csv")):
        with open(f) as fh:
            fh.readline()
            for line in fh:
                kind, robot, seq, t = line.rstrip().split(",")
                if kind == "pub":
                    pub[(robot, int(seq))] = int(t)
                elif kind == "use":
                    uses.append((robot, int(seq), int(t)))
    wire, use = [], []
    with open(probe_out) as fh:
        for line in fh:
            robot, seq, t = line.rstrip().split(",")
            t0 = pub.get((robot, int(seq)))
            if t0 is not None and t0 >= skip_ns:
                wire.append((int(t) - t0) / 1e6)
    dt_ns = int(0.02 * 1e9)
    on_time = 0
    for robot, seq, t in uses:
        t0 = pub.get((robot, seq))
        if t0 is not None and t0 >= skip_ns:
            use.append((t - t0) / 1e6)
            # message seq carries s at time seq dt: used by the tick that starts then, it is current
            on_time += (t - epoch_ns) // dt_ns <= seq
    res = {"n": n, "mode": args.mode, "stagger": args.stagger, "control_rate_hz": 50, "messages_published": len(pub),
           "wire": summary(wire), "use": summary(use),
           "wire_missing": sum(1 for k, t in pub.items() if t >= skip_ns) - len(wire),
           "used_by_its_own_tick_fraction": round(on_time / len(use), 5) if use else None}
    for name in ("wire", "use"):
        s = res[name]
        print(f"{name:>5}: {s['n']:6d} messages  p50 {s['p50_ms']:8.3f} ms  p99 {s['p99_ms']:8.3f} ms  "
              f"max {s['max_ms']:8.3f} ms", flush=True)
    print(f"used by the tick of its own time (s(seq dt) at tick seq): {res['used_by_its_own_tick_fraction']}")
    print(json.dumps(res))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
