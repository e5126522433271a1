"""The distributed fleet, end to end: real router, recorder and agent processes on loopback.

Every test starts `pathsync up` as a real process on free ports; the `procs`
fixture SIGKILLs whatever is left at teardown, even when a test fails.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from fleetutil import alive, children_of, pathsync, read_json, wait_gone
from sim.results.metrics import spread
from sim.results.recording import read_recording
from sim.scenario import load_scenario

PAPER = "scenarios/paper.toml"
NOMINAL = {"r1": 1.0, "r2": 2.0, "r3": 3.0, "r4": 4.0}


def run_up(procs, out: Path, *extra: str, timeout_s: float = 180.0):
    # time scale 5: at 10 the paper (1 kHz ticks per robot) misses deadlines on these shared 2 cores
    p = procs.start(pathsync("up", PAPER, "--out", str(out), "--time-scale", "5", *extra))
    output, _ = p.communicate(timeout=timeout_s)
    return p.returncode, output.decode(errors="replace")


def check_paper_convergence(out: Path) -> dict:
    """Convergence read back from the recording itself, not from what the launcher derived."""
    rec = read_recording(out / "recording.mcap")
    assert not rec.truncated
    ts = rec.timeseries(("r1", "r2", "r3", "r4"))
    assert ts.robots == ("r1", "r2", "r3", "r4")
    k = int(np.argmin(np.abs(ts.t - 60.0)))
    assert abs(ts.t[k] - 60.0) < 1e-6
    speeds = dict(zip(ts.robots, ts["v"][k]))
    for r, v in NOMINAL.items():
        assert abs(speeds[r] - v) < 0.02, (r, speeds[r])
    assert spread(ts)[k] < 1e-2
    return {"speeds": speeds, "spread": float(spread(ts)[k])}


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_paper_fleet_converges_and_leaves_no_process(procs, tmp_path, mode):
    out = tmp_path / mode
    code, output = run_up(procs, out, "--mode", mode)
    assert code == 0, output
    meta = read_json(out / "meta.json")
    agents = [p for p in meta["processes"] if p["role"] == "agent"]
    assert sorted(p["name"] for p in agents) == ["r1", "r2", "r3", "r4"]
    assert len({p["pid"] for p in agents}) == 4
    roles = {p["role"] for p in meta["processes"]}
    assert roles == ({"agent", "recorder"} if mode == "peer" else {"agent", "recorder", "router"})
    check_paper_convergence(out)
    # the run directory has the simulator's layout, and no INCOMPLETE marker
    for name in ("scenario.toml", "meta.json", "timeseries.csv", "events.csv", "metrics.json", "recording.mcap"):
        assert (out / name).is_file(), name
    assert not (out / "INCOMPLETE").exists()
    metrics = read_json(out / "metrics.json")
    diff = metrics["difference_from_sim"]
    assert diff["t_compared_s"] == pytest.approx(60.0)
    assert max(abs(v) for v in diff["final_speed_diff_mps"].values()) < 0.02
    # each robot heard s only from its topology neighbours
    sc = load_scenario(out / "scenario.toml")
    for r in sc.robot_ids:
        rx = metrics["robots"][r]["rx"]
        assert set(rx) == set(sc.topology.neighbours(r)), (r, rx)
        assert min(rx.values()) > 1000
    # no process remains after a normal end
    assert not [p["pid"] for p in meta["processes"] if alive(p["pid"])]


def _start_and_wait_running(procs, out: Path, duration: str = "600"):
    p = procs.start(pathsync("up", PAPER, "--out", str(out), "--time-scale", "1", "--duration", duration))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        kids = children_of(p.pid)
        logs = {f.name for f in (out / "logs").glob("*.log")} if (out / "logs").exists() else set()
        if len(kids) >= 7 and logs >= {"r1.log", "r2.log", "r3.log", "r4.log"}:
            time.sleep(3.0)  # agents are in their control loops
            return p, children_of(p.pid)
        time.sleep(0.2)
    raise AssertionError("the fleet did not come up")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_stops_every_process_and_writes_the_run(procs, tmp_path, sig):
    out = tmp_path / "run"
    p, kids = _start_and_wait_running(procs, out)
    assert len(kids) == 7  # router, recorder, the fork server (sim.fleet.forkserver), 4 agents
    p.send_signal(sig)
    p.wait(timeout=60)
    assert p.returncode == 130
    assert wait_gone(kids, 10.0) == set()
    meta = read_json(out / "meta.json")
    assert meta["interrupted"] == signal.Signals(sig).name
    assert not (out / "INCOMPLETE").exists()
    rec = read_recording(out / "recording.mcap")
    assert rec.telemetry and not rec.truncated


def test_sigkill_of_the_launcher_leaves_no_child(procs, tmp_path):
    out = tmp_path / "run"
    p, kids = _start_and_wait_running(procs, out)
    procs.extra |= kids
    p.kill()
    p.wait(timeout=10)
    assert wait_gone(kids, 15.0) == set()
    # the recorder was told to stop (SIGTERM on its parent's death) and closed the file
    assert (out / "INCOMPLETE").exists()
    rec = read_recording(out / "recording.mcap")
    assert rec.telemetry


@pytest.mark.campaign
def test_late_robot_joins_and_is_synchronised(procs, tmp_path):
    out = tmp_path / "late"
    code, output = run_up(procs, out, "--late", "r3=15", "--duration", "90")
    assert code == 0, output
    rec = read_recording(out / "recording.mcap")
    ts = rec.timeseries(("r1", "r2", "r3", "r4"))
    i3 = ts.robots.index("r3")
    first = ts.t[np.nonzero(~np.isnan(ts["gamma"][:, i3]))[0][0]]
    assert first >= 14.0  # r3 really started late
    sp = spread(ts)
    k15 = int(np.argmin(np.abs(ts.t - (first + 0.5))))
    assert sp[k15] > 0.5  # it joined far behind the others
    assert sp[-1] < 1e-2  # and was pulled into synchronisation
    assert abs(ts["v"][-1, i3] - 3.0) < 0.05
