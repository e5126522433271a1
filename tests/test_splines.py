"""Laws of the path tables (agent/splines.py) on any input: hypothesis-generated waypoint routes and
curvature data."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agent.paths import PathSet
from agent.splines import Waypoints
from agent.tables import Nodes, build_table, hermite_coefficients, table_nodes

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)


@SETTINGS
@given(st.lists(st.tuples(finite, finite, finite), min_size=2, max_size=2), st.floats(min_value=0.01, max_value=5.0))
def test_hermite_quintic_meets_its_end_data(ends, h):
    (c0, g0, q0), (c1, g1, q1) = ends
    a = hermite_coefficients(np.array([0.0, h]), np.array([c0, c1]), np.array([g0, g1]), np.array([q0, q1]))[0]
    p = np.polynomial.Polynomial(a)
    for poly, (v0, v1) in ((p, (c0, c1)), (p.deriv(), (g0, g1)), (p.deriv(2), (q0, q1))):
        scale = 1.0 + abs(v0) + abs(v1)
        assert abs(poly(0.0) - v0) < 1e-12 * scale
        assert abs(poly(h) - v1) < 1e-9 * scale * max(1.0, 1.0 / h ** 2)


@SETTINGS
@given(st.lists(st.tuples(finite, finite, finite), min_size=3, max_size=30), finite, finite)
def test_table_is_self_consistent(data, psi0, x0):
    """Whatever the knot data, the table's cc, psiF and p are continuous at the knots and p' = exp(i psiF)."""
    h = np.array([0.05 + abs(d[0]) * 0.1 for d in data])
    s = np.concatenate([[0.0], np.cumsum(h)])[:len(data)]
    cc, gc, hc = (np.array([d[k] for d in data]) * 0.3 for k in range(3))
    from agent.splines import _Bare
    t = build_table(Nodes(s, cc, gc, hc, psi0, x0, 0.0), False)
    ps = PathSet([_Bare(t)])
    k = t.knots[1:-1]
    a, b = ps.frame(k - 1e-12), ps.frame(k + 1e-12)
    for f, tol in (("px", 1e-10), ("py", 1e-10), ("psiF", 1e-10), ("cc", 1e-10), ("gc", 1e-9)):
        assert np.max(np.abs(getattr(a, f) - getattr(b, f)), initial=0.0) < tol, f
    # hc, whose own slope may reach 1e5 per m^3 on these short segments: each segment's quintic ends with the
    # next one's (cc, gc, hc)
    co, h = t.coef[:-1], np.diff(t.knots)
    end = [sum(co[:, j] * h ** j for j in range(6)), sum(j * co[:, j] * h ** (j - 1) for j in range(1, 6)),
           sum(j * (j - 1) * co[:, j] * h ** (j - 2) for j in range(2, 6))]
    kn = table_nodes(t)
    assert np.all(np.isin(s, t.knots))  # refined, never moved: the given knots are knots of the table
    for e, start, data in zip(end, (kn.cc, kn.gc, kn.hc), ("cc", "gc", "hc")):
        np.testing.assert_allclose(e, start[1:], rtol=1e-9, atol=1e-9, err_msg=data)
    # p is the integral of exp(i psiF): from knot to knot, and beyond the ends, by 64-node Gauss-Legendre
    # of the frame's own psiF over each segment
    xg, wg = np.polynomial.legendre.leggauss(64)
    edges = np.concatenate([[t.knots[0] - 1.0], t.knots, [t.knots[-1] + 1.0]])
    z = 0j
    f_start = ps.frame(edges[:1])
    for lo, hi in zip(edges[:-1], edges[1:]):
        u = 0.5 * (lo + hi) + 0.5 * (hi - lo) * xg
        z += 0.5 * (hi - lo) * np.sum(wg * np.exp(1j * ps.frame(u).psiF))
        f = ps.frame(np.array([hi]))
        assert abs(complex(f.px[0] - f_start.px[0], f.py[0] - f_start.py[0]) - z) < 1e-10 * (1 + abs(z))


@st.composite
def star_routes(draw):
    """A closed route around the origin: n >= 6 points at increasing angles and radii in [10, 30] m."""
    n = draw(st.integers(min_value=6, max_value=14))
    radii = draw(st.lists(st.floats(min_value=10.0, max_value=30.0), min_size=n, max_size=n))
    jitter = draw(st.lists(st.floats(min_value=-0.3, max_value=0.3), min_size=n, max_size=n))
    ang = [2 * math.pi * (k + jitter[k]) / n for k in range(n)]
    return tuple((r * math.cos(a), r * math.sin(a)) for r, a in zip(radii, ang))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])  # each builds a spline
@given(star_routes())
def test_any_closed_route_is_a_c2_path_through_its_points(route):
    try:
        path = Waypoints(route)
    except ValueError as exc:  # a spline with (nearly) a cusp is refused, with a reason
        assert "cusp" in str(exc)
        return
    assert np.max(np.abs(PathSet([path]).frame(np.linspace(0, path.table.length, 5001)).cc)) <= 10.5
    t = path.table
    ps = PathSet([path])
    # closed: the seam joins with no jump, and the tangent turns by a whole number of turns
    a, b = ps.frame(np.array([-1e-12, t.length - 1e-12])), ps.frame(np.array([1e-12, t.length + 1e-12]))
    # (the table integrates its interpolated curvature: on these deliberately wild routes the lap closes to
    # ~1e-7 m, on the shipped ones to ~1e-11 m)
    assert np.all(np.abs(b.px - a.px) < 1e-6) and np.all(np.abs(b.py - a.py) < 1e-6)
    assert np.all(np.abs(b.cc - a.cc) < 1e-7)
    assert abs(t.turn / (2 * math.pi) - round(t.turn / (2 * math.pi))) < 1e-8
    assert math.hypot(t.px[-1] - t.px[0], t.py[-1] - t.py[0]) < 1e-6
    # arc length: |p'| = 1
    u = np.linspace(0.01, t.length - 0.01, 2001)  # (the seam, where p may jump by its closure error ~1e-11 m,
    e = 1e-3                                         # is checked above)
    g = [ps.frame(u + k * e) for k in (-2, -1, 1, 2)]
    dx = (g[0].px - 8 * g[1].px + 8 * g[2].px - g[3].px) / (12 * e)
    dy = (g[0].py - 8 * g[1].py + 8 * g[2].py - g[3].py) / (12 * e)
    assert np.max(np.abs(np.hypot(dx, dy) - 1.0)) < 1e-7  # (fourth-order differences on a wild route)
    # through every waypoint (to the nearest of 20001 samples refined by the sample spacing)
    f = ps.frame(np.linspace(0.0, t.length, 20001))
    step = t.length / 20000
    for x, y in route:
        assert np.min(np.hypot(f.px - x, f.py - y)) < step
