"""Event-triggered sending on the wire: a real `pathsync up` fleet of the paper in event mode (30 s
at time scale 5, failure detection on), its s
messages counted by an outside Zenoh subscriber, against the RobotNode netsim of the same scenario."""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from agent.zconfig import zenoh_config
from fleetutil import pathsync, read_json
from sim.results.metrics import spread
from sim.results.recording import read_recording
from sim.results.timeseries import Timeseries
from sim.runs import run_netsim
from sim.scenario import load_scenario
from sim.fleet.supervisor import free_port

REPO = Path(__file__).resolve().parents[1]
EVENT = REPO / "scenarios" / "comm" / "event.toml"
TIME_SCALE = "5"
DURATION_S = 30.0  # past the settling time to 1e-2 (27.6 s), 6 s of wall time


def open_session(ep: str, timeout_s: float = 30.0) -> zenoh.Session:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(zenoh_config("client", connect=[ep]))
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def event_with_detection(tmp_path: Path) -> Path:
    """scenarios/comm/event.toml with failure detection on (0.5 s staleness timeout, liveliness), no fault."""
    text = EVENT.read_text().replace('topology = "../topologies/ring4.toml"',
                                     f'topology = "{REPO / "scenarios" / "topologies" / "ring4.toml"}"')
    p = tmp_path / "event.toml"
    p.write_text(text + "\n[faults.agent]\ndetect_failures = true\nstale_timeout_s = 0.5\n")
    return p


def test_event_fleet_sends_on_the_wire_what_the_netsim_sends(procs, tmp_path):
    scenario = event_with_detection(tmp_path)
    sc = load_scenario(scenario)
    assert sc.faults is not None and sc.faults.agent.detect_failures and not sc.faults.has_link_faults
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "fleet"
    p = procs.start(pathsync("up", str(scenario), "--out", str(out), "--time-scale", TIME_SCALE, "--port", str(port),
                                "--duration", str(DURATION_S)))
    seqs: dict[str, set[int]] = defaultdict(set)
    lock = threading.Lock()

    def on_s(sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        with lock:
            seqs[m["id"]].add(m["seq"])

    with open_session(ep) as session:
        session.declare_subscriber(f"pathsync/{sc.fleet}/*/s", on_s)
        output, _ = p.communicate(timeout=240)
    assert p.returncode == 0, output.decode(errors="replace")
    _, net = run_netsim(sc, tmp_path / "netsim", duration_s=DURATION_S)
    on_wire = {r: len(seqs[r]) for r in sc.robot_ids}
    # the subscriber was there from the first message on: every robot's first send (seq 1) was seen
    assert all(min(seqs[r]) == 1 for r in sc.robot_ids), {r: min(seqs[r]) for r in sc.robot_ids}
    sent = net["comm"]["messages_sent"]
    print(f"s messages on the wire {on_wire}, netsim {sent}")
    total_wire, total_net = sum(on_wire.values()), sum(sent.values())
    assert abs(total_wire - total_net) <= 0.05 * total_net, (on_wire, sent)
    for r in sc.robot_ids:
        assert abs(on_wire[r] - sent[r]) <= 0.05 * sent[r], (r, on_wire, sent)
    assert total_net <= 0.1 * 4 * (round(DURATION_S / 0.01) + 1)  # at least 90 % fewer than periodic 100 Hz
    fleet = read_json(out / "metrics.json")
    # the 0.25 s heartbeat kept every neighbour in every row, on the real wire too
    # (a robot that ends its run a little after a neighbour may see its liveliness go: "not alive")
    stale = [line for line in (out / "events.csv").read_text().splitlines()
             if "neighbour_dropped" in line and "silent" in line]
    assert stale == [] and "neighbour_dropped" not in net["events"]
    assert fleet["comm"]["mode"] == "event"
    # what the robots counted (by their last telemetry, up to 0.1 s before the end) is what the outside
    # subscriber saw: at most two more on the wire (sent in that last 0.1 s), and a few fewer at most,
    # as s is put with congestion control DROP and a loaded machine's router drops some on the way to
    # a slow subscriber (measured: one message of three robots on a quiet machine; 5 of r2's 168 with
    # the suite's numeric lane beside the fleet)
    for r in sc.robot_ids:
        counted = fleet["comm"]["messages_sent"][r]
        assert -max(2, 0.04 * counted) <= on_wire[r] - counted <= 2, (r, fleet["comm"], on_wire)
        iv = fleet["comm"]["send_intervals"][r]
        assert 0.02 <= iv["send_interval_mean_s"] <= 0.25 and iv["send_interval_p99_s"] == 0.25, (r, iv)
    # the fleet converges like the netsim: settling time to 1e-2 within 10 %, final speeds, the gammas
    t_fleet, t_net = fleet["settling_time_s"]["0.01"], net["settling_time_s"]["0.01"]
    assert t_fleet is not None and abs(t_fleet - t_net) <= 0.1 * t_net, (t_fleet, t_net)
    assert fleet["final_spread"] < 1e-2 and net["final_spread"] < 1e-2
    for r in sc.robot_ids:
        assert abs(fleet["final_speed_mps"][r] - net["final_speed_mps"][r]) < 0.02
    rec = read_recording(out / "recording.mcap")
    ts = rec.timeseries(sc.robot_ids)
    assert spread(ts)[-1] < 1e-2
    # gamma of every robot, at every record from 1 s on, within 0.03 rad of the netsim's (the first
    # second is the path-following transient, where a few ms of wire latency move it most)
    net_ts = Timeseries.read_csv(tmp_path / "netsim" / "timeseries.csv")
    common, ka, kb = np.intersect1d(np.round(ts.t, 6), np.round(net_ts.t, 6), return_indices=True)
    assert common.size >= 10 * DURATION_S - 10 and common[-1] >= DURATION_S
    dg = np.abs(ts["gamma"][ka] - net_ts["gamma"][kb])[common >= 1.0]
    print(f"settling 1e-2: fleet {t_fleet} s, netsim {t_net} s; final spread fleet {fleet['final_spread']:.3g}, "
          f"netsim {net['final_spread']:.3g}; max |gamma_fleet - gamma_netsim| after 1 s {np.nanmax(dg):.3g}")
    # (under 0.01 on a quiet machine; 0.024 once with other work on both cores: a few late ticks early on
    # shift the fleet's common gamma by about 0.012 for good, every robot alike)
    assert np.nanmax(dg) < 0.03, float(np.nanmax(dg))
