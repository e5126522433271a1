"""A compose fleet's processes without the containers: the commands docker/compose.yaml runs, on loopback.

The router, `pathsync record-run` and one `pathsync agent --epoch announce --connect-retry`
per robot are started as real processes with the very arguments the generated compose file
gives each service (read from sim.docker.compose.compose_spec, with the service name `router`
replaced by 127.0.0.1 and a free port), agents first, before the router is up.  The node
faults go through the real `pathsync compose-faults`, with a stand-in for the docker CLI
(a small script put first on PATH): a "container" is a local process, `docker kill`
is SIGKILL of it.  The docker CLI and engine themselves are exercised by docker/e2e.sh.
"""

from __future__ import annotations

import json
import os
import stat
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fleetutil import REPO, read_json
from sim.docker.compose import ComposeOptions, compose_spec
from sim.fleet.supervisor import free_port
from sim.scenario import load_scenario
from sim.results.timeseries import Timeseries

CRASH = REPO / "scenarios" / "faults" / "crash.toml"
K = "5"  # as the other fleet tests: at 10 (1 ms ticks) this machine misses deadlines under load


def service_commands(sc_path: Path, port: int, scenario_file: Path, runs: Path) -> dict[str, list[str]]:
    spec = compose_spec(load_scenario(sc_path), ComposeOptions(router_port=port))
    out = {}
    for name, svc in spec["services"].items():
        for a in svc["command"][1:]:
            a = a.replace("tcp/router:", "tcp/127.0.0.1:").replace("tcp/0.0.0.0:", "tcp/127.0.0.1:")
            a = a.replace("${PATHSYNC_TIME_SCALE:-1}", K).replace("/pathsync/scenario.toml", str(scenario_file))
            out.setdefault(name, []).append(a.replace("/runs/", f"{runs}/"))
        out[name] = [sys.executable, "-m", "sim.cli", *out[name]]
    return out


FAKE_DOCKER = '''#!{python}
"""A stand-in for the docker CLI: containers are the local processes listed in {pids}."""
import json, os, signal, sys
pids = json.load(open({pids!r}))
a = sys.argv[1:]
with open({calls!r}, "a") as fh:
    fh.write(" ".join(a) + "\\n")
if a[:1] == ["compose"] and "ps" in a:
    print(pids[a[-1]])
elif a[:2] == ["kill", "--signal"]:
    os.kill(int(a[3]), getattr(signal, a[2]))
else:
    sys.exit("fake docker: unsupported: " + " ".join(a))
'''


@pytest.mark.campaign
def test_compose_services_run_the_crash_fleet_and_write_the_run_directory(procs, tmp_path):
    port = free_port()
    sc = load_scenario(CRASH)
    scenario_file = tmp_path / "scenario.toml"
    from sim.results import rundir

    rundir.write_scenario(tmp_path, sc)  # what the compose file embeds: the resolved scenario
    runs = tmp_path / "runs"
    cmds = service_commands(CRASH, port, scenario_file, runs)
    run_dir = runs / "compose-faults-crash"
    logs = {}

    def start(name: str):
        logs[name] = tmp_path / f"{name}.log"
        with open(logs[name], "wb") as fh:
            return procs.start(cmds[name], stdout=fh, stderr=fh)

    t0 = time.time()
    agents = {r: start(r) for r in sc.robot_ids}  # before the router: they must wait for it
    recorder = start("recorder")
    time.sleep(1.0)
    assert all(p.poll() is None for p in agents.values())
    router = start("router")

    bindir = tmp_path / "bin"
    bindir.mkdir()
    (tmp_path / "pids.json").write_text(json.dumps({r: p.pid for r, p in agents.items()}))
    fake = bindir / "docker"
    fake.write_text(FAKE_DOCKER.format(python=sys.executable, pids=str(tmp_path / "pids.json"),
                                       calls=str(tmp_path / "calls.txt")))
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    env = dict(os.environ, PATH=f"{bindir}{os.pathsep}{os.environ['PATH']}")
    faults = procs.start([sys.executable, "-m", "sim.cli", "compose-faults", str(CRASH), "-f", "compose.yaml",
                          "--run-dir", str(run_dir), "--since", repr(t0), "--timeout", "120"], env=env)
    out, _ = faults.communicate(timeout=180)
    assert faults.returncode == 0, out.decode()
    assert "crash r2 (docker kill, " in out.decode()
    assert recorder.wait(120) == 0, logs["recorder"].read_text()
    assert router.wait(20) == 0, logs["router"].read_text()  # told by the recorder that the run is over
    assert agents["r2"].wait(5) == -9
    assert all(agents[r].wait(10) == 0 for r in ("r1", "r3", "r4"))
    assert (tmp_path / "calls.txt").read_text().splitlines()[-1].startswith("kill --signal SIGKILL ")

    # the run directory, as `pathsync up` writes it
    assert not (run_dir / "INCOMPLETE").exists()
    for name in ("scenario.toml", "meta.json", "timeseries.csv", "events.csv", "metrics.json", "recording.mcap",
                 "epoch.json", "node_faults.jsonl"):
        assert (run_dir / name).is_file(), name
    meta = read_json(run_dir / "meta.json")
    assert meta["kind"] == "compose" and meta["time_scale"] == float(K) and meta["recording"]["truncated"] is False
    assert meta["epoch_unix"] == read_json(run_dir / "epoch.json")["epoch_unix"]
    [crash] = meta["faults"]["node_faults"]
    assert crash[1:3] == ["crash", "r2"] and crash[0] == pytest.approx(20.0, abs=0.5)
    events = (run_dir / "events.csv").read_text()
    assert ",crash,r2,docker kill " in events
    assert ",neighbour_dropped,r1,r2: " in events and ",neighbour_dropped,r3,r2: " in events

    ts = Timeseries.read_csv(run_dir / "timeseries.csv")
    assert ts.robots == ("r1", "r2", "r3", "r4") and ts.t[-1] == pytest.approx(80.0)
    g = ts["gamma"]
    last_r2 = ts.t[np.nonzero(~np.isnan(g[:, 1]))[0][-1]]
    assert 19.0 <= last_r2 <= 22.0  # the stand-in docker is a Python script: ~0.1 s of wall time late
    survivors = g[-1, [0, 2, 3]]
    assert np.ptp(survivors) < 0.01
    v = ts["v"][-1]
    assert abs(v[0] - 1.0) < 0.05 and abs(v[2] - 3.0) < 0.05 and abs(v[3] - 4.0) < 0.05
    m = read_json(run_dir / "metrics.json")
    assert m["kind"] == "compose" and m["final_spread"] < 0.01
