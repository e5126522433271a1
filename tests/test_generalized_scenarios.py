"""The four scenarios of generalized paths converge (issue 16): scenarios/waypoints.toml, racetrack.toml,
figure8.toml (smooth Delta) and offset_convoy.toml (4 robots on offset curves of one waypoint path).

For each: by 90 s the coordination spread and every path error are below 1e-3; V2 never increases from
one step to the next beyond round-off; and the numpy path and the compiled kernel agree to 1e-12."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.splines import Tabulated
from sim.engine.ideal import simulate
from sim.results.metrics import scenario_metrics, spread
from sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
NEW = ["waypoints", "racetrack", "figure8", "offset_convoy"]
COLUMNS = ("x", "y", "psi", "s", "gamma", "x1", "y1", "psi1", "v", "vd", "r", "F", "N", "V2")


def scenario(name: str):
    return load_scenario(REPO / "scenarios" / f"{name}.toml")


@pytest.fixture(scope="module", params=NEW)
def run(request):
    sc = scenario(request.param)
    res = simulate(sc, record_every=1, accelerate=True)  # every step, the compiled kernel
    assert res.engine == "numba"
    return sc, res


def test_shape(run):
    sc, _ = run
    assert all(isinstance(r.path, Tabulated) for r in sc.robots)
    assert sc.duration_s >= 90.0
    if sc.name in ("figure8", "waypoints", "offset_convoy"):
        assert sc.gains.eta > 0  # their curvature changes sign: smooth Delta
    if sc.name in ("waypoints", "offset_convoy"):
        assert len(sc.robots[0].path.points) >= 8 and sc.robots[0].path.closed
    if sc.name == "offset_convoy":
        assert len(sc.robots) == 4
        assert sorted(r.path.offset_m for r in sc.robots) == [-4.5, -1.5, 1.5, 4.5]
        assert len({r.path.points for r in sc.robots}) == 1  # one base path
        assert all(r.lam == 1.0 and r.phi == 0.0 for r in sc.robots)  # abreast: equal base arc length s


def test_converges_by_90_s(run):
    sc, res = run
    ts = res.timeseries
    after = ts.t >= 90.0 - 1e-9
    assert spread(ts)[after].max() < 1e-3
    for c in ("x1", "y1", "psi1"):
        assert np.abs(ts[c][after]).max() < 1e-3, c
    # and it started far from it
    assert spread(ts)[0] > 1.0 and np.abs(ts["y1"][0]).max() > 1.0
    m = scenario_metrics(sc, ts, res.vd_out_of_range)
    assert m["vd_out_of_range_count"] == 0 and m["v_out_of_range_samples"] == 0
    assert m["final_speed_error_max_mps"] < 1e-3


def test_offset_lanes_stay_abreast_through_the_curves():
    """Once synchronised, the four lanes' targets are on one normal of the route (equal s), and the robots
    with them: every robot within 1e-3 m of the point at distance d from the same base point."""
    sc = scenario("offset_convoy")
    res = simulate(sc, record_every=10, accelerate=True)
    ts = res.timeseries
    late = ts.t >= 90.0
    s = ts["s"][late]
    assert (s.max(axis=1) - s.min(axis=1)).max() < 1e-3
    from agent.splines import Waypoints
    base = Waypoints(sc.robots[0].path.points)
    from agent.paths import PathSet
    for i, r in enumerate(sc.robots):
        f = PathSet([base]).frame(s[:, 0])
        d = r.path.offset_m
        gap = np.hypot(ts["x"][late, i] - (f.px - d * np.sin(f.psiF)), ts["y"][late, i] - (f.py + d * np.cos(f.psiF)))
        assert gap.max() < 1e-3, (r.id, gap.max())
    # and the lanes' speeds differ through the curves, as J = 1 - d cc says
    v = ts["v"][late]
    assert (v.max(axis=1) - v.min(axis=1)).max() > 1.0


def test_V2_never_increases(run):
    _, res = run
    V2 = res.timeseries["V2"]
    assert np.all(np.isfinite(V2))
    rise = np.diff(V2, axis=0) / np.maximum(1.0, V2[:-1])
    assert rise.max() <= 1e-12, f"V2 rose by {rise.max():g} (relative)"
    assert np.all(V2[-1] < 1e-8 * V2[0])


@pytest.mark.parametrize("name", NEW)
def test_numpy_and_kernel_agree(name):
    """The first 20 s of each (the transient, where everything moves most), every step, both engines."""
    sc = scenario(name)
    a = simulate(sc, duration_s=20.0, record_every=1, accelerate=False)
    b = simulate(sc, duration_s=20.0, record_every=1, accelerate=True)
    assert (a.engine, b.engine) != ("numba", "numba") and b.engine == "numba"
    for c in COLUMNS:
        np.testing.assert_allclose(b.timeseries[c], a.timeseries[c], rtol=0, atol=1e-12, err_msg=c)
    np.testing.assert_allclose(b.final_state, a.final_state, rtol=0, atol=1e-12)
