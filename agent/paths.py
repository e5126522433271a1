"""Path geometry, parametrised by arc length s.

Every path gives, at s: the point p(s) = (px, py), the tangent angle psiF(s),
the signed curvature cc(s) (positive when the path turns left), its derivative
gc(s) = dcc/ds and the second derivative hc(s) = d2cc/ds2.  hc is needed by the
exact psi-ddot-d of eq. (9) when Delta of eq. (4) varies along the path.

All evaluations are vectorised: `PathSet.frame(s)` evaluates a heterogeneous
fleet of paths at an array of s, one entry per robot, with no Python loop over
robots (one numpy pass per kind of path).  s is never wrapped here: closed paths
reduce s internally, so the caller keeps s cumulative for coordination.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from agent import xp
from agent.jit import law


class Frame(NamedTuple):
    """Geometry of the virtual target P at s (arrays, one entry per robot).

    cc, gc, hc are derivatives along the path's own arc length sigma.  J = dsigma/ds is 1 for every
    path parameterised by its own arc length; an offset curve (offset_m) is parameterised by its base
    path's arc length s instead, so that robots on offset lanes are abreast when their s are equal
    (docs/paths.md), and there J = 1 - d cc_base(s), dJ = dJ/ds."""

    px: np.ndarray
    py: np.ndarray
    psiF: np.ndarray
    cc: np.ndarray
    gc: np.ndarray
    hc: np.ndarray
    J: np.ndarray
    dJ: np.ndarray


class CircleParams(NamedTuple):
    """A fleet's circles as arrays (one entry per robot), or one circle as floats."""

    cx: np.ndarray
    cy: np.ndarray
    radius: np.ndarray
    direction: np.ndarray
    start_angle: np.ndarray


class LineParams(NamedTuple):
    x0: np.ndarray
    y0: np.ndarray
    heading: np.ndarray


class SineCurvatureParams(NamedTuple):
    """`table[row]` is the robot's tabulated period (`_integrate_period`)."""

    x0: np.ndarray
    y0: np.ndarray
    heading: np.ndarray
    c0: np.ndarray
    amplitude: np.ndarray
    period: np.ndarray
    table: np.ndarray
    row: np.ndarray


@law
def circle_frame(p: CircleParams, s: np.ndarray) -> Frame:
    d = p.direction
    theta = p.start_angle + d * s / p.radius
    px = p.cx + p.radius * xp.cos(theta)
    py = p.cy + p.radius * xp.sin(theta)
    psiF = theta + d * (0.5 * math.pi)
    zero = 0.0 * s
    cc = d / p.radius + zero
    return Frame(px, py, psiF, cc, zero, zero, 1.0 + zero, zero)


@law
def line_frame(p: LineParams, s: np.ndarray) -> Frame:
    h = p.heading
    px = p.x0 + s * xp.cos(h)
    py = p.y0 + s * xp.sin(h)
    zero = 0.0 * s
    return Frame(px, py, h + zero, zero, zero, zero, 1.0 + zero, zero)


@dataclass(frozen=True)
class Circle:
    """A circle of `radius` about (cx, cy); s = 0 at `start_angle` (rad).

    direction = +1 runs counter-clockwise (curvature +1/radius), -1 clockwise.
    """

    cx: float
    cy: float
    radius: float
    direction: int = 1
    start_angle: float = 0.0

    kind = "circle"
    Params = CircleParams
    frame_many = staticmethod(circle_frame)


@dataclass(frozen=True)
class Line:
    """A straight line through (x0, y0) with tangent angle `heading` (rad); s = 0 at (x0, y0)."""

    x0: float
    y0: float
    heading: float

    kind = "line"
    Params = LineParams
    frame_many = staticmethod(line_frame)


_TABLE_NODES = 2048  # per period; cubic Hermite error ~ (period/2048)^4 / 384


@law
def sine_turn(u: np.ndarray, c0: np.ndarray, a: np.ndarray, period: np.ndarray) -> np.ndarray:
    """psiF(u) - heading, the turning of the tangent after arc length u."""
    w = 2.0 * math.pi / period
    return c0 * u + (a / w) * (1.0 - xp.cos(w * u))


@law
def sine_curvature_frame(p: SineCurvatureParams, s: np.ndarray) -> Frame:
    c0, a, P = p.c0, p.amplitude, p.period
    w = 2.0 * math.pi / P
    k = xp.floor(s / P)
    u = s - k * P
    # Hermite interpolation of z(u) = int_0^u exp(i psiF) inside one period.
    h = P / _TABLE_NODES
    n = xp.index(u / h, _TABLE_NODES - 1)
    t = u / h - n
    rows = p.row
    table = p.table
    z0 = table[rows, n]
    z1 = table[rows, n + 1]
    m0 = xp.cexp(1j * sine_turn(n * h, c0, a, P)) * h
    m1 = xp.cexp(1j * sine_turn((n + 1) * h, c0, a, P)) * h
    t2, t3 = t * t, t * t * t
    zu = (2 * t3 - 3 * t2 + 1) * z0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * z1 + (t3 - t2) * m1
    # Periods already run: z(kP + u) = Z_P * sum_{j<k} e^{ij Theta} + e^{ik Theta} z(u).
    theta = c0 * P
    zP = table[rows, _TABLE_NODES]
    rot_k = xp.cexp(1j * k * theta)
    denom = 1.0 - xp.cexp(1j * theta)
    closed = abs(denom) < 1e-12
    series = xp.where(closed, k + 0j, (1.0 - rot_k) / xp.where(closed, 1.0, denom))
    z = zP * series + rot_k * zu
    z = xp.cexp(1j * p.heading) * z
    cos_ws = xp.cos(w * s)
    sin_ws = xp.sin(w * s)
    psiF = p.heading + c0 * s + (a / w) * (1.0 - cos_ws)
    cc = c0 + a * sin_ws
    gc = a * w * cos_ws
    hc = -a * w * w * sin_ws
    zero = 0.0 * s
    return Frame(p.x0 + z.real, p.y0 + z.imag, psiF, cc, gc, hc, 1.0 + zero, zero)


@dataclass(frozen=True)
class SineCurvature:
    """A smooth path of varying curvature, given by its intrinsic equation

        cc(s)   = c0 + amplitude * sin(omega s),   omega = 2 pi / period
        psiF(s) = heading + c0 s + (amplitude / omega) (1 - cos(omega s))

    starting at (x0, y0).  Each period turns the tangent by Theta = c0 * period;
    with c0 = 2 pi / (lobes * period), lobes >= 2, the path closes after `lobes` periods into
    a smooth rounded polygon (a "rosette").  The point p(s) is the integral of
    exp(i psiF): it is tabulated once over one period (Gauss-Legendre, exact to
    round-off) and interpolated by cubic Hermite with the exact tangent, then
    extended to any s, negative included, by the rotation symmetry.
    """

    x0: float
    y0: float
    heading: float
    c0: float
    amplitude: float
    period: float
    table: np.ndarray = field(init=False, repr=False, compare=False)

    kind = "sine_curvature"

    def __post_init__(self) -> None:
        object.__setattr__(self, "table", _integrate_period(self.c0, self.amplitude, self.period))

    tangent_angle = staticmethod(sine_turn)
    Params = SineCurvatureParams
    frame_many = staticmethod(sine_curvature_frame)


def _integrate_period(c0: float, a: float, period: float) -> np.ndarray:
    """z(u_n) = int_0^{u_n} exp(i (psiF - heading)) du at the Hermite nodes of one period."""
    h = period / _TABLE_NODES
    xg, wg = np.polynomial.legendre.leggauss(12)
    left = np.arange(_TABLE_NODES) * h
    u = left[:, None] + 0.5 * h * (xg[None, :] + 1.0)
    turn = sine_turn(u, np.float64(c0), np.float64(a), np.float64(period))
    pieces = (0.5 * h * np.exp(1j * turn) * wg[None, :]).sum(axis=1)
    return np.concatenate([[0.0 + 0j], np.cumsum(pieces)])


class PathTable(NamedTuple):
    """A path given by its intrinsic equation, tabulated: on segment n, [knots[n], knots[n+1]], the curvature
    is the quintic cc(s) = sum_j coef[n, j] t^j, t = s - knots[n] (so cc, gc and hc are continuous: each
    segment is the quintic Hermite interpolant of cc, gc, hc at its ends); psi[n] and (px[n], py[n]) are
    psiF and p at knots[n], the integrals of cc and of exp(i psiF) from the first knot.  `turn` is
    psiF(end) - psiF(start); a closed path repeats with period `length` (knots[0] = 0).  With `offset` d,
    the path is the offset curve p + d n of the table, at the table's s (Frame.J)."""

    knots: np.ndarray
    coef: np.ndarray
    psi: np.ndarray
    px: np.ndarray
    py: np.ndarray
    closed: bool
    length: float
    turn: float
    offset: float = 0.0  # d: the path is the curve d to the left of this table, parameterised by its s


class TableParams(NamedTuple):
    """A fleet's tabulated paths: row `row[i]` of the padded 2-D (3-D for coef) tables is robot i's."""

    closed: np.ndarray
    length: np.ndarray
    turn: np.ndarray
    offset: np.ndarray
    count: np.ndarray
    row: np.ndarray
    knots: np.ndarray
    coef: np.ndarray
    psi: np.ndarray
    px: np.ndarray
    py: np.ndarray


# Gauss-Legendre nodes and weights on [-1, 1]: p(s) = p(knot) + int exp(i psiF) over at most one segment,
# where psiF turns by a fraction of a radian (segments are short), is exact to round-off with 6 nodes.
_GL6 = np.polynomial.legendre.leggauss(6)
GL_X = tuple(float(x) for x in _GL6[0])
GL_W = tuple(float(w) for w in _GL6[1])


@law
def table_frame(p: TableParams, s: np.ndarray) -> Frame:
    rows = p.row
    closed = p.closed > 0.5
    k = xp.where(closed, xp.floor(s / p.length), 0.0 * s)
    u = s - k * p.length
    first = xp.take(p.knots, rows, 0)
    last = xp.take(p.knots, rows, p.count - 1)
    uc = xp.clamp(u, first, last)  # an open path goes on straight beyond its ends (where cc = gc = hc = 0)
    n = xp.locate(p.knots, rows, uc, p.count)
    t = uc - xp.take(p.knots, rows, n)
    a0, a1, a2 = xp.take3(p.coef, rows, n, 0), xp.take3(p.coef, rows, n, 1), xp.take3(p.coef, rows, n, 2)
    a3, a4, a5 = xp.take3(p.coef, rows, n, 3), xp.take3(p.coef, rows, n, 4), xp.take3(p.coef, rows, n, 5)
    cc = a0 + t * (a1 + t * (a2 + t * (a3 + t * (a4 + t * a5))))
    gc = a1 + t * (2.0 * a2 + t * (3.0 * a3 + t * (4.0 * a4 + t * 5.0 * a5)))
    hc = 2.0 * a2 + t * (6.0 * a3 + t * (12.0 * a4 + t * 20.0 * a5))
    psi_n = xp.take(p.psi, rows, n)
    b1, b2, b3, b4, b5, b6 = a0, a1 / 2.0, a2 / 3.0, a3 / 4.0, a4 / 5.0, a5 / 6.0
    psi = psi_n + t * (b1 + t * (b2 + t * (b3 + t * (b4 + t * (b5 + t * b6)))))
    cx = 0.0 * t
    cy = 0.0 * t
    for j in range(6):
        tj = 0.5 * t * (1.0 + GL_X[j])
        pj = psi_n + tj * (b1 + tj * (b2 + tj * (b3 + tj * (b4 + tj * (b5 + tj * b6)))))
        cx = cx + GL_W[j] * xp.cos(pj)
        cy = cy + GL_W[j] * xp.sin(pj)
    e = u - uc
    cos_psi, sin_psi = xp.cos(psi), xp.sin(psi)
    px = xp.take(p.px, rows, n) + 0.5 * t * cx + e * cos_psi
    py = xp.take(p.py, rows, n) + 0.5 * t * cy + e * sin_psi
    # the offset curve q = p + d n at base arc length s: own arc length sigma with dsigma/ds = J = 1 - d cc,
    # curvature cc/J, dcc_q/dsigma = gc/J^3, d2cc_q/dsigma2 = hc/J^4 + 3 d gc^2/J^5 (d = 0: the base itself)
    d = p.offset
    J = 1.0 - d * cc
    J2 = J * J
    return Frame(px - d * sin_psi, py + d * cos_psi, psi + k * p.turn, cc / J, gc / (J2 * J),
                 hc / (J2 * J2) + 3.0 * d * gc * gc / (J2 * J2 * J), J, -d * gc)


class Tabulated:
    """A path held as a `PathTable` (agent/splines.py builds them: waypoints, racetrack, lemniscate).

    Subclasses are frozen dataclasses with their own fields and a `table` built at construction."""

    kind = "table"
    Params = TableParams
    frame_many = staticmethod(table_frame)
    table: PathTable


def table_params(tables: Sequence[PathTable]) -> TableParams:
    """The tables stacked into padded arrays (rows past a table's count repeat its last knot)."""
    m = max(t.knots.size for t in tables)

    def pad(a: np.ndarray) -> np.ndarray:
        extra = m - a.shape[0]
        return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)]) if extra else a

    return TableParams(np.array([float(t.closed) for t in tables]), np.array([t.length for t in tables]),
                       np.array([t.turn for t in tables]), np.array([t.offset for t in tables]),
                       np.array([t.knots.size for t in tables], dtype=np.int64),
                       np.arange(len(tables), dtype=np.int64),
                       *(np.ascontiguousarray(np.stack([pad(getattr(t, f)) for t in tables]))
                         for f in ("knots", "coef", "psi", "px", "py")))


Path = Circle | Line | SineCurvature | Tabulated
_KINDS = (Circle, Line, SineCurvature, Tabulated)


def _param_fields(cls: type) -> list[str]:
    return [name for name in cls.Params._fields if name not in ("table", "row")]


def scalar_params(path: Path) -> CircleParams | LineParams | SineCurvatureParams | TableParams:
    """The parameters of one path as floats, for `frame_many` on a float s (one robot)."""
    if isinstance(path, Tabulated):
        t = path.table
        return TableParams(float(t.closed), float(t.length), float(t.turn), float(t.offset), int(t.knots.size), 0,
                           t.knots[None, :], t.coef[None, :, :], t.psi[None, :], t.px[None, :], t.py[None, :])
    cls = type(path)
    values: list[object] = [float(getattr(path, name)) for name in _param_fields(cls)]
    if cls is SineCurvature:
        values += [path.table[None, :], 0]
    return cls.Params(*values)


def _kind_of(path: Path) -> type:
    return Tabulated if isinstance(path, Tabulated) else type(path)


class PathOf:
    """One robot's path, evaluated at a float s: `frame(s)` holds floats."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._params = scalar_params(path)
        self._frame_many = _kind_of(path).frame_many

    def frame(self, s: float) -> Frame:
        return self._frame_many(self._params, s)


class PathSet:
    """The paths of a fleet, evaluated together: `frame(s)[i]` is robot i's path at s[i].

    `groups` holds, per kind of path present, (class, robot indices or None for all, parameter arrays)."""

    def __init__(self, paths: Sequence[Path]) -> None:
        self.paths = tuple(paths)
        self.n = len(self.paths)
        self.groups: list[tuple[type, np.ndarray | None, tuple]] = []
        for cls in _KINDS:
            idx = np.array([i for i, p in enumerate(self.paths) if _kind_of(p) is cls], dtype=np.int64)
            if idx.size == 0:
                continue
            members = [self.paths[i] for i in idx]
            if cls is Tabulated:
                self.groups.append((cls, None if idx.size == self.n else idx, table_params([m.table for m in members])))
                continue
            values: list[np.ndarray] = [np.array([getattr(m, name) for m in members], dtype=np.float64)
                                        for name in _param_fields(cls)]
            if cls is SineCurvature:
                values += [np.stack([m.table for m in members]), np.arange(idx.size)]
            self.groups.append((cls, None if idx.size == self.n else idx, cls.Params(*values)))

    def frame(self, s: np.ndarray) -> Frame:
        if len(self.groups) == 1 and self.groups[0][1] is None:
            cls, _, params = self.groups[0]
            return cls.frame_many(params, s)
        out = [np.empty(self.n) for _ in Frame._fields]
        for cls, idx, params in self.groups:
            part = cls.frame_many(params, s[idx])
            for arr, vals in zip(out, part):
                arr[idx] = vals
        return Frame(*out)
