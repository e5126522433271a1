"""A fleet across hosts: network namespaces, a router per host in a mesh, kernel faults (nftables).

The namespace tests need root and nft (CI runs as root and installs nftables if missing, as
docker/e2e.sh installs its engine); they are skipped with that reason otherwise.  The fleet tests
start real routers, agents and a recorder inside real namespaces: nothing is mocked.
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fleetutil import alive, pathsync, read_json
from sim.fleet import kernelfaults, netns
from sim.fleet.hosts import cross_host_links, round_robin
from sim.fleet.kernelfaults import NetFault, parse_net_faults, ruleset
from sim.fleet.netns import PREFIX, HostNet, list_namespaces, list_root_links
from sim.results.metrics import spread
from sim.results.recording import read_recording
from topology.fields import InputError

PAPER = "scenarios/paper.toml"
NOMINAL = {"r1": 1.0, "r2": 2.0, "r3": 3.0, "r4": 4.0}


def _ensure_nft() -> bool:
    """nft, installed from Debian if missing and root (as docker/e2e.sh installs its engine)."""
    if shutil.which("nft") is None and os.geteuid() == 0 and shutil.which("apt-get"):
        if subprocess.run(["apt-get", "install", "-y", "nftables"], capture_output=True).returncode != 0:
            subprocess.run(["apt-get", "update"], capture_output=True)
            subprocess.run(["apt-get", "install", "-y", "nftables"], capture_output=True)
    return shutil.which("nft") is not None


needs_root = pytest.mark.skipif(os.geteuid() != 0 or not _ensure_nft(),
                                reason="needs root and nft (network namespaces and nftables rules)")


def ours() -> tuple[list[str], list[str], str]:
    """What of pathsync's is left: namespaces, root links, and the root namespace's nft tables."""
    tables = subprocess.run(["nft", "list", "tables"], capture_output=True, text=True).stdout
    return ([n for n in list_namespaces() if n.startswith(PREFIX)],
            [l for l in list_root_links() if l.startswith(PREFIX)], tables if "pathsync" in tables else "")


# -- pure: parsing, rules, placement, per-link counts ---------------------------------------------
@pytest.mark.parametrize("entry, message", [
    ({"kind": "jam"}, r"faults\.net\[0\]\.kind: expected one of loss, partition, link_down, got 'jam'"),
    ({"kind": "loss", "p": 1.5}, r"faults\.net\[0\]\.p: must be a probability in \[0, 1\], got 1\.5"),
    ({"kind": "loss", "p": 0.3, "to": 3}, r"faults\.net\[0\]\.to: expected a host number 1\.\.2, got 3"),
    ({"kind": "partition", "groups": [1, 2]}, r"faults\.net\[0\]\.groups: expected two or more lists"),
    ({"kind": "link_down", "host": 2, "start_s": 5.0, "end_s": 1.0}, r"faults\.net\[0\]\.end_s: must be after"),
    ({"kind": "loss", "p": 0.3, "rate": 1}, r"faults\.net\[0\]\.rate"),
])
def test_bad_net_fault_is_one_line(entry, message):
    with pytest.raises(InputError, match=rf"^x\.toml: {message}") as err:
        parse_net_faults({"net": [entry]}, "x.toml", 2)
    assert "\n" not in str(err.value)


def test_rules_drop_per_direction_and_between_groups():
    loss = parse_net_faults({"net": [{"kind": "loss", "p": 0.3, "from": 1, "to": 2}]}, "x", 2)[0]
    assert loss.pairs == ((1, 2),)
    assert "ip daddr 10.77.0.2 numgen random mod 10000 < 3000 drop" in ruleset(1, [loss])
    assert "drop" not in ruleset(2, [loss])  # the other direction is untouched
    part = parse_net_faults({"net": [{"kind": "partition", "groups": [[1], [2, 3]]}]}, "x", 3)[0]
    r1, r3 = ruleset(1, [part]), ruleset(3, [part])
    assert "ip daddr 10.77.0.2 drop" in r1 and "ip saddr 10.77.0.3 drop" in r1
    assert "10.77.0.2" not in r3 and "ip daddr 10.77.0.1 drop" in r3
    assert "drop" not in ruleset(1, [])


def test_changes_in_time_order_end_before_start_at_one_time():
    a = NetFault("partition", 10.0, 30.0, pairs=((1, 2),))
    b = NetFault("link_down", 30.0, 40.0, host=2)
    assert [(t, w) for t, w, _ in kernelfaults.changes((b, a))] == [(10.0, "start"), (30.0, "end"),
                                                                    (30.0, "start"), (40.0, "end")]


def test_round_robin_and_cross_host_counts():
    placement = round_robin(["r1", "r2", "r3", "r4"], 2)
    assert placement == {"r1": 1, "r2": 2, "r3": 1, "r4": 2}
    robots = {"r1": {"published": 100, "rx": {"r2": 90}}, "r2": {"published": 100, "rx": {"r1": 70, "r3": 80}},
              "r3": {"published": 100, "rx": {"r2": 100}}, "r4": {"published": 100, "rx": {}}}
    links = cross_host_links(robots, placement, {"r1": ["r2"], "r2": ["r1", "r3"], "r3": ["r2"], "r4": []})
    assert links == {"h1->h2": {"sent": 200, "received": 150, "lost_fraction": 0.25},
                     "h2->h1": {"sent": 200, "received": 190, "lost_fraction": pytest.approx(0.05)}}


def test_netns_without_root_is_one_line_exit_2(monkeypatch, capsys):
    from sim import cli

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert cli.main(["up", PAPER, "--hosts", "2", "--netns", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "pathsync up: --netns: needs root (network namespaces, veths and nftables rules)"


# -- real namespaces, no fleet --------------------------------------------------------------------
def _listen(netns: str) -> subprocess.Popen:
    code = "import socket,time;s=socket.socket();s.bind(('0.0.0.0',9000));s.listen();time.sleep(30)"
    p = subprocess.Popen(["ip", "netns", "exec", netns, sys.executable, "-c", code])
    time.sleep(0.5)
    return p


def _reaches(netns: str | None, addr: str) -> bool:
    code = f"import socket;socket.create_connection(('{addr}',9000),timeout=1)"
    cmd = (["ip", "netns", "exec", netns] if netns else []) + [sys.executable, "-c", code]
    return subprocess.run(cmd, capture_output=True).returncode == 0


@needs_root
def test_hosts_reach_each_other_only_and_partition_heals():
    with HostNet("unit", 2) as net:
        h1, h2 = net.hosts
        srv = _listen(h2.netns)
        try:
            assert _reaches(h1.netns, h2.addr) and _reaches(None, h2.addr)  # the launcher's veth too
            route = subprocess.run(["ip", "netns", "exec", h1.netns, "ip", "route"], capture_output=True,
                                   text=True).stdout
            assert "default" not in route  # nothing routes outside
            part = NetFault("partition", 0.0, 1.0, pairs=((1, 2), (2, 1)))
            kernelfaults.apply(net, [part])
            assert not _reaches(h1.netns, h2.addr)
            kernelfaults.apply(net, [])
            assert _reaches(h1.netns, h2.addr)
            kernelfaults.apply(net, [NetFault("link_down", 0.0, 1.0, host=2)])
            assert not _reaches(h1.netns, h2.addr)
            kernelfaults.apply(net, [])
            assert _reaches(h1.netns, h2.addr)
        finally:
            srv.kill()
            srv.wait()
    assert ours() == ([], [], "")


@needs_root
def test_stale_set_of_a_killed_launcher_is_removed_at_the_next_start():
    code = ("import time,sys;from sim.fleet.netns import HostNet\n"
            "n=HostNet('stale',2).__enter__();print('up',flush=True);time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    assert p.stdout.readline().strip() == b"up"
    assert len(ours()[0]) == 3 and len(ours()[1]) == 1
    p.kill()
    p.wait()
    assert len(ours()[0]) == 3  # SIGKILL: left behind
    with HostNet("next", 1):
        names = ours()[0]
        assert names and all(f"-{os.getpid()}-" in n for n in names)  # only the live set is left
    assert ours() == ([], [], "")


# -- fleets across hosts (heavy: run under /tmp/pathsync-heavy.lock) ------------------------------
def _up(procs, out: Path, *extra: str, scenario: str = PAPER, k: str = "5"):
    return procs.start(pathsync("up", scenario, "--hosts", "2", "--netns", "--time-scale", k, "--out", str(out),
                                *extra))


@needs_root
def test_paper_fleet_converges_across_two_hosts(procs, tmp_path):
    out = tmp_path / "run"
    p = _up(procs, out)
    output, _ = p.communicate(timeout=240)
    assert p.returncode == 0, output.decode(errors="replace")
    ts = read_recording(out / "recording.mcap").timeseries(("r1", "r2", "r3", "r4"))
    k = int(np.argmin(np.abs(ts.t - 60.0)))
    for i, r in enumerate(ts.robots):
        assert abs(ts["v"][k, i] - NOMINAL[r]) < 0.02, (r, ts["v"][k, i])
    assert spread(ts)[k] < 1e-2
    meta = read_json(out / "meta.json")
    where = {p["name"]: (p["host"], p["address"]) for p in meta["processes"]}
    assert where["r1"] == (1, "10.77.0.1") and where["r2"] == (2, "10.77.0.2")
    assert where["recorder"] == (1, "10.77.0.1") and where["h2"] == (2, "10.77.0.2")
    assert all(p["netns"].endswith(f"-h{p['host']}") for p in meta["processes"])
    links = read_json(out / "metrics.json")["s_across_hosts"]
    assert set(links) == {"h1->h2", "h2->h1"}
    for link in links.values():  # each robot's two neighbours are on the other host
        assert link["received"] > 0.9 * link["sent"] > 0
    assert ours() == ([], [], "")


def _sim_t(ns: int, meta: dict) -> float:
    return (ns / 1e9 - meta["epoch_unix"]) * meta["time_scale"]


@pytest.mark.campaign
@needs_root
def test_kernel_partition_heals(procs, tmp_path):
    """scenarios/hosts/kernel-partition.toml: r1, r2 on h1, r3, r4 on h2, partitioned in [20, 40) s."""
    out = tmp_path / "run"
    # --allow-lag: the judge (sim.fleet.judge) rightly says the cut links lost messages
    p = _up(procs, out, "--duration", "80", "--allow-lag", scenario="scenarios/hosts/kernel-partition.toml")
    output, _ = p.communicate(timeout=300)
    assert p.returncode == 0, output.decode(errors="replace")
    meta = read_json(out / "meta.json")
    received = read_json(out / "metrics.json")["realtime"]["received_fraction"]
    cross = {"r1->r4", "r4->r1", "r2->r3", "r3->r2"}
    assert all(received[k] < 0.9 for k in cross) and all(received[k] > 0.95 for k in set(received) - cross)
    events = list(csv.DictReader(open(out / "events.csv")))
    kernel = [e for e in events if e["detail"].startswith("by=kernel")]
    assert [e["kind"] for e in kernel] == ["net_partition", "net_partition_end"]
    assert 19.0 < float(kernel[0]["t"]) < 21.5 and 39.0 < float(kernel[1]["t"]) < 41.5
    rec = read_recording(out / "recording.mcap")  # the recorder is on h1: it sees h2 again after the heal
    ts = rec.timeseries(("r1", "r2", "r3", "r4"))
    g = ts["gamma"]
    at = lambda t: int(np.argmin(np.abs(ts.t - t)))  # noqa: E731
    # each side syncs internally: r1-r2 on h1 during the partition, r3-r4 on h2 as first seen after it
    assert abs(g[at(39.0), 0] - g[at(39.0), 1]) < 0.3 * abs(g[at(19.0), 0] - g[at(19.0), 1])
    back = next(k for k in range(at(40.0), len(ts.t)) if np.isfinite(g[k, 2]) and np.isfinite(g[k, 3]))
    assert abs(g[back, 2] - g[back, 3]) < 0.3 * abs(g[at(19.0), 2] - g[at(19.0), 3])  # before it: h2 unseen since
    # liveliness across the router mesh: h2's robots went out (seen from h1) during it, came back after it
    seen = {r: [(_sim_t(ns, meta), a) for ns, rob, a in rec.alive if rob == r] for r in ("r3", "r4")}
    for r, changes in seen.items():
        assert any(20.0 < t < 40.0 and not a for t, a in changes), (r, changes)
        assert any(40.0 < t < 70.0 and a for t, a in changes), (r, changes)
    readmitted = {(e["robot"], e["detail"]) for e in events if e["kind"] == "neighbour_readmitted"
                  and float(e["t"]) > 40.0}
    assert {("r1", "r4"), ("r2", "r3"), ("r3", "r2"), ("r4", "r1")} <= readmitted
    assert spread(ts)[at(80.0)] < 1e-2  # the fleet resynchronised
    assert ours() == ([], [], "")


@needs_root
@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGTERM])
def test_nothing_left_after_ctrl_c_or_sigterm(procs, tmp_path, how):
    p = _up(procs, tmp_path / "run", "--duration", "200")
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not (tmp_path / "run" / "logs" / "r4.log").exists():
        time.sleep(0.2)
    time.sleep(3)
    assert len(ours()[0]) == 3
    p.send_signal(how)
    p.communicate(timeout=60)
    assert ours() == ([], [], "")


@needs_root
def test_nothing_left_after_sigkill_and_the_next_start(procs, tmp_path):
    p = _up(procs, tmp_path / "run", "--duration", "200")
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not (tmp_path / "run" / "logs" / "r4.log").exists():
        time.sleep(0.2)
    time.sleep(2)
    inside = [pid for ns in ours()[0] for pid in netns.pids_in(ns)]
    assert inside  # the hosts' routers and agents
    p.kill()
    p.wait()
    assert len(ours()[0]) == 3  # left behind: the next start removes them, and what runs in them
    q = _up(procs, tmp_path / "next", "--duration", "5", "--no-compare", k="10")
    q.communicate(timeout=120)
    assert ours() == ([], [], "")
    assert [pid for pid in inside if alive(pid)] == []


# -- the scenario's [hosts] table ------------------------------------------------------------------
def _paper_with(tmp_path: Path, extra: str) -> Path:
    """The paper's scenario plus `extra`, in tmp_path (with the topology file it names)."""
    repo = Path(__file__).resolve().parent.parent
    if not (tmp_path / "topologies").exists():
        shutil.copytree(repo / "scenarios" / "topologies", tmp_path / "topologies")
    f = tmp_path / "sc.toml"
    f.write_text((repo / PAPER).read_text() + "\n" + extra)
    return f


def test_hosts_table_places_the_robots_and_survives_the_run_directory(tmp_path):
    from sim.scenario import load_scenario
    from sim.results import rundir

    sc = load_scenario(_paper_with(tmp_path, '[hosts]\nh1 = ["r1", "r2"]\nh2 = ["r3"]\nh3 = ["r4"]\n'))
    assert sc.hosts == {"r1": 1, "r2": 1, "r3": 2, "r4": 3}
    d = tmp_path / "d"
    d.mkdir()
    rundir.write_scenario(d, sc)
    assert load_scenario(d / "scenario.toml").hosts == sc.hosts  # what the run reads back


@pytest.mark.parametrize("table, message", [
    ('h1 = ["r1", "r2", "r3"]', r"hosts: robot 'r4' is on no host"),
    ('h1 = ["r1", "r2"]\nh3 = ["r3", "r4"]', r"hosts: hosts must be h1 \.\. h2 without gaps, got h1, h3"),
    ('h1 = ["r1", "r2", "r9"]\nh2 = ["r3", "r4"]', r"hosts\.h1: no robot 'r9' in this scenario"),
    ('h1 = ["r1", "r2"]\nh2 = ["r2", "r3", "r4"]', r"hosts\.h2: robot 'r2' is already on h1"),
    ('host1 = ["r1", "r2", "r3", "r4"]', r"hosts\.host1: a host is named h1, h2, \.\.\."),
    ('h1 = "r1"', r"hosts\.h1: expected a list of robot ids"),
])
def test_bad_hosts_table_is_one_line_exit_2(tmp_path, capsys, table, message):
    from sim import cli

    f = _paper_with(tmp_path, "[hosts]\n" + table + "\n")
    assert cli.main(["check", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert re.search(rf"^{re.escape(str(f))}: {message}", err[0]), err


def test_age_percentiles_over_every_robot():
    from sim.fleet.hosts import age_percentiles

    hist = [{"0": 50, "1": 30}, {"1": 19, "5": 1}]
    assert age_percentiles(hist, 0.01) == {"p50_s": 0.0, "p99_s": 0.01}
    assert age_percentiles(hist + [{"9": 2}], 0.01)["p99_s"] == pytest.approx(0.09)
    assert age_percentiles([], 0.01) == {"p50_s": None, "p99_s": None}


def test_udp_router_links_carry_tcp_and_udp_and_s_goes_best_effort():
    from sim.fleet.hosts import HostsPlan

    class Net:  # only the hosts' addresses are read
        hosts = [type("H", (), {"addr": f"10.77.0.{i}", "index": i, "netns": f"ns{i}"})() for i in (1, 2, 3)]

    udp, tcp = HostsPlan(Net(), {"r1": 1}, "udp"), HostsPlan(Net(), {"r1": 1}, "tcp")
    assert udp.router_args(3) == ["router", "--lease-ms", "2000", "--max-links", "2",
                                  "--listen", "tcp/10.77.0.3:7447", "--listen", "udp/10.77.0.3:7447",
                                  "--connect", "tcp/10.77.0.1:7447", "--connect", "udp/10.77.0.1:7447",
                                  "--connect", "tcp/10.77.0.2:7447", "--connect", "udp/10.77.0.2:7447"]
    assert tcp.router_args(1) == ["router", "--lease-ms", "2000", "--listen", "tcp/10.77.0.1:7447"]
    assert udp.agent_connect("r1") == ["tcp/10.77.0.1:7447"]  # inside the host: never a kernel fault
    assert udp.agent_extra("f") == {"qos/publication": [{"key_exprs": ["pathsync/f/*/s"],
                                                         "config": {"reliability": "best_effort"}}]}
    assert tcp.agent_extra("f") == {}


@pytest.mark.parametrize("argv, message", [
    (["--hosts", "0", "--netns"], "pathsync up: --hosts: must be between 1 and 200, got 0"),
    (["--hosts", "2"], "pathsync up: --hosts: --hosts and --transport need --netns (the hosts are network namespaces)"),
    (["--netns", "--mode", "peer"], "pathsync up: --netns: runs a router per host: not with --mode peer or --secure"),
])
def test_bad_hosts_options_are_one_line_exit_2(capsys, argv, message):
    from sim import cli

    assert cli.main(["up", PAPER, "--out", "/nonexistent/x", *argv]) == 2
    assert capsys.readouterr().err.strip() == message
