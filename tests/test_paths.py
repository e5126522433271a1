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
