"""What crosses the wire between robots, checked from outside with a real Zenoh session.

A real router and one real agent process (r1 of a path graph r1 - r2 - r3) run on
loopback.  The test itself plays the other robots: it declares r2's liveliness
token, publishes s messages on r2's key, and publishes telemetry and
non-neighbour s messages that no controller may read.
"""

from __future__ import annotations

import queue
import time
from pathlib import Path

import msgpack
import pytest
import tomli_w
import zenoh

from agent.messages import SMessage
from agent.zconfig import zenoh_config
from fleetutil import pathsync
from sim.fleet.supervisor import free_port


def scenario(tmp_path: Path) -> Path:
    data = {
        "name": "wire", "fleet": "wire", "seed": 0, "duration_s": 60.0, "dt_s": 0.01, "record_rate_hz": 10.0,
        "topology": {"robots": ["r1", "r2", "r3"], "edges": [["r1", "r2"], ["r2", "r3"]]},
        "speed": {"vmin_mps": 0.2, "vmax_mps": 3.0, "va_hat": 1.5, "vb_hat": 0.5},
        "gains": {"k0": 1.0, "epsilon": 2.0, "k1": 2.0, "k2": 2.0, "k3": 2.0, "k4": 2.0},
        "robot_defaults": {"lambda": 1.0, "initial": {"s0": 0.0, "x1": 0.0, "y1": 0.0, "psi1_rad": 0.0, "v_mps": 1.5}},
        "robots": {r: {"path": {"kind": "line", "point": [0.0, 4.0 * i], "heading_rad": 0.0}}
                   for i, r in enumerate(["r1", "r2", "r3"])},
    }
    p = tmp_path / "wire.toml"
    p.write_text(tomli_w.dumps(data))
    return p


def test_agent_publishes_only_s_and_hears_only_its_neighbours_s(procs, tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs.start(pathsync("router", "--listen", ep))
    sc_file = scenario(tmp_path)
    got_s: queue.Queue = queue.Queue()
    got_tel: queue.Queue = queue.Queue()
    deadline = time.monotonic() + 15
    while True:
        try:
            session = zenoh.open(zenoh_config("client", connect=[ep]))
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    with session:
        everything: queue.Queue = queue.Queue()
        session.declare_subscriber("pathsync/wire/r1/s", lambda s: got_s.put(s.payload.to_bytes()))
        session.declare_subscriber("pathsync/wire/r1/telemetry", lambda s: got_tel.put(s.payload.to_bytes()))
        session.declare_subscriber("pathsync/wire/**", lambda s: everything.put(str(s.key_expr)))
        token = session.liveliness().declare_token("pathsync/wire/alive/r2")
        agent = procs.start(pathsync("agent", str(sc_file), "--robot", "r1", "--connect", ep, "--epoch", "now",
                                     "--duration", "60"))
        # r1's s messages: exactly {id, seq, s, t}, id r1, seq strictly increasing
        first = msgpack.unpackb(got_s.get(timeout=30), raw=False)
        assert set(first) == {"id", "seq", "s", "t"}
        assert first["id"] == "r1"
        seqs = [first["seq"]] + [msgpack.unpackb(got_s.get(timeout=5), raw=False)["seq"] for _ in range(20)]
        assert all(b > a for a, b in zip(seqs, seqs[1:]))

        pub_r2 = session.declare_publisher("pathsync/wire/r2/s")
        tel_r2 = session.declare_publisher("pathsync/wire/r2/telemetry")
        pub_r3 = session.declare_publisher("pathsync/wire/r3/s")
        t0, seen = first["t"], time.monotonic()
        sent_valid, seq = 0, 0
        for k in range(50):
            t = t0 + time.monotonic() - seen  # r1's time (time scale 1): a stamp it finds plausible
            seq = max(seq + 1, round(t / 0.01))
            # a valid neighbour value, a non-neighbour's s, and telemetry claiming a wild state
            pub_r2.put(SMessage("r2", seq, 1.5 * t, t).encode())
            sent_valid += 1
            pub_r3.put(SMessage("r3", seq, 1.5 * t, t).encode())
            tel_r2.put(msgpack.packb({"id": "r2", "t": t, "s": 1e6, "gamma": 1e6, "v": 99.0}))
            time.sleep(0.02)
        time.sleep(1.0)
        while not got_tel.empty():
            last = msgpack.unpackb(got_tel.get(), raw=False)
        assert last["rx"] == {"r2": sent_valid}  # every valid s from r2, nothing else
        assert last["drops"] == {}  # r3 and telemetry never even reached r1's receive path
        assert last["degree"] == 1
        # r1 follows r2's s: its desired speed stays inside the vd range, not pulled by the 1e6 telemetry
        assert 1.0 <= last["vd"] <= 2.0
        # nothing but s, telemetry, events and liveliness came from the agent
        keys = set()
        while not everything.empty():
            keys.add(everything.get())
        assert {k for k in keys if "/r1/" in k} == {"pathsync/wire/r1/s", "pathsync/wire/r1/telemetry"}
        token.undeclare()
        agent.terminate()
        assert agent.wait(timeout=15) == 0
