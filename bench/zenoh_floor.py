"""The floor under bench/latency.py: one Zenoh put to one subscriber, nothing else running.

    python bench/zenoh_floor.py [--messages 400] [--period-s 0.02]

Two sessions of this process, on loopback, publish a 40-byte payload (express) every
--period-s and time it from just before the put to the subscriber's callback (wall clock):
through a `pathsync router` (client mode, two hops, as the fleet's default), and peer to peer
(one hop, as `--mode peer`).  What a fleet's s messages take cannot be less than this; the
rest is the fleet's own CPU contention.  Prints p50, p99, max of each, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from agent.zconfig import zenoh_config  # noqa: E402
from sim.fleet.supervisor import free_port  # noqa: E402


def measure(sub_conf, pub_conf, messages: int, period_s: float) -> list[float]:
    import zenoh

    lat_ms: list[float] = []

    def on_sample(sample: zenoh.Sample) -> None:
        t = time.time_ns()
        lat_ms.append((t - int.from_bytes(sample.payload.to_bytes()[:8], "little")) / 1e6)

    with zenoh.open(sub_conf) as sub_session, zenoh.open(pub_conf) as pub_session:
        sub = sub_session.declare_subscriber("floor/x", on_sample)
        pub = pub_session.declare_publisher("floor/x", express=True)
        time.sleep(0.5)
        for _ in range(messages):
            pub.put(time.time_ns().to_bytes(8, "little") + b"x" * 32)
            time.sleep(period_s)
        time.sleep(0.3)
        sub.undeclare()
    return sorted(lat_ms)


def stats(lat_ms: list[float]) -> dict[str, float]:
    if not lat_ms:
        return {"n": 0}
    return {"n": len(lat_ms), "p50_ms": round(lat_ms[len(lat_ms) // 2], 4),
            "p99_ms": round(lat_ms[min(len(lat_ms) - 1, int(len(lat_ms) * 0.99))], 4), "max_ms": round(lat_ms[-1], 4)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=400)
    ap.add_argument("--period-s", type=float, default=0.02)
    args = ap.parse_args()
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-m", "sim.cli", "router", "--listen", ep], cwd=REPO,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.5)
        client = stats(measure(zenoh_config("client", connect=[ep]), zenoh_config("client", connect=[ep]),
                               args.messages, args.period_s))
    finally:
        router.terminate()
        router.wait(10)
    peer_ep = f"tcp/127.0.0.1:{free_port()}"
    peer = stats(measure(zenoh_config("peer", listen=[peer_ep]), zenoh_config("peer", connect=[peer_ep]),
                         args.messages, args.period_s))
    for name, s in (("via router", client), ("peer to peer", peer)):
        print(f"{name:>13}: n = {s['n']}, p50 {s.get('p50_ms')} ms, p99 {s.get('p99_ms')} ms, max {s.get('max_ms')} ms")
    print(json.dumps({"period_s": args.period_s, "client_via_router": client, "peer": peer}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
