"""Generalized paths, tabulated once at construction: waypoint splines, racetracks, lemniscates, offsets.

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
from typing import Callable, NamedTuple

import numpy as np

from agent.paths import GL_W, GL_X, PathOf, PathTable, Tabulated

MAX_SEGMENT_M = 0.25  # the longest table segment: cc's interpolation error ~ (h/2)^6 / 720 * |cc^(6)|
MAX_TURN_RAD = 0.05  # and at most this much turning of the tangent per segment
MAX_CURVATURE_PER_M = 10.0  # a curve with a tighter bend (radius under 0.1 m) is refused: nearly a cusp
MAX_KNOTS = 200_000  # 50 km of path at MAX_SEGMENT_M: a longer path is refused, not tabulated
RUN_OUT_M = 5.0  # an open path's curvature is brought smoothly to 0 over this length beyond each end
_GL16 = np.polynomial.legendre.leggauss(16)


class Nodes(NamedTuple):
    """Curvature data at the knots, before integration: s, cc, gc, hc (arrays) and the start pose."""

    s: np.ndarray
    cc: np.ndarray
    gc: np.ndarray
    hc: np.ndarray
    psi0: float
    x0: float
    y0: float


def hermite_coefficients(s: np.ndarray, cc: np.ndarray, gc: np.ndarray, hc: np.ndarray) -> np.ndarray:
    """coef[n] of the quintic with value, slope and second derivative cc, gc, hc at both ends of segment n
    (t = s - s_n); the last row (no segment) is zero."""
    h = np.diff(s)
    a0, a1, a2 = cc[:-1], gc[:-1], 0.5 * hc[:-1]
    d0 = cc[1:] - (a0 + a1 * h + a2 * h * h)
    d1 = gc[1:] - (a1 + 2.0 * a2 * h)
    d2 = hc[1:] - 2.0 * a2
    a3 = (20.0 * d0 - 8.0 * d1 * h + d2 * h * h) / (2.0 * h ** 3)
    a4 = (-30.0 * d0 + 14.0 * d1 * h - 2.0 * d2 * h * h) / (2.0 * h ** 4)
    a5 = (12.0 * d0 - 6.0 * d1 * h + d2 * h * h) / (2.0 * h ** 5)
    coef = np.zeros((s.size, 6))
    coef[:-1] = np.stack([a0, a1, a2, a3, a4, a5], axis=1)
    return coef


def refine(nd: Nodes, max_segment_m: float = MAX_SEGMENT_M, max_turn_rad: float = MAX_TURN_RAD) -> Nodes:
    """The same curvature (each segment's quintic) on knots close enough that no segment is longer than
    max_segment_m nor turns the tangent by more than max_turn_rad (bounded by 16 samples of |cc|): the
    6-node quadrature of p in `table_frame` is then exact to round-off.  A restricted quintic is its own
    Hermite interpolant, so the path is unchanged."""
    s = np.asarray(nd.s, dtype=np.float64)
    coef = hermite_coefficients(s, nd.cc, nd.gc, nd.hc)[:-1]
    h = np.diff(s)
    x = np.linspace(0.0, 1.0, 16)
    t = h[:, None] * x[None, :]
    kmax = np.max(np.abs(sum(coef[:, j:j + 1] * t ** j for j in range(6))), axis=1)
    m = np.maximum(np.ceil(h / max_segment_m), np.ceil(h * kmax / max_turn_rad)).astype(np.int64)
    m = np.maximum(m, 1)
    if np.all(m == 1):
        return nd
    if int(m.sum()) > MAX_KNOTS:
        raise ValueError(f"the path is too long for {MAX_KNOTS} knots of at most {max_segment_m:g} m")
    ss, cc, gc, hc = [s[:1]], [nd.cc[:1]], [nd.gc[:1]], [nd.hc[:1]]
    for n in range(h.size):
        tt = h[n] * np.arange(1, m[n] + 1) / m[n]
        a = coef[n]
        ss.append(s[n] + tt)
        if m[n] == 1:
            cc.append(nd.cc[n + 1:n + 2])
            gc.append(nd.gc[n + 1:n + 2])
            hc.append(nd.hc[n + 1:n + 2])
            continue
        inner = tt[:-1]
        cc.append(np.append(sum(a[j] * inner ** j for j in range(6)), nd.cc[n + 1]))
        gc.append(np.append(sum(j * a[j] * inner ** (j - 1) for j in range(1, 6)), nd.gc[n + 1]))
        hc.append(np.append(sum(j * (j - 1) * a[j] * inner ** (j - 2) for j in range(2, 6)), nd.hc[n + 1]))
        ss[-1][-1] = s[n + 1]
    return Nodes(np.concatenate(ss), np.concatenate(cc), np.concatenate(gc), np.concatenate(hc),
                 nd.psi0, nd.x0, nd.y0)


def build_table(nd: Nodes, closed: bool) -> PathTable:
    """Integrate the curvature quintics into psiF and p at each knot (the very sums `table_frame` makes),
    after `refine`."""
    s = np.asarray(nd.s, dtype=np.float64)
    if np.any(np.diff(s) <= 0.0):
        raise ValueError("knots must increase")
    nd = refine(nd)
    s = nd.s
    coef = hermite_coefficients(s, nd.cc, nd.gc, nd.hc)
    h = np.diff(s)
    b = coef[:-1] / np.arange(1, 7)  # psi(t) - psi_n = sum_j b_j t^(j+1)

    def turn_to(t: np.ndarray) -> np.ndarray:  # psi(t) - psi_n on each segment, t an array per segment
        acc = np.zeros_like(t)
        for j in range(5, -1, -1):
            acc = (acc + b[:, j:j + 1]) * t
        return acc

    dpsi = turn_to(h[:, None])[:, 0]
    psi = nd.psi0 + np.concatenate([[0.0], np.cumsum(dpsi)])
    # the same 6-node rule as table_frame, so that p is continuous at every knot to round-off
    tj = 0.5 * h[:, None] * (1.0 + np.array(GL_X)[None, :])
    pj = psi[:-1, None] + turn_to(tj)
    w = np.array(GL_W)[None, :]
    dx = 0.5 * h * (w * np.cos(pj)).sum(axis=1)
    dy = 0.5 * h * (w * np.sin(pj)).sum(axis=1)
    px = nd.x0 + np.concatenate([[0.0], np.cumsum(dx)])
    py = nd.y0 + np.concatenate([[0.0], np.cumsum(dy)])
    s0 = s[0]
    return PathTable(s - s0, coef, psi, px, py, bool(closed), float(s[-1] - s0), float(psi[-1] - psi[0]))


def run_out(nd: Nodes, length_m: float = RUN_OUT_M, max_segment_m: float = MAX_SEGMENT_M) -> Nodes:
    """An open path with its curvature brought to 0 (with gc = hc = 0) over length_m beyond each end, so
    that the straight lines the table continues with join it C2: each run is the quintic Hermite from the
    end's (cc, gc, hc) to (0, 0, 0), cut into segments of at most max_segment_m (the same quintic, so that
    the quadrature of p stays exact)."""
    m = _segments(length_m, max_segment_m, 1)

    def ramp(c: float, g: float, q: float, sign: float) -> tuple[np.ndarray, ...]:
        # the quintic from (c, g, q) at x = 0 to (0, 0, 0) at x = sign * length_m, at its inner knots
        co = hermite_coefficients(np.array([0.0, length_m]), np.array([c, 0.0]), np.array([sign * g, 0.0]),
                                  np.array([q, 0.0]))[0]
        x = np.linspace(0.0, length_m, m + 1)[1:]
        k = sum(co[j] * x ** j for j in range(6))
        dk = sum(j * co[j] * x ** (j - 1) for j in range(1, 6))
        d2k = sum(j * (j - 1) * co[j] * x ** (j - 2) for j in range(2, 6))
        return sign * x, k, sign * dk, d2k

    xb, kb, gb, qb = ramp(nd.cc[0], nd.gc[0], nd.hc[0], -1.0)  # backwards from the start
    xe, ke, ge, qe = ramp(nd.cc[-1], nd.gc[-1], nd.hc[-1], 1.0)
    s = np.concatenate([nd.s[0] + xb[::-1], nd.s, nd.s[-1] + xe])
    cc = np.concatenate([kb[::-1], nd.cc, ke])
    gc = np.concatenate([gb[::-1], nd.gc, ge])
    hc = np.concatenate([qb[::-1], nd.hc, qe])
    back = build_table(Nodes(s[:m + 1] - s[0], cc[:m + 1], gc[:m + 1], hc[:m + 1], 0.0, 0.0, 0.0), False)
    # the run-in from pose (0, 0, 0) ends at (ex, ey) turned by back.turn: start it where it ends at the path's start
    psi0 = nd.psi0 - back.turn
    ex, ey = back.px[-1], back.py[-1]
    x0 = nd.x0 - (math.cos(psi0) * ex - math.sin(psi0) * ey)
    y0 = nd.y0 - (math.sin(psi0) * ex + math.cos(psi0) * ey)
    return Nodes(s, cc, gc, hc, psi0, x0, y0)


def table_start(table: PathTable, start_s: float) -> PathTable:
    """The same table with s measured from `start_s` (the run-in of an open path lies at s < 0)."""
    return table._replace(knots=table.knots - start_s)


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


def _segments(length: float, max_segment_m: float, least: int) -> int:
    if not math.isfinite(length) or length / max_segment_m > MAX_KNOTS:
        raise ValueError(f"the path is too long for {MAX_KNOTS} knots of at most {max_segment_m:g} m")
    return max(least, int(math.ceil(length / max_segment_m)))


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

def table_nodes(t: PathTable) -> Nodes:
    """A table's knot data back (cc, gc, hc from its quintics at each knot)."""
    a = t.coef
    h = np.diff(t.knots)
    end = lambda j: a[:-1, j]  # noqa: E731
    cc = np.concatenate([a[:-1, 0], [sum(end(j) * h ** j for j in range(6))[-1]]])
    gc = np.concatenate([a[:-1, 1], [sum(j * end(j) * h ** (j - 1) for j in range(1, 6))[-1]]])
    hc = np.concatenate([2.0 * a[:-1, 2], [sum(j * (j - 1) * end(j) * h ** (j - 2) for j in range(2, 6))[-1]]])
    return Nodes(t.knots.copy(), cc, gc, hc, float(t.psi[0]), float(t.px[0]), float(t.py[0]))


def placed(t: PathTable, x: float, y: float, rotation_rad: float) -> PathTable:
    """The table rotated by rotation_rad about the origin, then moved by (x, y)."""
    c, s = math.cos(rotation_rad), math.sin(rotation_rad)
    return t._replace(psi=t.psi + rotation_rad, px=x + c * t.px - s * t.py, py=y + s * t.px + c * t.py)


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


def _between_knots(t: PathTable) -> np.ndarray:
    """cc at the middle of every segment (with the knots, enough to bound J = 1 - d cc)."""
    h = 0.5 * np.diff(t.knots)
    a = t.coef[:-1]
    return sum(a[:, j] * h ** j for j in range(6))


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
