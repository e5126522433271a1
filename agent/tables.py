"""Path tables from curvature data at knots: the quintic Hermite curvature, its integration into psiF and p
(`build_table`, the sums `agent.paths.table_frame` makes), refinement, an open path's run-out, and
placement.  agent/splines.py builds the knot data of each kind of path; docs/paths.md explains the
construction."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agent.paths import GL_W, GL_X, PathTable

MAX_SEGMENT_M = 0.25  # the longest table segment: cc's interpolation error ~ (h/2)^6 / 720 * |cc^(6)|
MAX_TURN_RAD = 0.05  # and at most this much turning of the tangent per segment
MAX_CURVATURE_PER_M = 10.0  # a curve with a tighter bend (radius under 0.1 m) is refused: nearly a cusp
MAX_KNOTS = 200_000  # 50 km of path at MAX_SEGMENT_M: a longer path is refused, not tabulated
RUN_OUT_M = 5.0  # an open path's curvature is brought smoothly to 0 over this length beyond each end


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


def _segments(length: float, max_segment_m: float, least: int) -> int:
    if not math.isfinite(length) or length / max_segment_m > MAX_KNOTS:
        raise ValueError(f"the path is too long for {MAX_KNOTS} knots of at most {max_segment_m:g} m")
    return max(least, int(math.ceil(length / max_segment_m)))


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


def _between_knots(t: PathTable) -> np.ndarray:
    """cc at the middle of every segment (with the knots, enough to bound J = 1 - d cc)."""
    h = 0.5 * np.diff(t.knots)
    a = t.coef[:-1]
    return sum(a[:, j] * h ** j for j in range(6))
