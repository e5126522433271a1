"""The [robots.<id>.path] table: one path kind each, parsed into `agent.paths` objects, and back.

Every kind may be placed: `rotation_rad` turns it about the origin, then `origin = [x, y]` moves it.
The tabulated kinds (waypoints, racetrack, lemniscate; agent/splines.py) also take `offset_m`: the
curve that distance to the left of the base path (negative: to the right).
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from agent.paths import Circle, Line, Path, SineCurvature
from agent.splines import Lemniscate, Racetrack, Waypoints
from topology.fields import Table, describe

MIN_WAYPOINTS = 6  # a degree-5 spline needs more points than its degree
MAX_WAYPOINTS = 100_000
PLACEMENT = ("origin", "rotation_rad")

def _placement_dict(p: Waypoints | Racetrack | Lemniscate) -> dict[str, Any]:
    return {"offset_m": p.offset_m, "origin": list(p.origin), "rotation_rad": p.rotation_rad}


def path_to_dict(p: Path) -> dict[str, Any]:
    if isinstance(p, Waypoints):
        return {"kind": "waypoints", "points": [list(q) for q in p.points], "closed": p.closed,
                "smoothing_m2": p.smoothing_m2, **_placement_dict(p)}
    if isinstance(p, Racetrack):
        return {"kind": "racetrack", "straight_m": p.straight_m, "radius_m": p.radius_m,
                "transition_m": p.transition_m, "direction": "ccw" if p.direction > 0 else "cw",
                **_placement_dict(p)}
    if isinstance(p, Lemniscate):
        return {"kind": "lemniscate", "half_width_m": p.a_m, **_placement_dict(p)}
    if isinstance(p, Circle):
        return {"kind": "circle", "center": [p.cx, p.cy], "radius_m": p.radius,
                "direction": "ccw" if p.direction > 0 else "cw", "start_angle_rad": p.start_angle}
    if isinstance(p, Line):
        return {"kind": "line", "point": [p.x0, p.y0], "heading_rad": p.heading}
    return {"kind": "sine_curvature", "start": [p.x0, p.y0], "heading_rad": p.heading, "c0_per_m": p.c0,
            "amplitude_per_m": p.amplitude, "period_m": p.period}


PATH_KINDS = ("circle", "line", "sine_curvature", "waypoints", "racetrack", "lemniscate")


def _rotate(x: float, y: float, c: float, s: float, o: tuple[float, float]) -> tuple[float, float]:
    return o[0] + c * x - s * y, o[1] + s * x + c * y


def _place(path: Path, origin: tuple[float, float], rot: float) -> Path:
    """An analytic path rotated by rot about the origin, then moved by origin."""
    c, s = math.cos(rot), math.sin(rot)
    if isinstance(path, Circle):
        cx, cy = _rotate(path.cx, path.cy, c, s, origin)
        return Circle(cx, cy, path.radius, path.direction, path.start_angle + rot)
    if isinstance(path, Line):
        x0, y0 = _rotate(path.x0, path.y0, c, s, origin)
        return Line(x0, y0, path.heading + rot)
    x0, y0 = _rotate(path.x0, path.y0, c, s, origin)
    return SineCurvature(x0, y0, path.heading + rot, path.c0, path.amplitude, path.period)


def read_waypoints_csv(file: FsPath) -> tuple[list[tuple[float, float]], str]:
    """Waypoints from a CSV file: a header line naming the columns x_m and y_m (metres, any order, other
    columns ignored), then one point per line.  Returns (points, problem); problem is '' if none."""
    try:
        with open(file, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        return [], f"no such file {os.fspath(file)!r}"
    except (OSError, UnicodeDecodeError, csv.Error, ValueError) as exc:
        return [], f"cannot read {os.fspath(file)!r}: {exc}"
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if not rows:
        return [], f"{file.name}: empty (expected a header x_m,y_m and one point per line)"
    head = [h.strip() for h in rows[0]]
    if "x_m" not in head or "y_m" not in head:
        return [], f"{file.name} line 1: the header must name the columns x_m and y_m, got {','.join(head)[:60]!r}"
    ix, iy = head.index("x_m"), head.index("y_m")
    pts = []
    for k, r in enumerate(rows[1:MAX_WAYPOINTS + 2], start=2):
        try:
            x, y = float(r[ix]), float(r[iy])
        except (IndexError, ValueError):
            return [], f"{file.name} line {k}: expected numbers in columns x_m and y_m, got {','.join(r)[:60]!r}"
        if not (math.isfinite(x) and math.isfinite(y)):
            return [], f"{file.name} line {k}: coordinates must be finite"
        pts.append((x, y))
    return pts, ""


def _points(t: Table, base_dir: FsPath) -> list[tuple[float, float]]:
    if t.has("points") == t.has("file"):
        t.used.update(("points", "file"))
        t.errors.add(t.where, "give either points = [[x, y], ...] or file = 'route.csv', not both" if t.has("file")
                     else "missing points (give points = [[x, y], ...] or file = 'route.csv')")
        return []
    if t.has("file"):
        name = t.string("file")
        if not name:
            return []
        pts, problem = read_waypoints_csv(base_dir / name)
        if problem:
            t.errors.add(t.field("file"), problem)
            return []
    else:
        raw = t.array("points")
        pts = []
        for i, q in enumerate(raw[:MAX_WAYPOINTS + 1]):
            if not isinstance(q, list) or len(q) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                                for v in q):
                t.errors.add(f"{t.field('points')}[{i}]", f"expected an array of 2 numbers [x, y], got {describe(q)}")
                return []
            pts.append((float(q[0]), float(q[1])))
    where = t.field("file" if t.has("file") else "points")
    if len(pts) > MAX_WAYPOINTS:
        t.errors.add(where, f"more than {MAX_WAYPOINTS} waypoints")
        return []
    if len(pts) < MIN_WAYPOINTS:
        t.errors.add(where, f"need at least {MIN_WAYPOINTS} waypoints, got {len(pts)}")
        return []
    gaps = np.hypot(*np.diff(np.array(pts), axis=0).T)
    if np.any(gaps <= 1e-6):
        k = int(np.argmax(gaps <= 1e-6))
        t.errors.add(where, f"waypoints {k} and {k + 1} coincide")
        return []
    return pts


def _tabulated(t: Table, kind: str, base_dir: FsPath) -> Path | None:
    n = t.errors.count
    offset = t.number("offset_m", 0.0)
    origin = t.vector("origin", 2, (0.0, 0.0))
    rot = t.number("rotation_rad", 0.0)
    if kind == "waypoints":
        pts = _points(t, base_dir)
        closed = t.boolean("closed", True)
        smoothing = t.number("smoothing_m2", 0.0, nonnegative=True)
        if closed and pts and math.hypot(pts[0][0] - pts[-1][0], pts[0][1] - pts[-1][1]) <= 1e-6:
            pts = pts[:-1]  # a closed route may repeat its first point at the end
        make = lambda: Waypoints(tuple(pts), closed, smoothing, offset, origin, rot)  # noqa: E731
    elif kind == "racetrack":
        straight = t.number("straight_m", positive=True)
        radius = t.number("radius_m", positive=True)
        transition = t.number("transition_m", positive=True)  # no transition: the curvature would jump
        direction = t.string("direction", "ccw", choices=("ccw", "cw"))
        if radius > 0 and transition >= 0:
            t.check("transition_m", transition < math.pi * radius,
                    f"must be shorter than the half-turn pi * radius_m = {math.pi * radius:.4g}, got {transition:g}")
        make = lambda: Racetrack(straight, radius, transition, 1 if direction == "ccw" else -1,  # noqa: E731
                                 offset, origin, rot)
    else:
        a = t.number("half_width_m", positive=True)
        make = lambda: Lemniscate(a, offset, origin, rot)  # noqa: E731
    if t.errors.count > n:
        return None
    try:
        with np.errstate(all="ignore"):
            path = make()
    except ValueError as exc:
        t.errors.add(t.field("offset_m") if "offset" in str(exc) else t.where, f"the path cannot be built: {exc}")
        return None
    tab = path.table
    if not all(np.all(np.isfinite(a)) for a in (tab.coef, tab.psi, tab.px, tab.py)):
        t.errors.add(t.where, "the path cannot be tabulated (its curvature is not finite)")
        return None
    return path


def parse_path(t: Table, base_dir: FsPath | None = None) -> Path | None:
    if not t.ok:
        return None
    n = t.errors.count
    kind = t.string("kind", choices=PATH_KINDS)
    path: Path | None = None
    if kind in ("waypoints", "racetrack", "lemniscate"):
        path = _tabulated(t, kind, base_dir if base_dir is not None else FsPath("."))
        t.finish()
        return path if t.errors.count == n else None
    placed = any(t.has(k) for k in PLACEMENT)
    origin = t.vector("origin", 2, (0.0, 0.0))
    rot = t.number("rotation_rad", 0.0)
    if kind == "circle":
        cx, cy = t.vector("center", 2)
        radius = t.number("radius_m", positive=True)
        direction = t.string("direction", "ccw", choices=("ccw", "cw"))
        start = t.number("start_angle_rad", 0.0)
        path = Circle(cx, cy, radius, 1 if direction == "ccw" else -1, start)
    elif kind == "line":
        x0, y0 = t.vector("point", 2)
        path = Line(x0, y0, t.number("heading_rad", 0.0))
    elif kind == "sine_curvature":
        x0, y0 = t.vector("start", 2, (0.0, 0.0))
        heading = t.number("heading_rad", 0.0)
        period = t.number("period_m", positive=True)
        amplitude = t.number("amplitude_per_m", 0.0)
        c0 = math.nan
        if t.has("lobes") and t.has("c0_per_m"):
            t.used.update(("lobes", "c0_per_m"))
            t.errors.add(t.where, "give either c0_per_m or lobes, not both")
        elif not t.has("lobes") and not t.has("c0_per_m"):
            t.used.update(("lobes", "c0_per_m"))
            t.errors.add(t.field("c0_per_m"), "missing (give c0_per_m, or lobes to close the path)")
        elif t.has("lobes"):
            lobes = t.integer("lobes", minimum=2)  # one lobe would turn 2 pi per period and drift, not close
            if lobes >= 2 and period > 0:
                c0 = 2.0 * math.pi / (lobes * period)
        else:
            c0 = t.number("c0_per_m")
        if t.errors.count == n:
            with np.errstate(all="ignore"):
                path = SineCurvature(x0, y0, heading, c0, amplitude, period)
            if not np.all(np.isfinite(path.table)):
                t.errors.add(t.where, "the path cannot be tabulated: c0_per_m, amplitude_per_m or period_m "
                             "is too large")
    else:
        t.used.update(t.data)  # the kind is wrong: the other keys cannot be judged
    t.finish()
    if path is not None and placed and t.errors.count == n:
        path = _place(path, origin, rot)
    return path if t.errors.count == n else None


