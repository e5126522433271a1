"""The paper's Section IV reproduced by `pathsync sim`, and the shipped scenarios."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.results.report import FIGURES
from sim.results.timeseries import Timeseries

REPO = Path(__file__).resolve().parent.parent


def sim(scenario: str, out: Path, *extra: str) -> dict:
    res = subprocess.run([sys.executable, "-m", "sim.cli", "sim", scenario, "--out", str(out), *extra],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def paper_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("paper")
    return [(base / name, sim("scenarios/paper.toml", base / name)) for name in ("a", "b")]


def test_paper_speeds_spread_and_path_errors(paper_runs):
    out, m = paper_runs[0]
    for r, v in {"r1": 1.0, "r2": 2.0, "r3": 3.0, "r4": 4.0}.items():
        assert abs(m["final_speed_mps"][r] - v) < 0.01
    ts = Timeseries.read_csv(out / "timeseries.csv")
    k = int(np.argmin(np.abs(ts.t - 60.0)))
    assert ts.t[k] == pytest.approx(60.0)
    gamma = ts["gamma"][k]
    assert gamma.max() - gamma.min() < 1e-3  # gamma = s / r: the normalised spread
    for c in ("x1", "y1", "psi1"):
        assert np.abs(ts[c][k]).max() < 1e-3, c
    assert m["vd_out_of_range_count"] == 0  # checked at every control step, not only at records
    assert 0.1 <= m["vd_min_mps"] and m["vd_max_mps"] <= 6.0
    assert m["settling_time_s"]["0.001"] is not None and m["settling_time_s"]["0.001"] < 60.0


def test_same_scenario_and_seed_give_byte_identical_files(paper_runs):
    (a, _), (b, _) = paper_runs
    for name in ("timeseries.csv", "events.csv", "metrics.json", "scenario.toml"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    meta = json.loads((a / "meta.json").read_text())
    assert meta["seed"] == 1 and meta["versions"]["pathsync"]


def test_report_draws_the_five_figures(paper_runs):
    out, _ = paper_runs[0]
    res = subprocess.run([sys.executable, "-m", "sim.cli", "report", str(out)], cwd=REPO, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name


@pytest.mark.parametrize("scenario, speed", [("scenarios/line_abreast.toml", 1.5), ("scenarios/rosette8.toml", 2.0)])
def test_shipped_scenarios_synchronise(tmp_path, scenario, speed):
    m = sim(scenario, tmp_path / "run")
    assert m["final_spread"] < 1e-3
    assert all(abs(v - speed) < 0.01 for v in m["final_speed_mps"].values())
    assert all(abs(e) < 1e-3 for e in m["final_path_error_max"].values())
    assert m["vd_out_of_range_count"] == 0
