"""Four TurtleBot 4-sized robots behind zenoh-bridge-ros2dds' wire (scenarios/plants/turtlebot4.toml),
run as real robots would be: `start_standin = false`, and each robot (a stand-in that speaks the
bridge's plain keys, commanded with TwistStamped, its odom frame starting where it stands) started
apart from the fleet and connected to the router's `--router-listen` endpoint, where a bridge on a
TurtleBot 4 would connect.  Real processes, a real router, loopback only.

An outside client on the router sees what crosses (plain keys, CDR, no attachment; odom in each
robot's own frame) and sends malformed odom on r2's key; r2's process drops and counts each, and the
fleet converges and agrees with `pathsync sim` of the same scenario (the stand-ins' plant, no wire).
The bridge itself is not run here (no ROS install): the stand-ins take its place on its wire.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import zenoh

from agent import ros2msgs
from agent.ros2plant import OdomAnchor, odom_state
from fleetutil import pathsync, read_json
from sim.engine.plantsim import simulate_plants
from sim.fleet.supervisor import free_port
from sim.results.metrics import spread
from sim.results.recording import read_recording
from sim.scenario import load_scenario
from test_fleet_ros2 import ds_dt, open_client

REPO = Path(__file__).resolve().parent.parent
SCENARIO = "scenarios/plants/turtlebot4.toml"
NOMINAL = {"r1": 0.05, "r2": 0.10, "r3": 0.15, "r4": 0.20}
DURATION_S = 90.0


class Wire:
    """What crosses r1's bridge keys, as an outside client on the router sees it."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.samples: list[tuple[str, bytes, bool]] = []  # (key, payload, had an attachment)
        self.commanded = threading.Event()
        self._subs = [session.declare_subscriber(k, self._on) for k in ("r1/cmd_vel", "r1/odom")]

    def _on(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append((str(s.key_expr), s.payload.to_bytes(), s.attachment is not None))
        if str(s.key_expr) == "r1/cmd_vel":
            self.commanded.set()

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def attack(session: zenoh.Session, duration_s: float, rate_hz: float) -> Counter[str]:
    """Malformed samples on r2's odom key: the reasons r2's process must count them under."""
    pub = session.declare_publisher("r2/odom", congestion_control=zenoh.CongestionControl.BLOCK)
    twist = ros2msgs.encode(ros2msgs.twist(0.1, 0.0), ros2msgs.TWIST)  # a Twist where an Odometry goes
    cut = ros2msgs.encode(ros2msgs.odometry(1, 50.0, 50.0, 0.0, 0.0, 0.0, "odom", "base_link"),
                          ros2msgs.ODOMETRY)[:-40]
    sent: Counter[str] = Counter()
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        for payload in (twist, cut, b"\x07\x07\x07"):
            pub.put(payload)
            sent["cdr"] += 1
        pub.put(bytes(70_000))
        sent["oversized"] += 1
        time.sleep(1.0 / rate_hz)
    pub.undeclare()
    return sent


def wait_listening(port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            assert time.monotonic() < deadline, f"nothing listens on {port}"
            time.sleep(0.05)


@pytest.mark.campaign
def test_turtlebot4_fleet_on_the_bridge_wire_converges_and_drops_malformed_odom(procs, tmp_path: Path) -> None:
    out = tmp_path / "tb4"
    scenario = tmp_path / "turtlebot4.toml"
    text = (REPO / SCENARIO).read_text()
    assert "start_standin = true" in text
    scenario.write_text(text.replace("start_standin = true", "start_standin = false").replace(
        '"../topologies/ring4.toml"', repr(str(REPO / "scenarios/topologies/ring4.toml")).replace("'", '"')))
    port, outside = free_port(), free_port()
    p = procs.start(pathsync("up", str(scenario), "--out", str(out), "--time-scale", "5", "--port", str(port),
                             "--router-listen", f"tcp/127.0.0.1:{outside}"))
    wait_listening(outside, 60.0)
    robots = [procs.start(pathsync("ros2-robot", r, "--scenario", str(scenario), "--time-scale", "5",
                                   "--connect", f"tcp/127.0.0.1:{outside}", "--duration", repr(DURATION_S + 1.0)))
              for r in NOMINAL]
    with open_client(f"tcp/127.0.0.1:{outside}") as session:
        wire = Wire(session)
        assert wire.commanded.wait(120.0), "r1's controller never commanded its robot"
        sent = attack(session, duration_s=8.0, rate_hz=10.0)  # about t = 0 to 40 s of the run
        output, _ = p.communicate(timeout=180)
        wire.close()
    assert p.returncode == 0, output.decode(errors="replace")
    meta = read_json(out / "meta.json")
    assert all(c["returncode"] in (0, -15) for c in meta["processes"]), meta["processes"]
    assert not [c for c in meta["processes"] if c["role"] == "ros2-robot"]  # the robots were not the fleet's
    for robot in robots:  # each robot ran its course and stopped by itself
        log, _ = robot.communicate(timeout=60)
        assert robot.returncode == 0 and b"stopped after" in log, log

    # what crossed: plain keys, CDR without attachment, TwistStamped in base_link, odom in r1's own frame
    with wire.lock:
        samples = list(wire.samples)
    cmds = [ros2msgs.decode(b, ros2msgs.TWIST_STAMPED) for k, b, _ in samples if k == "r1/cmd_vel"]
    odoms = [odom_state(ros2msgs.decode(b, ros2msgs.ODOMETRY)) for k, b, _ in samples if k == "r1/odom"]
    assert not any(att for _, _, att in samples)
    assert len(cmds) > 1500 and {c.header.frame_id for c in cmds} == {"base_link"}
    assert len(odoms) > 1500
    sc = load_scenario(scenario)
    start = tuple(float(x) for x in sc.robot_config("r1").initial_state[:3])
    anchor = OdomAnchor(*start)  # odom (0, 0, 0) is where r1 stood
    late = [anchor.apply(o) for o in odoms[len(odoms) // 2:]]
    on_circle = [abs(math.hypot(x, y - 0.5) - 0.5) for x, y, *_ in late]
    assert max(on_circle) < 0.01, max(on_circle)  # through the anchor, on r1's path (radius 0.5 about (0, 0.5))
    raw = [abs(math.hypot(x, y - 0.5) - 0.5) for x, y, *_ in odoms[len(odoms) // 2:]]
    assert max(raw) > 0.1  # ... and not without it: odom's frame is the robot's, not the scenario's

    # the fleet converges, as `pathsync sim` does
    ts = read_recording(out / "recording.mcap").timeseries(tuple(NOMINAL))
    fleet_v = ds_dt(ts, DURATION_S)
    sim = simulate_plants(sc).timeseries
    sim_v = ds_dt(sim, DURATION_S)
    last = (ts.t > DURATION_S - 1.0 - 1e-9) & (ts.t < DURATION_S + 1e-9)
    final_spread = float(np.median(spread(ts)[last]))
    print(f"fleet: spread {final_spread:.3g}, ds/dt {fleet_v}; sim: ds/dt {sim_v}; sent {dict(sent)}")
    assert final_spread < 1e-2
    for r, v in fleet_v.items():
        assert abs(v - NOMINAL[r]) < 0.02 * NOMINAL[r], (r, v)
        assert abs(v - sim_v[r]) < 0.02 * NOMINAL[r], (r, v, sim_v[r])

    # every malformed sample dropped under its reason by r2's process; nothing else dropped anywhere
    m = read_json(out / "metrics.json")
    assert m["realtime"]["held"], m["realtime"]["reasons"]
    assert m["plants"]["r2"]["ros2"]["odom_dropped"] == dict(sent)
    assert sum(sent.values()) >= 4 * 60
    for r in NOMINAL:
        ros2 = m["plants"][r]["ros2"]
        assert (ros2["wire"], ros2["cmd_vel_key"], ros2["odom_key"]) == ("bridge", f"{r}/cmd_vel", f"{r}/odom")
        assert ros2["stale_events"] == 0 and ros2["odom_received"] > 1700, ros2
        if r != "r2":
            assert ros2["odom_dropped"] == {}, (r, ros2)


@pytest.mark.campaign
def test_a_robot_silent_for_a_second_is_a_stale_odom_that_comes_back_and_the_fleet_resynchronises(
        procs, tmp_path: Path) -> None:
    """A TurtleBot 4 whose Wi-Fi drops: r2's stand-in stopped (SIGSTOP) for 1.2 s of wall time (6 s of
    the run at x 5), then continued.  r2's process says its odom went stale and came back; the verdict
    names the spell and both times; r1 and r3 drop r2 and take it back; the whole fleet re-synchronises."""
    import csv
    import os
    import signal

    from test_fleet_ros2 import standin_pid

    out = tmp_path / "dropout"
    port = free_port()
    p = procs.start(pathsync("up", SCENARIO, "--out", str(out), "--time-scale", "5", "--port", str(port)))
    with open_client(f"tcp/127.0.0.1:{port}") as session:
        wire = Wire(session)
        assert wire.commanded.wait(120.0), "r1's controller never commanded its robot"
        wire.close()
        victim = standin_pid(p.pid, "r2")
        time.sleep(4.0)  # about t = 20 s
        os.kill(victim, signal.SIGSTOP)
        time.sleep(1.2)
        os.kill(victim, signal.SIGCONT)
        output, _ = p.communicate(timeout=180)
    assert p.returncode == 3, output.decode(errors="replace")  # the run did not go as its schedule said
    with open(out / "events.csv") as fh:
        events = list(csv.DictReader(fh))
    stale = [(float(e["t"]), e["robot"]) for e in events if e["kind"] == "odom_stale"]
    resumed = [(float(e["t"]), e["robot"]) for e in events if e["kind"] == "odom_resumed"]
    assert [r for _, r in stale] == ["r2"] and [r for _, r in resumed] == ["r2"], (stale, resumed)
    t_stale, t_back = stale[0][0], resumed[0][0]
    assert 10.0 < t_stale < 40.0 and 3.0 < t_back - t_stale < 9.0, (t_stale, t_back)
    dropped = {(e["robot"], e["detail"].split(":")[0]) for e in events if e["kind"] == "neighbour_dropped"}
    assert {("r1", "r2"), ("r3", "r2")} <= dropped, dropped

    m = read_json(out / "metrics.json")
    reasons = m["realtime"]["reasons"]
    assert m["realtime"]["causes"] == ["odom"], reasons
    assert any(r.startswith(f"r2's odom went stale at t = {t_stale:.2f} s") and f"came back at t = {t_back:.2f} s"
               in r for r in reasons), reasons
    assert m["odom_stale"] == [{"robot": "r2", "stale_t_s": pytest.approx(t_stale), "resumed_t_s":
                                pytest.approx(t_back), "detail": m["odom_stale"][0]["detail"]}]
    ts = read_recording(out / "recording.mcap").timeseries(tuple(NOMINAL))
    during = (ts.t > t_stale + 0.2) & (ts.t < t_back - 0.2)
    s2 = ts["s"][during, ts.robots.index("r2")]
    assert np.nanmax(s2) - np.nanmin(s2) < 1e-9  # r2's controller did not step on a frozen odom
    after = (ts.t > t_back + 2.0) & (ts.t < t_back + 3.0)
    last = (ts.t > DURATION_S - 1.0 - 1e-9) & (ts.t < DURATION_S + 1e-9)
    gap, final = float(np.median(spread(ts)[after])), float(np.median(spread(ts)[last]))
    print(f"stale {t_stale:.2f} s, back {t_back:.2f} s; spread {gap:.3g} after, {final:.3g} at the end; {reasons}")
    assert final < 1e-2 and final < 0.2 * gap  # r2 back in the formation, all four synchronised
    fleet_v = ds_dt(ts, DURATION_S)
    for r, v in fleet_v.items():
        assert abs(v - NOMINAL[r]) < 0.02 * NOMINAL[r], (r, v)
