"""`difference_from_sim` of a fleet run: against `pathsync sim`, capped for long runs."""

from __future__ import annotations

from pathlib import Path

import pytest

import sim.fleet.outcome as launcher
from sim.engine.ideal import kernel_cached, simulate
from sim.scenario import load_scenario

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def test_a_run_compared_with_itself_differs_by_nothing_and_long_runs_are_compared_up_to_the_cap(monkeypatch):
    sc = load_scenario(PAPER)
    # the engine compare_with_sim takes (the kernel when it is cached): the same engine differs by nothing
    ts = simulate(sc, duration_s=4.0, accelerate=True if kernel_cached() else None).timeseries
    full = launcher.compare_with_sim(sc, ts, 4.0)
    assert full["t_compared_s"] == pytest.approx(4.0)
    assert full["max_abs_gamma_diff"] == 0.0 and full["max_abs_speed_diff_mps"] == 0.0
    # a run longer than the cap is re-simulated only up to it, and says so
    monkeypatch.setattr(launcher, "COMPARE_MAX_S", 1.5)
    capped = launcher.compare_with_sim(sc, ts, 4.0)
    assert capped["t_compared_s"] == pytest.approx(1.5)
    assert capped["max_abs_gamma_diff"] == 0.0
    # and a fleet that drifted shows it
    drifted = ts.__class__(ts.t, ts.robots, {c: (a + 0.25 if c == "v" else a) for c, a in ts.data.items()})
    off = launcher.compare_with_sim(sc, drifted, 4.0)
    assert off["final_speed_diff_mps"] == {r: pytest.approx(0.25) for r in ts.robots}
