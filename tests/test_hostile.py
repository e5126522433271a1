"""A hostile client floods one robot's s key for a whole real fleet run.

`pathsync up` runs the paper's fleet (real router, recorder and four agent
processes on loopback).  The test is an outside Zenoh client on the router: from
the moment r2's first genuine s message appears until shortly before the end, it
publishes on r2's key (`pathsync/paper/r2/s`) a round robin of garbage: random
bytes, every kind of malformed map, wrong types, NaN and ±inf, s = ±1e300,
forged far-future sequence numbers, stale replays of r2's own earlier messages
and 1 MiB payloads; and, now and then, garbage on r2's telemetry key, on the
events key and on the epoch key.  r2's neighbours in the ring are r1 and r3; r4 never
subscribes to r2's key.

What must hold: the fleet converges as it does without the attack, no process
dies, each neighbour's drop counters account for exactly what the attacker sent
(by reason), the recorder saw every one of them on the wire, and the drops reach
events.csv as rate-limited `messages_dropped` events.
"""

from __future__ import annotations

import csv
import math
import random
import threading
import time
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from agent.messages import SMessage
from agent.zconfig import zenoh_config
from fleetutil import pathsync, read_json
from sim.fleet.supervisor import free_port
from sim.results.metrics import spread
from sim.results.recording import read_recording

PAPER = "scenarios/paper.toml"
NOMINAL = {"r1": 1.0, "r2": 2.0, "r3": 3.0, "r4": 4.0}
TIME_SCALE = 5
RATE_HZ = 400.0  # hostile messages per wall second
STOP_BEFORE_END_S = 4.0  # simulated: the last hostile messages must still reach a running control loop
MIB = 1 << 20


def pack(obj) -> bytes:
    return msgpack.packb(obj)


class Attacker:
    """Publishes a round robin of hostile payloads on r2's s key; counts what it sent by the drop
    reason each must cause at a neighbour (a value known from the payload, not from the code under
    test)."""

    def __init__(self, session: zenoh.Session, seed: int = 7) -> None:
        self.rng = random.Random(seed)
        # BLOCK: every hostile message must reach the router, so that the counts can be compared
        self.pub = session.declare_publisher("pathsync/paper/r2/s", congestion_control=zenoh.CongestionControl.BLOCK)
        self.genuine: list[SMessage] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber("pathsync/paper/r2/s", self._on_genuine)
        self.sent: Counter = Counter()  # expected drop reason -> messages
        self.sent_wire: Counter = Counter()  # what the recorder's stateless decoder must call them
        self.sent_kinds: Counter = Counter()
        self.mine: set[bytes] = set()
        # and garbage on the keys only the recorder and the launcher read: no robot may care
        self.side = {k: session.declare_publisher(f"pathsync/paper/{k}",
                                                  congestion_control=zenoh.CongestionControl.BLOCK)
                     for k in ("r2/telemetry", "events", "epoch")}
        self.side_sent: Counter = Counter()

    def _on_genuine(self, sample: zenoh.Sample) -> None:
        b = sample.payload.to_bytes()
        if b in self.mine or len(b) > 128:
            return
        try:
            m = msgpack.unpackb(b)
            msg = SMessage(m["id"], m["seq"], m["s"], m["t"])
        except Exception:
            return
        if isinstance(msg.seq, int) and msg.seq < 10**9 and isinstance(msg.s, float) and abs(msg.s) < 1e6:
            with self.lock:
                self.genuine.append(msg)

    def latest(self) -> SMessage | None:
        with self.lock:
            return self.genuine[-1] if self.genuine else None

    def payloads(self):
        """(kind, expected reason at a neighbour, reason at the recorder or None if it decodes)."""
        r = self.rng
        while True:
            last = self.latest()
            assert last is not None
            yield "random_bytes", b"\xc1" + r.randbytes(r.randrange(0, 100)), "not_msgpack", "not_msgpack"
            yield "not_a_map", pack(r.choice([[1, 2, 3], 3.5, "r2", None, True])), "not_map", "not_map"
            yield "missing_field", pack({"id": "r2", "seq": last.seq, "s": last.s}), "missing_field", "missing_field"
            yield "extra_field", pack({"id": "r2", "seq": last.seq, "s": last.s, "t": last.t, "v": 1}), \
                "extra_field", "extra_field"
            bad = r.choice([{"seq": str(last.seq)}, {"seq": float(last.seq)}, {"seq": True}, {"s": "1.0"},
                            {"t": None}, {"id": 2}, {"s": [1.0]}])
            yield "wrong_type", pack({"id": "r2", "seq": last.seq + 1, "s": last.s, "t": last.t, **bad}), \
                "wrong_type", "wrong_type"
            field, value = r.choice([("s", math.nan), ("s", math.inf), ("s", -math.inf), ("t", math.nan),
                                     ("t", math.inf)])
            yield "non_finite", pack({"id": "r2", "seq": last.seq + 1, "s": last.s, "t": last.t, field: value}), \
                "non_finite", "non_finite"
            yield "impostor", pack({"id": "r1", "seq": last.seq + 1, "s": last.s, "t": last.t}), \
                "sender_mismatch", "sender_mismatch"
            # a huge s 0.4 s ahead of the last genuine message seen here (a sequence number a neighbour
            # has not reached yet, but not so far ahead as to be `future`): a jump.  If this thread
            # lagged more than 0.4 s of simulated time behind the fleet it would be a replay.
            yield "1e300", SMessage("r2", last.seq + 40, r.choice([1e300, -1e300]), last.t).encode(), \
                "jump|replay", None
            yield "far_future", SMessage("r2", r.choice([10**9, 2**62]), last.s, last.t).encode(), "future", None
            with self.lock:
                old = self.genuine[r.randrange(0, max(1, len(self.genuine) - 50))]
            yield "stale_replay", old.encode(), "replay", None
            if self.sent_kinds["mib"] < self.sent_kinds["random_bytes"] // 20:
                yield "mib", r.randbytes(MIB), "oversized", "oversized"
            if self.sent_kinds["random_bytes"] % 10 == 0:
                self.side_garbage()

    def side_garbage(self) -> None:
        """Undecodable telemetry and events (the recorder drops them as such), and epoch
        announcements that no robot may take: the robots have their epoch already."""
        r = self.rng
        for key in ("r2/telemetry", "events"):
            self.side[key].put(r.choice([b"\xc1" + r.randbytes(20), pack([1, 2]), pack("x"),
                                         b"\x80" * 70_000, r.randbytes(MIB)]))
            self.side_sent[key] += 1
        self.side["epoch"].put(r.choice([pack({"epoch": 1e300}), pack({"epoch": "now"}), b"\xc1", pack([0])]))
        self.side_sent["epoch"] += 1

    def run(self, stop_at_t: float, deadline_wall: float) -> None:
        period = 1.0 / RATE_HZ
        while self.latest() is None:
            if time.monotonic() > deadline_wall:
                raise TimeoutError("r2 never published")
            time.sleep(0.01)
        gen = self.payloads()
        nxt = time.monotonic()
        while self.latest().t < stop_at_t and time.monotonic() < deadline_wall:
            kind, payload, reason, wire = next(gen)
            if len(payload) <= 128:
                self.mine.add(payload)
            self.pub.put(payload)
            self.sent[reason] += 1
            self.sent_kinds[kind] += 1
            if wire is not None:
                self.sent_wire[wire] += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))


def open_client(ep: str, timeout_s: float = 30.0) -> zenoh.Session:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(zenoh_config("client", connect=[ep]))
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def test_fleet_converges_and_accounts_for_a_hostile_flood_on_r2s_key(procs, tmp_path):
    out = tmp_path / "hostile"
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    launcher = procs.start(pathsync("up", PAPER, "--out", str(out), "--time-scale", str(TIME_SCALE),
                                    "--port", str(port)))
    with open_client(ep) as session:
        attacker = Attacker(session)
        attacker.run(stop_at_t=60.0 - STOP_BEFORE_END_S, deadline_wall=time.monotonic() + 120)
        output, _ = launcher.communicate(timeout=120)
    text = output.decode(errors="replace")
    assert launcher.returncode == 0, text
    sent = attacker.sent
    print("hostile messages sent:", dict(attacker.sent_kinds), "expected drops:", dict(sent))
    assert sum(sent.values()) > 4000 and attacker.sent_kinds["mib"] >= 15

    # no process died: every agent ran its whole duration and exited cleanly
    meta = read_json(out / "meta.json")
    assert {p["name"]: p["returncode"] for p in meta["processes"] if p["role"] == "agent"} == \
        {"r1": 0, "r2": 0, "r3": 0, "r4": 0}
    assert all(p["returncode"] in (0, -15) for p in meta["processes"]), meta["processes"]

    # the fleet converged as without the attack
    rec = read_recording(out / "recording.mcap")
    assert not rec.truncated
    ts = rec.timeseries(("r1", "r2", "r3", "r4"))
    k = int(np.argmin(np.abs(ts.t - 60.0)))
    assert abs(ts.t[k] - 60.0) < 1e-6
    speeds = dict(zip(ts.robots, ts["v"][k]))
    print("speeds at 60 s:", speeds, "spread:", spread(ts)[k])
    for r, v in NOMINAL.items():
        assert abs(speeds[r] - v) < 0.02, (r, speeds[r])
    assert spread(ts)[k] < 1e-2
    # and no hostile value reached a controller: vd never left its bounds on any robot
    metrics = read_json(out / "metrics.json")
    assert metrics["vd_out_of_range_count"] == 0

    # each neighbour of r2 dropped exactly what was sent, by reason; the others dropped nothing
    robots = metrics["robots"]
    for r in ("r1", "r3"):
        drops = Counter(robots[r]["drops"])
        print(r, "drops:", dict(drops))
        either = drops.pop("jump", 0) + drops.pop("replay", 0)
        assert either == sent["jump|replay"] + sent["replay"], (r, either)
        assert robots[r]["drops"]["jump"] >= 0.9 * sent["jump|replay"], r
        assert dict(drops) == {k: v for k, v in sent.items() if k not in ("jump|replay", "replay")}, r
        assert robots[r]["rx"]["r2"] > 2500  # r2's genuine messages kept arriving
    for r in ("r2", "r4"):
        assert robots[r]["drops"] == {}, (r, robots[r]["drops"])

    # the recorder saw every hostile message on the wire, and classified the stateless ones alike;
    # the garbage telemetry and events it kept out of the recording, as undecodable
    print("side garbage:", dict(attacker.side_sent))
    assert attacker.side_sent["events"] >= 40
    assert dict(rec.dropped) == {**attacker.sent_wire,
                                 "undecodable": attacker.side_sent["r2/telemetry"] + attacker.side_sent["events"]}

    # drops reached events.csv, at most one event per robot per simulated second
    with open(out / "events.csv") as fh:
        rows = [row for row in csv.DictReader(fh) if row["kind"] == "messages_dropped"]
    by_robot = Counter(row["robot"] for row in rows)
    assert set(by_robot) == {"r1", "r3"}
    assert all(50 <= k <= 61 for k in by_robot.values()), by_robot
    assert all(row["detail"].startswith("r2: ") for row in rows)
    for r in ("r1", "r3"):
        reported = Counter()
        for row in rows:
            if row["robot"] == r:
                for part in row["detail"].removeprefix("r2: ").split():
                    reason, k = part.split("=")
                    reported[reason] += int(k)
        # what was reported by the end (the last second's drops wait for a next report)
        assert sum(reported.values()) <= sum(robots[r]["drops"].values())
        assert sum(reported.values()) >= sum(robots[r]["drops"].values()) - RATE_HZ * 1.5 / TIME_SCALE
