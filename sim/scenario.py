"""Scenario files (TOML): the fleet, its paths, gains, speed profile, and run settings.

Every field is validated at load; problems come back together as one
`InputError`, one line each: 'FILE: FIELD: what is wrong'.  `Scenario.to_dict()`
is the resolved scenario (defaults filled in, topology embedded), which
`load_scenario_dict` reads back to an equal Scenario.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from agent.closedloop import Coordination
from agent.frenet import pose_from_frenet
from agent.pathfollowing import Gains
from agent.paths import Circle, Line, Path, PathSet, SineCurvature
from topology.fields import Errors, InputError, Table, describe, key_text, read_toml, short_repr
from topology.graph import Topology
from topology.load import parse_topology

FLEET_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
RANGE_TOL = 1e-9
MAX_STEPS = 1e9  # duration_s / dt_s
MAX_HINT_ROBOTS = 1000  # 'did you mean' among the topology's robots only for fleets up to this size


@dataclass(frozen=True)
class SpeedProfile:
    """Speed limits and the speed profile (va_hat, vb_hat) of eq. (13), in coordination units."""

    vmin_mps: float
    vmax_mps: float
    va_hat: float
    vb_hat: float


@dataclass(frozen=True)
class Initial:
    """Initial condition: the target's s0, and either Frenet errors from it or an inertial pose."""

    s0: float
    frame: str  # "frenet" (x1, y1, psi1) or "pose" (x, y, psi)
    a: float
    b: float
    c: float
    v_mps: float
    r_radps: float


@dataclass(frozen=True)
class RobotSpec:
    id: str
    path: Path
    lam: float
    phi: float
    initial: Initial


@dataclass(frozen=True)
class Scenario:
    name: str
    fleet: str
    seed: int
    duration_s: float
    dt_s: float
    record_rate_hz: float
    allow_disconnected: bool
    topology: Topology
    speed: SpeedProfile
    gains: Gains
    robots: tuple[RobotSpec, ...]
    source: str = field(default="", compare=False)
    faults: dict[str, Any] = field(default_factory=dict)  # the [faults] table as written (agent.faults)

    @property
    def record_every(self) -> int:
        """Control steps per record."""
        return max(1, round(1.0 / (self.record_rate_hz * self.dt_s)))

    @property
    def robot_ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

    def robot(self, robot_id: str) -> RobotSpec:
        return self.robots[self.topology.index[robot_id]]

    def path_set(self) -> PathSet:
        return PathSet([r.path for r in self.robots])

    def coordination(self) -> Coordination:
        return Coordination(np.array([r.lam for r in self.robots]), np.array([r.phi for r in self.robots]),
                            self.speed.va_hat, self.speed.vb_hat)

    def initial_state(self) -> np.ndarray:
        """The fleet's initial state, rows [X, Y, psiB, v, r, s], one column per robot."""
        ini = [r.initial for r in self.robots]
        s0 = np.array([i.s0 for i in ini])
        a, b, c = (np.array([getattr(i, k) for i in ini]) for k in "abc")
        frenet = np.array([i.frame == "frenet" for i in ini])
        f = self.path_set().frame(s0)
        X, Y, psi = pose_from_frenet(a, b, c, f)
        X = np.where(frenet, X, a)
        Y = np.where(frenet, Y, b)
        psi = np.where(frenet, psi, c)
        return np.stack([X, Y, psi, np.array([i.v_mps for i in ini]), np.array([i.r_radps for i in ini]), s0])

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed (a command-line override, say).  The run settings
        duration_s, dt_s, record_rate_hz and seed are checked as in a file: InputError if invalid."""
        from dataclasses import replace
        errors = Errors(self.source or "<scenario>")
        run = {k: changes[k] for k in ("seed", "duration_s", "dt_s", "record_rate_hz") if k in changes}
        if run:
            t = Table(run, "", errors)
            seed = t.integer("seed", self.seed, minimum=0)
            duration, dt, rate = (t.number(k, getattr(self, k), positive=True)
                                  for k in ("duration_s", "dt_s", "record_rate_hz"))
            _check_run(errors, duration, dt, rate)
            errors.raise_if_any()
            changes.update({k: v for k, v in (("seed", seed), ("duration_s", duration), ("dt_s", dt),
                                              ("record_rate_hz", rate)) if k in run})
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario: every default explicit and the topology embedded."""
        return {
            "name": self.name,
            "fleet": self.fleet,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "dt_s": self.dt_s,
            "record_rate_hz": self.record_rate_hz,
            "allow_disconnected": self.allow_disconnected,
            "topology": {"robots": list(self.topology.robots), "edges": [list(e) for e in self.topology.edges]},
            "speed": {"vmin_mps": self.speed.vmin_mps, "vmax_mps": self.speed.vmax_mps,
                      "va_hat": self.speed.va_hat, "vb_hat": self.speed.vb_hat},
            "gains": {"k0": self.gains.k0, "epsilon": self.gains.eps, "k1": self.gains.k1, "k2": self.gains.k2,
                      "k3": self.gains.k3, "k4": self.gains.k4},
            "robots": {r.id: _robot_dict(r) for r in self.robots},
            **({"faults": self.faults} if self.faults else {}),
        }


def _robot_dict(r: RobotSpec) -> dict[str, Any]:
    ini = r.initial
    names = ("x1", "y1", "psi1_rad") if ini.frame == "frenet" else ("x", "y", "psi_rad")
    initial = {"s0": ini.s0, names[0]: ini.a, names[1]: ini.b, names[2]: ini.c, "v_mps": ini.v_mps,
               "r_radps": ini.r_radps}
    return {"lambda": r.lam, "phi": r.phi, "path": path_to_dict(r.path), "initial": initial}


def path_to_dict(p: Path) -> dict[str, Any]:
    if isinstance(p, Circle):
        return {"kind": "circle", "center": [p.cx, p.cy], "radius_m": p.radius,
                "direction": "ccw" if p.direction > 0 else "cw", "start_angle_rad": p.start_angle}
    if isinstance(p, Line):
        return {"kind": "line", "point": [p.x0, p.y0], "heading_rad": p.heading}
    return {"kind": "sine_curvature", "start": [p.x0, p.y0], "heading_rad": p.heading, "c0_per_m": p.c0,
            "amplitude_per_m": p.amplitude, "period_m": p.period}


PATH_KINDS = ("circle", "line", "sine_curvature")


def _path(t: Table) -> Path | None:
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


FRENET_KEYS = ("x1", "y1", "psi1_rad")
POSE_KEYS = ("x", "y", "psi_rad")


def _initial(t: Table) -> Initial:
    s0 = t.number("s0", 0.0)
    has_frenet = any(t.has(k) for k in FRENET_KEYS)
    has_pose = any(t.has(k) for k in POSE_KEYS)
    if has_frenet and has_pose:
        t.errors.add(t.where, "give either Frenet errors (x1, y1, psi1_rad) or a pose (x, y, psi_rad), not both")
    t.used.update(POSE_KEYS + FRENET_KEYS)  # the keys of the frame not read are absent: all are known
    keys, frame = (POSE_KEYS, "pose") if has_pose and not has_frenet else (FRENET_KEYS, "frenet")
    a, b, c = (t.number(k, 0.0) for k in keys)
    v = t.number("v_mps", 0.0)
    r = t.number("r_radps", 0.0)
    t.finish()
    return Initial(s0, frame, a, b, c, v, r)


def _merge(defaults: dict[str, Any], own: dict[str, Any]) -> dict[str, Any]:
    out = dict(defaults)
    out.update(own)
    return out


def _names(ids: list[str], limit: int = 8) -> str:
    shown = ", ".join(short_repr(r) for r in ids[:limit])
    return shown + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")


def _check_run(errors: Errors, duration: float, dt: float, rate: float) -> None:
    """The relations between duration_s, dt_s and record_rate_hz (each already valid or NaN)."""
    if dt > 0 and rate > 0:
        period = 1.0 / rate
        k = period / dt
        if not math.isfinite(k) or k < 1.0 - 1e-9 or abs(k - round(k)) > 1e-6 * max(1.0, k):
            errors.add("record_rate_hz", f"the record period 1/record_rate_hz = {period:g} s must be a whole "
                       f"multiple of dt_s = {dt:g} s")
    if dt > 0 and duration > 0:
        if duration < dt:
            errors.add("duration_s", f"must be at least one step dt_s = {dt:g}, got {duration:g}")
        elif not duration / dt <= MAX_STEPS:
            errors.add("duration_s", f"duration_s / dt_s = {duration / dt:.3g} steps, more than the "
                       f"{MAX_STEPS:.0e} allowed")


def parse_scenario(data: Any, name: str, base_dir: FsPath, errors: Errors, *, default_name: str = "scenario") -> Scenario | None:
    n0 = errors.count
    top = Table(data, "", errors)
    if not top.ok:
        return None
    sc_name = top.string("name", default_name)
    fleet = top.string("fleet", sc_name if FLEET_NAME.fullmatch(sc_name) else "fleet")
    if top.has("fleet") and isinstance(top.data["fleet"], str) and not FLEET_NAME.fullmatch(fleet):
        errors.add("fleet", f"fleet name {short_repr(fleet)} must be 1-64 letters, digits, '_' or '-' "
                   "(it is a Zenoh key segment)")
    seed = top.integer("seed", 0, minimum=0)
    duration = top.number("duration_s", positive=True)
    dt = top.number("dt_s", positive=True)
    rate = top.number("record_rate_hz", 10.0, positive=True)
    allow_disc = top.boolean("allow_disconnected", False)
    _check_run(errors, duration, dt, rate)

    # topology: a table embedded here, or a file named relative to this scenario
    topology: Topology | None = None
    traw = top.raw("topology")
    if isinstance(traw, str):
        tpath = base_dir / traw
        terrs = Errors(os.fspath(tpath))
        try:
            topology = parse_topology(Table(read_toml(tpath), "", terrs), allow_disconnected=allow_disc)
            terrs.raise_if_any()
        except InputError as exc:
            errors.extend(exc.problems)
            errors.add("topology", f"topology file {short_repr(traw, 200)} is not valid")
            topology = None
    elif isinstance(traw, dict):
        topology = parse_topology(Table(traw, "topology", errors), allow_disconnected=allow_disc)
    elif "topology" in top.data:
        errors.add("topology", f"expected a topology table or the name of a topology file, got {describe(traw)}")

    sp = top.table("speed")
    vmin = sp.number("vmin_mps", positive=True)
    vmax = sp.number("vmax_mps", positive=True)
    va = sp.number("va_hat", positive=True)
    vb = sp.number("vb_hat", positive=True)
    sp.finish()
    speed_ok = all(math.isfinite(x) for x in (vmin, vmax, va, vb))
    if speed_ok:
        sp.check("vmax_mps", vmax > vmin, f"must exceed vmin_mps = {vmin:g}, got {vmax:g}")
        sp.check("vb_hat", vb < va, f"must be below va_hat = {va:g} (the paper requires va > vb > 0), got {vb:g}")
        speed_ok = vmax > vmin and vb < va

    g = top.table("gains")
    gains = Gains(*(g.number(k, positive=True) for k in ("k0", "epsilon", "k1", "k2", "k3", "k4")))
    g.finish()

    defaults_raw = top.raw("robot_defaults", {})
    if not isinstance(defaults_raw, dict):
        errors.add("robot_defaults", f"expected a table, got {describe(defaults_raw)}")
        defaults_raw = {}
    default_path = "path" in defaults_raw
    origins = {k: f"robot_defaults.{key_text(k)}" for k in defaults_raw}
    if not top.has("robots") and not default_path:
        errors.add("robots", "missing (give a [robots.<id>] table for each robot of the topology, "
                   "or a robot_defaults.path for all)")
    rtab = top.table("robots", required=False)
    robots: list[RobotSpec] = []
    if rtab.ok:
        rtab.used.update(rtab.data)
        if topology is not None:
            for rid in rtab.data:
                if rid not in topology.index:
                    hint = ""
                    if not errors.full and len(topology.robots) <= MAX_HINT_ROBOTS:
                        close = difflib.get_close_matches(rid, topology.robots, n=1, cutoff=0.6)
                        hint = f" (did you mean {close[0]!r}?)" if close else ""
                    errors.add(rtab.field(rid), f"not in the topology{hint}")
            ids = list(topology.robots) if top.has("robots") or default_path else []
            if top.has("robots") and not default_path:
                missing = [rid for rid in ids if rid not in rtab.data]
                if missing:
                    errors.add("robots", f"no entry for topology robot{'s' if len(missing) > 1 else ''} "
                               f"{_names(missing)} (or give robot_defaults.path)")
                ids = [rid for rid in ids if rid in rtab.data]
        else:  # the topology is unusable: still check the entries given
            ids = list(rtab.data)
        speed = (vmin, vmax, va, vb) if speed_ok else None
        for rid in ids:
            own = rtab.data.get(rid, {})
            if not isinstance(own, dict):
                errors.add(rtab.field(rid), f"expected a table, got {describe(own)}")
                continue
            merged_origins = {k: v for k, v in origins.items() if k not in own}
            spec = _robot(Table(_merge(defaults_raw, own), rtab.field(rid), errors, merged_origins), rid, speed)
            if spec is not None:
                robots.append(spec)
    # the fault schedule (agent.faults), checked against the robots it names
    faults_raw = top.raw("faults", {})
    if topology is not None:
        from agent.faults import parse_faults

        parse_faults(Table(faults_raw, "faults", errors), topology.robots)
    top.finish()
    if errors.count > n0 or topology is None:
        return None
    return Scenario(sc_name, fleet, seed, duration, dt, rate, allow_disc, topology,
                    SpeedProfile(vmin, vmax, va, vb), gains, tuple(robots), source=name,
                    faults=faults_raw if isinstance(faults_raw, dict) else {})


def _robot(t: Table, rid: str, speed: tuple[float, float, float, float] | None) -> RobotSpec | None:
    n = t.errors.count
    lam = t.number("lambda", 1.0, positive=True)
    phi = t.number("phi", 0.0)
    path = _path(t.table("path"))
    initial = _initial(t.table("initial", required=False))
    t.finish()
    if t.errors.count == n and speed is not None:
        vmin, vmax, va, vb = speed
        lo, hi = lam * (va - vb), lam * (va + vb)
        if lo < vmin - RANGE_TOL or hi > vmax + RANGE_TOL:
            t.errors.add(t.field("lambda"), f"vd range lambda*(va_hat -/+ vb_hat) = {lam:g}*({va:g} -/+ {vb:g}) = "
                         f"[{lo:g}, {hi:g}] leaves [vmin_mps, vmax_mps] = [{vmin:g}, {vmax:g}]")
    if t.errors.count > n or path is None:
        return None
    return RobotSpec(rid, path, lam, phi, initial)


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario file; raises InputError naming the file and the field."""
    name = os.fspath(path)
    errors = Errors(name)
    data = read_toml(name)
    sc = parse_scenario(data, name, FsPath(name).parent, errors, default_name=FsPath(name).stem)
    errors.raise_if_any()
    assert sc is not None
    return sc


def load_scenario_dict(data: dict[str, Any], name: str = "<scenario>") -> Scenario:
    errors = Errors(name)
    sc = parse_scenario(data, name, FsPath("."), errors)
    errors.raise_if_any()
    assert sc is not None
    return sc


SCENARIO_KEYS = ("name", "fleet", "seed", "duration_s", "dt_s", "record_rate_hz", "allow_disconnected", "topology",
                 "speed", "gains", "robot_defaults")


def is_scenario_data(data: dict[str, Any]) -> bool:
    """A scenario has a topology, speed, gains, run settings and a robots table; a topology file has
    only robots (an array), edges and generate at the top."""
    return any(k in data for k in SCENARIO_KEYS) or isinstance(data.get("robots"), dict)
