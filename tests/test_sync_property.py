"""Proposition 2, as a property: on any connected graph and from any (moderate) initial errors
and speeds, the fleet's coordination states synchronise and every desired speed stays in
[vmin, vmax]."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.engine.ideal import simulate
from sim.results.metrics import spread
from sim.scenario import load_scenario_dict

GAINS = {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0}  # as in scenarios/paper.toml
VMIN, VMAX = 0.1, 6.0
# (va_hat, vb_hat) with lambda * (va_hat -/+ vb_hat) inside [VMIN, VMAX] for every robot:
#   circles: lambda = radius in [1.5, 3]:  [1.5 * 0.1, 3 * 1.9] = [0.15, 5.7]
#   lines:   lambda = 1:                   [0.2, 5.8]
PROFILE = {"circle": (1.0, 0.9), "line": (3.0, 2.8)}


@st.composite
def fleets(draw):
    n = draw(st.integers(3, 8))
    perm = draw(st.permutations(range(n)))
    edges = set()
    for i in range(1, n):  # random spanning tree ...
        j = draw(st.integers(0, i - 1))
        edges.add(tuple(sorted((perm[i], perm[j]))))
    others = [(a, b) for a in range(n) for b in range(a + 1, n) if (a, b) not in edges]
    if others:  # ... plus random extra edges
        edges.update(draw(st.lists(st.sampled_from(others), max_size=n, unique=True)))
    initial = [{
        "s0": draw(st.floats(-2.0, 2.0)),
        "x1": draw(st.floats(-5.0, 5.0)),
        "y1": draw(st.floats(-5.0, 5.0)),
        "psi1_rad": draw(st.floats(-1.5, 1.5)),
        "v_mps": draw(st.floats(0.5, 4.0)),
    } for _ in range(n)]
    return n, sorted(edges), initial


def _scenario(kind: str, n: int, edges, initial, duration: float):
    robots = {}
    for i in range(n):
        if kind == "circle":  # concentric circles, in-line formation (lambda = radius)
            radius = 1.5 + 1.5 * i / (n - 1)
            path = {"kind": "circle", "center": [1.0, -2.0], "radius_m": radius, "direction": "ccw",
                    "start_angle_rad": 0.3}
            lam = radius
        else:  # parallel lines 3 m apart, lambda = 1
            path = {"kind": "line", "point": [0.0, 3.0 * i], "heading_rad": 0.2}
            lam = 1.0
        robots[f"r{i}"] = {"lambda": lam, "path": path, "initial": initial[i]}
    va, vb = PROFILE[kind]
    return load_scenario_dict({
        "name": "sync", "duration_s": duration, "dt_s": 0.02, "record_rate_hz": 5.0,
        "topology": {"robots": [f"r{i}" for i in range(n)], "edges": [[f"r{a}", f"r{b}"] for a, b in edges]},
        "speed": {"vmin_mps": VMIN, "vmax_mps": VMAX, "va_hat": va, "vb_hat": vb},
        "gains": GAINS, "robots": robots,
    })


def _algebraic_connectivity(sc) -> float:
    return float(np.linalg.eigvalsh(sc.topology.laplacian.toarray())[1])  # tiny graphs: dense is fine here


def check_synchronises(kind: str, fleet) -> None:
    n, edges, initial = fleet
    probe = _scenario(kind, n, edges, initial, 1.0)
    assert probe.topology.connected
    # linearised consensus rate is vb * lambda2; 12 / rate (plus the path-following transient) is ample
    duration = 20.0 + 12.0 / (PROFILE[kind][1] * _algebraic_connectivity(probe))
    sc = _scenario(kind, n, edges, initial, round(duration, 1))
    res = simulate(sc)
    ts = res.timeseries
    sp = spread(ts)
    assert np.all(np.isfinite(ts["gamma"]))
    assert sp[-1] < 1e-2, f"spread {sp[-1]:g} after {ts.t[-1]:g} s"
    # every vd in [vmin, vmax]: checked at every step by the simulator, and in the records
    assert res.vd_out_of_range == 0
    assert VMIN <= np.min(ts["vd"]) and np.max(ts["vd"]) <= VMAX
    # and the speeds settle on the nominal ones, lambda_i * va_hat
    lam = sc.coordination().lam
    np.testing.assert_allclose(ts["v"][-1], lam * PROFILE[kind][0], rtol=0, atol=1e-2)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleet=fleets())
def test_concentric_circles_synchronise(fleet):
    check_synchronises("circle", fleet)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleet=fleets())
def test_parallel_lines_synchronise(fleet):
    check_synchronises("line", fleet)


def test_worst_graph_path8_circles():
    """The slowest graph on 8 robots (a path, lambda2 = 0.152), initial errors as in the paper."""
    n = 8
    initial = [{"s0": (-1.0) ** i * 1.5, "x1": 5.0, "y1": 5.0, "psi1_rad": 0.785, "v_mps": 2.0} for i in range(n)]
    check_synchronises("circle", (n, [(i, i + 1) for i in range(n - 1)], initial))


def test_saturated_speed_at_band_edge_is_in_range():
    robots = {f"r{i}": {"lambda": 20.0, "path": {"kind": "circle", "center": [0.0, 0.0], "radius_m": 20.0},
                        "initial": {"s0": s0, "v_mps": 4.0}} for i, s0 in enumerate([0.0, 1000.0])}
    sc = load_scenario_dict({
        "duration_s": 2.0, "dt_s": 0.01, "topology": {"robots": ["r0", "r1"], "edges": [["r0", "r1"]]},
        "speed": {"vmin_mps": VMIN, "vmax_mps": VMAX, "va_hat": 0.2, "vb_hat": 0.1}, "gains": GAINS,
        "robots": robots,
    })
    res = simulate(sc)
    vd = res.timeseries["vd"]
    assert np.max(vd) == pytest.approx(VMAX, abs=1e-12)  # saturated at the band edge (holds)
    assert res.vd_out_of_range == 0  # one-ulp excursions past the band edge are round-off
