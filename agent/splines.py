"""Generalized paths, tabulated once at construction: waypoint splines, racetracks, lemniscates, offsets.

This module gives each kind's knot data; agent/tables.py turns knot data into a `PathTable`.

Every kind here ends as an `agent.paths.PathTable`: knots s_n along the arc length with the curvature
cc, its derivative gc = dcc/ds and hc = d2cc/ds2 at each knot; on each segment the curvature is the
quintic Hermite interpolant of those six values, so cc is C2 along the whole path (hc, which the
exact psi-ddot-d of eq. (9) needs, is continuous).  The tangent angle psiF is the exact integral of that
quintic and the point p(s) is the integral of exp(i psiF) (Gauss-Legendre on each short segment), so
the table is self-consistent to round-off: |p'(s)| = 1, psiF' = cc, cc' = gc, gc' = hc.  What the
table approximates (the spline through the waypoints, the lemniscate) is met to the interpolation
error, far below a millimetre (tests/test_splines.py measures it).

Construction:
  * a parametric curve r(u) (the waypoint spline, the lemniscate of Gerono) gives at each knot its
    derivatives r', ..., r'''' and so cc, gc, hc by the chain rule (`curve_nodes`); the knots are the
    curve's own breakpoints (the spline's knots, where its fifth derivative jumps) subdivided to at
    most `MAX_SEGMENT_M`, with s from Gauss-Legendre quadrature of |r'(u)|;
  * a racetrack is intrinsic: cc(s) is 0 on the straights, 1/R on the arcs, and a quintic smootherstep
    between (zero gc and hc at both ends), which the quintic Hermite segments reproduce exactly;
  * an offset curve at distance d to the left of a path is not tabulated again: `table_frame` moves the
    base point by d along the normal and gives the offset's curvature cc/(1 - d cc) and its derivatives
    along its own arc length, at the BASE path's s (Frame.J = dsigma/ds = 1 - d cc): robots on offset
    lanes with equal s are abreast, exactly, through every curve.
The waypoint spline uses scipy.interpolate (splprep, degree 5), imported only when one is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from agent.paths import PathOf, PathTable, Tabulated
from agent.tables import (MAX_CURVATURE_PER_M, MAX_KNOTS, MAX_SEGMENT_M, MAX_TURN_RAD, Nodes, _between_knots,
                          _segments, build_table, placed, run_out, table_nodes, table_start)

_GL16 = np.polynomial.legendre.leggauss(16)  # arc length of a curve's step

# -- parametric curves r(u) -------------------------------------------------------------------

Derivs = Callable[[np.ndarray], tuple[np.ndarray, ...]]  # u -> (x, y, x', y', x'', y'', x''', y''', x'''', y'''')


def curvature_of(d: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """|r'|, and cc, dcc/ds, d2cc/ds2 of a plane curve from its derivatives in u up to the fourth."""
    _, _, x1, y1, x2, y2, x3, y3, x4, y4 = d
    Q = x1 * x1 + y1 * y1
    Qu = 2.0 * (x1 * x2 + y1 * y2)
    Quu = 2.0 * (x2 * x2 + y2 * y2 + x1 * x3 + y1 * y3)
    N = x1 * y2 - y1 * x2
    Nu = x1 * y3 - y1 * x3
    Nuu = x2 * y3 - y2 * x3 + x1 * y4 - y1 * x4
    w = np.sqrt(Q)
    k = N * Q ** -1.5
    ku = Nu * Q ** -1.5 - 1.5 * N * Q ** -2.5 * Qu
    kuu = Nuu * Q ** -1.5 - 3.0 * Nu * Q ** -2.5 * Qu + 3.75 * N * Q ** -3.5 * Qu * Qu - 1.5 * N * Q ** -2.5 * Quu
    wu = Qu / (2.0 * w)
    gc = ku / w
    hc = (kuu / w - ku * wu / (w * w)) / w
    return w, k, gc, hc


def curve_nodes(derivs: Derivs, breaks: np.ndarray, max_segment_m: float = MAX_SEGMENT_M) -> Nodes:
    """Knots along r(u) for u over `breaks` (increasing; the curve is analytic between breaks): each span
    cut into equal steps of u, at most max_segment_m long, s by 16-node Gauss-Legendre of |r'|."""
    xg, wg = _GL16
    us: list[np.ndarray] = []
    total = 0
    for a, b in zip(breaks[:-1], breaks[1:]):
        ug = 0.5 * (a + b) + 0.5 * (b - a) * xg
        w, k, _, _ = curvature_of(derivs(ug))
        length = 0.5 * (b - a) * float(np.sum(wg * w))
        kmax = float(np.max(np.abs(k)))
        if not kmax <= MAX_CURVATURE_PER_M:
            raise ValueError(f"the curve turns too sharply (radius of curvature {1.0 / kmax:.3g} m, under "
                             f"{1.0 / MAX_CURVATURE_PER_M:g} m; nearly a cusp): move or add waypoints, or smooth it")
        # short enough that psiF turns at most MAX_TURN_RAD per segment (the quadrature of p stays exact)
        m = max(_segments(length, max_segment_m, 2), _segments(length * kmax, MAX_TURN_RAD, 2))
        total += m
        if total > MAX_KNOTS:
            raise ValueError(f"the path is too long for {MAX_KNOTS} knots of at most {max_segment_m:g} m")
        us.append(np.linspace(a, b, m + 1)[:-1])
    u = np.concatenate(us + [np.array([breaks[-1]])])
    lo, hi = u[:-1], u[1:]
    ug = 0.5 * (lo + hi)[:, None] + 0.5 * (hi - lo)[:, None] * xg[None, :]
    speed = curvature_of(derivs(ug.ravel()))[0].reshape(ug.shape)
    ds = 0.5 * (hi - lo) * (speed * wg[None, :]).sum(axis=1)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    d = derivs(u)
    w, cc, gc, hc = curvature_of(d)
    if np.any(w <= 1e-9 * max(1.0, float(np.max(w)))):
        raise ValueError("the curve has a cusp (its tangent vanishes)")
    kmax = float(np.max(np.abs(cc)))
    if not kmax <= MAX_CURVATURE_PER_M:
        raise ValueError(f"the curve turns too sharply (radius of curvature {1.0 / kmax:.3g} m, under "
                         f"{1.0 / MAX_CURVATURE_PER_M:g} m; nearly a cusp): move or add waypoints, or smooth it")
    return Nodes(s, cc, gc, hc, math.atan2(float(d[3][0]), float(d[2][0])), float(d[0][0]), float(d[1][0]))


def gerono(a: float) -> Derivs:
    """The lemniscate of Gerono, x = a sin u, y = (a/2) sin 2u: a figure-eight 2a wide and a tall."""
    def derivs(u: np.ndarray) -> tuple[np.ndarray, ...]:
        out = []
        for k in range(5):
            out += [a * np.sin(u + 0.5 * k * math.pi), 0.5 * a * 2.0 ** k * np.sin(2.0 * u + 0.5 * k * math.pi)]
        return tuple(out)
    return derivs


def waypoint_spline(points: np.ndarray, closed: bool, smoothing: float) -> tuple[Derivs, np.ndarray]:
    """A degree-5 parametric spline through (smoothing = 0) or near the points: scipy's splprep (FITPACK),
    periodic if closed, parameterised by chord length; returns its derivatives and its breakpoints."""
    from scipy.interpolate import splev, splprep  # imported only to build the path

    pts = np.asarray(points, dtype=np.float64)
    if closed:
        pts = np.vstack([pts, pts[:1]])
    chord = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    u = chord / chord[-1]
    k = 5 if closed or len(pts) > 5 else len(pts) - 1
    tck, _ = splprep([pts[:, 0], pts[:, 1]], u=u, k=k, s=smoothing * len(pts), per=1 if closed else 0, quiet=2)
    scale = chord[-1]  # u in metres of chord, so |r'| is near 1

    def derivs(uu: np.ndarray) -> tuple[np.ndarray, ...]:
        out = []
        for order in range(5):
            if order <= k:
                x, y = splev(np.asarray(uu) / scale, tck, der=order)
            else:
                x = y = np.zeros_like(np.asarray(uu, dtype=np.float64))
            out += [np.asarray(x) / scale ** order, np.asarray(y) / scale ** order]
        return tuple(out)

    knots = np.unique(np.clip(tck[0], 0.0, 1.0))
    return derivs, knots * scale


# -- intrinsic: the racetrack -----------------------------------------------------------------

def racetrack_nodes(straight_m: float, radius_m: float, transition_m: float,
                    max_segment_m: float = MAX_SEGMENT_M) -> Nodes:
    """Two straights and two half-turns, each half-turn a transition in (curvature 0 -> 1/R, a quintic
    smootherstep), an arc of radius R and a transition out; counter-clockwise, starting mid-straight at
    the origin heading +x.  Each half-turn turns pi, so the arc is pi R - transition_m long."""
    arc = math.pi * radius_m - transition_m
    c = 1.0 / radius_m
    half = [(0.5 * straight_m, "flat0"), (transition_m, "up"), (arc, "flatc"), (transition_m, "down"),
            (0.5 * straight_m, "flat0")]
    ss, cc, gc, hc = [0.0], [0.0], [0.0], [0.0]
    for lap in range(2):
        for length, piece in half:
            if length <= 0.0:
                continue
            m = _segments(length, max_segment_m, 1)
            x = np.linspace(0.0, 1.0, m + 1)[1:]
            S = x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)
            dS = 30.0 * x * x * (1.0 - x) ** 2 / length
            d2S = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / length ** 2
            if piece == "flat0":
                k, g, q = 0.0 * x, 0.0 * x, 0.0 * x
            elif piece == "flatc":
                k, g, q = c + 0.0 * x, 0.0 * x, 0.0 * x
            elif piece == "up":
                k, g, q = c * S, c * dS, c * d2S
            else:
                k, g, q = c * (1.0 - S), -c * dS, -c * d2S
            ss += list(ss[-1] + length * x)
            cc += list(k)
            gc += list(g)
            hc += list(q)
    return Nodes(np.array(ss), np.array(cc), np.array(gc), np.array(hc), 0.0, 0.0, 0.0)


# -- offsets and placement --------------------------------------------------------------------

def check_offset(t: PathTable, d: float) -> None:
    """An offset d must stay inside every radius of curvature: J = 1 - d cc > 0 along the whole table."""
    if d == 0.0:
        return
    nd = table_nodes(t)
    cc = np.concatenate([nd.cc, _between_knots(t)])
    J = 1.0 - d * cc
    if np.any(J <= MIN_J):
        i = int(np.argmin(J))
        s = np.concatenate([nd.s, 0.5 * (nd.s[:-1] + nd.s[1:])])[i]
        raise ValueError(f"offset {d:g} m is beyond the radius of curvature {1.0 / abs(cc[i]):.3g} m at "
                         f"s = {s:.4g} m")


MIN_J = 0.2  # an offset lane may be at most 80 % of the way to the centre of curvature


def lane_scale_range(path) -> tuple[float, float]:
    """(min, max) of J = 1 - d cc along a path (at its knots and mid-segments); (1, 1) without an offset."""
    d = getattr(path, "offset_m", 0.0)
    if not isinstance(path, Tabulated) or d == 0.0:
        return 1.0, 1.0
    t = path.table
    cc = np.concatenate([table_nodes(t).cc, _between_knots(t)])
    J = 1.0 - d * cc
    return float(J.min()), float(J.max())


def _finish(nd: Nodes, closed: bool, offset_m: float, origin: tuple[float, float], rotation_rad: float,
            center: bool = False) -> PathTable:
    if not closed:
        start = nd.s[0]
        nd = run_out(nd)
        table = build_table(nd, False)
        table = table_start(table, start - nd.s[0])
    else:
        table = build_table(nd, True)
    if center:  # a centrally symmetric closed path: its centre is the mean of p(0) and p(L/2)
        mid = PathOf(_Bare(table)).frame(0.5 * table.length)
        cx, cy = 0.5 * (table.px[0] + mid.px), 0.5 * (table.py[0] + mid.py)
        table = table._replace(px=table.px - cx, py=table.py - cy)
    check_offset(table, offset_m)
    return placed(table, origin[0], origin[1], rotation_rad)._replace(offset=float(offset_m))


@dataclass(frozen=True)
class _Bare(Tabulated):
    """A table alone, to evaluate it while building."""

    table: PathTable


# -- the path kinds -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Waypoints(Tabulated):
    """A degree-5 spline through (or, with smoothing > 0, near) the waypoints, by arc length."""

    points: tuple[tuple[float, float], ...]
    closed: bool = True
    smoothing_m2: float = 0.0  # FITPACK's s per point: the mean squared distance allowed from the points
    offset_m: float = 0.0
    origin: tuple[float, float] = (0.0, 0.0)
    rotation_rad: float = 0.0
    table: PathTable = field(init=False, repr=False, compare=False)

    kind = "waypoints"

    def __post_init__(self) -> None:
        derivs, breaks = waypoint_spline(np.array(self.points), self.closed, self.smoothing_m2)
        nd = curve_nodes(derivs, breaks)
        object.__setattr__(self, "table", _finish(nd, self.closed, self.offset_m, self.origin, self.rotation_rad))


@dataclass(frozen=True)
class Racetrack(Tabulated):
    """Two straights and two half-circles of radius R joined by C2 transitions (see racetrack_nodes),
    centred on the origin before placement, counter-clockwise (direction -1: clockwise)."""

    straight_m: float
    radius_m: float
    transition_m: float
    direction: int = 1
    offset_m: float = 0.0
    origin: tuple[float, float] = (0.0, 0.0)
    rotation_rad: float = 0.0
    table: PathTable = field(init=False, repr=False, compare=False)

    kind = "racetrack"

    def __post_init__(self) -> None:
        nd = racetrack_nodes(self.straight_m, self.radius_m, self.transition_m)
        if self.direction < 0:
            nd = nd._replace(cc=-nd.cc, gc=-nd.gc, hc=-nd.hc)
        object.__setattr__(self, "table", _finish(nd, True, self.offset_m, self.origin, self.rotation_rad,
                                                  center=True))


@dataclass(frozen=True)
class Lemniscate(Tabulated):
    """The lemniscate of Gerono, x = a sin u, y = (a/2) sin 2u (2a wide, a tall), by arc length; s = 0 at the
    crossing, heading 45 degrees, then the right lobe (turning clockwise); curvature changes sign at the
    crossing."""

    a_m: float
    offset_m: float = 0.0
    origin: tuple[float, float] = (0.0, 0.0)
    rotation_rad: float = 0.0
    table: PathTable = field(init=False, repr=False, compare=False)

    kind = "lemniscate"

    def __post_init__(self) -> None:
        nd = curve_nodes(gerono(self.a_m), np.linspace(0.0, 2.0 * math.pi, 9))
        object.__setattr__(self, "table", _finish(nd, True, self.offset_m, self.origin, self.rotation_rad))
