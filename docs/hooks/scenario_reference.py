"""The scenario file reference page, generated from the readers themselves.

Every reader of a user file asks for its fields through `topology.fields.Table`'s getters.  Inside
`topology.fields.record_fields()` each getter notes the table, the key, its type, default and limits:
this module runs the readers over specimen files that take every branch of them (`SPECIMEN`,
`SPECIMEN_GENERATED`, `ENVELOPE`) and turns the notes into tables.  Only the meanings (`MEANING`)
are written by hand; tests/test_docs_reference.py fails when a reader asks for a field that no
specimen reaches, that has no meaning, or that the page does not list.

    python docs/hooks/scenario_reference.py     # prints the page (mkdocs builds it: docs/hooks/reference.py)
"""

from __future__ import annotations

import math
import re
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from topology.fields import Errors, FieldRead, record_fields  # noqa: E402

# The modules that read user files field by field: every getter call in them must be reached by a specimen.
READERS = ("topology/load.py", "sim/scenario/load.py", "sim/scenario/paths.py", "sim/scenario/comm.py", "sim/scenario/plant.py",
           "sim/scenario/ros2.py",
           "sim/scenario/faults.py", "sim/scenario/hosts.py", "sim/fleet/kernelfaults.py", "sim/chaos/envelope.py")
GETTERS = ("number", "integer", "string", "boolean", "vector", "array", "table", "raw")

# A scenario that uses every table, every field and every variant the readers know (each robot its own path kind).
SPECIMEN = """
name = "specimen"
fleet = "specimen"
seed = 7
duration_s = 60.0
dt_s = 0.01
record_rate_hz = 10.0
allow_disconnected = false

[topology]
robots = ["r1", "r2", "r3", "r4", "r5", "r6", "r7", "r8"]
edges = [["r1", "r2"], ["r2", "r3"], ["r3", "r4"], ["r4", "r5"], ["r5", "r6"], ["r6", "r7"], ["r7", "r8"], ["r8", "r1"]]

[speed]
vmin_mps = 0.1
vmax_mps = 6.0
va_hat = 0.2
vb_hat = 0.1

[gains]
k0 = 1.0
epsilon = 2.0
k1 = 3.0
k2 = 3.0
k3 = 3.0
k4 = 2.0

[helmsman]
delta = "smooth"
eta_per_m = 0.05

[robot_defaults]
lambda = 5.0
phi = 0.0
initial = { s0 = 0.0, x1 = 1.0, y1 = 1.0, psi1_rad = 0.0, v_mps = 1.0, r_radps = 0.0 }

[robots.r1]
path = { kind = "circle", center = [0.0, 5.0], radius_m = 5.0, direction = "ccw", start_angle_rad = 0.0, origin = [0.0, 0.0], rotation_rad = 0.0 }
[robots.r2]
path = { kind = "line", point = [0.0, 0.0], heading_rad = 0.0 }
initial = { s0 = 0.0, x = 0.0, y = 1.0, psi_rad = 0.0, v_mps = 1.0, r_radps = 0.0 }
[robots.r3]
path = { kind = "sine_curvature", start = [0.0, 0.0], heading_rad = 0.0, c0_per_m = 0.05, amplitude_per_m = 0.02, period_m = 25.0 }
[robots.r4]
path = { kind = "sine_curvature", start = [0.0, 0.0], heading_rad = 0.0, lobes = 4, amplitude_per_m = 0.05, period_m = 25.0 }
[robots.r5]
path = { kind = "waypoints", points = [[0.0, 0.0], [20.0, 0.0], [30.0, 15.0], [20.0, 30.0], [0.0, 30.0], [-10.0, 15.0]], closed = true, smoothing_m2 = 0.0, offset_m = 0.0 }
[robots.r6]
path = { kind = "waypoints", file = "route.csv", closed = true }
[robots.r7]
path = { kind = "racetrack", straight_m = 30.0, radius_m = 10.0, transition_m = 6.0, direction = "ccw" }
[robots.r8]
path = { kind = "lemniscate", half_width_m = 15.0 }

[robots.r1.plant]
kind = "sampled"
interface = "force"
mass_kg = 1.0
yaw_inertia_kgm2 = 1.0
force_limit_N = 50.0
yaw_torque_limit_Nm = 50.0
substep_s = 0.005
belief = { mass_kg = 1.0, yaw_inertia_kgm2 = 1.0 }
sensing = { pose_noise_m = 0.01, heading_noise_rad = 0.01, speed_noise_mps = 0.01, yaw_rate_noise_radps = 0.01, delay_s = 0.02 }
[robots.r2.plant]
kind = "sampled"
interface = "velocity"
substep_s = 0.005
speed_lag_s = 0.05
yaw_rate_lag_s = 0.05
accel_limit_mps2 = 20.0
yaw_accel_limit_radps2 = 40.0
[robots.r3.plant]
kind = "mujoco"
interface = "velocity"
mass_kg = 1.0
yaw_inertia_kgm2 = 1.0
wheel_radius_m = 0.1
track_width_m = 0.5
friction = 1.0
wheel_torque_limit_Nm = 5.0
timestep_s = 0.002
wheel_kv = 5.0
[robots.r4.plant]
kind = "model"
[robots.r5.plant]
kind = "ros2"
interface = "velocity"
ros_namespace = "r5"
odom_topic = "odom"
cmd_vel_topic = "cmd_vel"
cmd_vel_type = "geometry_msgs/msg/Twist"
wire = "rmw_zenoh"
odom_origin = "scenario"
stale_s = 0.5
standin = "sampled"
start_standin = true
odom_rate_hz = 100.0
mass_kg = 1.0
yaw_inertia_kgm2 = 1.0
substep_s = 0.005
speed_lag_s = 0.05
yaw_rate_lag_s = 0.05
accel_limit_mps2 = 20.0
yaw_accel_limit_radps2 = 40.0
[robots.r6.plant]
kind = "ros2"
wire = "bridge"
bridge_namespace = "lab"
cmd_vel_type = "geometry_msgs/msg/TwistStamped"
odom_origin = "start"

[comm]
mode = "event"
threshold = 0.05
min_interval_s = 0.02
max_interval_s = 0.25

[ros2]
enabled = true
mode = "rmw_zenoh"
domain_id = 0
rate_hz = 10.0
path_period_s = 1.0
namespace = "fleet"
distribution = "jazzy"

[hosts]
h1 = ["r1", "r2", "r3", "r4"]
h2 = ["r5", "r6", "r7", "r8"]

[faults.agent]
detect_failures = true
stale_timeout_s = 0.5
compensate_delay = false
liveliness = true

[[faults.delay]]
start_s = 0.0
end_s = 30.0
links = ["r1->r2", "r2<->r3"]
delay_s = 0.05
jitter_s = 0.01
distribution = "uniform"

[[faults.delay]]
link = "r3->r4"
delay_s = 0.02

[[faults.loss]]
link = "r1->r2"
p = 0.3

[[faults.loss]]
links = ["r2->r1"]
p = 0.1

[[faults.gilbert_elliott]]
links = "all"
p = 0.05
r = 0.2
1-h = 1.0
1-k = 0.0

[[faults.gilbert_elliott]]
link = "r4->r5"
p = 0.05

[[faults.duplicate]]
p = 0.1

[[faults.duplicate]]
link = "r1->r2"
p = 0.1

[[faults.duplicate]]
links = "all"
p = 0.1

[[faults.reorder]]
p = 0.1
hold_s = 0.05

[[faults.reorder]]
link = "r1->r2"
p = 0.1
hold_s = 0.05

[[faults.reorder]]
links = "all"
p = 0.1
hold_s = 0.05

[[faults.cut]]
link = "r5->r6"
start_s = 7.0
end_s = 8.0

[[faults.cut]]
links = ["r1<->r2"]
start_s = 5.0
end_s = 6.0

[[faults.partition]]
shape = "halves"
start_s = 10.0
end_s = 12.0

[[faults.partition]]
shape = "isolate"
robot = "r2"
start_s = 12.0
end_s = 14.0

[[faults.partition]]
shape = "bridge"
bridge = "r5"
start_s = 14.0
end_s = 16.0

[[faults.partition]]
shape = "groups"
groups = [["r1", "r2"], ["r3", "r4"]]
start_s = 16.0
end_s = 18.0

[[faults.switching]]
start_s = 0.0
end_s = 20.0
period_s = 4.0
on_s = 1.0
edges = [{ link = "r1<->r2", phase_s = 0.0 }, { links = ["r2<->r3"], phase_s = 1.0 }]

[[faults.switching]]
start_s = 20.0
end_s = 40.0
edges = [{ link = "r3<->r4", on = [[20.0, 25.0], [30.0, 35.0]] }]

[[faults.crash]]
robot = "r2"
at_s = 20.0

[[faults.restart]]
robot = "r2"
at_s = 30.0
state = "resume"

[[faults.pause]]
robot = "r3"
start_s = 20.0
end_s = 25.0

[[faults.router]]
at_s = 30.0
down_s = 5.0

[[faults.router]]
at_s = 50.0
restart = false

[[faults.recorder]]
at_s = 20.0
down_s = 3.0

[[faults.recorder]]
at_s = 50.0
restart = false

[[faults.clock]]
robot = "r2"
offset_s = 0.2
drift_ppm = 100.0
start_s = 0.0

[[faults.net]]
kind = "loss"
p = 0.3
from = 1
to = 2
start_s = 0.0
end_s = 30.0

[[faults.net]]
kind = "partition"
groups = [[1], [2]]
start_s = 20.0
end_s = 40.0

[[faults.net]]
kind = "link_down"
host = 2
"""

ROUTE_CSV = "x_m,y_m\n0.0,0.0\n20.0,0.0\n30.0,15.0\n20.0,30.0\n0.0,30.0\n-10.0,15.0\n"

# A generated graph, one path for every robot, the paper's helmsman and periodic sending.
SPECIMEN_GENERATED = """
duration_s = 10.0
dt_s = 0.01
topology = { generate = { kind = "ring", n = 4, prefix = "r" } }
[speed]
vmin_mps = 0.1
vmax_mps = 6.0
va_hat = 0.2
vb_hat = 0.1
[gains]
k0 = 1.0
epsilon = 2.0
k1 = 3.0
k2 = 3.0
k3 = 3.0
k4 = 2.0
[helmsman]
delta = "paper"
[comm]
mode = "periodic"
rate_hz = 50.0
[robot_defaults]
lambda = 5.0
path = { kind = "circle", center = [0.0, 5.0], radius_m = 5.0 }
"""

# A chaos envelope (`pathsync chaos --envelope FILE`) giving every field.
ENVELOPE = """
kinds = ["loss", "gilbert_elliott", "delay", "duplicate", "reorder", "cut", "partition", "switching", "crash", "pause"]
heal_s = 60.0
settle_s = 60.0
hold_s = 5.0
max_link_faults = 4
max_crashed = 1
max_paused = 1
min_window_s = 1.0
[agent]
detect_failures = true
stale_timeout_s = 0.5
compensate_delay = false
liveliness = true
[loss]
p = [0.05, 0.6]
[gilbert_elliott]
p = [0.01, 0.2]
r = [0.05, 0.5]
[delay]
delay_s = [0.0, 1.0]
jitter_s = [0.0, 0.2]
[duplicate]
p = [0.05, 0.5]
[reorder]
p = [0.05, 0.5]
hold_s = [0.01, 0.3]
[switching]
period_s = [1.0, 8.0]
on_fraction = [0.25, 0.75]
[crash]
down_s = [1.0, 8.0]
restart_p = 0.75
states = ["fresh", "resume"]
fresh_by_s = 10.0
[pause]
pause_s = [0.5, 8.0]
[router]
p = 0.5
down_s = [1.0, 8.0]
[clock]
offset_s = [-1.0, 1.0]
drift_ppm = [-1000.0, 1000.0]
step_p = 0.5
[checks]
transient_s = 20.0
path_error_m = 1.0
spread = 1e-2
speed_tolerance = 0.01
record_every_step_max_robots = 16
watch_every = 250
"""

# Tables whose fields depend on one of their keys: one reference table per value.
VARIANTS = {"robots.<id>.path": "kind", "faults.net[]": "kind", "robots.<id>.plant": "kind"}

# Keys the readers take without a getter (by pattern, or marked known with `Table.used` for another reader).
OTHER_KEYS: dict[tuple[str, str], dict[str, str]] = {
    ("scenario", "hosts"): {"h<N>": "array of robot ids"},
    ("scenario", "faults"): {"net": "array of tables"},  # read by sim/fleet/kernelfaults.py
}


@dataclass(frozen=True)
class Field:
    file: str          # 'scenario' or 'envelope'
    section: str       # the table's pattern: '' top level, 'speed', 'faults.delay[]', 'robots.<id>.path kind = "circle"'
    key: str
    kind: str
    required: bool
    defaults: tuple[Any, ...]  # every default a reader gave (more than one: it depends on other fields)
    limits: tuple[tuple[str, Any], ...]

    @property
    def name(self) -> str:
        return f"{self.section}.{self.key}" if self.section else self.key


def section_of(read: FieldRead) -> str:
    where = re.sub(r"\[\d+\]", "[]", read.where)
    where = re.sub(r"^robots\.[^.\[]+", "robots.<id>", where)
    where = re.sub(r"^robot_defaults(?=\.|$)", "robots.<id>", where)  # a field merged from robot_defaults
    where = re.sub(r"^plant(?=\.|$)", "robots.<id>.plant", where)  # a robot's plant merged from [plant]
    variant = VARIANTS.get(where)
    if variant is not None and isinstance(read.table_data, dict) and isinstance(read.table_data.get(variant), str):
        where = f'{where} {variant} = "{read.table_data[variant]}"'
    return where


def read_specimens() -> dict[str, list[FieldRead]]:
    """Every getter call the readers make on the specimens: {'scenario': [...], 'envelope': [...]}."""
    from sim.chaos.envelope import parse_envelope
    from sim.fleet.kernelfaults import parse_net_faults
    from sim.scenario import load_scenario

    out: dict[str, list[FieldRead]] = {}
    with tempfile.TemporaryDirectory() as tmp, record_fields() as notes:
        d = Path(tmp)
        (d / "route.csv").write_text(ROUTE_CSV)
        for name, text in (("specimen.toml", SPECIMEN), ("generated.toml", SPECIMEN_GENERATED)):
            (d / name).write_text(text)
            sc = load_scenario(d / name)
            if sc.faults is not None:
                parse_net_faults(sc.faults.raw, name, 2)
        out["scenario"] = list(notes)
        notes.clear()
        errors = Errors("envelope.toml")
        parse_envelope(tomllib.loads(ENVELOPE), errors)
        errors.raise_if_any()
        out["envelope"] = list(notes)
    return out


def collect(reads: dict[str, list[FieldRead]] | None = None) -> list[Field]:
    """The fields the readers asked for, in the order first asked, one per (file, section, key)."""
    reads = read_specimens() if reads is None else reads
    fields: dict[tuple[str, str, str], list[FieldRead]] = {}
    for file, notes in reads.items():
        for r in notes:
            fields.setdefault((file, section_of(r), r.key), []).append(r)
    out = []
    for (file, section, key), rs in fields.items():
        typed = [r for r in rs if r.kind != "raw"] or rs
        defaults: list[Any] = []
        for r in rs:
            if not r.required and r.default not in defaults:
                defaults.append(r.default)
        out.append(Field(file, section, key, typed[0].kind, all(r.required for r in rs), tuple(defaults),
                         typed[0].limits))
    for (file, section), keys in OTHER_KEYS.items():
        for key, kind in keys.items():
            out.append(Field(file, section, key, kind, False, (), ()))
    return out


UNIT_SUFFIXES = (("_radps2", "rad/s²"), ("_mps2", "m/s²"), ("_radps", "rad/s"), ("_mps", "m/s"), ("_per_m", "1/m"),
                 ("_kgm2", "kg·m²"), ("_m2", "m²"), ("_rad", "rad"), ("_hz", "Hz"), ("_kg", "kg"), ("_Nm", "N·m"),
                 ("_N", "N"), ("_s", "s"), ("_m", "m"))


def meta_of(f: Field) -> dict[str, str]:
    """The hand-written part of a row: MEANING at the field's name, else at its table without the variant,
    else at '*.KEY' (a key that means the same in every table of the file)."""
    base = f.section.partition(" ")[0]
    for name in (f.name, f"{base}.{f.key}" if base else f.key, f"*.{f.key}"):
        if f"{f.file}:{name}" in MEANING:
            return MEANING[f"{f.file}:{name}"]
    return {}


def unit_of(f: Field) -> str:
    meta = meta_of(f)
    if "unit" in meta:
        return meta["unit"]
    for suffix, unit in UNIT_SUFFIXES:
        if f.key.endswith(suffix):
            return unit
    return ""


def _plant_default(f: Field) -> str | None:
    """A plant field's default: the reader reads a field only when given, and agent.plant's PlantSpec and
    Sensing hold what stands when it is not."""
    base = f.section.partition(" ")[0]
    if f.file != "scenario" or not base.startswith("robots.<id>.plant") or f.kind == "table" or f.key == "kind":
        return None
    from agent.plant import PlantSpec, Sensing
    if base.endswith(".belief"):
        return f"the plant's own `{f.key}`"
    value = getattr(Sensing() if base.endswith(".sensing") else PlantSpec(), f.key, None)
    if value is None:
        return None
    return "no limit" if isinstance(value, float) and math.isinf(value) else f"`{_toml_value(value)}`"


def _envelope_range(f: Field) -> tuple[float, float] | None:
    """An envelope's [low, high] range: its reader takes the default from sim.chaos.envelope.RANGES."""
    if f.file != "envelope" or f.kind != "raw":
        return None
    from sim.chaos.envelope import RANGES
    return RANGES.get(f.section, {}).get(f.key)


def type_of(f: Field) -> str:
    meta = meta_of(f)
    if "type" in meta:
        return meta["type"]
    if _envelope_range(f) is not None:
        return "[low, high]"
    lim = dict(f.limits)
    if f.kind == "number":
        return "number > 0" if lim.get("positive") else "number ≥ 0" if lim.get("nonnegative") else "number"
    if f.kind == "integer":
        bounds = [f"≥ {lim['minimum']}"] if "minimum" in lim else []
        bounds += [f"≤ {lim['maximum']}"] if "maximum" in lim else []
        return " ".join(["integer"] + bounds)
    if f.kind == "string" and "choices" in lim:
        return " \\| ".join(f'`"{c}"`' for c in lim["choices"])
    if f.kind == "vector":
        return f"array of {lim['length']} numbers"
    return {"raw": "any", "table": "table"}.get(f.kind, f.kind)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isinf(v):
        return "forever"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict) and not v:
        return "none"
    return repr(v)


def default_of(f: Field) -> str:
    meta = meta_of(f)
    if "default" in meta:
        return meta["default"]
    if _plant_default(f) is not None:
        return _plant_default(f)
    if _envelope_range(f) is not None:
        return f"`{_toml_value(list(_envelope_range(f)))}`"
    if f.required:
        return "required"
    if f.kind == "table" and f.file == "envelope":
        return "the defaults below"
    if len(f.defaults) == 1 and f.defaults[0] is not None:
        empty = isinstance(f.defaults[0], (dict, list)) and not f.defaults[0]
        return "none" if empty else f"`{_toml_value(f.defaults[0])}`"
    return "optional"


def heading(section: str, file: str = "scenario") -> str:
    if not section:
        return "Top level" if file == "scenario" else "Top level of the envelope"
    base, _, variant = section.partition(" ")
    if base.endswith("[]") and "[]." in base:  # an array inside an array entry: faults.switching[].edges[]
        parent, child = base.rsplit(".", 1)
        text = f"`{child[:-2]}` entries of {heading(parent, file)}"
    elif base.endswith("[]"):
        text = f"`[[{base[:-2]}]]`"
    else:
        text = f"`[{base}]`"
    return text + (f" with `{variant}`" if variant else "")


def ordered(sections: list[str]) -> list[str]:
    """Sections grouped under their parents (a table's sub-tables after it), else in the order first read."""
    first: dict[str, int] = {}
    for i, sec in enumerate(sections):
        parts = sec.partition(" ")[0].split(".")
        for k in range(len(parts)):
            first.setdefault(".".join(parts[:k + 1]), i)

    def key(sec: str) -> tuple[int, ...]:
        if not sec:
            return (-1,)
        parts = sec.partition(" ")[0].split(".")
        return tuple(first[".".join(parts[:k + 1])] for k in range(len(parts))) + (sections.index(sec),)

    return sorted(sections, key=key)


INTRO = """# Scenario file reference

Generated from the readers themselves (every field as `topology/fields.py`'s getters ask for it, in
`sim/scenario/`, `topology/load.py`, `sim/fleet/kernelfaults.py` and `sim/chaos/envelope.py`), so
it lists what `pathsync check` accepts: a key not listed here is an error (`FILE: FIELD: unknown
key (did you mean ...?)`). `<id>` stands for a robot id, `[]` for every entry of an array of
tables. A unit column says what a number is in; names end in their unit (`_s`, `_m`, `_mps`,
`_rad`, `_hz`, `_per_m`). Examples: the shipped scenarios under `scenarios/`, and the
[first fleet](getting-started.md#your-first-fleet).

A topology file (named by `topology = "FILE"`, relative to the scenario) holds the keys of
`[topology]` below at its top level; a scenario's `[plant]` table holds the keys of
`[robots.<id>.plant]` for every robot (a robot's own plant table overrides it field by field).
"""


def render(fields: list[Field] | None = None) -> str:
    fields = collect() if fields is None else fields
    lines = [INTRO]
    for file, title in (("scenario", None), ("envelope", "## The chaos envelope (`pathsync chaos --envelope FILE`)")):
        if title:
            lines += ["", title, "", "Every field is optional; the defaults are the default envelope ([faults and "
                      "chaos](chaos.md)). Ranges are `[low, high]`, drawn uniformly.", ""]
        else:
            lines += ["## The scenario file", ""]
        sections: dict[str, list[Field]] = {}
        for f in fields:
            if f.file == file:
                sections.setdefault(f.section, []).append(f)
        noted: set[str] = set()
        for section in ordered(list(sections)):
            fs = sections[section]
            lines += [f"### {heading(section, file)}", ""]
            base = section.partition(" ")[0]
            note = MEANING.get(f"{file}:[{base}]", {}).get("meaning")
            if note and base not in noted:  # once, above the first variant of a table
                lines += [note, ""]
                noted.add(base)
            lines += ["| field | type | unit | default | meaning |", "| --- | --- | --- | --- | --- |"]
            for f in fs:
                meaning = re.sub(r"(?<!\\)\|", r"\\|", meta_of(f).get("meaning", ""))  # a | would end the cell
                lines.append(f"| `{f.key}` | {type_of(f)} | {unit_of(f)} | {default_of(f)} | {meaning} |")
            lines.append("")
    return "\n".join(lines) + "\n"


def listed_fields(page: str) -> set[tuple[str, str, str]]:
    """(file, heading, key) of every row of a rendered page: what the page shows, read back."""
    out = set()
    file, head = "scenario", ""
    for line in page.splitlines():
        if line.startswith("## The chaos envelope"):
            file = "envelope"
        elif line.startswith("### "):
            head = line[4:]
        else:
            m = re.match(r"\| `([^`]+)` \|", line)
            if m:
                out.add((file, head, m.group(1)))
    return out


from meanings import MEANING  # noqa: E402  (docs/hooks/meanings.py: the one hand-written column)

if __name__ == "__main__":
    sys.stdout.write(render())
