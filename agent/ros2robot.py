"""`pathsync ros2-robot ROBOT_ID`: a stand-in ROS 2 differential-drive robot on rmw_zenoh's wire, or
(its plant's `wire = "bridge"`) a DDS robot as zenoh-bridge-ros2dds presents it: plain keys, CDR without
attachment, and the bridge's route tokens in place of rmw_zenoh's.

It is what a ros2 plant (agent.ros2plant) drives when no real robot is there: a ROS 2 node
(`/<ns>/ros2_robot`, with its node, publisher and subscription liveliness tokens) that subscribes
`/<ns>/cmd_vel` (geometry_msgs/msg/Twist) and publishes `/<ns>/odom` (nav_msgs/msg/Odometry, frame
`odom`, child `base_link`) at `rate_hz` (its cmd_vel a Twist, or a TwistStamped as the plant's
`cmd_vel_type` says), integrating a velocity-commanded plant: the sampled unicycle
with a first-order lag and acceleration limits (agent.plantode) by default, or the MuJoCo robot
(agent.mujocoplant) with `--plant mujoco`.

Its base loop is a real robot's: at each of its ticks it publishes the state it is in, then holds the
latest cmd_vel for one period (zero if none came for `cmd_timeout_s`: a base's cmd_vel watchdog).
Until the first cmd_vel it stands at its initial state and publishes it (in the scenario's frame, or
with `odom_origin = "start"` in an odom frame that starts there, as a robot that booted there); its clock starts at that
first command's arrival, and it ticks half a period after each of the controller's ticks (the first
command's arrival + (k + 1/2) periods), so that each command is in before the tick that holds it and
each odom before the controller's next tick: the loop sees the robot one period late, as a sensing
delay of one control step would (docs/ros2-robots.md).  Simulated time runs at `time_scale` x wall
time, like the fleet's.  Time comes from an injected clock.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import sys
from dataclasses import dataclass, replace

from agent import ros2msgs
from agent.clock import Clock, ScaledWallClock, wall_ns
from agent.lifetime import die_with_parent
from agent.plant import PlantSpec
from agent.ros2link import Ros2Node, topic_name
from agent.ros2plant import OdomAnchor
from agent.ros2plantkeys import ROBOT_NODE as NODE_NAME
from agent.sampled import make_plant

ODOM_FRAME, BASE_FRAME = "odom", "base_link"
CMD_TIMEOUT_S = 0.5  # simulated seconds without a cmd_vel: the base stops (a watchdog like a real base's)
PHASE = 0.5  # the base ticks this fraction of a period after each command is due


@dataclass(frozen=True)
class StandInOptions:
    robot: str
    namespace: str
    plant: PlantSpec  # velocity interface; kind sampled or mujoco
    initial: tuple[float, float, float, float, float]  # (X, Y, psi, v, r) in the odom frame
    rate_hz: float = 100.0  # odom per simulated second
    time_scale: float = 1.0
    domain_id: int = 0
    odom_topic: str = "odom"
    cmd_vel_topic: str = "cmd_vel"
    cmd_timeout_s: float = CMD_TIMEOUT_S
    duration_s: float | None = None  # simulated seconds after the first command (None: until stopped)
    distribution: str = ros2msgs.DEFAULT_DISTRIBUTION  # rosbags' type store


class StandIn:
    """One stand-in robot on an open Zenoh session, its clock injected."""

    def __init__(self, opts: StandInOptions, clock: Clock, stamp_epoch_unix: float = 0.0) -> None:
        """stamp_epoch_unix: odom's header stamps are this plus the stand-in's simulated time."""
        self.opts, self.clock, self.stamp_epoch_unix = opts, clock, stamp_epoch_unix
        self.period_s = 1.0 / opts.rate_hz
        spec = replace(opts.plant, interface="velocity").standin_spec()
        self.plant = make_plant(spec, opts.initial, self.period_s)
        self.psi = opts.initial[2]
        # odom_origin "start": its odom frame is its initial pose (odom reads (0, 0, 0) there)
        self.frame = OdomAnchor(*opts.initial[:3]) if opts.plant.odom_origin == "start" else None
        self.cmd = (0.0, 0.0)
        self.cmd_t_s = -math.inf  # when the command held came
        self.ticks = 0
        self.stop = asyncio.Event()
        self.cmd_seq = 0  # the sequence number of the command held (0: none yet)
        # bench/ros2_latency.py (agent.process TRACE_ENV): (kind, seq, ref, wall ns) of each command taken
        # ("cmd", its seq, 0, its arrival) and each odom ("odom", its seq, the command it is the first to show)
        self.trace: list[tuple[str, int, int, int]] | None = None

    def _take(self, sub) -> None:
        msgs = sub.take()
        if msgs:
            tw, att = msgs[-1]
            v, r = ros2msgs.twist_values(tw)
            if math.isfinite(v) and math.isfinite(r):
                seq = sub.received if att is None else att.sequence_number  # the bridge's wire has no attachment
                self.cmd, self.cmd_t_s, self.cmd_seq = (v, r), sub.arrivals[-1], seq
                if self.trace is not None:
                    self.trace.append(("cmd", seq, 0, int(self.clock.wall_of(self.cmd_t_s) * 1e9)))
            else:
                sub.dropped["nonfinite"] += 1

    def _publish(self, pub, t_s: float, shows: int = 0) -> None:
        """The odom of the state now; `shows`: the command whose step led to it (for the trace)."""
        X, Y, yaw, v, r = self.plant.state()
        self.psi += math.remainder(yaw - self.psi, 2 * math.pi)
        if self.frame is not None:
            X, Y, yaw = self.frame.inverse((X, Y, yaw))
        stamp = ros2msgs.stamp_ns(self.stamp_epoch_unix, max(0.0, t_s))
        pub.publish(ros2msgs.odometry(stamp, X, Y, yaw, v, r, ODOM_FRAME, BASE_FRAME, pub.node.distribution))
        if self.trace is not None:
            self.trace.append(("odom", pub.sequence_number, shows, wall_ns()))

    def write_trace(self, directory: str) -> None:
        path = os.path.join(directory, f"{self.opts.robot}.ros2-robot.trace.csv")
        with open(path + ".tmp", "w") as fh:
            fh.write("kind,seq,ref,wall_ns\n")
            fh.writelines(f"{k},{q},{c},{t}\n" for k, q, c, t in self.trace or ())
        os.replace(path + ".tmp", path)

    async def run(self, session) -> int:
        o = self.opts
        loop = asyncio.get_running_loop()
        p = o.plant
        node = Ros2Node(session, o.domain_id, o.namespace, NODE_NAME, wall_ns, distribution=o.distribution,
                        wire=p.wire, bridge_namespace=p.bridge_namespace, announce=True)
        odom = node.publisher(topic_name(o.namespace, o.odom_topic), ros2msgs.ODOMETRY)
        cmd = node.subscription(topic_name(o.namespace, o.cmd_vel_topic), p.cmd_vel_type,
                                handover=(loop, self.clock.now_s))
        where = (f"on domain {o.domain_id}" if p.wire != "bridge" else "behind a bridge (plain keys)")
        print(f"ros2-robot {o.robot}: {node.namespace}/{NODE_NAME} {where}: odom on {odom.keyexpr} at {o.rate_hz:g} "
              f"Hz, cmd_vel ({p.cmd_vel_type}) on {cmd.keyexpr}, plant {self.plant.__class__.__name__}",
              file=sys.stderr)
        try:
            t0 = await self._armed(odom, cmd)
            if t0 is not None:
                await self._drive(odom, cmd, t0)
        finally:
            node.close()
        print(f"ros2-robot {o.robot}: stopped after {self.ticks} ticks, {odom.sequence_number} odom published, "
              f"{cmd.received} cmd_vel received, dropped {dict(cmd.dropped)}", file=sys.stderr)
        return 0

    async def _armed(self, odom, cmd) -> float | None:
        """At rest at the initial state, publishing it, until the first command: its arrival time."""
        while not self.stop.is_set():
            self._publish(odom, self.clock.now_s())
            try:
                async with asyncio.timeout(self.period_s / self.opts.time_scale):
                    await cmd.arrived.wait()
            except TimeoutError:
                continue
            self._take(cmd)
            if self.cmd_t_s > -math.inf:
                return self.cmd_t_s
        return None

    async def _drive(self, odom, cmd, t0: float) -> None:
        o, P = self.opts, self.period_s
        k = 0
        held = 0  # the command of the last step
        while not self.stop.is_set():
            t = t0 + (k + PHASE) * P
            await self.clock.sleep_until(t)
            if self.stop.is_set():
                break
            self._publish(odom, t, held)  # the state it is in now
            self._take(cmd)
            fresh = t - self.cmd_t_s <= o.cmd_timeout_s
            v, r = self.cmd if fresh else (0.0, 0.0)
            held = self.cmd_seq if fresh else 0
            self.plant.step(v, r, P)  # held until the next tick
            self.ticks += 1
            k += 1
            if o.duration_s is not None and k * P >= o.duration_s:
                break


def run_standin(opts: StandInOptions, connect: tuple[str, ...], mode: str = "client") -> int:
    import zenoh

    from agent.process import AGENT_ZENOH_RUNTIME, TRACE_ENV
    from agent.zconfig import zenoh_config

    die_with_parent()
    os.environ.setdefault("ZENOH_RUNTIME", AGENT_ZENOH_RUNTIME)
    conf = zenoh_config(mode, connect=connect)

    async def main() -> int:
        start = wall_ns() / 1e9
        standin = StandIn(opts, ScaledWallClock(start, opts.time_scale), start)
        trace_dir = os.environ.get(TRACE_ENV) or None
        if trace_dir is not None:
            standin.trace = []
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, standin.stop.set)
        with zenoh.open(conf) as session:
            rc = await standin.run(session)
        if trace_dir is not None:
            standin.write_trace(trace_dir)
        return rc

    return asyncio.run(main())
