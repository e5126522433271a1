"""`pathsync compose`: the compose file generated from a scenario, without a Docker engine.

What a compose engine would do with the file is tested for real by docker/e2e.sh (which also
has `docker compose config` parse it); here: the structure the fleet depends on, the YAML
read back by a YAML parser (PyYAML, a test-only dependency), the committed docker/compose.yaml
being up to date, one-line errors, and the healthcheck and connect-retry pieces the file
relies on, with real sockets and real processes.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetutil import pathsync
from sim.docker import health
from sim.docker.compose import ComposeOptions, compose_spec, render, to_yaml, yaml_scalar
from sim.docker.hostfaults import plan
from sim.fleet.supervisor import free_port
from sim.scenario import load_scenario, load_scenario_dict
from test_cli import assert_no_traceback
from test_cli import pathsync as pathsync_exe

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.toml"
COMMITTED = REPO / "docker" / "compose.yaml"
REGENERATE = "pathsync compose scenarios/paper.toml -o docker/compose.yaml"


@pytest.fixture(scope="module")
def spec():
    return compose_spec(load_scenario(PAPER), ComposeOptions(), out_dir=str(REPO / "docker"))


def test_services_one_per_robot_plus_router_and_recorder(spec):
    assert list(spec["services"]) == ["router", "recorder", "r1", "r2", "r3", "r4"]
    assert spec["name"] == "pathsync-paper"


def test_every_service_has_init_pull_never_a_healthcheck_and_only_the_fleet_network(spec):
    for name, svc in spec["services"].items():
        assert svc["init"] is True, name
        assert svc["pull_policy"] == "never", name
        assert svc["image"] == "pathsync:local", name
        check = "listening" if name == "router" else "connected"
        assert svc["healthcheck"]["test"] == ["CMD", "python", "-m", "sim.docker.health", check, "7447"], name
        assert svc["networks"] == ["fleet"], name
        assert "ports" not in svc and "network_mode" not in svc, name
    for name in ("recorder", "r1", "r2", "r3", "r4"):
        assert spec["services"][name]["depends_on"] == {"router": {"condition": "service_healthy"}}


def test_one_network_on_one_pinned_private_subnet(spec):
    assert spec["networks"] == {"fleet": {"driver": "bridge", "internal": True,
                                          "ipam": {"config": [{"subnet": "172.29.56.0/24"}]}}}


def test_endpoints_are_explicit_and_name_services(spec):
    services = set(spec["services"])
    router = spec["services"]["router"]["command"]
    assert router[:4] == ["pathsync", "router", "--listen", "tcp/0.0.0.0:7447"]
    assert router[4:] == ["--exit-on", "pathsync/paper/done"]
    for name in ("recorder", "r1", "r2", "r3", "r4"):
        cmd = spec["services"][name]["command"]
        connects = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--connect"]
        assert connects == ["tcp/router:7447"], name
        host = connects[0].split("/")[1].split(":")[0]
        assert host in services
    for robot in ("r1", "r2", "r3", "r4"):
        cmd = spec["services"][robot]["command"]
        assert cmd[:6] == ["pathsync", "agent", "/pathsync/scenario.toml", "--robot", robot, "--connect"]
        assert cmd[7:] == ["--connect-retry", "--epoch", "announce", "--time-scale", "${PATHSYNC_TIME_SCALE:-1}"]
    rec = spec["services"]["recorder"]
    assert rec["command"][:3] == ["pathsync", "record-run", "/pathsync/scenario.toml"]
    assert rec["command"][-4:] == ["--out", "/runs/compose-paper", "--time-scale", "${PATHSYNC_TIME_SCALE:-1}"]
    assert rec["volumes"] == [{"type": "bind", "source": "${PATHSYNC_RUNS:-../runs}", "target": "/runs",
                               "bind": {"create_host_path": True}}]


def test_the_image_is_built_from_docker_without_network(spec):
    assert spec["services"]["router"]["build"] == {
        "context": ".", "network": "none", "args": {"BASE_IMAGE": "${PATHSYNC_BASE_IMAGE:-python:3.11-slim}"}}
    assert [s for s, svc in spec["services"].items() if "build" in svc] == ["router"]


def test_the_embedded_scenario_is_the_resolved_scenario(spec):
    sc = load_scenario(PAPER)
    content = spec["configs"]["scenario"]["content"].replace("$$", "$")
    again = load_scenario_dict(tomllib.loads(content))
    assert again.to_dict() == sc.to_dict()
    for name in ("recorder", "r1"):
        assert spec["services"][name]["configs"] == [{"source": "scenario", "target": "/pathsync/scenario.toml"}]


def test_the_yaml_reads_back_as_the_spec(spec):
    text = to_yaml(spec, "a header\nof two lines")
    assert text.startswith("# a header\n# of two lines\nname: pathsync-paper\n")
    assert yaml.safe_load(text) == spec


def test_committed_compose_file_is_up_to_date(monkeypatch):
    monkeypatch.chdir(REPO)
    fresh = render(load_scenario("scenarios/paper.toml"), ComposeOptions(), "docker", REGENERATE)
    assert COMMITTED.read_text() == fresh, f"docker/compose.yaml is stale: regenerate it with `{REGENERATE}`"


def test_the_cli_writes_the_committed_file(tmp_path):
    # the same command from another folder: same file but for the paths relative to it
    res = subprocess.run(pathsync("compose", str(PAPER), "-o", str(tmp_path / "c.yaml"), "--runs-dir",
                                  str(tmp_path / "runs")), cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout == f"wrote {tmp_path / 'c.yaml'}: 4 robots, router, recorder; network 172.29.56.0/24\n"
    got = yaml.safe_load((tmp_path / "c.yaml").read_text())
    want = yaml.safe_load(COMMITTED.read_text())
    assert got["services"]["recorder"]["volumes"][0]["source"] == "${PATHSYNC_RUNS:-./runs}"
    assert got["services"]["router"]["build"]["context"] == os.path.relpath(REPO / "docker", tmp_path)
    for d in (got, want):
        d["services"]["recorder"]["volumes"][0].pop("source")
        d["services"]["router"]["build"].pop("context")
    assert got == want


@pytest.mark.parametrize("value, text", [
    ("pathsync", "pathsync"),
    ("--connect", "--connect"),
    ("-m", "-m"),
    ("sim.docker.health", "sim.docker.health"),
    ("/runs/compose-paper", "/runs/compose-paper"),
    ("7447", '"7447"'),
    ("2s", '"2s"'),
    ("true", '"true"'),
    ("No", '"No"'),
    ("on", '"on"'),
    ("null", '"null"'),
    ("~", '"~"'),
    ("", '""'),
    ("-", '"-"'),
    ("- x", '"- x"'),
    ("a: b", '"a: b"'),
    ("tcp/router:7447", '"tcp/router:7447"'),
    ("${PATHSYNC_TIME_SCALE:-1}", '"${PATHSYNC_TIME_SCALE:-1}"'),
    ("#x", '"#x"'),
    ("a b", '"a b"'),
    (True, "true"),
    (30, "30"),
    (0.5, "0.5"),
])
def test_yaml_scalars(value, text):
    assert yaml_scalar(value) == text
    assert yaml.safe_load(f"k: {text}") == {"k": value}


@settings(max_examples=300, deadline=None)
@given(st.text(st.characters(blacklist_categories=("Cs",)), max_size=30))
def test_any_string_reads_back(value):
    assert yaml.safe_load("k: " + yaml_scalar(value)) == {"k": value}
    assert yaml.safe_load(f"k: [{yaml_scalar(value)}, x]") == {"k": [value, "x"]}


# -- bad input: one line, exit 2 ------------------------------------------------------------------
PAPER_TEXT = PAPER.read_text()
RING4 = (REPO / "scenarios" / "topologies" / "ring4.toml").read_text()


@pytest.mark.parametrize("name, scenario, args, line", [
    ("bad-gain", PAPER_TEXT.replace("k2 = 3.0", "k2 = -3.0"), (), "s.toml: gains.k2: must be positive, got -3"),
    ("robot-named-router", PAPER_TEXT.replace('"r4"', '"router"').replace("[robots.r4]", "[robots.router]"), (),
     "s.toml: topology.robots: robot id 'router' is the name of the fleet's router service; rename the robot"),
    ("uppercase-robot", PAPER_TEXT.replace('"r4"', '"R4"').replace("[robots.r4]", "[robots.R4]"), (),
     "s.toml: topology.robots: robot id 'R4' cannot name a compose service (lowercase letters, digits, '_' or "
     "'-', starting with a letter or digit)"),
    ("public-subnet", PAPER_TEXT, ("--subnet", "8.8.8.0/24"),
     "--subnet: 8.8.8.0/24 must be a private IPv4 network of at least 16 addresses"),
    ("not-a-subnet", PAPER_TEXT, ("--subnet", "fleet"), "--subnet: not a network: 'fleet'"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, name, scenario, args, line):
    (tmp_path / "topologies").mkdir()
    ring = RING4.replace('"r4"', '"router"') if "router" in name else RING4
    ring = ring.replace('"r4"', '"R4"') if "uppercase" in name else ring
    (tmp_path / "topologies" / "ring4.toml").write_text(ring)
    (tmp_path / "s.toml").write_text(scenario)
    res = pathsync_exe("compose", "s.toml", "-o", "out.yaml", *args, cwd=tmp_path)
    assert_no_traceback(res)
    assert (res.returncode, res.stdout, res.stderr) == (2, "", line + "\n")
    assert not (tmp_path / "out.yaml").exists()


def test_missing_scenario_is_one_line_and_exit_2(tmp_path):
    res = pathsync_exe("compose", "nope.toml", cwd=tmp_path)
    assert (res.returncode, res.stdout) == (2, "")
    assert len(res.stderr.splitlines()) == 1 and res.stderr.startswith("nope.toml: ")


# -- the node faults the host applies ------------------------------------------------------------
def test_host_fault_plan_is_the_scenarios_node_faults_in_time_order():
    crash = load_scenario(REPO / "scenarios" / "faults" / "crash.toml")
    assert [(c.t, c.kind, c.robot) for c in plan(crash)] == [(20.0, "crash", "r2")]
    assert [(c.t, c.kind, c.robot) for c in plan(crash, [("r4", 30.0), ("r1", 5.0)])] == [
        (5.0, "crash", "r1"), (20.0, "crash", "r2"), (30.0, "crash", "r4")]
    pause = load_scenario(REPO / "scenarios" / "faults" / "pause.toml")
    assert [(c.t, c.kind, c.robot) for c in plan(pause)] == [(20.0, "pause", "r3"), (25.0, "unpause", "r3")]
    assert plan(load_scenario(PAPER)) == []


# -- the healthchecks: real sockets in this network namespace -------------------------------------
TCP_TABLE = """\
  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode
   0: 00000000:1D1F 00000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 1 1 0 100 0 0 10 0
   1: 0A1D3802:9C40 0A1D3803:1D1F 01 00000000:00000000 00:00000000 00000000     0        0 2 1 0 20 4 30 10 -1
"""


def test_tcp_table_rows():
    rows = health.sockets(TCP_TABLE.splitlines())
    assert rows == [(7455, 0, "0A"), (40000, 7455, "01")]
    assert health.healthy("listening", 7455, rows) and not health.healthy("listening", 40000, rows)
    assert health.healthy("connected", 7455, rows) and not health.healthy("connected", 7447, rows)


def _health(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sim.docker.health", *args], capture_output=True, text=True, cwd=REPO)


def test_healthcheck_sees_a_real_listener_and_a_real_connection():
    port = free_port()
    assert _health("listening", str(port)).stdout == f"unhealthy: nothing listens on port {port}\n"
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", port))
        srv.listen()
        assert _health("listening", str(port)).returncode == 0
        res = _health("connected", str(port))
        assert (res.returncode, res.stdout) == (1, f"unhealthy: nothing is connected to port {port}\n")
        with socket.create_connection(("127.0.0.1", port)):
            assert _health("connected", str(port)).returncode == 0
    assert _health("listening", "x").returncode == 2


# -- clients that start before their router (containers), and a router told to exit --------------
def _wait_for(proc: subprocess.Popen, log: Path, text: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in log.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def test_a_client_with_connect_retry_waits_for_a_late_router_and_the_router_exits_on_its_key(procs, tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    rec_log = tmp_path / "rec.log"
    no_retry = subprocess.run(pathsync("record", "--fleet", "f", "--connect", ep, "--out", str(tmp_path / "a.mcap")),
                              cwd=REPO, capture_output=True, text=True, timeout=60)
    assert no_retry.returncode != 0  # without --connect-retry a client gives up at once
    with open(rec_log, "wb") as fh:
        rec = procs.start(pathsync("record", "--fleet", "f", "--connect", ep, "--connect-retry",
                                   "--out", str(tmp_path / "b.mcap")), stdout=fh, stderr=fh)
    time.sleep(2.0)
    assert rec.poll() is None and "recorder ready" not in rec_log.read_text()
    router_log = tmp_path / "router.log"
    with open(router_log, "wb") as fh:
        router = procs.start(pathsync("router", "--listen", ep, "--exit-on", "pathsync/f/done"), stdout=fh, stderr=fh)
    assert _wait_for(rec, rec_log, "recorder ready", 20.0), rec_log.read_text()
    rec.terminate()
    assert rec.wait(10) == 0
    assert router.poll() is None
    # said thrice, as the recorder of a compose fleet says it: a put right after a session opens can go
    # before the router's subscription has reached the session (seen under load)
    put = ("import zenoh, sys, time; from agent.zconfig import zenoh_config\n"
           f"with zenoh.open(zenoh_config('client', connect=['{ep}'])) as s:\n"
           "    for _ in range(3): s.put('pathsync/f/done', b'done'); time.sleep(0.3)\n")
    subprocess.run([sys.executable, "-c", put], cwd=REPO, check=True, timeout=30)
    assert router.wait(10) == 0
    assert "router: pathsync/f/done said the run is over" in router_log.read_text()
