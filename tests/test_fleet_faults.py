"""The fault model in the real fleet: crash, restart, pause and a link cut, with real processes on loopback.

Experiments 3, 6 and 7 of the fault study, run by `pathsync up` at time scale K = 5
on free ports; the `procs` fixture SIGKILLs whatever is left at teardown, even
when a test fails.  Results are read back from the recording.

"At the end" is the median over the last END_WINDOW_S simulated seconds, not the
last sample alone: on a shared 2-core machine at time scale 5 a single stall
of one process (a 20 ms stall is 0.1 s simulated) can shake the last second.
"""

from __future__ import annotations

import csv
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from fleetutil import REPO, alive, children_of, pathsync, read_json
from sim.results.metrics import spread
from sim.results.recording import read_recording

ROBOTS = ("r1", "r2", "r3", "r4")
NOMINAL = {"r1": 1.0, "r2": 2.0, "r3": 3.0, "r4": 4.0}
K = 5.0  # time scale: 10 proved too tight on this shared 2-core machine (30-45 % deadline misses, end spread 0.08)
END_WINDOW_S = 5.0


def run_up(procs, scenario: str, out: Path, *extra: str, timeout_s: float = 240.0, watch=None):
    p = procs.start(pathsync("up", scenario, "--out", str(out), "--time-scale", repr(K), *extra))
    if watch is not None:
        watch(p)
    output, _ = p.communicate(timeout=timeout_s)
    return p.returncode, output.decode(errors="replace")


def events(out: Path) -> list[tuple[float, str, str, str]]:
    with open(out / "events.csv") as fh:
        return [(float(r["t"]), r["kind"], r["robot"], r["detail"]) for r in csv.DictReader(fh)]


def end_state(ts, robots) -> dict:
    """Median spread and speeds over the last END_WINDOW_S s, over the given robots."""
    cols = [ts.robots.index(r) for r in robots]
    sel = ts.t >= ts.t[-1] - END_WINDOW_S
    g = ts["gamma"][sel][:, cols]
    sp = np.nanmax(g, axis=1) - np.nanmin(g, axis=1)
    v = ts["v"][sel][:, cols]
    return {"spread": float(np.median(sp)), "last_spread": float(sp[-1]),
            "speeds": {r: float(np.median(v[:, i])) for i, r in enumerate(robots)}, "t_end": float(ts.t[-1])}


def assert_synchronised(st: dict, robots) -> None:
    assert st["spread"] < 1e-2, st
    for r in robots:
        assert abs(st["speeds"][r] - NOMINAL[r]) < 0.02, (r, st)


def pid_watcher(robot: str, found: dict):
    """Find the launcher's agent process for `robot`, then note the wall time at which it is gone."""

    def watch(p: subprocess.Popen) -> None:
        deadline = time.monotonic() + 120
        pid = None
        while time.monotonic() < deadline and p.poll() is None:
            for c in children_of(p.pid):
                try:
                    cmd = Path(f"/proc/{c}/cmdline").read_bytes().split(b"\0")
                except OSError:
                    continue
                if b"agent" in cmd and b"--robot" in cmd and cmd[cmd.index(b"--robot") + 1] == robot.encode():
                    pid = c
            if pid is not None:
                break
            time.sleep(0.05)
        found["pid"] = pid
        while pid is not None and time.monotonic() < deadline and p.poll() is None:
            if not alive(pid):
                found["gone_wall"] = time.time()
                return
            time.sleep(0.01)

    return watch


@pytest.mark.campaign
def test_crash_survivors_resynchronise(procs, tmp_path):
    out = tmp_path / "crash"
    found: dict = {}
    code, output = run_up(procs, "scenarios/faults/crash.toml", out, watch=pid_watcher("r2", found))
    assert code == 0, output
    meta = read_json(out / "meta.json")
    r2 = [p for p in meta["processes"] if p["role"] == "agent" and p["name"] == "r2"]
    assert len(r2) == 1 and r2[0]["pid"] == found["pid"] and r2[0]["returncode"] == -9
    # the PID is gone right after the crash time (epoch + 20 s / K)
    crash_wall = meta["epoch_unix"] + 20.0 / K
    lag = found["gone_wall"] - crash_wall
    print(f"crash: r2 pid {found['pid']} gone {lag * 1000:.0f} ms after the crash time")
    assert -0.02 < lag < 0.3, lag
    assert meta["seed"] == 1 and meta["faults"]["seed"] == 1
    assert meta["faults"]["table"]["crash"] == [{"robot": "r2", "at_s": 20.0}]
    ev = events(out)
    crash = [e for e in ev if e[1] == "crash"]
    assert len(crash) == 1 and crash[0][2] == "r2" and abs(crash[0][0] - 20.0) < 0.5
    dropped = {(e[2], e[3].split(":")[0]) for e in ev if e[1] == "neighbour_dropped"}
    assert {("r1", "r2"), ("r3", "r2")} <= dropped
    rec = read_recording(out / "recording.mcap")
    ts = rec.timeseries(ROBOTS)
    i2 = ts.robots.index("r2")
    last_r2 = ts.t[np.nonzero(~np.isnan(ts["gamma"][:, i2]))[0][-1]]
    assert 19.5 <= last_r2 <= 20.5
    survivors = ("r1", "r3", "r4")
    st = end_state(ts, survivors)
    print(f"crash: survivors at the end {st}")
    assert st["t_end"] > 79.0
    assert_synchronised(st, survivors)


@pytest.mark.campaign
def test_restart_rejoins_and_fleet_resynchronises(procs, tmp_path):
    out = tmp_path / "restart"
    code, output = run_up(procs, "scenarios/faults/restart.toml", out)
    assert code == 0, output
    meta = read_json(out / "meta.json")
    r3 = [p for p in meta["processes"] if p["role"] == "agent" and p["name"] == "r3"]
    assert len(r3) == 2, r3
    assert r3[0]["pid"] != r3[1]["pid"]
    assert r3[0]["returncode"] == -9 and r3[1]["returncode"] == 0
    assert not alive(r3[1]["pid"])
    ev = events(out)
    kinds = [(e[1], e[2]) for e in ev if e[1] in ("crash", "restart")]
    assert kinds == [("crash", "r3"), ("restart", "r3")]
    restart = next(e for e in ev if e[1] == "restart")
    assert f"pid={r3[1]['pid']}" in restart[3] and restart[3].startswith("fresh")
    start = [e for e in ev if e[1] == "start" and e[2] == "r3"]
    assert len(start) == 2
    print(f"restart: restart event at t = {restart[0]:.3f}, new process on the wire from t = {start[1][0]:.3f} "
          f"({start[1][3]})")
    readmitted = {e[2] for e in ev if e[1] == "neighbour_readmitted" and e[3] == "r3" and e[0] > 15.0}
    assert readmitted == {"r2", "r4"}
    rec = read_recording(out / "recording.mcap")
    ts = rec.timeseries(ROBOTS)
    i3 = ts.robots.index("r3")
    t3 = ts.t[~np.isnan(ts["gamma"][:, i3])]
    assert not ((t3 > 10.5) & (t3 < 15.0)).any()  # down between crash and restart
    assert (t3 > 15.0).sum() > 0.8 * (ts.t[-1] - start[1][0]) * 10  # and back, recorded at 10 Hz
    st = end_state(ts, ROBOTS)
    print(f"restart: fleet at the end {st}")
    assert st["t_end"] > 89.0
    assert_synchronised(st, ROBOTS)


@pytest.mark.campaign
def test_restart_resume_starts_from_the_crashed_state(procs, tmp_path):
    sc = copy_scenario(tmp_path, "restart.toml", "resume", {'state = "fresh"': 'state = "resume"'})
    out = tmp_path / "resume"
    code, output = run_up(procs, str(sc), out, "--no-compare")
    assert code == 0, output
    ev = events(out)
    restart = next(e for e in ev if e[1] == "restart")
    assert restart[3].startswith("resume from t=")
    rec = read_recording(out / "recording.mcap")
    r3 = rec.telemetry["r3"]
    before = [m for m in r3 if m["t"] <= 10.5][-1]
    after = next(m for m in r3 if m["t"] > 15.0)
    print(f"resume: r3 s = {before['s']:.3f} at t = {before['t']:.1f} (crash), "
          f"s = {after['s']:.3f} at t = {after['t']:.1f} (first sample after the restart)")
    assert abs(after["s"] - before["s"]) < 1.0  # not from s0 = 0
    assert abs(after["x"] - before["x"]) < 1.0 and abs(after["y"] - before["y"]) < 1.0
    st = end_state(rec.timeseries(ROBOTS), ROBOTS)
    print(f"resume: fleet at the end {st}")
    assert_synchronised(st, ROBOTS)


def test_pause_others_carry_on_and_paused_robot_recovers(procs, tmp_path):
    out = tmp_path / "pause"
    code, output = run_up(procs, "scenarios/faults/pause.toml", out)
    assert code == 0, output
    meta = read_json(out / "meta.json")
    r3 = [p for p in meta["processes"] if p["role"] == "agent" and p["name"] == "r3"]
    assert len(r3) == 1 and r3[0]["returncode"] == 0  # the same process, stopped and continued
    ev = events(out)
    assert [(e[1], e[2]) for e in ev if e[1] in ("pause", "unpause")] == [("pause", "r3"), ("unpause", "r3")]
    pause_t = next(e[0] for e in ev if e[1] == "pause")
    unpause_t = next(e[0] for e in ev if e[1] == "unpause")
    assert abs(pause_t - 20.0) < 0.5 and abs(unpause_t - 25.0) < 0.5
    # r3 went on from the current tick: about 5 s of ticks (500) were never run.  (The `resync`
    # event itself may be lost on the wire right after SIGCONT, events being best effort: the log has it.)
    assert "resync tick" in (out / "logs" / "r3.log").read_text()
    m = read_json(out / "metrics.json")
    skipped = m["robots"]["r1"]["ticks"] - m["robots"]["r3"]["ticks"]
    print(f"pause: r3 ran {skipped} ticks fewer than r1; resync event recorded: "
          f"{any(e[1] == 'resync' and e[2] == 'r3' for e in ev)}")
    assert 400 <= skipped <= 600
    rec = read_recording(out / "recording.mcap")
    ts = rec.timeseries(ROBOTS)
    win = (ts.t > pause_t + 0.3) & (ts.t < unpause_t - 0.1)
    counts = {r: int((~np.isnan(ts["gamma"][win, ts.robots.index(r)])).sum()) for r in ROBOTS}
    expected = int(win.sum())
    print(f"pause: telemetry samples during the pause {counts} of {expected}")
    assert counts["r3"] == 0  # the paused robot's telemetry stops
    for r in ("r1", "r2", "r4"):
        assert counts[r] >= 0.9 * expected, (r, counts)  # the others' continues
    # the others carried on at speed while r3 was stopped
    mid = win & (ts.t > pause_t + 2.0)
    for r in ("r1", "r2", "r4"):
        assert np.nanmin(ts["v"][mid, ts.robots.index(r)]) > 0.5 * NOMINAL[r]
    st = end_state(ts, ROBOTS)
    print(f"pause: fleet at the end {st}")
    assert st["t_end"] > 69.0
    assert_synchronised(st, ROBOTS)


def copy_scenario(tmp_path: Path, name: str, new_name: str, replace: dict[str, str], faults: str | None = None) -> Path:
    """scenarios/faults/NAME as NEW_NAME in tmp_path (own fleet key, topology by absolute path)."""
    text = (REPO / "scenarios/faults" / name).read_text()
    if faults is not None:
        text = text.split("# -- faults")[0] + faults
    text = text.replace('topology = "../topologies/ring4.toml"',
                        f'topology = "{(REPO / "scenarios/topologies/ring4.toml").as_posix()}"')
    old = name.removesuffix(".toml")
    text = text.replace(f'fleet = "faults-{old}"', f'fleet = "faults-{new_name}"')
    text = text.replace(f'name = "faults-{old}"', f'name = "faults-{new_name}"')
    for a, b in replace.items():
        assert a in text, a
        text = text.replace(a, b)
    out = tmp_path / f"{new_name}.toml"
    out.write_text(text)
    return out


CUT_FAULTS = """
# -- faults --
[[faults.cut]]
link = "r1->r2"            # one direction only: r2 never hears r1, r1 still hears r2
"""


def test_one_way_cut_reaches_one_neighbour_and_not_the_other(procs, tmp_path):
    sc = copy_scenario(tmp_path, "loss.toml", "cut1", {}, faults=CUT_FAULTS)
    out = tmp_path / "cut"
    code, output = run_up(procs, str(sc), out, "--duration", "20", "--no-compare")
    assert code == 0, output
    m = read_json(out / "metrics.json")
    rx = {r: m["robots"][r]["rx"] for r in ROBOTS}
    print(f"cut: rx counters {rx}")
    assert rx["r2"].get("r1", 0) == 0  # r2 never received r1's s
    assert rx["r2"]["r3"] > 800
    assert rx["r1"]["r2"] > 800  # while r1 still received r2's
    assert rx["r4"]["r1"] > 800  # and r1's s reached its other neighbour
    ev = events(out)
    cuts = [e for e in ev if e[1] == "cut"]
    assert [(e[2], e[3]) for e in cuts] == [("r2", "r1->r2 cut")]
    link = [e for e in ev if e[1] == "link_faults" and e[2] == "r2"]
    assert link and "cut=" in link[0][3] and not link[0][3].startswith("received=0")
    meta = read_json(out / "meta.json")
    assert meta["faults"]["table"] == {"cut": [{"link": "r1->r2"}]}
