"""`pathsync up`: the router, the recorder and one agent process per robot, on this machine.

The launcher hands every agent the same start epoch; after it the control loops run on their own.
A run goes through three phases:

1. start-up: the router (client mode), the recorder, then every agent; once all their liveliness
   tokens are up (`sim.fleet.monitor.FleetMonitor`), one epoch is announced;
2. the run, under one TaskGroup: the epoch said again for late processes, robots started late
   (`--late`), the scenario's node faults as real signals at their wall times epoch + t / K
   (`sim.fleet.signals.SignalFaults`, each published as an event by "launcher" and kept in the
   run's events.csv), the live progress line, until every agent has ended (or overran its duration);
3. shutdown, in order: SIGTERM to the agents, then the recorder (after it drained what is in
   flight), then the router; SIGKILL after a grace period (`sim.fleet.supervisor`).

Ctrl-C or SIGTERM cancels the current phase (start-up or run); shutdown always runs.  Children die
with the launcher even when it is SIGKILLed (PR_SET_PDEATHSIG).  Then the run directory is written
from the recording (`sim.fleet.outcome`); meta.json records the seed, the [faults] table and every
process, restarted ones with their own PID.

With `--netns` (`sim.fleet.hosts`, `sim.fleet.netns`) the run happens on emulated hosts: the
namespaces are made before start-up and removed after shutdown, whatever happened; each host's
router, the recorder on host 1 and every agent in its host's namespace; the scenario's
[[faults.net]] entries are played as nftables rules (`sim.fleet.kernelfaults`), events by "kernel".
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable, Coroutine

from agent.zconfig import EXTRA_ENV, zenoh_config
from sim.engine.nodefaults import apply, planned_changes
from sim.fleet import kernelfaults
from sim.fleet.hosts import HostsPlan, age_percentiles, cross_host_links, round_robin, start_hosts
from sim.fleet.judge import OVERRAN, LagWatch, Watched, robot_windows, sample_t
from sim.fleet.monitor import FleetMonitor
from sim.fleet.netns import HostNet
from sim.fleet.options import AgentCommand, FleetOptions, Infrastructure
from sim.fleet.outcome import write_fleet_outputs
from sim.fleet.recorderkeeper import RecorderKeeper, say_recorder_outages
from sim.fleet.routerkeeper import RouterKeeper
from sim.fleet.secure import MONITOR, SecretsDir, refuse_peer_mode, user_of
from sim.fleet.signals import SignalFaults
from sim.fleet.supervisor import Child, FleetError, Supervisor, cli_command, free_port, wait_for_log_line
from sim.results import rundir
from sim.scenario import Scenario, load_scenario

__all__ = ["FleetError", "FleetOptions", "Launcher", "free_port", "run_fleet"]

READY_TIMEOUT_S = 15.0  # wall seconds for the router to listen and the recorder to subscribe
RECORDER_DRAIN_S = 0.3  # wall seconds between the agents' end and the recorder's: what is in flight arrives
RECORDER_GRACE_S = 5.0  # the recorder may take this long to close its file
# an agent that has not ended this long after its duration (plus start-up and shutdown of n processes,
# OVERRUN_PER_ROBOT_S each) has overrun it: the run is stopped
OVERRUN_MARGIN_S = 10.0
OVERRUN_PER_ROBOT_S = 0.05
WATCH_S = 0.1  # wall seconds between two looks at the robots' simulated times (sim.fleet.judge)


class Launcher:
    def __init__(self, sc: Scenario, out: Path, opts: FleetOptions) -> None:
        self.sc = sc
        self.out = out
        self.opts = opts
        self.logs = out / "logs"
        self.duration_s = opts.duration_s if opts.duration_s is not None else sc.duration_s
        self.interrupted = ""
        self.started_s: float | None = None
        self.epoch: float | None = None
        self.fault_events: list[tuple[float, str, str, str]] = []  # node faults applied, as events
        self.secrets: SecretsDir | None = None
        self.router_ep = ""
        self._launched = 0.0  # time.monotonic() at the start: startup_s is from then to the epoch
        self._phase: asyncio.Task[Any] | None = None  # what Ctrl-C / SIGTERM cancels
        self.hosts: HostsPlan | None = None
        self.net_faults: tuple[kernelfaults.NetFault, ...] = ()
        self.lag: LagWatch | None = None  # sim.fleet.judge: how far each robot fell behind wall time x K
        self.latest: dict[str, dict[str, Any]] = {}  # the monitor's newest telemetry of each robot
        self._recorder_ready: asyncio.Future[None] | None = None  # awaited before the epoch
        self.keeper: RouterKeeper | None = None  # client mode on one host: the router, kept (sim.fleet.routerkeeper)
        self.recorder_keeper: RecorderKeeper | None = None  # [[faults.recorder]] (sim.fleet.recorderkeeper)
        self._record_args: list[str] = []  # the recorder's arguments but --out
        self.exits: list[dict[str, Any]] = []  # unplanned exits of the fleet's processes, as they were seen
        self._monitor: FleetMonitor | None = None

    async def run(self) -> dict[str, Any]:
        if self.opts.netns:
            with HostNet(self.out.name, self.opts.hosts) as net:  # removed at the end, whatever happens
                placement = self.sc.hosts or round_robin(self.sc.robot_ids, self.opts.hosts)
                self.hosts = HostsPlan(net, placement, self.opts.transport)
                self.net_faults = kernelfaults.parse_net_faults(self.sc.faults.raw if self.sc.faults else None,
                                                                str(self.out / "scenario.toml"), self.opts.hosts)
                return await self._run()
        if not self.opts.secure:
            return await self._run()
        with SecretsDir(self.sc) as self.secrets:  # removed at the end, whatever happens
            try:
                return await self._run()
            finally:
                self.secrets = None

    async def _run(self) -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._interrupt, sig)
        self.logs.mkdir(exist_ok=True)
        started = time.time()
        self._launched = time.monotonic()
        env_for = None if self.secrets is None else (lambda role, name: self.secrets.env(user_of(role, name)))
        if self.hosts is not None and self.hosts.agent_extra(self.sc.fleet):
            env_for = self._agent_extra_env()
        sup = Supervisor(env_for)
        sup.on_unplanned = self._unplanned
        try:
            await self._fleet(sup)
        finally:
            await sup.aclose(self.opts.grace_s)
        plan = self.secrets.plan if self.secrets is not None else None
        sc = self.sc
        return {"epoch_unix": self.epoch, "router_endpoint": None if self.opts.mode == "peer" else self.router_ep,
                "router_listen": list(self.opts.router_listen),
                "mode": self.opts.mode, "time_scale": self.opts.time_scale, "wall_time_s": time.time() - started,
                "startup_s": self.started_s,
                "processes": [{"role": c.role, "name": c.name, "pid": c.pid, "returncode": c.proc.returncode,
                               **(self.hosts.where(c.role, c.name) if self.hosts else {})} for c in sup.children],
                "hosts": self.hosts.summary() if self.hosts else None,
                "router_outages": [o.as_dict() for o in self.keeper.outages] if self.keeper else [],
                "recorder_outages": [o.as_dict() for o in self.recorder_keeper.outages] if self.recorder_keeper else [],
                "unplanned_exits": list(self.exits),
                "interrupted": self.interrupted or None,
                "secure": plan.summary() if plan else None,
                "faults": {"seed": sc.seed, "table": sc.faults.raw, "node_faults": [list(e) for e in self.fault_events]}
                if sc.faults is not None else None}

    def _agent_extra_env(self) -> Callable[[str, str], dict[str, str]]:
        """The agents' own Zenoh entries (sim.fleet.hosts.HostsPlan.agent_extra), as a file they read."""
        assert self.hosts is not None
        path = self.logs / "agent-zenoh-extra.json"
        path.write_text(json.dumps(self.hosts.agent_extra(self.sc.fleet)))
        return lambda role, name: {EXTRA_ENV: str(path)} if role == "agent" else {}

    def _sim_time(self) -> float:
        return (time.time() - self.epoch) * self.opts.time_scale if self.epoch is not None else 0.0

    def _event(self, t: float, kind: str, name: str, detail: str) -> None:
        """An event of the launcher's own: kept for events.csv (the recorder may miss it: the router may
        be down) and said on the wire."""
        self.fault_events.append((t, kind, name, detail))
        if self._monitor is not None and self.epoch is not None:
            self._monitor.put_event(t, kind, name, detail, by="launcher")
        self._phase_line(f"t = {t:.2f} s: {kind} {name}: {detail}")

    def _unplanned(self, child: Child) -> None:
        """A process of the fleet ended and nothing said it should: an event, a line, and the verdict's."""
        when = child.exited_unix or time.time()
        t = (when - self.epoch) * self.opts.time_scale if self.epoch is not None else None
        detail = f"{child.role} {child.status()} pid={child.pid}; not in the schedule"
        self.exits.append({"t_s": t, "role": child.role, "name": child.name, "status": child.status(),
                           "pid": child.pid})
        if t is not None:
            self._event(t, "died", child.name, detail)
            if child.role == "agent" and self.lag is not None:
                self.lag.excuse(child.name, t)
        if self.opts.progress:
            at = f"at t = {t:.2f} s" if t is not None else "before the start"
            self._say(f"{child.name} ({child.role}) died {at}: {child.status()}, not in the schedule")

    def _phase_line(self, line: str) -> None:
        """Without a terminal (stderr not a TTY: no live table), a line per phase of the run instead."""
        if self.opts.progress and not sys.stderr.isatty():
            self._say(line)

    def _say(self, line: str) -> None:
        """One line of what happens, on stderr (on a terminal, under the live table)."""
        sys.stderr.write(("\n" if sys.stderr.isatty() else "") + f"pathsync up: {line}\n")
        sys.stderr.flush()

    def _interrupt(self, sig: int) -> None:
        self.interrupted = signal.Signals(sig).name
        if self._phase is not None:
            self._phase.cancel()

    async def _cancellable(self, coro: Coroutine[Any, Any, Any]) -> None:
        """Run one phase; Ctrl-C / SIGTERM ends it (and only it)."""
        self._phase = asyncio.create_task(coro)
        try:
            await self._phase
        except asyncio.CancelledError:
            if not self.interrupted:
                raise
        except BaseExceptionGroup as group:  # a task of the run failed: its own error, not a group of one
            raise group.exceptions[0] if len(group.exceptions) == 1 else group
        finally:
            self._phase = None

    # -- the phases --------------------------------------------------------------------------------
    async def _fleet(self, sup: Supervisor) -> None:
        import zenoh

        if self.opts.fork_server:  # its imports run while the router and the recorder start
            await sup.start_fork_server(self.logs / "forkserver.log")
        infra, monitor_conf = await self._start_infrastructure(sup)
        command = AgentCommand(self.sc, self.out / "scenario.toml", self.opts, self.duration_s, infra)
        with zenoh.open(monitor_conf) as session:
            monitor = FleetMonitor(session, self.sc.fleet, len(self.sc.robots), asyncio.get_running_loop())
            self._monitor = monitor
            faults = SignalFaults(sup, command, self.logs, monitor, peer=self.opts.mode == "peer")
            try:
                await self._cancellable(self._start_agents(sup, monitor, faults, command))
                if self.epoch is not None and not self.interrupted:
                    await self._cancellable(self._conduct(sup, monitor, faults, command))
                if self.opts.progress and sys.stderr.isatty():
                    sys.stderr.write(self._progress_line(monitor) + "\n")
            finally:
                self.latest = dict(monitor.drain())  # for the verdict: the newest sample of each robot
                monitor.close()
                if self._recorder_ready is not None and not self._recorder_ready.done():
                    self._recorder_ready.cancel()
        self._phase_line("stopping: the agents, the recorder, " + ("the live view, " if self.opts.live else "")
                         + ("the router" if self.opts.mode != "peer" else "no router (peer mode)"))
        await sup.terminate(sup.of("agent"), self.opts.grace_s)
        await sup.terminate(sup.of("ros2-robot"), self.opts.grace_s)  # after their agents: no odom goes stale
        await asyncio.sleep(RECORDER_DRAIN_S)
        await sup.terminate(sup.of("recorder"), max(self.opts.grace_s, RECORDER_GRACE_S))
        await sup.terminate(sup.of("live"), self.opts.grace_s)
        await sup.terminate(sup.of("router"), self.opts.grace_s)

    async def _start_infrastructure(self, sup: Supervisor) -> tuple[Infrastructure, Any]:
        """The router (client mode) and the recorder, each ready; the monitor's session configuration."""
        sc, logs = self.sc, self.logs
        plan = self.secrets.plan if self.secrets is not None else None
        if self.hosts is not None:
            await start_hosts(sup, self.hosts, logs, sc.fleet, self.out / "recording.mcap", READY_TIMEOUT_S)
            self.router_ep = self.hosts.monitor_endpoint()
            infra = Infrastructure([], {}, {r: self.hosts.agent_connect(r) for r in sc.robot_ids},
                                   {r: self.hosts.prefix(self.hosts.placement[r]) for r in sc.robot_ids})
            return infra, zenoh_config("client", connect=[self.router_ep])
        if self.opts.mode == "peer":
            # no router: robots link only to their neighbours, plus the recorder and this monitor
            rec_ep, mon_ep = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
            rec_args = ["--mode", "peer", "--listen", rec_ep]
            monitor_conf = zenoh_config("peer", listen=[mon_ep])
            infra = Infrastructure([rec_ep, mon_ep], {r: free_port() for r in sc.robot_ids})
        else:
            port = self.opts.port or free_port()
            self.router_ep = f"{plan.scheme() if plan else 'tcp'}/127.0.0.1:{port}"
            self.keeper = RouterKeeper(sup, self.router_ep, port, logs, self._sim_time,
                                       lambda t, kind, detail: self._event(t, kind, "router", detail),
                                       also_listen=self.opts.router_listen)
            await self.keeper.start(READY_TIMEOUT_S)
            self._phase_line(f"router up on {', '.join((self.router_ep, *self.opts.router_listen))}")
            rec_args = ["--connect", self.router_ep]
            monitor_conf = zenoh_config("client", connect=[self.router_ep],
                                        extra=plan.clients[MONITOR] if plan else None)
            infra = Infrastructure([self.router_ep], {})
        self._record_args = ["--fleet", sc.fleet, *rec_args]
        recorder = await sup.spawn("recorder", "recorder", cli_command(
            "record", "--fleet", sc.fleet, "--out", str(self.out / "recording.mcap"), *rec_args), logs / "recorder.log")
        ready = wait_for_log_line(logs / "recorder.log", "recorder ready", recorder, READY_TIMEOUT_S)
        if self.opts.fork_server and not self.opts.live:
            # forked robots start in a fraction of the recorder's start-up: they start meanwhile, and
            # the epoch waits for both (_start_agents)
            self._recorder_ready = asyncio.ensure_future(ready)
            return infra, monitor_conf
        await ready
        self._phase_line("recorder up")
        if self.opts.live and self.opts.mode != "peer":  # the Foxglove live view: one more listener, like the recorder
            from sim.fleet.live import live_args

            await sup.spawn("live", "live", cli_command(*live_args(sc.fleet, self.opts.live, self.out / "scenario.toml",
                                                                   self.router_ep)), logs / "live.log")
        return infra, monitor_conf

    async def _start_standins(self, sup: Supervisor, infra: Infrastructure) -> None:
        """A stand-in ROS 2 robot (`pathsync ros2-robot`) for each ros2 robot that asks for one, before the
        agents: each agent waits for its robot's first odom before it says it is alive."""
        for r in self.sc.robots:
            if r.plant.kind == "ros2" and r.plant.start_standin:
                args = ["ros2-robot", r.id, "--scenario", str(self.out / "scenario.toml"),
                        "--time-scale", repr(self.opts.time_scale)]
                for ep in infra.connect:
                    args += ["--connect", ep]
                await sup.spawn("ros2-robot", r.id, cli_command(*args), self.logs / f"{r.id}.ros2-robot.log")

    async def _start_agents(self, sup: Supervisor, monitor: FleetMonitor, faults: SignalFaults,
                            command: AgentCommand) -> None:
        """Every robot not started late, up and waiting; then the one shared start epoch."""
        await self._start_standins(sup, command.infra)
        first = [r for r in self.sc.robot_ids if self.opts.late_s.get(r, 0.0) <= 0]
        for robot in first:
            faults.current[robot] = await sup.spawn("agent", robot, command(robot), self.logs / f"{robot}.log")

        def gave_up() -> str:
            ended = [c.name for c in sup.of("agent") if not c.running]
            return f"robots ended before the start: {', '.join(ended[:10])}" if ended else ""

        if self._recorder_ready is not None:
            await self._recorder_ready
            self._phase_line("recorder up")
        await monitor.wait_alive(first, self.opts.start_timeout_s, also=sup.changed, gave_up=gave_up)
        self._phase_line(f"robots in loop: {len(first)} of {len(self.sc.robots)} alive, waiting for the epoch"
                         + (f" ({len(self.sc.robots) - len(first)} start late)" if len(first) < len(self.sc.robots) else ""))
        self.epoch = command.epoch = monitor.announce_epoch()
        self._phase_line(f"epoch {self.epoch:.3f} (unix s): {self.duration_s:g} s of simulated time at "
                         f"x {self.opts.time_scale:g}, {self.duration_s / self.opts.time_scale:.1f} s of wall time")
        self.started_s = time.monotonic() - self._launched

    async def _conduct(self, sup: Supervisor, monitor: FleetMonitor, faults: SignalFaults,
                       command: AgentCommand) -> None:
        """From the epoch until every agent has ended."""
        assert self.epoch is not None
        k = self.opts.time_scale
        changes = planned_changes(self.sc.faults, self.duration_s)
        late = sorted((t, r) for r, t in self.opts.late_s.items() if t > 0)
        tasks: list[asyncio.Task[None]] = []
        self.lag = LagWatch(self.sc, self.opts.time_scale, robot_windows(self.sc, self.duration_s, self.opts.late_s))
        for e in self.exits:  # an agent that died before the epoch
            if e["role"] == "agent":
                self.lag.excuse(e["name"], 0.0)
        outages = self.sc.faults.routers if self.sc.faults is not None else ()
        async with asyncio.TaskGroup() as tg:
            tasks.append(tg.create_task(monitor.keep_announcing()))
            recorder_outages = self.sc.faults.recorders if self.sc.faults is not None else ()
            if recorder_outages and self.hosts is None:
                self.recorder_keeper = RecorderKeeper(sup, self.out, self._record_args, self.logs, self._sim_time,
                                                      lambda t, kind, detail: self._event(t, kind, "recorder", detail))
                tasks.append(tg.create_task(self.recorder_keeper.play(recorder_outages, self.epoch, k)))
            if self.keeper is not None:
                self.keeper.on_change = lambda down: self.lag.router(down, time.time() - self.epoch)
                tasks.append(tg.create_task(self.keeper.supervise()))
                if outages:
                    tasks.append(tg.create_task(self.keeper.play(outages, self.epoch, k)))
            tasks.append(tg.create_task(self._watch_realtime(monitor)))
            if self.opts.progress and sys.stderr.isatty():
                tasks.append(tg.create_task(self._show_progress(monitor)))
            for ch in changes:
                if ch.kind == "restart":
                    tasks.append(tg.create_task(faults.prepare_ahead(ch, self.epoch + ch.t / k)))
            if self.hosts is not None and self.net_faults:
                tasks.append(tg.create_task(kernelfaults.play(self.hosts.net, self.net_faults, self.epoch, k,
                                                              lambda *e: self._kernel_event(monitor, *e))))
            scheduled = [tg.create_task(self._start_late(sup, faults, command, late)),
                         tg.create_task(self._play_faults(monitor, faults, changes))]
            end = self.epoch + (self.duration_s + max(self.opts.late_s.values(), default=0.0)) / k
            try:
                async with asyncio.timeout(end + OVERRUN_MARGIN_S + OVERRUN_PER_ROBOT_S * len(self.sc.robots)
                                           - time.time()):
                    await self._until_ended(sup, scheduled)
            except TimeoutError:
                self.interrupted = OVERRAN
            finally:
                for t in tasks + scheduled:
                    t.cancel()

    def _kernel_event(self, monitor: FleetMonitor, kind: str, hosts: str, detail: str) -> None:
        t = monitor.sim_time(self.opts.time_scale)
        detail = f"by=kernel; {detail}"  # events.csv has no by column: the kernel's events say it here
        self.fault_events.append((t, kind, hosts, detail))
        self._phase_line(f"t = {t:.2f} s: {kind} {hosts}: {detail}")
        monitor.put_event(t, kind, hosts, detail, by="kernel")

    async def _until_ended(self, sup: Supervisor, scheduled: list[asyncio.Task[None]]) -> None:
        """Until every agent process has ended and nothing more is scheduled to start."""
        while True:
            sup.changed.clear()
            if all(t.done() for t in scheduled) and not any(c.running for c in sup.of("agent")):
                return
            await sup.changed.wait()

    async def _sleep_until_sim(self, t: float) -> None:
        assert self.epoch is not None
        await asyncio.sleep(max(0.0, self.epoch + t / self.opts.time_scale - time.time()))

    async def _start_late(self, sup: Supervisor, faults: SignalFaults, command: AgentCommand,
                          late: list[tuple[float, str]]) -> None:
        try:
            for t, robot in late:
                await self._sleep_until_sim(t)
                faults.current[robot] = await sup.spawn("agent", robot, command(robot), self.logs / f"{robot}.log")
        finally:
            sup.changed.set()

    async def _play_faults(self, monitor: FleetMonitor, faults: SignalFaults, changes: list) -> None:
        """Each node change at its wall time, on the signals back-end; each one an event."""
        try:
            for ch in changes:
                await self._sleep_until_sim(ch.t)
                if ch.kind == "restart":
                    await faults.prepare(ch)  # if it was not started ahead
                detail = apply(faults, ch, monitor.sim_time(self.opts.time_scale))
                t = monitor.sim_time(self.opts.time_scale)
                self.fault_events.append((t, ch.kind, ch.robot, detail))
                self._phase_line(f"t = {t:.2f} s: {ch.kind} {ch.robot}: {detail}")
                monitor.put_event(t, ch.kind, ch.robot, detail, by="launcher")
        finally:
            faults.sup.changed.set()

    async def _watch_realtime(self, monitor: FleetMonitor) -> None:
        """The hook of sim.fleet.judge: each robot's latest telemetry time against wall time x K; one
        warning, at once, when the fleet falls behind."""
        assert self.epoch is not None and self.lag is not None
        while True:
            self.latest = monitor.drain()
            warning = self.lag.observe(time.time() - self.epoch, {r: sample_t(m) for r, m in self.latest.items()})
            if warning and self.opts.progress:
                sys.stderr.write(("\n" if sys.stderr.isatty() else "") + f"pathsync up: {warning}\n")
                sys.stderr.flush()
            await asyncio.sleep(WATCH_S)

    def watched(self) -> Watched:
        """What the run's verdict needs from this conductor."""
        return Watched(self.opts.time_scale, dict(self.opts.late_s), dict(self.latest),
                       dict(self.lag.max_lag_wall_s) if self.lag is not None else None, self.interrupted or None,
                       tuple(o.as_dict() for o in self.keeper.outages) if self.keeper else (), tuple(self.exits),
                       tuple(o.as_dict() for o in self.recorder_keeper.outages) if self.recorder_keeper else ())

    async def _show_progress(self, monitor: FleetMonitor) -> None:
        """On a TTY: the live table of sim.fleet.dashboard, about 4 times a second."""
        from sim.fleet import dashboard

        deg = dict(zip(self.sc.topology.robots, (int(d) for d in self.sc.topology.degree)))
        while True:
            text = dashboard.render(monitor.drain(), monitor.alive, self.sc.robot_ids, deg, self.duration_s)
            sys.stderr.write(dashboard.frame(text))
            sys.stderr.flush()
            await asyncio.sleep(dashboard.REFRESH_S)

    def _progress_line(self, monitor: FleetMonitor) -> str:
        t, sp = monitor.status()
        end_s = self.duration_s
        frac = min(1.0, t / end_s) if end_s > 0 else 1.0
        bar = "#" * int(24 * frac)
        return (f"\rup [{bar:<24}] t = {t:7.2f} / {end_s:g} s   alive {len(monitor.alive)}/{len(self.sc.robots)}"
                f"   spread {sp:9.3g}" + ("   BEHIND real time" if self.lag is not None and self.lag.behind else ""))


def run_fleet(sc: Scenario, out: str | os.PathLike[str], opts: FleetOptions) -> tuple[Path, dict[str, Any], bool]:
    if opts.secure and opts.mode == "peer":
        refuse_peer_mode()
    t0 = time.time()
    d = rundir.begin(out)
    duration = opts.duration_s if opts.duration_s is not None else sc.duration_s
    rundir.write_scenario(d, sc.replace(duration_s=duration))
    sc_run = load_scenario(d / "scenario.toml")  # exactly what the agents read
    launcher = Launcher(sc_run, d, opts)
    launch = asyncio.run(launcher.run())
    rec, metrics = write_fleet_outputs(sc_run, d, launcher.fault_events, kind="fleet", compare_sim=opts.compare_sim,
                                       watched=launcher.watched(), publish_rate_hz=opts.publish_rate_hz,
                                       compensate_delay=opts.compensate_delay)
    if launcher.recorder_keeper is not None:
        say_recorder_outages(metrics, [o.as_dict() for o in launcher.recorder_keeper.outages], sc_run, rec)
        rundir.write_json(d / "metrics.json", metrics)
    if launcher.hosts is not None:
        metrics["s_across_hosts"] = cross_host_links(metrics.get("robots", {}), launcher.hosts.placement,
                                                     {r: sc_run.topology.neighbours(r) for r in sc_run.robot_ids})
        metrics["s_age_at_use"] = age_percentiles([p.get("age_ticks") or {} for p in metrics.get("robots", {}).values()],
                                                   sc_run.dt_s)
        rundir.write_json(d / "metrics.json", metrics)
    rundir.write_json(d / "meta.json", rundir.meta(sc_run, kind="fleet", started_unix=t0, **launch,
                                                   recording={"messages": rec.messages, "truncated": rec.truncated,
                                                              "parts": rec.parts}))
    if opts.rosbag:  # stamped as the live robots stamped their ROS 2 messages: the epoch plus simulated time
        from sim.results.rosbag import write_run_rosbag

        write_run_rosbag(d, sc_run, launcher.epoch or 0.0)
    rundir.finish(d)
    return d, metrics, launch["interrupted"] is None
