"""The control laws: the tanh speed law (13), the kinematic law (6) and the backstepping torque (9).

The central check is that psi-ddot-d inside the torque is the exact time derivative of
psi-dot-d along the closed loop: then the yaw-rate error e = psi1-dot - psi1-dot-d obeys
e-dot = -(psi1 - delta) - k3 e (eq. 8) exactly, which finite differences of e confirm.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.closedloop import Coordination, evaluate
from agent.coordination import desired_speed, desired_speed_rate
from agent.frenet import frenet_rates, pose_from_frenet
from agent.pathfollowing import Gains, path_following
from agent.paths import Circle, Line, PathSet, SineCurvature
from agent.rk4 import rk4_step
from sim.engine.ideal import simulate
from sim.scenario import load_scenario

PAPER = "scenarios/paper.toml"
GAINS = Gains(k0=1.0, eps=2.0, k1=3.0, k2=3.0, k3=3.0, k4=2.0)  # as in scenarios/paper.toml


# ---------------------------------------------------------------- speed law (13)

@settings(max_examples=500, deadline=None)
@given(u=st.floats(allow_nan=False, allow_infinity=True),
       lam=st.floats(1e-3, 100.0), va=st.floats(1e-3, 10.0), frac=st.floats(0.0, 1.0))
def test_desired_speed_stays_in_band(u, lam, va, frac):
    vb = frac * va
    vd = float(desired_speed(np.float64(u), lam, va, vb))
    assert lam * (va - vb) <= vd <= lam * (va + vb)


@settings(max_examples=200, deadline=None)
@given(u1=st.floats(-50, 50), u2=st.floats(-50, 50), lam=st.floats(0.1, 30.0),
       va=st.floats(0.01, 5.0), frac=st.floats(0.01, 0.99))
def test_desired_speed_decreasing_and_centred(u1, u2, lam, va, frac):
    vb = frac * va
    a, b = sorted((u1, u2))
    assert desired_speed(np.float64(a), lam, va, vb) >= desired_speed(np.float64(b), lam, va, vb)
    assert desired_speed(np.float64(0.0), lam, va, vb) == lam * va
    # the saturation values are reached
    assert desired_speed(np.float64(np.inf), lam, va, vb) == lam * (va - vb)
    assert desired_speed(np.float64(-np.inf), lam, va, vb) == lam * (va + vb)


def test_desired_speed_rate_is_exact_when_neighbours_move_at_va():
    """vd-dot of (13) is exact when every neighbour's gamma-dot is va_hat (its stated assumption)."""
    lam, va, vb, deg = 7.0, 0.3, 0.12, 3
    gi_dot = 0.41  # own rate, different from va
    def u_of(t):  # L_i Gamma(t) = deg * gamma_i(t) - sum_j gamma_j(t)
        return deg * (0.2 + gi_dot * t) - (0.5 + 0.1 + 0.3 + deg * va * t)
    t, h = 0.8, 1e-5
    fd = (desired_speed(u_of(t + h), lam, va, vb) - desired_speed(u_of(t - h), lam, va, vb)) / (2 * h)
    assert desired_speed_rate(u_of(t), gi_dot, deg, lam, va, vb) == pytest.approx(fd, rel=1e-8)
    assert desired_speed_rate(u_of(t), gi_dot, 0, lam, va, vb) == 0.0


# ---------------------------------------------------------------- the kinematic law at the origin

@pytest.mark.parametrize("v,r,cc,gc,hc,F", [
    (2.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (1.3, 0.4, 0.2, 0.0, 0.0, 0.5),
    (0.7, -0.3, -0.1, 0.05, -0.02, -1.0),
    (4.0, 1.1, 0.25, -0.3, 0.7, 2.0),
])
def test_path_following_at_origin(v, r, cc, gc, hc, F):
    z = np.zeros(1)
    pf = path_following(z, z, z, np.array([v]), np.array([r]), np.array([F]), np.array([cc]), np.array([gc]),
                        np.array([hc]), GAINS)
    assert pf.sdot[0] == v
    assert pf.delta[0] == 0.0
    assert pf.Delta[0] == GAINS.k0 * abs(cc) + GAINS.eps
    assert pf.e[0] == pytest.approx(r - cc * v, abs=1e-15)
    assert pf.psi1dot_d[0] == 0.0
    assert pf.V2[0] == pytest.approx(0.5 * (r - cc * v) ** 2, abs=1e-15)


# ---------------------------------------------------------------- no 0/0 in the sin-difference quotient

def _pf(x1, y1, psi1, v=1.7, r=0.3, F=0.4, cc=0.2, gc=0.05, hc=-0.01, g=GAINS):
    a = lambda q: np.array([q], dtype=float)
    return path_following(a(x1), a(y1), a(psi1), a(v), a(r), a(F), a(cc), a(gc), a(hc), g)


@pytest.mark.parametrize("x1,y1", [(0.0, 0.0), (0.3, -1.5), (-2.0, 4.0), (1.0, 1e-12)])
def test_sin_quotient_has_no_zero_over_zero(x1, y1):
    Delta = GAINS.k0 * 0.2 + GAINS.eps
    delta = math.atan2(-y1, Delta)  # exactly the code's delta (eq. 3), so psi1 - delta == 0.0
    with np.errstate(all="raise"):
        pf = _pf(x1, y1, delta)
        assert pf.delta[0] == delta
        for name, val in pf._asdict().items():
            assert np.all(np.isfinite(val)), name
        # continuous through z = 0
        for dz in (1e-9, -1e-9):
            near = _pf(x1, y1, delta + dz)
            assert near.N[0] == pytest.approx(pf.N[0], abs=1e-6)
            assert near.psi1dot_d[0] == pytest.approx(pf.psi1dot_d[0], abs=1e-7)
    # at z = 0, (sin psi1 - sin delta)/(psi1 - delta) is cos(delta): psi1dot_d = delta-dot - y1 v cos(delta)
    ref = _pf(x1, y1, delta, g=GAINS._replace(k2=0.0))
    x1dot, y1dot, _ = frenet_rates(x1, y1, delta, 1.7, 0.3, GAINS.k1 * x1 + 1.7 * math.cos(delta), 0.2)
    Delta_dot = GAINS.k0 * 0.05 * (GAINS.k1 * x1 + 1.7 * math.cos(delta))
    delta_dot = (-y1dot * Delta + y1 * Delta_dot) / (Delta ** 2 + y1 ** 2)
    assert ref.psi1dot_d[0] == pytest.approx(delta_dot - y1 * 1.7 * math.cos(delta), rel=1e-12, abs=1e-14)


def test_sin_quotient_switch_is_smooth():
    """N and psi1dot_d as functions of psi1 across the |z/2| = 1e-4 switch: no jump beyond round-off."""
    y1 = -0.8
    delta = math.atan2(-y1, GAINS.k0 * 0.2 + GAINS.eps)
    z = np.linspace(1.9e-4, 2.1e-4, 41)  # the switch is at z = 2e-4
    N = np.array([_pf(0.4, y1, delta + zi).N[0] for zi in z])
    d = np.diff(N)
    # the increments of a smooth function on an even grid are nearly equal
    assert np.ptp(d) < 1e-10


# ---------------------------------------------------------------- psi-ddot-d is exact: e-dot = -(psi1 - delta) - k3 e

class Sample(NamedTuple):
    e: np.ndarray
    z: np.ndarray
    psi1dot_d: np.ndarray
    psi1ddot_d_implied: np.ndarray


def _laws(y, ps, gains, coord):
    """e, z = psi1 - delta, psi1dot_d and the psi-ddot-d that the torque N implies (eq. 9 solved for it)."""
    deg, nb = np.zeros(y.shape[1]), np.zeros(y.shape[1])
    ev = evaluate(y, ps, gains, coord, deg, nb)
    f = ps.frame(y[5])
    v, r = y[3], y[4]
    pf = path_following(ev.x1, ev.y1, ev.psi1, v, r, ev.F, f.cc, f.gc, f.hc, gains)
    z = ev.psi1 - pf.delta
    x1dot, _, psi1dot = frenet_rates(ev.x1, ev.y1, ev.psi1, v, r, pf.sdot, f.cc)
    sddot = gains.k1 * x1dot + ev.F * np.cos(ev.psi1) - v * np.sin(ev.psi1) * psi1dot
    implied = pf.N - f.cc * sddot - f.gc * pf.sdot ** 2 + z + gains.k3 * pf.e
    return ev, Sample(pf.e, z, pf.psi1dot_d, implied)


def _d4(q: np.ndarray, dt: float) -> np.ndarray:
    """Fourth-order central difference of a sampled series (interior points 2..-2)."""
    return (q[:-4] - 8 * q[1:-3] + 8 * q[3:-1] - q[4:]) / (12 * dt)


LAW_PATHS = {
    "circle-ccw": Circle(0.0, 5.0, 10.0, 1, -math.pi / 2),
    "circle-cw": Circle(1.0, -2.0, 4.0, -1, 0.3),
    # k0 > 0 and varying curvature of one sign: Delta = k0 |cc| + eps varies smoothly with s
    "sine-left": SineCurvature(0.0, 0.0, 0.0, 0.3, 0.2, 8.0),
    "sine-right": SineCurvature(2.0, 1.0, 1.0, -0.25, 0.2, 5.0),
    "sine-lobes": SineCurvature(0.0, 0.0, 0.5, 2 * math.pi / (4 * 6.0), 0.2, 6.0),  # cc in [0.06, 0.46]
}


def _single_robot(path, x1=5.0, y1=5.0, psi1=math.pi / 4, v=2.0, lam=1.0, va=2.0, vb=1.0):
    ps = PathSet([path])
    f = ps.frame(np.array([0.0]))
    X, Y, psi = pose_from_frenet(np.array([x1]), np.array([y1]), np.array([psi1]), f)
    y0 = np.stack([X, Y, psi, np.array([v]), np.array([0.0]), np.array([0.0])])
    return ps, Coordination(np.array([lam]), np.array([0.0]), va, vb), y0


@pytest.mark.parametrize("name", list(LAW_PATHS))
def test_yaw_rate_error_obeys_eq8_along_trajectory(name):
    ps, coord, y = _single_robot(LAW_PATHS[name])
    k = ps.frame(np.array([0.0]))
    if isinstance(LAW_PATHS[name], SineCurvature):
        assert abs(k.gc[0]) > 0.0  # Delta really varies with s here
    dt, steps = 2e-3, 2000

    def rhs(q):
        ev = evaluate(q, ps, GAINS, coord, np.zeros(1), np.zeros(1))
        return ev.deriv, ev

    es, zs, ds, dds = [], [], [], []
    for _ in range(steps):
        _, smp = _laws(y, ps, GAINS, coord)
        es.append(smp.e[0]); zs.append(smp.z[0]); ds.append(smp.psi1dot_d[0]); dds.append(smp.psi1ddot_d_implied[0])
        y, _ = rk4_step(rhs, y, dt)
    e, z, d, dd = map(np.array, (es, zs, ds, dds))
    t = np.arange(steps) * dt
    assert np.abs(e).max() > 1.0  # a real transient
    # eq. (8), from finite differences of e
    err = np.abs(_d4(e, dt) - (-z[2:-2] - GAINS.k3 * e[2:-2]))
    scale = np.maximum(1.0, np.abs(e[2:-2]))
    assert np.max(err / scale) < 2e-5          # stiff first second: the difference's own truncation
    assert np.max(err[t[2:-2] > 1.0]) < 5e-9   # afterwards: round-off level
    # the same statement about psi-ddot-d itself: the torque's psi-ddot-d is d/dt psi1dot_d
    err2 = np.abs(_d4(d, dt) - dd[2:-2])
    assert np.max(err2 / np.maximum(1.0, np.abs(dd[2:-2]))) < 5e-3  # psi1dot_d is stiffer than e early on
    assert np.max(err2[t[2:-2] > 1.0]) < 5e-9


@pytest.mark.parametrize("name", list(LAW_PATHS) + ["line"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_yaw_rate_error_obeys_eq8_pointwise(name, seed):
    """At random states (not only along one trajectory): the derivative of e along the vector field."""
    path = Line(0.0, 0.0, 0.3) if name == "line" else LAW_PATHS[name]
    rng = np.random.default_rng(seed)
    n = 64
    ps = PathSet([path] * n)
    s = rng.uniform(-30, 30, n)
    f = ps.frame(s)
    X, Y, psi = pose_from_frenet(rng.uniform(-6, 6, n), rng.uniform(-6, 6, n), rng.uniform(-3, 3, n), f)
    y = np.stack([X, Y, psi, rng.uniform(0.1, 6.0, n), rng.uniform(-2, 2, n), s])
    coord = Coordination(np.full(n, 1.0), np.zeros(n), 2.0, 1.0)
    ev, smp = _laws(y, ps, GAINS, coord)
    h = 1e-4
    shifted = [_laws(y + k * h * ev.deriv, ps, GAINS, coord)[1] for k in (-2, -1, 1, 2)]
    fd_e = (shifted[0].e - 8 * shifted[1].e + 8 * shifted[2].e - shifted[3].e) / (12 * h)
    fd_d = (shifted[0].psi1dot_d - 8 * shifted[1].psi1dot_d + 8 * shifted[2].psi1dot_d - shifted[3].psi1dot_d) / (12 * h)
    np.testing.assert_allclose(fd_e, -smp.z - GAINS.k3 * smp.e, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(fd_d, smp.psi1ddot_d_implied, rtol=1e-7, atol=1e-7)


def test_yaw_rate_error_obeys_eq8_in_paper_scenario():
    """The paper scenario through the fleet simulator (record_every=1): e recomputed from the records."""
    sc = load_scenario(PAPER)
    res = simulate(sc, duration_s=20.0, record_every=1)
    ts = res.timeseries
    dt = sc.dt_s
    ps = sc.path_set()
    t = ts.t
    for i in range(len(sc.robots)):
        one = PathSet([sc.robots[i].path])
        f = one.frame(ts["s"][:, i])
        x1, y1, psi1, v, r, F = (ts[c][:, i] for c in ("x1", "y1", "psi1", "v", "r", "F"))
        pf = path_following(x1, y1, psi1, v, r, F, f.cc, f.gc, f.hc, sc.gains)
        np.testing.assert_allclose(pf.N, ts["N"][:, i], rtol=1e-12, atol=1e-12)  # the same torque as simulated
        e, z = pf.e, psi1 - pf.delta
        err = np.abs(_d4(e, dt) - (-z[2:-2] - sc.gains.k3 * e[2:-2]))
        assert np.max(err / np.maximum(1.0, np.abs(e[2:-2]))) < 1e-5
        assert np.max(err[t[2:-2] > 2.0]) < 2e-7
        assert np.abs(e[t > 2.0]).max() > 1e-3  # the law still has something to check there
    assert ps.n == 4


@pytest.mark.parametrize("name", ["paper", "figure8", "offset_convoy", "racetrack", "rosette8"])
def test_a_robot_tick_on_floats_is_bit_identical_to_the_array_step(name):
    """RobotNode.step integrates one robot on tuples of floats (agent.rk4.rk4_step_floats, rates_one):
    the same bits as rk4_step over `evaluate` on its state array, state and evaluation alike."""
    from agent.messages import SMessage
    from agent.node import RobotNode

    sc = load_scenario(f"scenarios/{name}.toml")
    for rid in sc.robot_ids[:2]:
        node = RobotNode(sc.robot_config(rid), lambda b: None, lambda b: None)
        for j in sc.topology.neighbours(rid):
            node.receive(j, SMessage(j, 1, sc.robot(j).initial.s0, 0.0).encode(), 0.0)
        for n in range(200):
            y0 = node.state.copy()
            deg, nsum = node.neighbour_information(n * sc.dt_s)

            def rhs(y):
                ev = evaluate(y, node.path, node.cfg.gains, node.coord, float(deg), nsum)
                return ev.deriv, ev

            ref, ev_ref = rk4_step(rhs, y0, sc.dt_s)
            ev = node.step(n)
            assert np.array_equal(node.state, ref), (rid, n, node.state - ref)
            assert all(np.array_equal(a, b) for a, b in zip(ev, ev_ref)), (rid, n)
