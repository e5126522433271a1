"""V2 = V1 + e^2/2 (eq. 10) is a Lyapunov function of each robot's path following: V2-dot is (11),
so V2 never increases along the simulated closed loop (beyond round-off and RK4 error)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.closedloop import Coordination, evaluate
from agent.frenet import pose_from_frenet
from agent.pathfollowing import path_following
from agent.paths import Circle, Line, PathSet, SineCurvature
from sim.engine.ideal import simulate
from sim.results.metrics import spread
from sim.scenario import load_scenario, load_scenario_dict

PAPER = "scenarios/paper.toml"
GAINS_TABLE = {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0}  # paper.toml


def assert_nonincreasing(V2: np.ndarray) -> None:
    d = np.diff(V2, axis=0)
    worst = np.max(d / np.maximum(1.0, V2[:-1]))
    assert worst <= 1e-9, f"V2 increased by {worst:g} (relative)"


def test_paper_scenario_V2_nonincreasing():
    sc = load_scenario(PAPER)
    res = simulate(sc, record_every=1)  # the full 60 s, every step
    ts = res.timeseries
    assert ts.t[-1] == pytest.approx(60.0) and ts.t.size == 6001
    V2 = ts["V2"]
    assert np.all(np.isfinite(V2))
    assert np.max(np.abs(ts["psi1"])) < 3.0  # no heading wrap: V2 is continuous (see the xfail below)
    assert_nonincreasing(V2)
    # and it really decays: from the initial errors x1 = y1 = 5, psi1 = pi/4 to almost nothing
    assert np.all(V2[0] > 25.0)
    assert np.all(V2[-1] < 1e-6 * V2[0])


def test_paper_scenario_V2_matches_eq10():
    sc = load_scenario(PAPER)
    ts = simulate(sc, duration_s=5.0, record_every=1).timeseries
    for i, robot in enumerate(sc.robots):
        f = PathSet([robot.path]).frame(ts["s"][:, i])
        x1, y1, psi1, v, r, F = (ts[c][:, i] for c in ("x1", "y1", "psi1", "v", "r", "F"))
        pf = path_following(x1, y1, psi1, v, r, F, f.cc, f.gc, f.hc, sc.gains)
        z = psi1 - pf.delta
        np.testing.assert_allclose(ts["V2"][:, i], 0.5 * (x1 ** 2 + y1 ** 2 + z ** 2 + pf.e ** 2), rtol=1e-13)


POINT_PATHS = {
    "circle": Circle(0.0, 0.0, 6.0, 1, 0.0),
    "circle-cw": Circle(3.0, 1.0, 3.0, -1, 1.0),
    "line": Line(1.0, 1.0, -0.4),
    "sine": SineCurvature(0.0, 0.0, 0.0, 0.3, 0.2, 8.0),
    "sine-right": SineCurvature(1.0, 2.0, 2.0, -0.4, 0.3, 4.0),
}


@pytest.mark.parametrize("name", list(POINT_PATHS))
def test_V2_rate_is_eq11(name):
    """d/dt V2 along the closed-loop vector field is -k1 x1^2 - v y1^2/sqrt(y1^2+Delta^2) - k2 z^2 - k3 e^2."""
    rng = np.random.default_rng(7)
    n = 100
    ps = PathSet([POINT_PATHS[name]] * n)
    s = rng.uniform(-25, 25, n)
    f = ps.frame(s)
    X, Y, psi = pose_from_frenet(rng.uniform(-6, 6, n), rng.uniform(-6, 6, n), rng.uniform(-2.5, 2.5, n), f)
    y = np.stack([X, Y, psi, rng.uniform(0.1, 6.0, n), rng.uniform(-2, 2, n), s])
    sc = load_scenario(PAPER)
    g = sc.gains
    coord = Coordination(np.ones(n), np.zeros(n), 2.0, 1.0)
    deg = nb = np.zeros(n)
    ev = evaluate(y, ps, g, coord, deg, nb)
    h = 1e-4
    Vs = [evaluate(y + k * h * ev.deriv, ps, g, coord, deg, nb).V2 for k in (-2, -1, 1, 2)]
    dV = (Vs[0] - 8 * Vs[1] + 8 * Vs[2] - Vs[3]) / (12 * h)
    pf = path_following(ev.x1, ev.y1, ev.psi1, y[3], y[4], ev.F, f.cc, f.gc, f.hc, g)
    z = ev.psi1 - pf.delta
    v = y[3]
    rate = -g.k1 * ev.x1 ** 2 - v * ev.y1 ** 2 / np.sqrt(ev.y1 ** 2 + pf.Delta ** 2) - g.k2 * z ** 2 - g.k3 * pf.e ** 2
    np.testing.assert_allclose(dV, rate, rtol=1e-7, atol=1e-7)
    assert np.all(rate < 0)


def _fleet_dict(robots: dict, *, n: int, duration: float, va: float, vb: float, k0: float = 1.0) -> dict:
    return {
        "name": "lyap", "duration_s": duration, "dt_s": 0.01, "record_rate_hz": 100.0,
        "topology": {"generate": {"kind": "ring", "n": n, "prefix": "r"}},
        "speed": {"vmin_mps": 0.1, "vmax_mps": 6.0, "va_hat": va, "vb_hat": vb},
        "gains": dict(GAINS_TABLE, k0=k0),
        "robots": robots,
    }


def _sine_fleet() -> dict:
    """Eight scaled copies of a 4-lobe rounded square (curvature always positive), lambda = scale."""
    rng = np.random.default_rng(3)
    period, lobes, amp = 6.0, 4, 0.2  # c0 = 2 pi / 24 = 0.26 > amp: cc in [0.06, 0.46] / scale
    robots = {}
    for i in range(8):
        scale = 1.0 + 0.2 * i  # 1.0 .. 2.4
        robots[f"r{i + 1}"] = {
            "lambda": scale,
            "path": {"kind": "sine_curvature", "start": [0.0, -3.0 * scale], "heading_rad": 0.0,
                     "period_m": period * scale, "amplitude_per_m": amp / scale, "lobes": lobes},
            "initial": {"s0": float(rng.uniform(-3, 3)), "x1": float(rng.uniform(-5, 5)),
                        "y1": float(rng.uniform(-5, 5)), "psi1_rad": float(rng.uniform(-1.2, 1.2)),
                        "v_mps": float(rng.uniform(0.5, 4.0)), "r_radps": float(rng.uniform(-0.5, 0.5))},
        }
    return robots


def test_sine_fleet_V2_nonincreasing():
    sc = load_scenario_dict(_fleet_dict(_sine_fleet(), n=8, duration=30.0, va=1.5, vb=0.9))
    paths = sc.path_set()
    assert all(isinstance(p, SineCurvature) for p in paths.paths)
    res = simulate(sc, record_every=1)
    ts = res.timeseries
    assert np.max(np.abs(ts["psi1"])) < 3.0
    assert res.vd_out_of_range == 0
    V2 = ts["V2"]
    assert_nonincreasing(V2)
    assert np.all(V2[-1] < 1e-4 * V2[0])
    # Delta varied along the run (k0 > 0, varying curvature): the case that needs hc in psi-ddot-d
    f = paths.frame(ts["s"][-1])
    assert np.all(np.abs(f.gc) + np.abs(f.hc) > 0)
    assert spread(ts)[-1] < spread(ts)[0]


def _one_robot(path: dict, initial: dict, duration: float = 10.0) -> dict:
    return {
        "duration_s": duration, "dt_s": 0.01, "topology": {"robots": ["a"], "edges": []},
        "speed": {"vmin_mps": 0.1, "vmax_mps": 6.0, "va_hat": 2.0, "vb_hat": 1.0},
        "gains": GAINS_TABLE, "robots": {"a": {"path": path, "initial": initial}},
    }


def _sign_change(delta: dict | None) -> dict:
    data = _one_robot(
        {"kind": "sine_curvature", "start": [0.0, 0.0], "c0_per_m": 0.1, "amplitude_per_m": 0.3, "period_m": 8.0},
        {"x1": 5.0, "y1": 5.0, "psi1_rad": math.pi / 4, "v_mps": 2.0})
    if delta is not None:
        data["helmsman"] = delta
    return data


@pytest.mark.parametrize("eta", [0.05, 0.01, 0.2])
def test_V2_nonincreasing_when_curvature_changes_sign_with_smooth_delta(eta):
    """Was a strict xfail: Delta = k0 |cc| + eps (4) has a kink where cc changes sign, so Delta-dot, delta-dot,
    psi1dot_d and e jumped there (V2 up by ~0.57 at t = 0.3 s).  The smooth form k0 sqrt(cc^2 + eta^2) + eps
    (helmsman.delta = "smooth") has none: V2 decreases through every zero of cc."""
    sc = load_scenario_dict(_sign_change({"delta": "smooth", "eta_per_m": eta}))
    assert sc.gains.eta == eta
    ts = simulate(sc, record_every=1).timeseries
    cc = PathSet([sc.robots[0].path]).frame(ts["s"][:, 0]).cc
    assert np.count_nonzero(np.diff(np.sign(cc))) >= 4  # the target crossed zeros of cc
    assert_nonincreasing(ts["V2"])
    assert ts["V2"][-1, 0] < 1e-6 * ts["V2"][0, 0]


def test_paper_delta_still_jumps_where_curvature_changes_sign():
    """The paper's form stays the default, defect included: V2 jumps up where cc changes sign."""
    sc = load_scenario_dict(_sign_change(None))
    assert sc.gains.eta == 0.0
    ts = simulate(sc, record_every=1).timeseries
    assert np.max(np.diff(ts["V2"][:, 0])) > 0.1


@pytest.mark.parametrize("r0", [2.0, 4.0, 6.0])
def test_V2_nonincreasing_through_heading_wrap(r0):
    """Was a strict xfail: psi1 was wrapped to (-pi, pi], so when the heading error passed +-pi, z = psi1 - delta
    jumped by 2 pi and V2 by ~49 (t = 0.04 s here).  psi1 is now continuous: the robot's heading error goes
    to (r = 2, the case of the old xfail, whose RK4 stages crossed it) or past pi (r0 = 4, 6 turn it further at
    first) and comes back to 0, not to 2 pi, with V2 decreasing."""
    sc = load_scenario_dict(_one_robot({"kind": "line", "point": [0.0, 0.0], "heading_rad": 0.0},
                                       {"x1": -4.0, "y1": -5.0, "psi1_rad": 3.1, "v_mps": 3.0, "r_radps": r0}))
    ts = simulate(sc, record_every=1).timeseries
    psi1 = ts["psi1"][:, 0]
    assert psi1.max() > (math.pi if r0 > 2.0 else 3.14)  # at or past the old wrap point
    assert abs(psi1[-1]) < 1e-6
    assert_nonincreasing(ts["V2"])


@pytest.mark.parametrize("turns", [0, 2, -3])
@pytest.mark.parametrize("backwards", [math.pi - 0.05, -(math.pi - 0.05), math.pi])
def test_robot_started_backwards_turns_the_short_way(turns, backwards):
    """A pose facing (nearly) backwards, given with any number of whole turns: psi1 starts in (-pi, pi] and
    goes to 0 without passing through +-pi again; V2 decreases."""
    psi = backwards + 2.0 * math.pi * turns  # the line's heading is 0
    sc = load_scenario_dict(_one_robot({"kind": "line", "point": [0.0, 0.0], "heading_rad": 0.0},
                                       {"s0": 0.0, "x": 1.0, "y": -2.0, "psi_rad": psi, "v_mps": 2.0}))
    y0 = sc.initial_state()
    assert -math.pi < y0[2, 0] <= math.pi
    assert math.cos(y0[2, 0]) == pytest.approx(math.cos(psi), abs=1e-12)
    ts = simulate(sc, record_every=1).timeseries
    psi1 = ts["psi1"][:, 0]
    assert abs(psi1[-1]) < 1e-6
    assert np.max(np.abs(psi1)) < math.pi + 0.5  # never a full extra turn
    assert_nonincreasing(ts["V2"])
