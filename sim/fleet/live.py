"""`pathsync live`: the fleet in Foxglove, live, through the Foxglove SDK's WebSocket server.

A process of its own (`pathsync up --live [HOST:PORT]` starts it beside the recorder):
it listens to the fleet's telemetry and events over Zenoh and serves the channels of
`sim.fleet.scene` (/scene, /robots/<id>/plot, /log) to any Foxglove client, at
`rate_hz`.  Zenoh never calls back into it: telemetry waits in a RingChannel (only the
latest samples matter) and events in a FIFO, both drained by the asyncio loop at each
publication, so nothing here can stall Zenoh's threads, and a slow or absent client
costs the fleet nothing (the SDK drops what a client cannot take).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
import time
from typing import Any

import msgpack

DEFAULT_LIVE = "127.0.0.1:8765"
RATE_HZ = 10.0  # publications per second of wall time: plenty for a live view, and half the cost of 20
PATHS_S = 2.0  # the static paths are sent again this often, for clients that join late
RING = 1024  # telemetry samples held between two publications (only the latest per robot is used)


def host_port(text: str) -> tuple[str, int]:
    """'HOST:PORT' (argparse type): the address the live view's WebSocket server listens on."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT with a port in 1..65535, got {text!r}")
    return host, int(port)


class LiveView:
    """What the live view knows (the latest telemetry per robot, the events not yet sent) and the
    SDK channels it publishes on.  `publish(now_ns)` sends one round."""

    def __init__(self, fleet: str, context: Any, sc=None) -> None:
        import foxglove
        from foxglove.channels import LogChannel, SceneUpdateChannel

        from sim.fleet import scene

        self.scene = scene
        self.fleet = fleet
        self.prefix = f"pathsync/{fleet}/"
        self.ctx = context
        self.order: list[str] = [r.id for r in sc.robots] if sc is not None else []
        self.points = scene.path_points(sc) if sc is not None else {}
        self.latest: dict[str, dict[str, Any]] = {}
        self.fresh: set[str] = set()
        self.events: list[dict[str, Any]] = []
        self.paths_ns = 0
        self.paths_msg = None
        self.scene_ch = SceneUpdateChannel(scene.SCENE_TOPIC, context=context)
        self.log_ch = LogChannel(scene.LOG_TOPIC, context=context)
        self._channel = foxglove.Channel
        self.plot_ch: dict[str, Any] = {}
        for r in self.order:
            self.plot_channel(r)
        self.sent = 0

    def plot_channel(self, robot: str):
        ch = self.plot_ch.get(robot)
        if ch is None:
            ch = self.plot_ch[robot] = self._channel(self.scene.plot_topic(robot), schema=self.scene.PLOT_SCHEMA,
                                                     context=self.ctx)
        return ch

    def on_sample(self, key: str, payload: bytes) -> None:
        """A telemetry sample or an event (anything else, or undecodable, is ignored)."""
        if not key.startswith(self.prefix) or len(payload) > 64 * 1024:
            return
        rest = key[len(self.prefix):].split("/")
        try:
            obj = msgpack.unpackb(payload, raw=False)
        except Exception:
            return
        if not isinstance(obj, dict):
            return
        if len(rest) == 2 and rest[1] == "telemetry":
            robot = rest[0]
            if robot not in self.order:
                if self.points:  # a scenario names the fleet's robots: anything else is not one of them
                    return
                self.order.append(robot)
            self.latest[robot] = obj
            self.fresh.add(robot)
        elif rest == ["events"]:
            self.events.append(obj)

    def publish(self, now_ns: int) -> None:
        if self.points and now_ns - self.paths_ns >= PATHS_S * 1e9:
            if self.paths_msg is None:  # built once (16 ms for 16 paths), sent again as it is
                self.paths_msg = self.scene.paths_update(self.points, self.order, now_ns)
            self.paths_ns = now_ns
            self.scene_ch.log(self.paths_msg, log_time=now_ns)
        if self.fresh:
            self.scene_ch.log(self.scene.robots_update(self.latest, self.order, now_ns), log_time=now_ns)
            for robot, row in self.scene.plot_samples(self.latest).items():
                if robot in self.fresh:
                    self.plot_channel(robot).log(row, log_time=now_ns)
            self.fresh.clear()
            self.sent += 1
        for ev in self.events:
            self.log_ch.log(self.scene.log_message(ev, now_ns), log_time=now_ns)
        self.events.clear()


def run_live(fleet: str, connect: list[str], listen: tuple[str, int], *, scenario: str | None = None,
             mode: str = "client", rate_hz: float = RATE_HZ) -> int:
    import foxglove
    import zenoh

    from agent.lifetime import die_with_parent
    from agent.zconfig import zenoh_config

    die_with_parent()
    # a light receiver (a few hundred telemetry samples a second): the robots' one-worker Zenoh runtime is
    # enough, and it keeps Zenoh's idle threads from costing the fleet's cores (ZENOH_RUNTIME still wins)
    from agent.process import AGENT_ZENOH_RUNTIME

    os.environ.setdefault("ZENOH_RUNTIME", AGENT_ZENOH_RUNTIME)
    sc = None
    if scenario:
        from sim.scenario import load_scenario

        sc = load_scenario(scenario)

    async def main() -> int:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        ctx = foxglove.Context()
        host, port = listen
        try:
            server = foxglove.start_server(name=f"pathsync {fleet}", host=host, port=port, context=ctx)
        except Exception as exc:  # the SDK raises its own error types; the fleet runs on without a live view
            print(f"pathsync live: cannot listen on {host}:{port}: {exc}", file=sys.stderr)
            return 1
        view = LiveView(fleet, ctx, sc)
        conf = zenoh_config(mode, connect=connect)
        try:
            with zenoh.open(conf) as session:
                tel = session.declare_subscriber(f"pathsync/{fleet}/*/telemetry", zenoh.handlers.RingChannel(RING))
                ev = session.declare_subscriber(f"pathsync/{fleet}/events", zenoh.handlers.FifoChannel(1024))
                print(f"live ready ws://{host}:{port}", flush=True)
                period = 1.0 / rate_hz
                while not stop.is_set():
                    try:
                        await asyncio.wait_for(stop.wait(), period)
                    except asyncio.TimeoutError:
                        pass
                    for sub in (tel, ev):
                        while (s := sub.try_recv()) is not None:
                            view.on_sample(str(s.key_expr), s.payload.to_bytes())
                    view.publish(time.time_ns())
                tel.undeclare()
                ev.undeclare()
        finally:
            server.stop()
        print(f"live sent {view.sent} scene updates", file=sys.stderr)
        return 0

    return asyncio.run(main())


def live_args(fleet: str, listen: str, scenario: os.PathLike[str] | str, connect: str) -> list[str]:
    """The command-line arguments of `pathsync live` for a fleet started by `pathsync up`."""
    return ["live", "--fleet", fleet, "--listen", listen, "--scenario", os.fspath(scenario), "--connect", connect]
