"""The fleet as Foxglove sees it: a 3D scene, per-robot plot samples and log lines.

Pure functions of the scenario and of the latest telemetry (no I/O, no clock): the
live view (`sim.fleet.live`, over the Foxglove SDK's WebSocket server) and the
recorder (`recording.mcap`) call the same ones, so a file opened later shows what a
live client saw.  Conventions (ROS): one fixed frame "world", metres and radians,
right-handed, z up; a robot's heading psi is a rotation about z.

Topics:
    /scene                foxglove.SceneUpdate: entity "paths" (one line strip per path),
                          "robot/<id>" (an arrow along the heading and a label; metadata
                          id, seq, t, s, v), "formation" (a line through the robots in
                          the topology's order)
    /robots/<id>/plot     JSON: t, s, gamma_minus_mean, v, vd, x1, y1, psi1
    /log                  foxglove.Log: the fleet's events
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np

from agent.paths import PathSet

FRAME = "world"
SCENE_TOPIC = "/scene"
LOG_TOPIC = "/log"
PATH_POINTS = 400  # per path
PLOT_FIELDS = ("t", "s", "gamma_minus_mean", "v", "vd", "x1", "y1", "psi1")
PLOT_SCHEMA = {"title": "pathsync.Plot", "type": "object",
               "properties": {k: {"type": "number"} for k in PLOT_FIELDS}}
PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))
LEVEL = {"crash": "Error", "restart": "Warning", "pause": "Warning", "unpause": "Info", "cut": "Warning",
         "uncut": "Info", "neighbour_lost": "Warning", "neighbour_dropped": "Warning", "messages_dropped": "Warning"}


def plot_topic(robot: str) -> str:
    return f"/robots/{robot}/plot"


def _m():
    import foxglove.messages as m  # imported here: the recorder runs without the SDK when it is missing

    return m


def _ts(ns: int):
    return _m().Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _colour(i: int, a: float = 1.0):
    r, g, b = PALETTE[i % len(PALETTE)]
    return _m().Color(r=r, g=g, b=b, a=a)


def _yaw(psi: float):
    return _m().Quaternion(x=0.0, y=0.0, z=math.sin(psi / 2.0), w=math.cos(psi / 2.0))


def path_points(sc, duration_s: float | None = None) -> dict[str, np.ndarray]:
    """Each robot's path as (K, 2) points: a whole loop for a circle, else the stretch the nominal
    speed covers in the run (from s = 0 and a little behind it)."""
    duration = sc.duration_s if duration_s is None else duration_s
    out = {}
    for r in sc.robots:
        p = r.path
        if getattr(p, "kind", "") == "circle":
            hi, lo = 2.0 * math.pi * p.radius, 0.0
        else:
            hi = max(1.0, 1.1 * r.lam * sc.speed.va_hat * duration + abs(r.initial.s0))
            lo = -0.05 * hi
        f = PathSet([p]).frame(np.linspace(lo, hi, PATH_POINTS))
        out[r.id] = np.column_stack([np.asarray(f.px, float).ravel(), np.asarray(f.py, float).ravel()])
    return out


def paths_update(points: Mapping[str, np.ndarray], robots: Iterable[str], log_ns: int):
    """The static part of the scene: one grey-tinted line strip per path."""
    m = _m()
    lines = []
    for i, robot in enumerate(robots):
        pts = points.get(robot)
        if pts is None:
            continue
        closed = np.allclose(pts[0], pts[-1], atol=1e-6)
        lines.append(m.LinePrimitive(
            type=m.LinePrimitiveLineType.LineLoop if closed else m.LinePrimitiveLineType.LineStrip,
            pose=m.Pose(position=m.Vector3(x=0.0, y=0.0, z=0.0), orientation=_yaw(0.0)),
            thickness=2.0, scale_invariant=True, color=_colour(i, 0.45),
            points=[m.Point3(x=float(x), y=float(y), z=0.0) for x, y in (pts[:-1] if closed else pts)]))
    return m.SceneUpdate(entities=[m.SceneEntity(timestamp=_ts(log_ns), frame_id=FRAME, id="paths", lines=lines)])


def _finite(tel: Mapping[str, Any], *keys: str) -> bool:
    return all(isinstance(tel.get(k), (int, float)) and math.isfinite(tel[k]) for k in keys)


def robots_update(latest: Mapping[str, Mapping[str, Any]], order: Iterable[str], log_ns: int, *,
                  arrow_m: float = 1.5):
    """The moving part: an oriented arrow and a label per robot, and the formation line.

    `latest` maps a robot to its latest telemetry sample; robots without a usable one are left out."""
    m = _m()
    entities, formation = [], []
    for i, robot in enumerate(order):
        tel = latest.get(robot)
        if tel is None or not _finite(tel, "x", "y", "psi"):
            continue
        x, y, psi = float(tel["x"]), float(tel["y"]), float(tel["psi"])
        formation.append(m.Point3(x=x, y=y, z=0.0))
        pose = m.Pose(position=m.Vector3(x=x, y=y, z=0.0), orientation=_yaw(psi))
        meta = [m.KeyValuePair(key="id", value=robot)]
        for k in ("seq", "t", "s", "v"):
            if k in tel:
                meta.append(m.KeyValuePair(key=k, value=repr(tel[k])))
        entities.append(m.SceneEntity(
            timestamp=_ts(log_ns), frame_id=FRAME, id=f"robot/{robot}", metadata=meta,
            arrows=[m.ArrowPrimitive(pose=pose, shaft_length=0.65 * arrow_m, shaft_diameter=0.12 * arrow_m,
                                     head_length=0.35 * arrow_m, head_diameter=0.3 * arrow_m, color=_colour(i))],
            texts=[m.TextPrimitive(pose=m.Pose(position=m.Vector3(x=x, y=y, z=0.6 * arrow_m), orientation=_yaw(0.0)),
                                   billboard=True, font_size=14.0, scale_invariant=True,
                                   color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0), text=robot)]))
    if len(formation) >= 2:
        entities.append(m.SceneEntity(timestamp=_ts(log_ns), frame_id=FRAME, id="formation", lines=[m.LinePrimitive(
            type=m.LinePrimitiveLineType.LineStrip, pose=m.Pose(position=m.Vector3(x=0.0, y=0.0, z=0.0),
                                                                orientation=_yaw(0.0)),
            thickness=1.5, scale_invariant=True, color=m.Color(r=0.9, g=0.9, b=0.9, a=0.8), points=formation)]))
    return m.SceneUpdate(entities=entities)


def plot_samples(latest: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """Per robot, the numbers of its plot topic; gamma_minus_mean is against the robots present."""
    gammas = [float(t["gamma"]) for t in latest.values() if _finite(t, "gamma")]
    mean = math.fsum(gammas) / len(gammas) if gammas else math.nan
    out = {}
    for robot, tel in latest.items():
        row = {k: float(tel[k]) for k in PLOT_FIELDS if k != "gamma_minus_mean" and _finite(tel, k)}
        if _finite(tel, "gamma") and math.isfinite(mean):
            row["gamma_minus_mean"] = float(tel["gamma"]) - mean
        out[robot] = row
    return out


def log_message(event: Mapping[str, Any], log_ns: int):
    """A fleet event as a Foxglove log line: '[t = 20.00 s] crash r2: SIGKILL ...'."""
    m = _m()
    kind = str(event.get("kind", ""))
    t = event.get("t")
    when = f"[t = {t:.2f} s] " if isinstance(t, (int, float)) and math.isfinite(t) else ""
    detail = str(event.get("detail", "") or "")
    text = f"{when}{kind} {event.get('robot', '')}" + (f": {detail}" if detail else "")
    return m.Log(timestamp=_ts(log_ns), level=getattr(m.LogLevel, LEVEL.get(kind, "Info")), message=text[:500],
                 name=str(event.get("by", "") or event.get("robot", "") or "fleet"))
