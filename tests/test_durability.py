"""Recordings survive a crash: the recorder is SIGKILLed mid-run and what it wrote is read back.

A real fleet (`pathsync up`: router, recorder, four agents) runs in real time.
The test SIGKILLs the recorder process, lets the fleet run on, then stops the
launcher with SIGINT.  The recording has no footer and its last chunk may be cut,
but everything up to at most one second before the kill must read back, with no
hole, and `pathsync export` must say what it recovered.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np

from fleetutil import REPO, alive, children_of, pathsync, read_json, wait_gone
from sim.results.recording import read_recording

PAPER = "scenarios/paper.toml"
ROBOTS = ("r1", "r2", "r3", "r4")


def cmdline(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().decode(errors="replace").split("\0")
    except FileNotFoundError:
        return []


def role_of(pid: int) -> str:
    args = cmdline(pid)
    i = args.index("sim.cli") if "sim.cli" in args else -1
    return args[i + 1] if 0 <= i < len(args) - 1 else ""


def start_fleet(procs, out: Path) -> tuple[subprocess.Popen, dict[str, int]]:
    p = procs.start(pathsync("up", PAPER, "--out", str(out), "--time-scale", "1", "--duration", "600"))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        kids = {pid: role_of(pid) for pid in children_of(p.pid)}
        if sorted(kids.values()).count("agent") == 4 and (out / "logs" / "r4.log").exists():
            # the agents are in their control loops once the recorder has telemetry of each
            time.sleep(4.0)
            procs.extra |= set(kids)
            return p, {role: pid for pid, role in kids.items() if role != "agent"}
        time.sleep(0.2)
    raise AssertionError("the fleet did not come up")


def test_sigkill_of_the_recorder_loses_at_most_the_last_second(procs, tmp_path):
    out = tmp_path / "run"
    launcher, infra = start_fleet(procs, out)
    recorder = infra["record"]
    time.sleep(3.0)
    kill_ns = time.time_ns()
    os.kill(recorder, signal.SIGKILL)
    assert wait_gone({recorder}, 5.0) == set()
    time.sleep(1.5)  # the fleet runs on without its recorder
    assert alive(launcher.pid)
    launcher.send_signal(signal.SIGINT)
    output, _ = launcher.communicate(timeout=60)
    assert launcher.returncode == 130, output.decode(errors="replace")

    rec = read_recording(out / "recording.mcap")
    assert rec.truncated
    lost_s = (kill_ns - rec.last_log_ns) / 1e9
    print(f"recovered {rec.messages} messages; the last was written {lost_s:.3f} s before the kill")
    assert 0.0 <= lost_s <= 1.0
    # every robot's telemetry, from its first sample to the kill less at most a second, without a hole
    meta = read_json(out / "meta.json")
    epoch, dt_rec = meta["epoch_unix"], 0.1  # paper.toml records at 10 Hz
    kill_t = kill_ns / 1e9 - epoch  # simulated time of the kill (time scale 1)
    ts = rec.timeseries(ROBOTS)
    assert ts.robots == ROBOTS
    for i, r in enumerate(ROBOTS):
        have = ts.t[~np.isnan(ts["v"][:, i])]
        assert have[0] == 0.0, r
        assert np.allclose(np.diff(have), dt_rec), f"{r}: a hole in the recovered telemetry"
        assert kill_t - 1.0 <= have[-1] <= kill_t + 0.05, (r, have[-1], kill_t)
    # the launcher still wrote the run directory from what was recovered, and said so
    assert meta["recording"]["truncated"] is True
    assert {p["role"]: p["returncode"] for p in meta["processes"]}["recorder"] == -signal.SIGKILL
    assert not (out / "INCOMPLETE").exists()
    assert (out / "timeseries.csv").read_text().count("\n") > 4 * 40

    # pathsync export reads the truncated recording and says what it recovered
    csv_out = tmp_path / "export.csv"
    res = subprocess.run(pathsync("export", str(out / "recording.mcap"), "--csv", str(csv_out)), cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    m = re.fullmatch(r".*recording\.mcap: truncated \((.+)\): recovered (\d+) messages, (\d+) time steps of 4 robots"
                     r" -> .*export\.csv\n", res.stdout)
    assert m, res.stdout
    assert int(m.group(2)) == rec.messages and int(m.group(3)) == ts.t.size
    assert csv_out.read_text().count("\n") == 1 + ts.t.size * 4


def test_a_recording_cut_anywhere_reads_back_up_to_the_cut(tmp_path):
    """A complete recording cut at many byte offsets (a crash mid-write) never raises, and what
    reads back grows with the offset up to the whole file."""
    from sim.fleet.recorder import Recorder

    path = tmp_path / "full.mcap"
    with open(path, "wb") as fh:
        rec = Recorder("f", fh)
        import msgpack
        for k in range(3000):
            rec.on_sample("pathsync/f/r1/telemetry", msgpack.packb({"id": "r1", "seq": k, "t": k * 0.1, "v": 1.0}),
                          10**18 + k * 10**8)
            if k % 300 == 299:
                rec.flush()
        rec.finish()
    data = path.read_bytes()
    counts = []
    for cut in np.linspace(0, len(data), 41).astype(int):
        part = tmp_path / "cut.mcap"
        part.write_bytes(data[:cut])
        got = read_recording(part)
        counts.append(len(got.telemetry.get("r1", [])))
        # a recording read as complete has everything (a cut in the summary after the data loses nothing)
        assert got.truncated or len(got.telemetry.get("r1", [])) == 3000
        assert got.truncated or cut > len(data) // 2
        seqs = [m["seq"] for m in got.telemetry.get("r1", [])]
        assert seqs == list(range(len(seqs)))  # a prefix, in order, nothing invented
    assert counts == sorted(counts) and counts[-1] == 3000
    # flushed every 300 messages: a cut loses at most the open chunk
    assert counts[-2] >= 3000 - 2 * 300
