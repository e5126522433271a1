"""The floor under a robot's CPU per tick: N processes that wake at 50 Hz and do (almost) nothing.

    python bench/tick_floor.py [--sizes 32,64,128] [--modes sleep,zenoh] [--duration 10] [--stagger]
                               [--recorder]

For each mode and each N, N processes are forked from this one (as the fleet's fork server forks
its robots: zenoh imported, no session open before the fork) and tick in lockstep on a shared
epoch, at --hz (50), for --warmup + --duration seconds:

* sleep:   each tick is a time.sleep to the tick's due time, and nothing else;
* zenoh:   the same, plus what a robot's tick does on the wire and nothing of its own Python:
           drain its two ring neighbours' s keys (zenoh.handlers.RingChannel, try_recv, as
           agent.transport.ZenohTransport.poll) and one express put of a 40-byte s message at
           REAL_TIME priority (as publish_s), through a `pathsync router` in client mode, with
           the robot's one-worker Zenoh runtime (agent.process.AGENT_ZENOH_RUNTIME);
* batched: as zenoh, with the s put neither express nor REAL_TIME (Zenoh's batching, default
           priority).
* peer:    as zenoh, in peer mode without a router: each process listens on its own port and
           links to its next ring neighbour, so each s goes straight to the two neighbours (as
           `pathsync up --mode peer`, without the recorder, which --recorder does not add here).

With --recorder the fleet's real recorder (`pathsync record`) also subscribes to everything, as
in `pathsync up`.  CPU is each process's own, every thread (/proc/PID/task/*/schedstat, kernel time
included), over the --duration window after --warmup; the router's and the recorder's likewise;
`others%` is the rest of the machine over the same window.  Each process also reports how late its
ticks started and how many s it received.  Prints one line per run, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import struct
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import zenoh  # noqa: E402  (no session before the fork: no thread exists yet)

from agent.messages import SMessage, s_key  # noqa: E402
from agent.process import AGENT_ZENOH_RUNTIME  # noqa: E402
from agent.zconfig import zenoh_config  # noqa: E402
from sim.fleet.supervisor import free_port  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ringfleet import machine_busy_s  # noqa: E402

FLEET = "floor"
MODES = ("sleep", "zenoh", "batched", "peer")


def task_cpu_ns(pid: int) -> dict[str, int]:
    """CPU ns of each thread of pid, summed by thread name (the main thread is 'main')."""
    out: dict[str, int] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as fh:
                ns = int(fh.read().split()[0])
            name = "main" if tid == str(pid) else open(f"/proc/{pid}/task/{tid}/comm").read().strip()
        except OSError:
            continue
        out[name] = out.get(name, 0) + ns
    return out


def robot(i: int, n: int, mode: str, endpoint: str, ticks: int, dt: float, offset_s: float,
          ready_w: int, go_r: int, out_w: int) -> None:
    """One forked process: open its session (zenoh modes), say ready, read the epoch, tick."""
    pub = subs = None
    payload = SMessage(f"r{i + 1}", 123456, 12.345678901234, 2469.12).encode()
    if mode != "sleep":
        if mode == "peer":  # endpoint: a port base; process i listens on base + i, links to its next neighbour
            host, base = endpoint.rsplit(":", 1)
            conf = zenoh_config("peer", listen=[f"{host}:{int(base) + i}"], connect=[f"{host}:{int(base) + (i + 1) % n}"])
        else:
            conf = zenoh_config("client", connect=[endpoint])
        session = zenoh.open(conf)
        express = mode != "batched"
        pub = session.declare_publisher(s_key(FLEET, f"r{i + 1}"), express=express,
                                        priority=zenoh.Priority.REAL_TIME if express else zenoh.Priority.DATA)
        subs = [session.declare_subscriber(s_key(FLEET, f"r{(i + d) % n + 1}"), zenoh.handlers.RingChannel(64))
                for d in (-1, 1)]
    os.write(ready_w, b"r")
    epoch = struct.unpack("d", os.read(go_r, 8))[0] + offset_s
    late = [0.0] * ticks
    received = 0
    sleep, now = time.sleep, time.time
    for k in range(ticks):
        due = epoch + k * dt
        rest = due - now()
        if rest > 0.0:
            sleep(rest)
        late[k] = now() - due
        if pub is not None:
            for sub in subs:
                while (sample := sub.try_recv()) is not None:
                    sample.payload.to_bytes()
                    received += 1
            pub.put(payload)
    late.sort()
    os.write(out_w, (json.dumps({"i": i, "misses": sum(x > dt for x in late), "received": received,
                                 "late_p50_ms": late[ticks // 2] * 1e3, "late_p99_ms": late[int(ticks * 0.99)] * 1e3,
                                 "late_max_ms": late[-1] * 1e3}) + "\n").encode())


def start_fleet(n: int, mode: str, endpoint: str, ticks: int, dt: float, stagger: bool):
    ready_r, ready_w = os.pipe()
    go_r, go_w = os.pipe()
    out_r, out_w = os.pipe()
    pids = []
    for i in range(n):
        pid = os.fork()
        if pid == 0:
            code = 0
            try:
                os.close(ready_r), os.close(go_w), os.close(out_r)
                robot(i, n, mode, endpoint, ticks, dt, (i / n) * dt / 2 if stagger else 0.0, ready_w, go_r, out_w)
            except BaseException:
                import traceback

                traceback.print_exc()
                code = 1
            os._exit(code)
        pids.append(pid)
    for fd in (ready_w, go_r, out_w):
        os.close(fd)
    return pids, ready_r, go_w, out_r


def read_exactly(fd: int, size: int, timeout_s: float) -> bytes:
    buf, end = b"", time.time() + timeout_s
    while len(buf) < size:
        if not select.select([fd], [], [], max(0.0, end - time.time()))[0]:
            raise TimeoutError(f"{len(buf)} of {size} bytes")
        chunk = os.read(fd, size - len(buf))
        if not chunk:
            raise EOFError(f"{len(buf)} of {size} bytes")
        buf += chunk
    return buf


def cpu_of(pids: list[int]) -> tuple[int, dict[str, int]]:
    total, by_thread = 0, {}
    for pid in pids:
        for name, ns in task_cpu_ns(pid).items():
            key = "main" if name == "main" else name.split("-")[0] + "-*" if "-" in name else name
            by_thread[key] = by_thread.get(key, 0) + ns
            total += ns
    return total, by_thread


def run_one(n: int, mode: str, endpoint: str, args, helpers: dict[str, int]) -> dict:
    dt = 1.0 / args.hz
    ticks = int(round((args.warmup + args.duration + 0.5) * args.hz))
    t_fork = time.time()
    pids, ready_r, go_w, out_r = start_fleet(n, mode, endpoint, ticks, dt, args.stagger)
    try:
        read_exactly(ready_r, n, 60 + n)
        startup_s = time.time() - t_fork  # the first fork to the last session's subscriptions
        epoch = time.time() + 0.5
        os.write(go_w, struct.pack("d", epoch) * n)
        time.sleep(max(0.0, epoch + args.warmup - time.time()))
        c0, b0 = cpu_of(pids), {k: sum(task_cpu_ns(p).values()) for k, p in helpers.items()}
        m0, w0 = machine_busy_s(), time.time()
        time.sleep(args.duration)
        c1, b1 = cpu_of(pids), {k: sum(task_cpu_ns(p).values()) for k, p in helpers.items()}
        m1, w1 = machine_busy_s(), time.time()
        lines = read_exactly_lines(out_r, n, ticks * dt + 30)
    finally:
        for pid in pids:
            os.waitpid(pid, 0)
        for fd in (ready_r, go_w, out_r):
            os.close(fd)
    window = w1 - w0
    agents_pct = 100 * (c1[0] - c0[0]) / 1e9 / window
    helper_pct = {k: 100 * (b1[k] - b0[k]) / 1e9 / window for k in helpers}
    others = 100 * (m1 - m0) / window - agents_pct - sum(helper_pct.values())
    per_tick = {k: (c1[1].get(k, 0) - c0[1].get(k, 0)) / 1e3 / n / (window * args.hz) for k in c1[1]}
    res = [json.loads(x) for x in lines]
    expected = 2 * ticks
    return {
        "n": n, "mode": mode, "stagger": args.stagger, "startup_s": round(startup_s, 2),
        "cpu_us_per_tick": round((c1[0] - c0[0]) / 1e3 / n / (window * args.hz), 1),
        "cpu_us_per_tick_by_thread": {k: round(v, 1) for k, v in sorted(per_tick.items())},
        "agents_pct": round(agents_pct, 1), **{f"{k}_pct": round(v, 1) for k, v in helper_pct.items()},
        "others_pct": round(others, 1), "total_pct": round(100 * (m1 - m0) / window, 1),
        "worst_miss_pct": round(100 * max(r["misses"] for r in res) / ticks, 2),
        "fleet_miss_pct": round(100 * sum(r["misses"] for r in res) / ticks / n, 2),
        "late_p50_ms": round(sorted(r["late_p50_ms"] for r in res)[n // 2], 2),
        "worst_late_p99_ms": round(max(r["late_p99_ms"] for r in res), 2),
        "worst_late_max_ms": round(max(r["late_max_ms"] for r in res), 2),
        "min_received_pct": round(100 * min(r["received"] for r in res) / expected, 1) if mode != "sleep" else None,
    }


def read_exactly_lines(fd: int, n: int, timeout_s: float) -> list[str]:
    buf, end = b"", time.time() + timeout_s
    while (got := buf.count(b"\n")) < n:
        if not select.select([fd], [], [], max(0.0, end - time.time()))[0]:
            raise TimeoutError(f"{got} of {n} results")
        chunk = os.read(fd, 65536)
        if not chunk:
            raise EOFError(f"{got} of {n} results")
        buf += chunk
    return buf.decode().splitlines()


def free_base(n: int) -> int:
    """A port p such that p .. p + n - 1 are free now (the peers' listening ports)."""
    import socket

    for base in range(21000, 60000 - n, 97):
        socks = []
        try:
            for k in range(n):
                sock = socket.socket()
                socks.append(sock)
                sock.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for sock in socks:
                sock.close()
    raise RuntimeError("no free range of ports")


def start_helpers(endpoint: str, recorder: bool, workdir: str) -> dict[str, subprocess.Popen]:
    env = {**os.environ, "PYTHONPATH": REPO}
    env.pop("ZENOH_RUNTIME", None)  # the router and the recorder keep Zenoh's default runtime, as in the fleet
    procs = {"router": subprocess.Popen([sys.executable, "-m", "sim.cli", "router", "--listen", endpoint], cwd=REPO,
                                        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)}
    if recorder:
        time.sleep(1.0)
        procs["recorder"] = subprocess.Popen(
            [sys.executable, "-m", "sim.cli", "record", "--fleet", FLEET, "--connect", endpoint,
             "--out", os.path.join(workdir, "floor.mcap")], cwd=REPO, env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    return procs


def row(r: dict) -> str:
    th = " ".join(f"{k} {v:.0f}" for k, v in r["cpu_us_per_tick_by_thread"].items())
    helpers = " ".join(f"{k[:-4]} {r[k]:.1f}%" for k in ("router_pct", "recorder_pct") if k in r)
    rx = f" rx>={r['min_received_pct']}%" if r["min_received_pct"] is not None else ""
    return (f"{r['mode']:>7} N={r['n']:<4} {r['cpu_us_per_tick']:6.1f} us/tick ({th}); agents {r['agents_pct']:.1f}% "
            f"{helpers} others {r['others_pct']:.1f}% | miss worst {r['worst_miss_pct']}% fleet {r['fleet_miss_pct']}% "
            f"late p50 {r['late_p50_ms']} p99 {r['worst_late_p99_ms']} max {r['worst_late_max_ms']} ms{rx}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="32,64,128")
    ap.add_argument("--modes", default="sleep,zenoh")
    ap.add_argument("--hz", type=float, default=50.0)
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds ticked before the CPU window")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of the CPU window")
    ap.add_argument("--stagger", action="store_true", help="process i of N ticks (i/N) dt/2 after the epoch")
    ap.add_argument("--recorder", action="store_true", help="also run the fleet's recorder (zenoh modes)")
    args = ap.parse_args()
    modes = args.modes.split(",")
    if set(modes) - set(MODES):
        ap.error(f"--modes: one of {', '.join(MODES)}")
    os.environ["ZENOH_RUNTIME"] = os.environ.get("ZENOH_RUNTIME", AGENT_ZENOH_RUNTIME)  # read by the children
    runs = []
    with tempfile.TemporaryDirectory() as workdir:
        for mode in modes:
            for n in (int(x) for x in args.sizes.split(",")):
                endpoint = f"tcp/127.0.0.1:{free_port() if mode != 'peer' else free_base(n)}"
                procs = start_helpers(endpoint, args.recorder, workdir) if mode not in ("sleep", "peer") else {}
                try:
                    r = run_one(n, mode, endpoint, args, {k: p.pid for k, p in procs.items()})
                finally:
                    for p in procs.values():
                        p.terminate()
                        p.wait(10)
                print(row(r), flush=True)
                runs.append(r)
    print(json.dumps({"hz": args.hz, "duration_s": args.duration, "runs": runs}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
