"""What `pathsync up` is told (FleetOptions), how its agents reach the fleet (Infrastructure), and the
command line each agent process is started with (AgentCommand)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sim.fleet.supervisor import cli_command
from sim.scenario import Scenario


@dataclass(frozen=True)
class FleetOptions:
    time_scale: float = 1.0
    duration_s: float | None = None
    mode: str = "client"  # "client": a router star; "peer": robots link only to their neighbours
    port: int | None = None  # router port (default: a free one)
    router_listen: tuple[str, ...] = ()  # endpoints the router also listens on (robots, bridges off this host)
    grace_s: float = 3.0
    late_s: dict[str, float] = field(default_factory=dict)  # robot -> simulated seconds after the epoch
    progress: bool = True
    compare_sim: bool = True
    start_timeout_s: float = 60.0
    publish_rate_hz: float | None = None  # None: the agents' default
    compensate_delay: bool = False
    stagger: bool = False  # robot i of N ticks at n dt + (i / N) dt / 2: not all at once
    secure: bool = False  # per-process credentials, the router's access control and TLS (sim.fleet.secure)
    hosts: int = 0  # > 0 with netns: that many emulated hosts, one router each (sim.fleet.hosts)
    netns: bool = False
    transport: str = "tcp"  # across hosts: the agents' and the router mesh's links (tcp | udp)
    live: str | None = None  # HOST:PORT of the Foxglove live view (sim.fleet.live), or None for none
    allow_lag: bool = False  # a run that did not hold real time (sim.fleet.judge) still exits 0
    fork_server: bool = True  # robots forked from one process that imported them (sim.fleet.forkserver)
    rosbag: bool = False  # also write the run directory's rosbag2 (sim.results.rosbag)


@dataclass
class Infrastructure:
    """How the agents reach the fleet: the endpoints they connect to and, in peer mode, their own ports."""

    connect: list[str]
    peer_ports: dict[str, int]
    connect_of: dict[str, list[str]] = field(default_factory=dict)  # across hosts: the robot's own router
    prefix_of: dict[str, list[str]] = field(default_factory=dict)  # across hosts: runs it in its namespace


class AgentCommand:
    """The command line of one robot's agent process."""

    def __init__(self, sc: Scenario, scenario_file: Path, opts: FleetOptions, duration_s: float,
                 infra: Infrastructure) -> None:
        self.sc, self.scenario_file, self.opts, self.duration_s, self.infra = sc, scenario_file, opts, duration_s, infra
        self.epoch: float | None = None  # once announced: a restarted process is told it at once

    def __call__(self, robot: str, resume: str | None = None, start_at: float | None = None) -> list[str]:
        sc, opts = self.sc, self.opts
        epoch = "announce" if self.epoch is None or start_at is None else repr(self.epoch)
        args = ["agent", str(self.scenario_file), "--robot", robot, "--time-scale", repr(opts.time_scale),
                "--epoch", epoch, "--duration", repr(self.duration_s)]
        if resume is not None:
            args += ["--resume-state", resume]
        if start_at is not None:
            args += ["--start-at", repr(start_at)]
        if opts.publish_rate_hz:
            args += ["--publish-rate", repr(opts.publish_rate_hz)]
        if opts.compensate_delay:
            args.append("--compensate-delay")
        if opts.stagger:
            # within the first half of the step: a value sent at n dt + offset still reaches a neighbour
            # before its tick n + 1, whatever its offset
            offset = sc.dt_s * 0.5 * sc.topology.index[robot] / max(1, len(sc.robots))
            args += ["--tick-offset", repr(offset)]
        ports = self.infra.peer_ports
        if ports:
            args += ["--mode", "peer", "--listen", f"tcp/127.0.0.1:{ports[robot]}"]
            # each link once: the later robot of a pair connects to the earlier one
            for j in sc.topology.neighbours(robot):
                if sc.topology.index[j] < sc.topology.index[robot]:
                    args += ["--connect", f"tcp/127.0.0.1:{ports[j]}"]
        for ep in self.infra.connect_of.get(robot, self.infra.connect):
            args += ["--connect", ep]
        return self.infra.prefix_of.get(robot, []) + cli_command(*args)
