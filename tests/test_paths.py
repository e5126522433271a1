"""Path geometry: p(s), psiF, cc, gc and hc agree with each other through finite differences.

For every path, s is arc length, so dp/ds = (cos psiF, sin psiF) with |dp/ds| = 1, and
cc = dpsiF/ds, gc = dcc/ds, hc = dgc/ds.  Central differences of step h have a truncation
error ~ h^2/6 * (third derivative); the tolerances below are a few times that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from agent.paths import Circle, Line, PathSet, SineCurvature

TWO_PI = 2.0 * math.pi


def wrapped(a):
    """a wrapped to (-pi, pi] (independent of agent.frenet.wrap_angle)."""
    return np.angle(np.exp(1j * np.asarray(a)))


PATHS = {
    "circle-ccw": Circle(1.0, -2.0, 5.0, 1, 0.3),
    "circle-cw": Circle(-3.0, 4.0, 2.5, -1, -1.2),
    "circle-ccw-small": Circle(0.0, 0.0, 0.7, 1, 2.0),
    "line": Line(1.5, -0.5, 0.7),
    "line-backwards": Line(-4.0, 2.0, -2.5),
    "sine-c0": SineCurvature(1.0, -2.0, 0.3, 0.2, 0.5, 7.0),
    "sine-c0-negative": SineCurvature(-1.0, 3.0, -2.0, -0.15, 0.4, 4.5),
    "sine-c0-zero": SineCurvature(0.0, 0.0, 1.0, 0.0, 0.8, 3.0),
    "sine-lobes-3": SineCurvature(2.0, 1.0, 0.4, TWO_PI / (3 * 6.0), 0.6, 6.0),
    "sine-lobes-5": SineCurvature(0.0, 0.0, 0.0, TWO_PI / (5 * 4.0), 1.1, 4.0),
}

S_RANGES = {
    "moderate": np.linspace(-13.0, 21.0, 701) + 0.0123,
    "negative": np.linspace(-95.0, -60.0, 401) + 0.0071,
}


def frames(path, s, h):
    ps = PathSet([path])
    return ps.frame(s), ps.frame(s + h), ps.frame(s - h)


def d4(ps: PathSet, field: str, s: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central difference of one Frame field (truncation ~ h^4/30 f^(5))."""
    g = [getattr(ps.frame(s + k * h), field) for k in (-2, -1, 1, 2)]
    return (g[0] - 8 * g[1] + 8 * g[2] - g[3]) / (12 * h)


def check_chain(ps: PathSet, s: np.ndarray, h: float, atol: float) -> None:
    """cc = dpsiF/ds, gc = dcc/ds, hc = dgc/ds."""
    f = ps.frame(s)
    np.testing.assert_allclose(d4(ps, "psiF", s, h), f.cc, rtol=0, atol=atol)
    np.testing.assert_allclose(d4(ps, "cc", s, h), f.gc, rtol=0, atol=atol)
    np.testing.assert_allclose(d4(ps, "gc", s, h), f.hc, rtol=0, atol=atol)


def cases():
    for name in PATHS:
        for rng in S_RANGES:
            yield pytest.param(name, rng, id=f"{name}-{rng}")


@pytest.mark.parametrize("name,rng", list(cases()))
def test_tangent_is_derivative_of_point(name, rng):
    path, s, h = PATHS[name], S_RANGES[rng], 1e-4
    f, fp, fm = frames(path, s, h)
    dx = (fp.px - fm.px) / (2 * h)
    dy = (fp.py - fm.py) / (2 * h)
    np.testing.assert_allclose(np.hypot(dx, dy), 1.0, rtol=0, atol=1e-8)  # arc length
    np.testing.assert_allclose(wrapped(np.arctan2(dy, dx) - f.psiF), 0.0, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name,rng", list(cases()))
def test_curvature_chain(name, rng):
    # psiF is not wrapped (it is a continuous function of s), so it can be differenced directly
    check_chain(PathSet([PATHS[name]]), S_RANGES[rng], 1e-3, 1e-10)


@pytest.mark.parametrize("name", [n for n in PATHS if n.startswith("sine")])
@pytest.mark.parametrize("periods", [40, 1000, -700])
def test_sine_far_from_origin(name, periods):
    """Many periods away (either side) the derivatives still agree (h larger: s is large)."""
    path = PATHS[name]
    s = periods * path.period + np.linspace(0.0, path.period, 97)  # includes both period seams
    h = 1e-3
    f, fp, fm = frames(path, s, h)
    dx = (fp.px - fm.px) / (2 * h)
    dy = (fp.py - fm.py) / (2 * h)
    assert np.all(np.isfinite(f.px)) and np.all(np.isfinite(f.py))
    np.testing.assert_allclose(np.hypot(dx, dy), 1.0, rtol=0, atol=1e-6)
    np.testing.assert_allclose(wrapped(np.arctan2(dy, dx) - f.psiF), 0.0, rtol=0, atol=1e-6)
    check_chain(PathSet([path]), s, 3e-3, 1e-9)


@pytest.mark.parametrize("name", [n for n in PATHS if n.startswith("sine")])
def test_sine_continuous_at_period_seams(name):
    path = PATHS[name]
    ps = PathSet([path])
    k = np.array([-50, -3, -1, 0, 1, 2, 9, 300], dtype=float)
    seam = k * path.period
    eps = 1e-9 * np.maximum(1.0, np.abs(seam))
    left, mid, right = ps.frame(seam - eps), ps.frame(seam), ps.frame(seam + eps)
    # across the seam the point moves by 2 eps along the tangent, with no jump
    np.testing.assert_allclose(right.px - left.px, 2 * eps * np.cos(mid.psiF), rtol=0, atol=1e-11)
    np.testing.assert_allclose(right.py - left.py, 2 * eps * np.sin(mid.psiF), rtol=0, atol=1e-11)


def _quad_point(path: SineCurvature, s: float) -> tuple[float, float]:
    """p(s) by adaptive quadrature of (cos psiF, sin psiF), split at the period seams."""
    def psi(u):
        return path.heading + SineCurvature.tangent_angle(u, path.c0, path.amplitude, path.period)
    lo, hi, sign = (0.0, s, 1.0) if s >= 0 else (s, 0.0, -1.0)
    cuts = [lo] + [k * path.period for k in range(math.ceil(lo / path.period), math.floor(hi / path.period) + 1)
                   if lo < k * path.period < hi] + [hi]
    x = y = 0.0
    for a, b in zip(cuts[:-1], cuts[1:]):
        x += quad(lambda u: math.cos(psi(u)), a, b, epsabs=1e-12, epsrel=1e-12, limit=200)[0]
        y += quad(lambda u: math.sin(psi(u)), a, b, epsabs=1e-12, epsrel=1e-12, limit=200)[0]
    return path.x0 + sign * x, path.y0 + sign * y


@pytest.mark.parametrize("name", [n for n in PATHS if n.startswith("sine")])
@pytest.mark.parametrize("s", [0.0, 0.37, 2.9, 11.1, 33.3, -0.2, -5.5, -26.0])
def test_sine_point_matches_quadrature(name, s):
    path = PATHS[name]
    f = PathSet([path]).frame(np.array([s]))
    x, y = _quad_point(path, s)
    assert f.px[0] == pytest.approx(x, abs=1e-9)
    assert f.py[0] == pytest.approx(y, abs=1e-9)
    assert f.psiF[0] == pytest.approx(path.heading + SineCurvature.tangent_angle(s, path.c0, path.amplitude, path.period), abs=1e-12)


@pytest.mark.parametrize("lobes,period,amplitude", [(2, 5.0, 0.7), (3, 6.0, 0.6), (4, 2.5, 1.4), (7, 3.0, 0.9)])
def test_sine_lobes_closes(lobes, period, amplitude):
    path = SineCurvature(1.3, -0.4, 0.8, TWO_PI / (lobes * period), amplitude, period)
    ps = PathSet([path])
    L = lobes * period
    s = np.array([0.0, L, -L, 5 * L])
    f = ps.frame(s)
    np.testing.assert_allclose(f.px, path.x0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.py, path.y0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.psiF - f.psiF[0], [0.0, TWO_PI, -TWO_PI, 5 * TWO_PI], rtol=0, atol=1e-9)
    np.testing.assert_allclose(f.cc, f.cc[0], rtol=0, atol=1e-12)
    # the whole path is periodic with period L, and not with any shorter whole number of periods
    u = np.linspace(-L, 2 * L, 301) + 0.017
    a, b = ps.frame(u), ps.frame(u + L)
    np.testing.assert_allclose(b.px, a.px, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.py, a.py, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.psiF - a.psiF, TWO_PI, rtol=0, atol=1e-9)
    for k in range(1, lobes):
        c = ps.frame(np.array([k * period]))
        assert math.hypot(c.px[0] - path.x0, c.py[0] - path.y0) > 1e-3


@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize("radius", [0.5, 5.0, 20.0])
def test_circle_geometry(direction, radius):
    c = Circle(2.0, -1.0, radius, direction, 0.4)
    s = np.linspace(-3 * radius, 10 * radius, 211)
    f = PathSet([c]).frame(s)
    np.testing.assert_allclose(np.hypot(f.px - 2.0, f.py + 1.0), radius, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f.cc, direction / radius, rtol=0, atol=0)
    np.testing.assert_array_equal(f.gc, 0.0)
    np.testing.assert_array_equal(f.hc, 0.0)
    # s = 0 at start_angle; the turning sense is the direction
    f0 = PathSet([c]).frame(np.array([0.0, 0.5 * math.pi * radius]))
    assert f0.px[0] == pytest.approx(2.0 + radius * math.cos(0.4), abs=1e-12)
    assert f0.py[0] == pytest.approx(-1.0 + radius * math.sin(0.4), abs=1e-12)
    assert f0.px[1] == pytest.approx(2.0 + radius * math.cos(0.4 + direction * 0.5 * math.pi), abs=1e-12)
    assert f0.py[1] == pytest.approx(-1.0 + radius * math.sin(0.4 + direction * 0.5 * math.pi), abs=1e-12)
    # the circle closes after one circumference with the tangent turned by +-2 pi
    g = PathSet([c]).frame(np.array([0.0, TWO_PI * radius]))
    assert g.px[1] == pytest.approx(g.px[0], abs=1e-9)
    assert g.psiF[1] - g.psiF[0] == pytest.approx(direction * TWO_PI, abs=1e-12)


def test_line_geometry():
    ln = Line(1.0, 2.0, 0.6)
    s = np.array([-3.0, 0.0, 4.5])
    f = PathSet([ln]).frame(s)
    np.testing.assert_allclose(f.px, 1.0 + s * math.cos(0.6), rtol=0, atol=1e-14)
    np.testing.assert_allclose(f.py, 2.0 + s * math.sin(0.6), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(f.psiF, 0.6)
    for arr in (f.cc, f.gc, f.hc):
        np.testing.assert_array_equal(arr, 0.0)


def test_sine_intrinsic_equation():
    p = PATHS["sine-c0"]
    s = np.linspace(-20, 20, 81)
    f = PathSet([p]).frame(s)
    w = TWO_PI / p.period
    np.testing.assert_allclose(f.cc, p.c0 + p.amplitude * np.sin(w * s), rtol=0, atol=1e-14)
    np.testing.assert_allclose(f.psiF, p.heading + p.c0 * s + p.amplitude / w * (1 - np.cos(w * s)), rtol=0, atol=1e-12)
    f0 = PathSet([p]).frame(np.array([0.0]))
    assert (f0.px[0], f0.py[0], f0.psiF[0]) == pytest.approx((p.x0, p.y0, p.heading), abs=1e-15)


MIXED_ORDER = ["sine-c0", "circle-cw", "line", "sine-lobes-3", "circle-ccw", "sine-c0-negative", "line-backwards",
               "circle-ccw-small", "sine-c0-zero"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mixed_pathset_matches_single_paths(seed):
    rng = np.random.default_rng(seed)
    paths = [PATHS[n] for n in MIXED_ORDER]
    ps = PathSet(paths)
    s = rng.uniform(-200, 200, len(paths))
    f = ps.frame(s)
    for i, p in enumerate(paths):
        g = PathSet([p]).frame(s[i:i + 1])
        for field in f._fields:
            assert getattr(f, field)[i] == getattr(g, field)[0], (MIXED_ORDER[i], field)


@pytest.mark.parametrize("h", [1e-4])
def test_mixed_pathset_finite_differences(h):
    paths = [PATHS[n] for n in MIXED_ORDER]
    ps = PathSet(paths)
    s = np.linspace(-40.0, 40.0, len(paths)) + 0.31
    f, fp, fm = ps.frame(s), ps.frame(s + h), ps.frame(s - h)
    dx = (fp.px - fm.px) / (2 * h)
    dy = (fp.py - fm.py) / (2 * h)
    np.testing.assert_allclose(np.hypot(dx, dy), 1.0, rtol=0, atol=1e-8)
    np.testing.assert_allclose(wrapped(np.arctan2(dy, dx) - f.psiF), 0.0, rtol=0, atol=1e-8)
    check_chain(ps, s, 1e-3, 1e-10)
    assert f.cc[MIXED_ORDER.index("circle-cw")] == pytest.approx(-1 / 2.5)
    assert f.cc[MIXED_ORDER.index("line")] == 0.0


def test_sine_single_lobe_is_rejected():
    """One lobe turns the tangent 2 pi per period but nothing closes the path (it drifts by
    int_0^P exp(i psiF) each period): closure by rotation symmetry needs lobes >= 2."""
    from sim.scenario import load_scenario_dict
    from topology.fields import InputError
    data = {
        "duration_s": 1.0, "dt_s": 0.01,
        "topology": {"robots": ["a"], "edges": []},
        "speed": {"vmin_mps": 0.1, "vmax_mps": 6.0, "va_hat": 1.0, "vb_hat": 0.5},
        "gains": {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0},
        "robots": {"a": {"path": {"kind": "sine_curvature", "start": [0.0, 0.0], "period_m": 9.0,
                                  "amplitude_per_m": 0.3, "lobes": 1}}},
    }
    with pytest.raises(InputError, match=r"^<scenario>: robots\.a\.path\.lobes: must be at least 2, got 1$"):
        load_scenario_dict(data)


# -- the tabulated kinds (agent/splines.py): waypoints, racetrack, lemniscate, their offsets and placements --

from agent.splines import Lemniscate, Racetrack, Waypoints  # noqa: E402

ROUTE = ((0.0, 0.0), (15.0, -1.0), (30.0, 0.0), (42.0, 6.0), (45.0, 18.0), (36.0, 28.0), (22.0, 26.0),
         (12.0, 32.0), (0.0, 30.0), (-9.0, 20.0), (-7.0, 9.0))
TABLE_PATHS = {
    "waypoints-closed": Waypoints(ROUTE),
    "waypoints-open": Waypoints(ROUTE, closed=False),
    "waypoints-smoothed": Waypoints(ROUTE, smoothing_m2=0.5),
    "waypoints-offset-left": Waypoints(ROUTE, offset_m=4.5),
    "waypoints-offset-right-open": Waypoints(ROUTE, closed=False, offset_m=-2.0),
    "racetrack": Racetrack(30.0, 10.0, 6.0),
    "racetrack-cw-placed": Racetrack(20.0, 6.0, 4.0, -1, 0.0, (3.0, -7.0), 2.2),
    "racetrack-offset": Racetrack(30.0, 10.0, 6.0, offset_m=-3.0, origin=(5.0, 5.0), rotation_rad=0.7),
    "racetrack-short-transition": Racetrack(10.0, 5.0, 2.0),
    "lemniscate": Lemniscate(15.0),
    "lemniscate-offset-placed": Lemniscate(15.0, offset_m=1.0, origin=(-4.0, 2.0), rotation_rad=-1.0),
}


def _away_from_knots(path, s: np.ndarray, margin: float) -> np.ndarray:
    """The s where hc may be differenced: hc is continuous, but its own derivative jumps at the knots."""
    t = path.table
    u = np.mod(s, t.length) if t.closed else s
    k = t.knots
    i = np.clip(np.searchsorted(k, u), 1, k.size - 1)
    return s[np.minimum(np.abs(u - k[i - 1]), np.abs(k[i] - u)) > margin]


def _table_range(path) -> np.ndarray:
    t = path.table
    lo, hi = (-t.length, 2.5 * t.length) if t.closed else (t.knots[0] - 10.0, t.knots[-1] + 10.0)
    return np.linspace(lo, hi, 4001) + 0.0123


@pytest.mark.parametrize("name", list(TABLE_PATHS))
def test_table_arc_length_and_tangent(name):
    """|p'(s)| = 1 to 1e-9 and the tangent of p is psiF, everywhere (beyond an open path's ends, too).

    An offset lane is parameterised by its base path's arc length: there |p'(s)| = J = 1 - d cc_base(s),
    its own arc length per unit of s (Frame.J), and J = 1 exactly on every other path."""
    path = TABLE_PATHS[name]
    ps = PathSet([path])
    s, h = _table_range(path), 1e-3  # fourth-order differences: p's third derivative reaches 1.4 per m^2
    f = ps.frame(s)
    dx, dy = d4(ps, "px", s, h), d4(ps, "py", s, h)
    np.testing.assert_allclose(np.hypot(dx, dy), f.J, rtol=0, atol=1e-9)
    if path.offset_m == 0.0:
        np.testing.assert_array_equal(f.J, 1.0)
        np.testing.assert_array_equal(f.dJ, 0.0)
    else:
        assert f.J.min() < 0.99 or f.J.max() > 1.01
    np.testing.assert_allclose(wrapped(np.arctan2(dy, dx) - f.psiF), 0.0, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", list(TABLE_PATHS))
def test_table_curvature_chain(name):
    """cc = dpsiF/ds, gc = dcc/ds and hc = dgc/ds wherever the stencil avoids a knot (cc is C2 there, not C3:
    a stencil across a knot sees the jump of dhc/ds; continuity at the knots is tested below)."""
    path = TABLE_PATHS[name]
    ps = PathSet([path])
    s, h = _table_range(path), 1e-3
    away = _away_from_knots(path, s, 2.5 * h)
    assert away.size > 0.8 * s.size
    g = ps.frame(away)
    # d/dsigma = (1/J) d/ds: on an offset lane the derivatives along its own arc length
    np.testing.assert_allclose(d4(ps, "psiF", away, h) / g.J, g.cc, rtol=0, atol=1e-10)
    np.testing.assert_allclose(d4(ps, "cc", away, h) / g.J, g.gc, rtol=0, atol=1e-10)
    np.testing.assert_allclose(d4(ps, "gc", away, h) / g.J, g.hc, rtol=0, atol=1e-9)
    np.testing.assert_allclose(d4(ps, "J", away, h), g.dJ, rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", list(TABLE_PATHS))
def test_table_continuous_at_knots_and_seams(name):
    """p, psiF, cc, gc and hc have no jump at any knot, nor at a closed path's seam s = k L (C2 curvature)."""
    path = TABLE_PATHS[name]
    t = path.table
    ps = PathSet([path])
    knots = t.knots[1:-1]
    if t.closed:
        knots = np.concatenate([knots, t.length * np.array([-1.0, 0.0, 1.0, 2.0])])
    eps = 1e-9
    a, b = ps.frame(knots - eps), ps.frame(knots + eps)
    for name_, atol in (("px", 1e-8), ("py", 1e-8), ("psiF", 1e-8), ("cc", 1e-8), ("gc", 1e-8), ("hc", 1e-7),
                        ("J", 1e-8), ("dJ", 1e-8)):
        np.testing.assert_allclose(getattr(b, name_), getattr(a, name_), rtol=0, atol=atol, err_msg=name_)


def _nearest_s(ps: PathSet, x: float, y: float, s0: float) -> float:
    """Newton on (p(s) - q) . t(s) = 0 from s0: the foot of the perpendicular from q on the path."""
    s = s0
    for _ in range(30):
        f = ps.frame(np.array([s]))
        dx, dy = f.px[0] - x, f.py[0] - y
        c, sn = math.cos(f.psiF[0]), math.sin(f.psiF[0])
        g = dx * c + dy * sn
        dg = 1.0 + f.cc[0] * (dx * sn - dy * c)
        s -= g / dg
    return s


@pytest.mark.parametrize("closed", [True, False])
def test_waypoint_spline_passes_through_the_points(closed):
    path = Waypoints(ROUTE, closed=closed)
    ps = PathSet([path])
    t = path.table
    f0 = ps.frame(np.array([0.0]))
    assert (f0.px[0], f0.py[0]) == pytest.approx(ROUTE[0], abs=1e-9)
    grid = np.linspace(0.0, t.length if closed else t.knots[-1], 20001)
    g = ps.frame(grid)
    for x, y in ROUTE:
        s0 = grid[np.argmin(np.hypot(g.px - x, g.py - y))]
        s = _nearest_s(ps, x, y, s0)
        f = ps.frame(np.array([s]))
        assert math.hypot(f.px[0] - x, f.py[0] - y) < 1e-7


def test_smoothing_spline_stays_near_the_points():
    path = Waypoints(ROUTE, smoothing_m2=0.5)
    g = PathSet([path]).frame(np.linspace(0.0, path.table.length, 20001))
    d = [np.min(np.hypot(g.px - x, g.py - y)) for x, y in ROUTE]
    assert max(d) < 3.0 and max(d) > 1e-3  # near, not through


@pytest.mark.parametrize("base,offset", [(Waypoints(ROUTE), 4.5), (Waypoints(ROUTE), -3.0),
                                         (Waypoints(ROUTE, closed=False), 2.0),
                                         (Racetrack(30.0, 10.0, 6.0), 3.0), (Lemniscate(15.0), -1.0)])
def test_offset_lane_is_at_distance_d_at_the_same_s(base, offset):
    """At every s the lane's point is the base point moved d along the base's left normal, with the same
    tangent (robots with equal s are abreast), curvature cc/(1 - d cc) and J = 1 - d cc; a closed lane's own
    length is L - d * (turning of the lap)."""
    kwargs = {k: getattr(base, k) for k in base.__dataclass_fields__ if k not in ("table", "offset_m")}
    lane = type(base)(**kwargs, offset_m=offset)
    pb, pl = PathSet([base]), PathSet([lane])
    s = np.linspace(-30.0, 2.0 * base.table.length, 2997)
    fb, fl = pb.frame(s), pl.frame(s)
    # (psiF of lap k adds k * turn, which is 2 pi to ~1e-12: the normal is taken from psiF of lap 0)
    np.testing.assert_allclose(fl.px, fb.px - offset * np.sin(fb.psiF), rtol=0, atol=1e-10)
    np.testing.assert_allclose(fl.py, fb.py + offset * np.cos(fb.psiF), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(fl.psiF, fb.psiF)
    np.testing.assert_allclose(fl.cc, fb.cc / (1 - offset * fb.cc), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(fl.J, 1 - offset * fb.cc, rtol=0, atol=1e-15)
    if base.table.closed:
        u = np.linspace(0.0, base.table.length, 200001)
        own = np.trapezoid(pl.frame(u).J, u)
        assert own == pytest.approx(base.table.length - offset * base.table.turn, abs=1e-6)


def test_offset_beyond_the_radius_of_curvature_is_refused():
    with pytest.raises(ValueError, match=r"^offset 8 m is beyond the radius of curvature 7\.\d+ m at s = "):
        Waypoints(ROUTE, offset_m=8.0)
    Waypoints(ROUTE, offset_m=6.0)  # J >= 0.2 still


def test_racetrack_geometry():
    S, R, T = 30.0, 10.0, 6.0
    rt = Racetrack(S, R, T)
    t = rt.table
    assert t.length == pytest.approx(2 * S + 2 * math.pi * R + 2 * T, abs=1e-12)
    assert t.turn == pytest.approx(TWO_PI, abs=1e-12)
    ps = PathSet([rt])
    # straights (curvature exactly 0) and arcs (exactly 1/R) where the profile says so
    f = ps.frame(np.linspace(-0.5 * S + 0.01, 0.5 * S - 0.01, 101))
    np.testing.assert_array_equal(f.cc, 0.0)
    np.testing.assert_allclose(f.py, f.py[0], rtol=0, atol=1e-12)  # a straight line
    arc = ps.frame(0.5 * S + T + np.linspace(0.01, math.pi * R - T - 0.01, 101))
    np.testing.assert_allclose(arc.cc, 1 / R, rtol=0, atol=1e-12)
    centre_x, centre_y = arc.px - R * np.sin(arc.psiF), arc.py + R * np.cos(arc.psiF)  # p + R n
    np.testing.assert_allclose(centre_x, centre_x[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(centre_y, centre_y[0], rtol=0, atol=1e-9)
    # centrally symmetric about the origin, closed
    a, b = ps.frame(np.linspace(0, t.length / 2, 51)), ps.frame(np.linspace(0, t.length / 2, 51) + t.length / 2)
    np.testing.assert_allclose(a.px, -b.px, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.py, -b.py, rtol=0, atol=1e-9)
    assert 0.0 <= PathSet([rt]).frame(np.linspace(0, t.length, 5001)).cc.min()
    cw = PathSet([Racetrack(S, R, T, -1)]).frame(np.linspace(0, t.length, 101))
    assert cw.cc.max() <= 0.0 and cw.cc.min() == pytest.approx(-1 / R)


def test_lemniscate_is_gerono():
    a = 15.0
    lem = Lemniscate(a)
    t = lem.table
    f = PathSet([lem]).frame(np.linspace(0.0, t.length, 3001))
    np.testing.assert_allclose(f.py ** 2, f.px ** 2 * (1 - f.px ** 2 / a ** 2), rtol=0, atol=1e-7)
    assert f.px.max() == pytest.approx(a, abs=1e-3) and f.py.max() == pytest.approx(a / 2, abs=1e-3)
    assert t.turn == pytest.approx(0.0, abs=1e-9)  # a figure-eight's tangent does not turn over a lap
    assert f.cc.min() < -0.3 and f.cc.max() > 0.3  # the curvature changes sign
    assert (f.px[0], f.py[0], f.psiF[0]) == pytest.approx((0.0, 0.0, math.pi / 4), abs=1e-12)


@pytest.mark.parametrize("name", ["racetrack", "lemniscate", "waypoints-closed"])
def test_placement_is_a_rigid_motion(name):
    base = TABLE_PATHS[name]
    kwargs = {k: getattr(base, k) for k in base.__dataclass_fields__ if k not in ("table", "origin", "rotation_rad")}
    moved = type(base)(**kwargs, origin=(7.0, -3.0), rotation_rad=1.1)
    s = np.linspace(-20.0, 80.0, 301)
    a, b = PathSet([base]).frame(s), PathSet([moved]).frame(s)
    c, sn = math.cos(1.1), math.sin(1.1)
    np.testing.assert_allclose(b.px, 7.0 + c * a.px - sn * a.py, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.py, -3.0 + sn * a.px + c * a.py, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.psiF, a.psiF + 1.1, rtol=0, atol=1e-12)
    for fld in ("cc", "gc", "hc"):
        np.testing.assert_array_equal(getattr(b, fld), getattr(a, fld))


def test_mixed_pathset_with_tables_matches_single_paths():
    """Tables of different lengths share one padded group; each robot still gets exactly its own path,
    and the float evaluation of one robot (the robot process) gives the same numbers."""
    from agent.paths import PathOf
    paths = [TABLE_PATHS["racetrack"], PATHS["circle-cw"], TABLE_PATHS["waypoints-open"], TABLE_PATHS["lemniscate"],
             PATHS["sine-c0"], TABLE_PATHS["waypoints-offset-left"]]
    ps = PathSet(paths)
    s = np.array([500.3, -3.0, 170.0, -12.0, 4.0, 33.3])
    f = ps.frame(s)
    for i, p in enumerate(paths):
        g = PathSet([p]).frame(s[i:i + 1])
        h = PathOf(p).frame(float(s[i]))
        for fld in f._fields:
            assert getattr(f, fld)[i] == getattr(g, fld)[0], (i, fld)
            if not isinstance(p, SineCurvature):  # (its float path uses cmath, an ulp from numpy's exp)
                assert getattr(h, fld) == getattr(g, fld)[0], (i, fld)
