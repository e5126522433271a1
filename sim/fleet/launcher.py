"""`pathsync up`: the router, the recorder and one agent process per robot, on this machine.

The launcher hands every agent the same start epoch; after it the control loops
run on their own.  It shows a live line (simulated time, robots alive, the
coordination spread, from the telemetry), stops everything at the end or on
Ctrl-C / SIGTERM (SIGTERM first, SIGKILL after a grace period), and writes the
run directory from the recording.  Children die with the launcher even when it
is SIGKILLed: each sets PR_SET_PDEATHSIG at start and checks its parent.

Node faults of the scenario's [faults] table (agent.faults) are real signals to
real processes, each at its wall time epoch + t / K: a crash is SIGKILL of the
robot's agent process, a pause SIGSTOP and, at the window's end, SIGCONT, and a
restart a new agent process for that robot.  The new process is started
RESTART_LEAD_S of wall time ahead (in peer mode, not before the old one is dead:
it takes over the robot's port) and stays off the wire, with no liveliness
token and no subscription, until the restart time (--start-at), so that
interpreter and session start-up do not delay it.  `fresh` starts from the
initial state at the current tick, as a late joiner; `resume` from the state of
the last telemetry sample the launcher's monitor received before the crash,
written at the crash to a file the new process reads at its start
(--resume-state @FILE).  Each node fault is published as an event (by
"launcher") and kept in the run's events.csv; meta.json records the seed, the
[faults] table and every process, restarted ones with their own PID.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import json

import msgpack
import numpy as np

from agent.faultylink import schedule_of
from agent.messages import epoch_key, events_key, robot_of_key
from agent.process import PARENT_ENV
from agent.zconfig import zenoh_config
from sim.results import rundir
from sim.engine.ideal import simulate
from sim.results.metrics import spread
from sim.results.recording import read_recording
from sim.results.metrics import scenario_metrics
from sim.scenario import Scenario, load_scenario
from sim.fleet.secure import MONITOR, SecretsDir, refuse_peer_mode, user_of
from sim.fleet.judge import OVERRAN, LagWatch, judge_run, live_at_end, robot_windows, sample_t


RESTART_LEAD_S = 1.5  # wall seconds: a restarted robot's process starts this much ahead (Python, Zenoh)


class FleetError(RuntimeError):
    """The fleet could not be started or run."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class FleetOptions:
    time_scale: float = 1.0
    duration_s: float | None = None
    mode: str = "client"  # "client": a router star; "peer": robots link only to their neighbours
    port: int | None = None  # router port (default: a free one)
    grace_s: float = 3.0
    late_s: dict[str, float] = field(default_factory=dict)  # robot -> simulated seconds after the epoch
    progress: bool = True
    compare_sim: bool = True
    start_timeout_s: float = 60.0
    publish_rate_hz: float | None = None  # None: the agents' default
    compensate_delay: bool = False
    stagger: bool = False  # robot i of N ticks at n dt + (i / N) dt / 2: not all at once
    secure: bool = False  # per-process credentials, the router's access control and TLS (sim.fleet.secure)
    allow_lag: bool = False  # a run that did not hold real time (sim.fleet.judge) still exits 0


@dataclass
class Child:
    role: str
    name: str
    proc: asyncio.subprocess.Process
    resumed: bool = False  # a restarted robot's process that resumes the crashed state

    @property
    def pid(self) -> int:
        return self.proc.pid


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "sim.cli", *args]


class Launcher:
    def __init__(self, sc: Scenario, out: Path, opts: FleetOptions) -> None:
        self.sc = sc
        self.out = out
        self.opts = opts
        self.children: list[Child] = []
        self.stop = asyncio.Event()
        self.interrupted = ""
        self.started_s: float | None = None
        self.latest: dict[str, dict[str, Any]] = {}
        self.alive: set[str] = set()
        self.schedule = schedule_of(sc)
        self.fault_events: list[tuple[float, str, str, str]] = []  # node faults applied, as events
        self.crash_state: dict[str, dict[str, Any]] = {}  # robot -> its last telemetry before the crash
        self.env = dict(os.environ, **{PARENT_ENV: str(os.getpid())})
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        self.secrets: SecretsDir | None = None
        self.lag: LagWatch | None = None  # sim.fleet.judge: how far each robot fell behind wall time x K

    async def spawn(self, role: str, name: str, args: list[str], log: Path) -> Child:
        fh = open(log, "ab")
        # with --secure, each child gets the path of its own credentials file and no one else's
        env = self.env if self.secrets is None else dict(self.env, **self.secrets.env(user_of(role, name)))
        proc = await asyncio.create_subprocess_exec(*args, stdout=fh, stderr=fh, stdin=asyncio.subprocess.DEVNULL,
                                                    env=env, start_new_session=True, cwd=os.getcwd())
        fh.close()
        child = Child(role, name, proc)
        self.children.append(child)
        return child

    async def wait_for_port(self, port: int, timeout_s: float = 15.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                _, w = await asyncio.open_connection("127.0.0.1", port)
                w.close()
                return
            except OSError:
                await asyncio.sleep(0.05)
        raise FleetError(f"the router did not listen on port {port} within {timeout_s:g} s")

    async def wait_for_file_line(self, log: Path, text: str, child: Child, timeout_s: float = 15.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if log.exists() and text in log.read_text(errors="replace"):
                return
            if child.proc.returncode is not None:
                break
            await asyncio.sleep(0.05)
        raise FleetError(f"the {child.role} did not start (see {log})")

    async def terminate(self, children: list[Child], grace_s: float) -> None:
        live = [c for c in children if c.proc.returncode is None]
        for c in live:
            try:
                os.killpg(c.pid, signal.SIGCONT)  # a paused child must run to see SIGTERM
                c.proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        if live:
            done, pending = await asyncio.wait([asyncio.ensure_future(c.proc.wait()) for c in live], timeout=grace_s)
            for c in live:
                if c.proc.returncode is None:
                    try:
                        os.killpg(c.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    await c.proc.wait()

    def on_telemetry(self, robot: str, payload: bytes) -> None:
        try:
            m = msgpack.unpackb(payload, raw=False)
        except Exception:
            return
        if isinstance(m, dict):
            self.latest[robot] = m

    def on_alive(self, robot: str, alive: bool) -> None:
        (self.alive.add if alive else self.alive.discard)(robot)

    def drain_telemetry(self) -> None:
        while (sample := self.telemetry_sub.try_recv()) is not None:
            self.on_telemetry(robot_of_key(str(sample.key_expr)), sample.payload.to_bytes())

    def progress_line(self, end_s: float) -> str:
        self.drain_telemetry()
        ts = [m.get("t", 0.0) for m in self.latest.values() if isinstance(m.get("t"), (int, float))]
        gs = [m.get("gamma") for m in self.latest.values() if isinstance(m.get("gamma"), (int, float))]
        t = max(ts) if ts else 0.0
        sp = (max(gs) - min(gs)) if len(gs) > 1 else float("nan")
        frac = min(1.0, t / end_s) if end_s > 0 else 1.0
        bar = "#" * int(24 * frac)
        return (f"\rup [{bar:<24}] t = {t:7.2f} / {end_s:g} s   alive {len(self.alive)}/{len(self.sc.robots)}"
                f"   spread {sp:9.3g}" + ("   BEHIND real time" if self.lag is not None and self.lag.behind else ""))

    def watch_realtime(self, epoch: float, duration_s: float) -> None:
        """The hook of sim.fleet.judge: fold each robot's latest telemetry time; warn once, at once,
        when the fleet falls behind wall time x K."""
        if self.lag is None:
            self.lag = LagWatch(self.sc, self.opts.time_scale, robot_windows(self.sc, duration_s, self.opts.late_s))
        self.drain_telemetry()
        warning = self.lag.observe(time.time() - epoch, {r: sample_t(m) for r, m in self.latest.items()})
        if warning and self.opts.progress:
            sys.stderr.write(("\n" if sys.stderr.isatty() else "") + f"pathsync up: {warning}\n")
            sys.stderr.flush()

    async def run(self) -> dict[str, Any]:
        if not self.opts.secure:
            return await self._run()
        with SecretsDir(self.sc) as self.secrets:  # removed at the end, whatever happens
            try:
                return await self._run()
            finally:
                self.secrets = None

    async def _run(self) -> dict[str, Any]:
        import zenoh

        sc, opts, out = self.sc, self.opts, self.out
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._interrupt, sig)
        logs = out / "logs"
        logs.mkdir(exist_ok=True)
        duration = opts.duration_s if opts.duration_s is not None else sc.duration_s
        scenario_file = out / "scenario.toml"
        n = len(sc.robots)
        port = opts.port or free_port()
        plan = self.secrets.plan if self.secrets is not None else None
        router_ep = f"{plan.scheme() if plan else 'tcp'}/127.0.0.1:{port}"
        started = time.time()
        launch_t0 = time.monotonic()
        epoch = None
        try:
            peer = opts.mode == "peer"
            if peer:
                # no router: robots link only to their neighbours, plus the recorder and this monitor
                rec_ep, mon_ep = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
                router = None
                rec_args = ["--mode", "peer", "--listen", rec_ep]
                monitor_conf = zenoh_config("peer", listen=[mon_ep])
                infra = [rec_ep, mon_ep]
            else:
                router = await self.spawn("router", "router", _cmd("router", "--listen", router_ep), logs / "router.log")
                await self.wait_for_port(port)
                rec_args = ["--connect", router_ep]
                monitor_conf = zenoh_config("client", connect=[router_ep], extra=plan.clients[MONITOR] if plan else None)
                infra = [router_ep]
            recorder = await self.spawn("recorder", "recorder", _cmd(
                "record", "--fleet", sc.fleet, "--out", str(out / "recording.mcap"), *rec_args), logs / "recorder.log")
            await self.wait_for_file_line(logs / "recorder.log", "recorder ready", recorder)
            peer_ports = {r: free_port() for r in sc.robot_ids} if peer else {}
            with zenoh.open(monitor_conf) as session:
                # the progress line needs only the latest telemetry: a ring, drained at each refresh
                self.telemetry_sub = session.declare_subscriber(f"pathsync/{sc.fleet}/*/telemetry",
                                                                zenoh.handlers.RingChannel(4 * n + 16))
                subs = [
                    self.telemetry_sub,
                    session.liveliness().declare_subscriber(f"pathsync/{sc.fleet}/alive/*", lambda s: loop.call_soon_threadsafe(
                        self.on_alive, robot_of_key(str(s.key_expr)), s.kind == zenoh.SampleKind.PUT), history=True),
                ]
                epoch_pub = session.declare_publisher(epoch_key(sc.fleet))
                events_pub = session.declare_publisher(events_key(sc.fleet))

                def agent_args(robot: str, resume: str | None = None, known_epoch: float | None = None,
                               start_at: float | None = None) -> list[str]:
                    # a restarted process is told the epoch at once: waiting for the next announcement
                    # would delay its start by up to 0.25 s of wall time (2.5 s simulated at K = 10)
                    args = ["agent", str(scenario_file), "--robot", robot, "--time-scale", repr(opts.time_scale),
                            "--epoch", "announce" if known_epoch is None else repr(known_epoch),
                            "--duration", repr(duration)]
                    if resume is not None:
                        args += ["--resume-state", resume]
                    if start_at is not None:
                        args += ["--start-at", repr(start_at)]
                    if opts.publish_rate_hz:
                        args += ["--publish-rate", repr(opts.publish_rate_hz)]
                    if opts.compensate_delay:
                        args.append("--compensate-delay")
                    if opts.stagger:
                        # within the first half of the step: a value sent at n dt + offset still reaches
                        # a neighbour before its tick n + 1, whatever its offset
                        offset = sc.dt_s * 0.5 * sc.topology.index[robot] / max(1, n)
                        args += ["--tick-offset", repr(offset)]
                    if peer:
                        args += ["--mode", "peer", "--listen", f"tcp/127.0.0.1:{peer_ports[robot]}"]
                        # each link once: the later robot of a pair connects to the earlier one
                        for j in sc.topology.neighbours(robot):
                            if sc.topology.index[j] < sc.topology.index[robot]:
                                args += ["--connect", f"tcp/127.0.0.1:{peer_ports[j]}"]
                    for ep in infra:
                        args += ["--connect", ep]
                    return args

                agents = []
                first = [r for r in sc.robot_ids if opts.late_s.get(r, 0.0) <= 0]
                for robot in first:
                    agents.append(await self.spawn("agent", robot, _cmd(*agent_args(robot)), logs / f"{robot}.log"))
                # every robot is up and waiting: now the one shared start epoch
                deadline = time.monotonic() + self.opts.start_timeout_s
                while not self.stop.is_set() and not self.alive >= set(first):
                    if time.monotonic() > deadline or any(a.proc.returncode is not None for a in agents):
                        missing = sorted(set(first) - self.alive)
                        raise FleetError(f"robots did not come up within {self.opts.start_timeout_s:g} s: "
                                           f"{', '.join(missing[:10])}")
                    await asyncio.sleep(0.02)
                epoch = time.time() + 0.5
                self.started_s = time.monotonic() - launch_t0
                announce = msgpack.packb({"epoch": epoch})
                epoch_pub.put(announce)
                last_announce = time.monotonic()
                late = sorted((opts.late_s[r], r) for r in sc.robot_ids if r not in first)
                changes = list(self.schedule.node_changes()) if self.schedule is not None else []
                changes = [c for c in changes if c.t <= duration]
                restarts = 0
                prepared: dict[int, tuple[Child, Path | None]] = {}  # restart change -> its process, state file

                def write_state(robot: str, path: Path) -> bool:
                    """The crashed state for a restart that resumes: the agent reads it at its start time."""
                    last = self.crash_state.get(robot) or {}
                    if not all(isinstance(last.get(k), (int, float)) for k in ("x", "y", "psi", "v", "r", "s")):
                        return False
                    tmp = path.with_suffix(".tmp")
                    tmp.write_text(json.dumps({k: float(last[k]) for k in ("x", "y", "psi", "v", "r", "s", "t")}))
                    os.replace(tmp, path)
                    return True

                async def prepare(ch) -> None:
                    """Start the restart's process ahead of time; it stays off the wire until ch.t."""
                    nonlocal restarts
                    restarts += 1
                    state_file = logs / f"{ch.robot}.restart{restarts}.state.json" if ch.state == "resume" else None
                    if state_file is not None:
                        write_state(ch.robot, state_file)  # if it has crashed already; else at the crash
                    resume = f"@{state_file}" if state_file is not None else None
                    new = await self.spawn("agent", ch.robot, _cmd(*agent_args(ch.robot, resume, epoch, ch.t)),
                                           logs / f"{ch.robot}.restart{restarts}.log")
                    prepared[id(ch)] = (new, state_file)

                def current(robot: str) -> Child | None:
                    mine = [a for a in agents if a.name == robot]
                    return mine[-1] if mine else None

                def fault_event(kind: str, robot: str, detail: str) -> None:
                    ev = (float((time.time() - epoch) * opts.time_scale), kind, robot, detail)
                    self.fault_events.append(ev)
                    events_pub.put(msgpack.packb({"t": ev[0], "kind": kind, "robot": robot, "detail": detail,
                                                  "by": "launcher"}))

                async def apply(ch) -> None:
                    nonlocal restarts
                    child = current(ch.robot)
                    pid = child.pid if child is not None else None
                    sched = f"at_s={ch.t:g}"
                    if ch.kind == "restart":
                        if id(ch) not in prepared:
                            await prepare(ch)
                        new, state_file = prepared.pop(id(ch))
                        new.resumed = state_file is not None and state_file.exists()
                        agents.append(new)
                        how = ch.state if new.resumed or ch.state == "fresh" else "fresh (no state to resume)"
                        rs = f" from t={self.crash_state.get(ch.robot, {}).get('t')}" if new.resumed else ""
                        fault_event("restart", ch.robot, f"{how}{rs} pid={new.pid} (was {pid}) {sched}")
                        return
                    if child is None or child.proc.returncode is not None:
                        fault_event(ch.kind, ch.robot, f"no process to signal {sched}")
                        return
                    if ch.kind == "crash":
                        self.drain_telemetry()
                        if ch.robot in self.latest:
                            self.crash_state[ch.robot] = dict(self.latest[ch.robot])
                        os.kill(pid, signal.SIGKILL)
                        for other, (proc, state_file) in list(prepared.items()):
                            if proc.name == ch.robot and state_file is not None:
                                write_state(ch.robot, state_file)
                        fault_event("crash", ch.robot, f"SIGKILL pid={pid} {sched}")
                    elif ch.kind == "pause":
                        os.kill(pid, signal.SIGSTOP)
                        fault_event("pause", ch.robot, f"SIGSTOP pid={pid} {sched}")
                    elif ch.kind == "unpause":
                        os.kill(pid, signal.SIGCONT)
                        fault_event("unpause", ch.robot, f"SIGCONT pid={pid} {sched}")

                # run until every agent has finished its duration, or we are stopped
                end_wall = epoch + (duration + max(opts.late_s.values(), default=0.0)) / opts.time_scale + 10.0 + 0.05 * n
                while not self.stop.is_set() and (late or changes or any(a.proc.returncode is None for a in agents)):
                    if late and time.time() >= epoch + late[0][0] / opts.time_scale:
                        robot = late.pop(0)[1]
                        agents.append(await self.spawn("agent", robot, _cmd(*agent_args(robot)), logs / f"{robot}.log"))
                    while changes and time.time() >= epoch + changes[0].t / opts.time_scale:
                        await apply(changes.pop(0))
                    for ch in changes:  # start a restart's process ahead (Python and Zenoh take a while)
                        if (ch.kind == "restart" and id(ch) not in prepared
                                and time.time() >= epoch + ch.t / opts.time_scale - RESTART_LEAD_S):
                            old = current(ch.robot)
                            # in peer mode the new process listens on the robot's own port: not before
                            # the old one has released it
                            if not peer or old is None or old.proc.returncode is not None:
                                await prepare(ch)
                    if changes:
                        self.drain_telemetry()  # the latest state of each robot, for a restart that resumes
                    if time.monotonic() - last_announce > 0.25:
                        epoch_pub.put(announce)  # for robots that start late
                        last_announce = time.monotonic()
                    if time.time() > end_wall:
                        self.interrupted = OVERRAN
                        break
                    self.watch_realtime(epoch, duration)
                    if opts.progress and sys.stderr.isatty():
                        sys.stderr.write(self.progress_line(duration))
                        sys.stderr.flush()
                    wait = 0.1
                    if changes:  # be on time for the next node fault
                        wait = max(0.0, min(wait, epoch + changes[0].t / opts.time_scale - time.time()))
                    try:
                        await asyncio.wait_for(self.stop.wait(), wait)
                    except asyncio.TimeoutError:
                        pass
                if opts.progress and sys.stderr.isatty():
                    sys.stderr.write(self.progress_line(duration) + "\n")
                for sub in subs:
                    sub.undeclare()
                epoch_pub.undeclare()
                events_pub.undeclare()
            await self.terminate(agents, opts.grace_s)
            await asyncio.sleep(0.3)  # the recorder drains what is in flight
            await self.terminate([recorder], max(opts.grace_s, 5.0))
            if router is not None:
                await self.terminate([router], opts.grace_s)
        finally:
            await self.terminate(self.children, opts.grace_s)
        wall = time.time() - started
        return {"epoch_unix": epoch, "router_endpoint": None if opts.mode == "peer" else router_ep,
                "mode": opts.mode, "time_scale": opts.time_scale, "wall_time_s": wall,
                "startup_s": self.started_s,
                "processes": [{"role": c.role, "name": c.name, "pid": c.pid, "returncode": c.proc.returncode}
                              for c in self.children],
                "interrupted": self.interrupted or None,
                "secure": plan.summary() if plan else None,
                "faults": {"seed": sc.seed, "table": sc.faults, "node_faults": [list(e) for e in self.fault_events]}
                if sc.faults else None}

    def _interrupt(self, sig: int) -> None:
        self.interrupted = signal.Signals(sig).name
        self.stop.set()

    async def _sleep_until_wall(self, wall: float) -> None:
        delay = wall - time.time()
        if delay > 0:
            try:
                await asyncio.wait_for(self.stop.wait(), delay)
            except asyncio.TimeoutError:
                pass


COMPARE_MAX_S = 600.0  # simulated seconds: a soak of hours is not re-simulated to its end


def compare_with_sim(sc: Scenario, ts, duration_s: float) -> dict[str, Any]:
    """How far the fleet was from `pathsync sim` on the same scenario, at the end of the run or
    after COMPARE_MAX_S if that comes first (`t_compared_s` says which)."""
    res = simulate(sc, duration_s=min(duration_s, COMPARE_MAX_S))
    sim_ts = res.timeseries
    common = np.intersect1d(np.round(ts.t, 9), np.round(sim_ts.t, 9))
    if common.size == 0:
        return {}
    ka = np.searchsorted(np.round(ts.t, 9), common)
    kb = np.searchsorted(np.round(sim_ts.t, 9), common)
    cols = [sim_ts.robots.index(r) for r in ts.robots]
    dg = ts["gamma"][ka] - sim_ts["gamma"][kb][:, cols]
    dv = ts["v"][ka] - sim_ts["v"][kb][:, cols]
    last_a, last_b = ka[-1], kb[-1]
    sp_fleet = spread(ts)[last_a]
    sp_sim = spread(sim_ts)[last_b]

    def nmax(x):
        return float(np.nanmax(np.abs(x))) if np.isfinite(x).any() else None

    return {"t_compared_s": float(common[-1]),
            "final_speed_diff_mps": {r: float(dv[-1, i]) for i, r in enumerate(ts.robots)},
            "final_spread_fleet": float(sp_fleet), "final_spread_sim": float(sp_sim),
            "max_abs_gamma_diff": nmax(dg), "max_abs_speed_diff_mps": nmax(dv)}


def run_fleet(sc: Scenario, out: str | os.PathLike[str], opts: FleetOptions) -> tuple[Path, dict[str, Any], bool]:
    if opts.secure and opts.mode == "peer":
        refuse_peer_mode()
    t0 = time.time()
    d = rundir.begin(out)
    duration = opts.duration_s if opts.duration_s is not None else sc.duration_s
    sc_run = sc.replace(duration_s=duration)
    rundir.write_scenario(d, sc_run)
    sc_run = load_scenario(d / "scenario.toml")  # exactly what the agents read
    launcher = Launcher(sc_run, d, opts)
    launch = asyncio.run(launcher.run())
    rec = read_recording(d / "recording.mcap")
    ts = rec.timeseries(sc_run.robot_ids)
    rundir.write_timeseries(d, ts)
    # the launcher's node faults are in the recording too, unless the recorder missed one
    events = list(rec.events) + [e for e in launcher.fault_events if e not in set(rec.events)]
    rundir.write_events(d, sorted(events, key=lambda e: e[0]))
    windows = robot_windows(sc_run, duration, opts.late_s)
    metrics = fleet_metrics(sc_run, rec, ts, live_at_end(windows, duration))
    if opts.compare_sim and ts.t.size and "t_final_s" in metrics:
        metrics["difference_from_sim"] = compare_with_sim(sc_run, ts.until(metrics["t_final_s"]), duration)
    metrics["realtime"] = judge_run(
        sc_run, opts.time_scale, rec.telemetry, duration_s=duration, windows=windows, latest=launcher.latest,
        max_lag_wall_s=launcher.lag.max_lag_wall_s if launcher.lag is not None else None,
        interrupted=launch["interrupted"]).as_dict()
    rundir.write_json(d / "metrics.json", metrics)
    rundir.write_json(d / "meta.json", rundir.meta(sc_run, kind="fleet", started_unix=t0, **launch,
                                                   recording={"messages": rec.messages, "truncated": rec.truncated}))
    rundir.finish(d)
    return d, metrics, launch["interrupted"] is None


def fleet_metrics(sc: Scenario, rec, ts, live: tuple[str, ...] | None = None) -> dict[str, Any]:
    per_robot = {}
    for r in sc.robot_ids:
        last = rec.last_telemetry(r)
        per_robot[r] = {k: last.get(k) for k in ("ticks", "deadline_misses", "vd_out_of_range", "published",
                                                  "rx", "drops", "degree")}
    vd_count = sum(int(p["vd_out_of_range"] or 0) for p in per_robot.values())
    if ts.t.size == 0:
        return {"kind": "fleet", "robots": per_robot, "error": "no telemetry was recorded"}
    m = scenario_metrics(sc, ts, vd_count, live=live if live is not None else sc.robot_ids)
    # telemetry lost on the way (dropped under congestion): holes between a robot's first and last sample
    missing = {}
    for i, r in enumerate(ts.robots):
        have = ~np.isnan(ts["v"][:, i])
        idx = np.nonzero(have)[0]
        missing[r] = int(idx[-1] - idx[0] + 1 - idx.size) if idx.size else 0
    ticks = sum(int(p["ticks"] or 0) for p in per_robot.values())
    misses = sum(int(p["deadline_misses"] or 0) for p in per_robot.values())
    m.update(kind="fleet", robots=per_robot, s_messages_recorded=dict(rec.s_messages),
             deadline_miss_fraction=misses / ticks if ticks else None,
             dropped_on_wire=dict(rec.dropped), telemetry_samples_missing=missing)
    return m
