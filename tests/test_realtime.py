"""A fleet that cannot keep up says so (issue 18): real `pathsync up` runs, judged by sim.fleet.judge.

The overload: a ring of 24 robots at a 50 Hz control rate and time scale 10 asks for
24 x 500 ticks per second of wall time, several times what two cores can run (about
0.6 ms of CPU per tick and robot, docs/benchmarks.md): within a second of the epoch every
robot is behind.  The honest run: the paper's four robots at time scale 5.  Like every fleet
test, run them under the shared heavy-run lock (flock ... pytest).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from fleetutil import REPO, pathsync, read_json

def ring(path: Path, n: int, duration_s: float) -> Path:
    spec = importlib.util.spec_from_file_location("ringfleet", REPO / "bench" / "ringfleet.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.write_ring_scenario(path, n, duration_s=duration_s)


def up(procs, scenario, out: Path, *extra: str, timeout_s: float = 180.0) -> tuple[int, str]:
    p = procs.start(pathsync("up", str(scenario), "--out", str(out), "--no-compare", *extra))
    output, _ = p.communicate(timeout=timeout_s)
    return p.returncode, output.decode(errors="replace")


def no_spread_of_zero(metrics: dict) -> None:
    """No metric claims a spread of 0: a spread is a number of two robots or more, or None with a reason."""
    sp = metrics["final_spread"]
    if sp is None:
        assert metrics["final_spread_reason"].endswith("a spread needs two")
    else:
        assert sp > 0
    assert metrics["settling_time_s"]["0.001"] is None or metrics["settling_time_s"]["0.001"] <= metrics["t_final_s"]


def test_an_overloaded_fleet_is_caught(procs, tmp_path):
    scenario = ring(tmp_path / "ring24.toml", 24, duration_s=20.0)
    out = tmp_path / "run"
    code, output = up(procs, scenario, out, "--time-scale", "10")
    assert code == 3, output
    # the warning, while the fleet ran (before the summary line)
    warn = output.index("pathsync up: warning: the fleet is falling behind real time x 10: ")
    assert warn < output.index(f"wrote {out}")
    assert "try a lower --time-scale or fewer robots" in output[warn:]
    assert "pathsync up: the run did not hold real time x 10:" in output
    m = read_json(out / "metrics.json")
    rt = m["realtime"]
    assert rt["held"] is False
    text = "\n".join(rt["reasons"])
    assert "fell behind real time x 10" in text and "deadline misses: " in text, text
    assert rt["max_lag_wall_s"] > 0.5 and rt["deadline_miss_fraction_max"] > 0.5
    for r in rt["reasons"]:
        assert f"  - {r}" in output  # every reason, with its numbers, in the final summary
    no_spread_of_zero(m)
    assert m["t_final_reason"] == "the end of the run" or m["t_final_s"] < 20.0
    # the summary line never shows a spread of 0 either
    line = next(ln for ln in output.splitlines() if ln.startswith(f"wrote {out}"))
    assert "final spread 0," not in line


def test_allow_lag_accepts_the_run_and_still_records_why(procs, tmp_path):
    scenario = ring(tmp_path / "ring16.toml", 16, duration_s=10.0)
    out = tmp_path / "run"
    code, output = up(procs, scenario, out, "--time-scale", "10", "--allow-lag")
    assert code == 0, output
    rt = read_json(out / "metrics.json")["realtime"]
    assert rt["held"] is False and rt["reasons"]
    assert "pathsync up: the run did not hold real time x 10:" in output


def test_an_honest_run_still_passes(procs, tmp_path):
    out = tmp_path / "paper"
    code, output = up(procs, REPO / "scenarios" / "paper.toml", out, "--time-scale", "5")
    assert code == 0, output
    assert "warning" not in output and "did not hold" not in output
    m = read_json(out / "metrics.json")
    rt = m["realtime"]
    assert rt["held"] is True and rt["reasons"] == [], rt["reasons"]
    assert rt["deadline_miss_fraction_max"] < 0.2 and rt["max_lag_wall_s"] < 0.5
    assert rt["received_fraction_min"] > 0.99
    assert all(p["telemetry_last_t_s"] == pytest.approx(60.0) for p in rt["robots"].values())
    assert m["t_final_s"] == pytest.approx(60.0) and m["t_final_reason"] == "the end of the run"
    assert m["robots_without_data"] == [] and 0 < m["final_spread"] < 1e-2
    json.dumps(m, allow_nan=False)  # every number is a number
