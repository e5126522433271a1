"""A ROS 2 robot as the plant of a robot process (`[plant] kind = "ros2"`): the controller measures the
robot from its latest `odom` (nav_msgs/msg/Odometry) and commands it through `cmd_vel`
(geometry_msgs/msg/Twist, or TwistStamped with `cmd_vel_type`), the velocity interface of
agent.sampled: (linear.x, angular.z) = (vd, r_d).  The wire is rmw_zenoh's, or with `wire = "bridge"`
zenoh-bridge-ros2dds' plain keys (a DDS robot such as a TurtleBot 4's Create 3 behind that bridge).

Odom's frame.  With `odom_origin = "scenario"` odom's poses are in the scenario's frame (a stand-in's,
a simulator's).  A real robot's odom frame starts where it booted: with `odom_origin = "start"` the
robot stands at its initial pose of the scenario (or its resumed one) when its first odom comes, and
every later odom pose is read through that one rigid transform (`OdomAnchor`); the twist is in the
body frame and needs none.

`Ros2Plant` is the Plant of agent.sampled.SeparateLoop with no I/O of its own: `state()` is the latest
odom it was given, `step()` hands the held command to `on_command`.  `Ros2Drive` is its wire: the
robot process's ROS 2 node (agent.ros2link), one publisher (cmd_vel) and one subscription (odom), and
the staleness watch, polled at every control tick on the process's own clock.

Stale odom.  A robot that has sent no new odom for `stale_s` (simulated seconds, the agent's clock) is
silent: its measurement is frozen, and a controller that went on integrating its virtual target
against it would report a coordinated fleet while the robot stands still or drives blind.  From the
first tick past stale_s, until odom comes back, the robot process
- publishes an `odom_stale` event (once), then `odom_resumed` when a new odom arrives;
- commands a zero twist at every tick (the robot's own cmd_vel watchdog may stop it anyway);
- does not step its controller: s stays where it was and no s is published, so that neighbours with
  failure detection ([faults.agent] detect_failures) drop it after their stale_timeout_s, and
  neighbours without it hold its last s, as for a crashed robot;
- goes on publishing telemetry (flagged `odom_stale`), with the last odom as its state.
The run's verdict names each robot whose odom went stale, when, and whether it came back
(sim.fleet.judge).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable

from agent import ros2msgs
from agent.plant import PlantSpec
from agent.ros2link import Ros2Node, Ros2Publisher, Ros2Subscription, topic_name
from agent.ros2plantkeys import CONTROLLER_NODE as NODE_NAME

ODOM_REASON_PREFIX = "odom_"  # the node's drop counters: odom_<reason> (agent.ros2link's reasons)
BASE_FRAME = "base_link"  # a TwistStamped's frame: the body's (REP 105)


@dataclass(frozen=True)
class OdomAnchor:
    """The rigid transform from a robot's odom frame to the scenario's: pose = (X0, Y0) + R(psi0) (x, y),
    heading psi0 + yaw."""

    X0: float
    Y0: float
    psi0: float

    @staticmethod
    def of(start: tuple[float, float, float], first: tuple[float, float, float]) -> "OdomAnchor":
        """The transform that puts the first odom pose `first` (x, y, yaw) at `start` (X, Y, psi)."""
        psi0 = start[2] - first[2]
        c, s = math.cos(psi0), math.sin(psi0)
        return OdomAnchor(start[0] - (c * first[0] - s * first[1]), start[1] - (s * first[0] + c * first[1]), psi0)

    def apply(self, y: tuple[float, float, float, float, float]) -> tuple[float, float, float, float, float]:
        c, s = math.cos(self.psi0), math.sin(self.psi0)
        x, yy = y[0], y[1]
        return (self.X0 + c * x - s * yy, self.Y0 + s * x + c * yy, math.remainder(y[2] + self.psi0, 2 * math.pi),
                y[3], y[4])

    def inverse(self, pose: tuple[float, float, float]) -> tuple[float, float, float]:
        """The odom pose of a scenario pose (what a robot booted at the anchor would report)."""
        c, s = math.cos(self.psi0), math.sin(self.psi0)
        dx, dy = pose[0] - self.X0, pose[1] - self.Y0
        return (c * dx + s * dy, -s * dx + c * dy, math.remainder(pose[2] - self.psi0, 2 * math.pi))


def odom_state(msg: Any) -> tuple[float, float, float, float, float] | None:
    """(X, Y, psi, v, r) of an Odometry (pose in its frame, twist in the body frame, REP 105); None if a
    number is not finite."""
    p = msg.pose.pose.position
    out = (float(p.x), float(p.y), ros2msgs.yaw_of(msg), float(msg.twist.twist.linear.x),
           float(msg.twist.twist.angular.z))
    return out if all(math.isfinite(x) for x in out) else None


class Ros2Plant:
    """The plant protocol of agent.plant over a robot outside this process."""

    interface = "velocity"

    def __init__(self, initial: tuple[float, float, float, float, float]) -> None:
        self.y = tuple(float(x) for x in initial)
        self.on_command: Callable[[float, float], None] | None = None
        self.commands = 0

    @property
    def saturated_steps(self) -> int:
        return 0  # the robot's own limits are its business: it does not say

    def state(self) -> tuple[float, float, float, float, float]:
        return self.y  # type: ignore[return-value]

    def measured(self, y: tuple[float, float, float, float, float]) -> None:
        self.y = y

    def step(self, u1: float, u2: float, dt_s: float) -> tuple[float, float, float, float, float]:
        """Command (v, r) = (u1, u2) until the next tick; the state is whatever odom says next."""
        self.commands += 1
        if self.on_command is not None:
            self.on_command(u1, u2)
        return self.y  # type: ignore[return-value]


class Ros2Drive:
    """The robot process's end of a ROS 2 robot: cmd_vel out, odom in, and whether odom is stale."""

    def __init__(self, session, robot: str, spec: PlantSpec, domain_id: int, plant: Ros2Plant,
                 now_ns: Callable[[], int], *, distribution: str = ros2msgs.DEFAULT_DISTRIBUTION) -> None:
        self.spec, self.plant, self.now_ns = spec, plant, now_ns
        ns = spec.namespace(robot)
        self.node = Ros2Node(session, domain_id, ns, NODE_NAME, now_ns, distribution=distribution, wire=spec.wire,
                             bridge_namespace=spec.bridge_namespace)
        self.cmd_topic, self.odom_topic = topic_name(ns, spec.cmd_vel_topic), topic_name(ns, spec.odom_topic)
        self.cmd: Ros2Publisher = self.node.publisher(self.cmd_topic, spec.cmd_vel_type)
        self.odom: Ros2Subscription = self.node.subscription(self.odom_topic, ros2msgs.ODOMETRY)
        self.anchor: OdomAnchor | None = None  # odom_origin "start": set by the first odom
        self.last_rx_s: float | None = None  # the agent's time of the last odom accepted
        self.stale = False
        self.stale_since_s: float | None = None
        self.stale_events = 0
        self.zero_commands = 0
        self.nonfinite = 0
        plant.on_command = self.command

    def command(self, v_mps: float, r_radps: float) -> None:
        self.cmd.publish(ros2msgs.command(self.spec.cmd_vel_type, self.now_ns(), BASE_FRAME, v_mps, r_radps,
                                          self.node.distribution))

    def poll(self, now_s: float) -> bool:
        """Take the odom that arrived; True if a new one was accepted."""
        fresh = False
        for msg, _ in self.odom.take():
            y = odom_state(msg)
            if y is None:
                self.nonfinite += 1
                self.odom.dropped["nonfinite"] += 1
                continue
            if self.spec.odom_origin == "start":
                if self.anchor is None:
                    self.anchor = OdomAnchor.of(self.plant.state()[:3], y[:3])
                y = self.anchor.apply(y)
            self.plant.measured(y)
            fresh = True
        if fresh:
            self.last_rx_s = now_s
        return fresh

    def check(self, t_s: float) -> str | None:
        """At control time t_s: 'odom_stale' or 'odom_resumed' when that changes, else None."""
        silent = self.last_rx_s is None or t_s - self.last_rx_s > self.spec.stale_s
        if silent and not self.stale:
            self.stale, self.stale_since_s = True, t_s
            self.stale_events += 1
            return "odom_stale"
        if not silent and self.stale:
            self.stale = False
            return "odom_resumed"
        return None

    def stop(self) -> None:
        """The zero twist of a silent robot's tick (or of the end of the run)."""
        self.zero_commands += 1
        self.command(0.0, 0.0)

    def drops(self) -> Counter[str]:
        return Counter({ODOM_REASON_PREFIX + k.replace("-", "_"): v for k, v in self.odom.dropped.items()})

    def report(self) -> dict[str, Any]:
        """What the telemetry says of the robot's wire (SeparateLoop.report's `ros2`)."""
        return {"odom_topic": self.odom_topic, "cmd_vel_topic": self.cmd_topic, "wire": self.spec.wire,
                "odom_key": self.odom.keyexpr, "cmd_vel_key": self.cmd.keyexpr, "odom_received": self.odom.received,
                "odom_dropped": dict(self.odom.dropped), "cmd_vel_published": self.cmd.sequence_number,
                "odom_stale": self.stale, "stale_events": self.stale_events, "zero_commands": self.zero_commands}

    def close(self) -> None:
        self.node.close()
