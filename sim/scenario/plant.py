"""The [plant] table (every robot) and [robots.<id>.plant] (one robot, field by field over [plant]):
which plant each robot's controller drives (agent.plant), read once into a PlantSpec per robot.

    [plant]
    kind = "mujoco"               # model (default: the paper's joint integration) | sampled | mujoco
    interface = "force"           # force | velocity (a cmd_vel robot; sampled or mujoco)
    mass_kg = 1.0                 # the plant's truth
    yaw_inertia_kgm2 = 1.0
    [plant.belief]                # what the controller believes (default: the truth)
    mass_kg = 1.0
    yaw_inertia_kgm2 = 1.0
    [plant.sensing]               # what it measures (default: the truth, at once)
    pose_noise_m = 0.0
    heading_noise_rad = 0.0
    speed_noise_mps = 0.0
    yaw_rate_noise_radps = 0.0
    delay_s = 0.0                 # a whole number of dt_s

Fields by kind: sampled takes force_limit_N, yaw_torque_limit_Nm, substep_s, and with the velocity
interface speed_lag_s, yaw_rate_lag_s, accel_limit_mps2, yaw_accel_limit_radps2; mujoco takes
wheel_radius_m, track_width_m, friction, wheel_torque_limit_Nm, timestep_s, wheel_kv and (velocity
interface) wheel_accel_limit_mps2.  A field that
does not apply to the kind is an error, as is any field but `kind` for the model plant.

    [robots.r1.plant]
    kind = "ros2"                 # a ROS 2 robot on rmw_zenoh (agent.ros2plant): cmd_vel out, odom in
    ros_namespace = "r1"          # default: the robot's id (topics /r1/cmd_vel, /r1/odom)
    odom_topic = "odom"
    cmd_vel_topic = "cmd_vel"
    cmd_vel_type = "geometry_msgs/msg/Twist"  # or "geometry_msgs/msg/TwistStamped" (Jazzy's TurtleBot 4)
    wire = "rmw_zenoh"            # or "bridge": behind zenoh-bridge-ros2dds (plain keys, CDR, no attachment)
    bridge_namespace = ""         # wire = "bridge": the bridge's `namespace` (its keys' first chunks)
    odom_origin = "scenario"      # odom poses in the scenario's frame, or "start": the robot's odom frame
                                  # starts where it stands at its first odom, its initial pose in the scenario
    stale_s = 0.5                 # no new odom this long (simulated s): an odom_stale fault
    standin = "sampled"           # what stands in for it in the simulators and `pathsync ros2-robot`
    start_standin = true          # `pathsync up` starts the stand-in (false: a real robot answers)
    odom_rate_hz = 100.0          # the stand-in's odom rate (default: one a control step)

A ros2 robot is velocity-commanded (interface = "velocity", its default) and takes the fields of its
stand-in's kind (sampled's velocity fields, or mujoco's), which the simulators and the stand-in use.
"""

from __future__ import annotations

import math
from dataclasses import fields as dc_fields
from typing import Any

from agent.plant import (CMD_VEL_TYPES, INTERFACES, MODEL, ODOM_ORIGINS, PLANT_KINDS, ROS2_WIRES, STANDIN_KINDS,
                         PlantSpec, Sensing)
from topology.fields import Errors, Table, describe

COMMON = ("kind", "interface", "mass_kg", "yaw_inertia_kgm2", "belief", "sensing")
SAMPLED_FORCE = ("force_limit_N", "yaw_torque_limit_Nm", "substep_s")
SAMPLED_VELOCITY = ("substep_s", "speed_lag_s", "yaw_rate_lag_s", "accel_limit_mps2", "yaw_accel_limit_radps2")
MUJOCO = ("wheel_radius_m", "track_width_m", "friction", "wheel_torque_limit_Nm", "timestep_s", "wheel_kv",
          "wheel_accel_limit_mps2")
ROS2 = ("ros_namespace", "odom_topic", "cmd_vel_topic", "cmd_vel_type", "wire", "bridge_namespace", "odom_origin",
        "stale_s", "standin", "start_standin", "odom_rate_hz")
ROS2_STRINGS = ("ros_namespace", "odom_topic", "cmd_vel_topic", "bridge_namespace")
ROS2_CHOICES = {"cmd_vel_type": CMD_VEL_TYPES, "wire": ROS2_WIRES, "odom_origin": ODOM_ORIGINS}
SENSING = tuple(f.name for f in dc_fields(Sensing))
BELIEF = {"mass_kg": "mass_belief_kg", "yaw_inertia_kgm2": "yaw_inertia_belief_kgm2"}
STEP_TOL = 1e-9


def merge_plant(top: dict[str, Any], own: Any) -> Any:
    """A robot's plant table over the fleet's [plant]: field by field, and belief / sensing field by field."""
    if not isinstance(own, dict) or not isinstance(top, dict):
        return own if own is not None else top
    out = dict(top)
    for k, v in own.items():
        out[k] = dict(top[k], **v) if k in ("belief", "sensing") and isinstance(v, dict) and isinstance(
            top.get(k), dict) else v
    return out


def _allowed(kind: str, interface: str, standin: str = "sampled") -> tuple[str, ...]:
    if kind == "model":
        return ("kind",)
    if kind == "ros2":
        return _allowed(standin, "velocity") + ROS2
    if kind == "sampled":
        return COMMON + (SAMPLED_FORCE if interface == "force" else SAMPLED_VELOCITY)
    return COMMON + MUJOCO


def parse_plant(t: Table, dt_s: float) -> PlantSpec:
    """One robot's plant table (already merged over [plant]); problems go to t's errors."""
    if not t.ok or not t.data:
        t.finish()
        return MODEL
    kind = t.string("kind", "model", choices=PLANT_KINDS)
    interface = t.string("interface", "velocity" if kind == "ros2" else "force", choices=INTERFACES) \
        if kind != "model" or t.has("interface") else "force"
    if kind == "model" and t.has("interface") and interface == "velocity":
        t.errors.add(t.field("interface"), 'the model plant is the paper\'s force/torque robot (2): a velocity '
                     'interface needs kind = "sampled" or "mujoco"')
    if kind == "ros2" and interface == "force":
        t.errors.add(t.field("interface"), 'a ROS 2 robot is commanded by its cmd_vel (geometry_msgs/msg/Twist): '
                     'it takes interface = "velocity"')
    standin = t.string("standin", "sampled", choices=STANDIN_KINDS) if kind == "ros2" else "sampled"
    allowed = _allowed(kind, interface, standin or "sampled")
    for key in t.data:
        if key == "interface" and kind == "model":
            t.used.add(key)  # reported above when it matters; "force" is the model's own
        elif key not in allowed and key in _every_field():
            t.used.add(key)
            t.errors.add(t.field(key), f'does not apply to kind = "{kind}"'
                         + (f' with interface = "{interface}"' if kind == "sampled" else "")
                         + f" (it takes: {', '.join(allowed)})")
    values: dict[str, Any] = {"kind": kind, "interface": interface}
    for key in allowed[2:]:
        if key in ("belief", "sensing") or not t.has(key):
            continue
        if key in ROS2:
            values.update(_ros2_field(t, key))
            continue
        values[key] = t.number(key, positive=True)
    if kind != "model":
        values.update(_belief(t.table("belief", required=False)))
        values["sensing"] = _sensing(t.table("sensing", required=False), dt_s)
    t.used.update(allowed)  # an unknown key's hint is then the nearest field of this kind
    t.finish()
    if kind == "ros2" and standin:
        values["standin"] = standin
    spec = PlantSpec(**{k: v for k, v in values.items()
                        if not (isinstance(v, float) and math.isnan(v)) and v is not None})
    if spec.kind == "ros2" and spec.bridge_namespace and spec.wire == "rmw_zenoh":
        t.errors.add(t.field("bridge_namespace"), 'applies to wire = "bridge" only (rmw_zenoh\'s keys have no '
                     'bridge namespace)')
    _check_steps(t, spec.standin_spec(), dt_s)
    return spec


def _every_field() -> set[str]:
    return set(COMMON) | set(SAMPLED_FORCE) | set(SAMPLED_VELOCITY) | set(MUJOCO) | set(ROS2)


def _ros2_field(t: Table, key: str) -> dict[str, Any]:
    """One ros2 field, checked: ROS names (a namespace, a topic) are [A-Za-z0-9_] words joined by '/'."""
    if key == "standin":
        return {}  # read with the kind
    if key == "start_standin":
        return {key: t.boolean(key)}
    if key in ROS2_CHOICES:
        return {key: t.string(key, choices=ROS2_CHOICES[key])}
    if key in ROS2_STRINGS:
        name = t.string(key)
        words = name.strip("/").split("/")
        if name and not all(w and (w[0].isalpha() or w[0] == "_") and all(c.isalnum() or c == "_" for c in w)
                            for w in words):
            t.errors.add(t.field(key), f"must be a ROS name (letters, digits and _ between slashes, not starting "
                         f"with a digit), got {name!r}")
            return {}
        if not name and key not in ("ros_namespace", "bridge_namespace"):
            t.errors.add(t.field(key), "must not be empty")
            return {}
        return {key: name.strip("/")}
    return {key: t.number(key, positive=True)}


def _belief(t: Table) -> dict[str, float]:
    out = {BELIEF[k]: t.number(k, positive=True) for k in BELIEF if t.has(k)}
    t.used.update(BELIEF)
    t.finish()
    return {k: v for k, v in out.items() if not math.isnan(v)}


def _sensing(t: Table, dt_s: float) -> Sensing:
    vals = {k: t.number(k, nonnegative=True) for k in SENSING if t.has(k)}
    t.used.update(SENSING)
    t.finish()
    vals = {k: v for k, v in vals.items() if not math.isnan(v)}
    d = vals.get("delay_s", 0.0)
    if d > 0 and dt_s > 0 and abs(d / dt_s - round(d / dt_s)) > STEP_TOL * max(1.0, d / dt_s):
        t.errors.add(t.field("delay_s"), f"must be a whole number of control steps dt_s = {dt_s:g} s, got {d:g}")
        vals.pop("delay_s")
    return Sensing(**vals)


def _check_steps(t: Table, spec: PlantSpec, dt_s: float) -> None:
    """The plant's own steps against the control step dt_s."""
    if not dt_s > 0:
        return
    for key, step in (("substep_s", spec.substep_s if spec.kind == "sampled" else None),
                      ("timestep_s", spec.timestep_s if spec.kind == "mujoco" else None)):
        if step is None:
            continue
        k = dt_s / step
        if k < 1 - STEP_TOL or abs(k - round(k)) > STEP_TOL * max(1.0, k):
            t.errors.add(t.field(key), f"must divide the control step dt_s = {dt_s:g} s a whole number of "
                         f"times, got {step:g}")


def plant_to_dict(spec: PlantSpec) -> dict[str, Any]:
    """The resolved plant table (only the fields that apply to its kind)."""
    if spec.kind == "model":
        return {"kind": "model"}
    out: dict[str, Any] = {"kind": spec.kind, "interface": spec.interface}
    for key in _allowed(spec.kind, spec.interface, spec.standin)[2:]:
        if key in ("belief", "sensing"):
            continue
        value = getattr(spec, key)
        if isinstance(value, (str, bool)):
            out[key] = value
        elif value is not None and math.isfinite(value):
            out[key] = value
    out["belief"] = {"mass_kg": spec.mass_belief, "yaw_inertia_kgm2": spec.inertia_belief}
    out["sensing"] = {k: getattr(spec.sensing, k) for k in SENSING}
    return out


def check_plant_raw(raw: Any, where: str, errors: Errors) -> bool:
    """Whether a plant entry is a table (else one problem)."""
    if isinstance(raw, dict):
        return True
    errors.add(where, f"expected a table, got {describe(raw)}")
    return False
