"""The [robots.<id>.path] table: one path kind each, parsed into `agent.paths` objects, and back."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agent.paths import Circle, Line, Path, SineCurvature
from topology.fields import Table

def path_to_dict(p: Path) -> dict[str, Any]:
    if isinstance(p, Circle):
        return {"kind": "circle", "center": [p.cx, p.cy], "radius_m": p.radius,
                "direction": "ccw" if p.direction > 0 else "cw", "start_angle_rad": p.start_angle}
    if isinstance(p, Line):
        return {"kind": "line", "point": [p.x0, p.y0], "heading_rad": p.heading}
    return {"kind": "sine_curvature", "start": [p.x0, p.y0], "heading_rad": p.heading, "c0_per_m": p.c0,
            "amplitude_per_m": p.amplitude, "period_m": p.period}


PATH_KINDS = ("circle", "line", "sine_curvature")


def parse_path(t: Table) -> Path | None:
    if not t.ok:
        return None
    n = t.errors.count
    kind = t.string("kind", choices=PATH_KINDS)
    path: Path | None = None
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
    return path if t.errors.count == n else None


