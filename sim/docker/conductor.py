"""`pathsync record-run SCENARIO --connect EP --out DIR`: the recorder of a compose fleet.

A compose fleet has no launcher, so its recorder service does the launcher's other jobs:

1. it starts `pathsync record` (sim.fleet.recorder) as a child, recording everything to
   DIR/recording.mcap, and waits until it is subscribed;
2. it waits until every robot's liveliness token is up, then announces one start epoch
   (now + EPOCH_LEAD_S) on pathsync/<fleet>/epoch, as `pathsync up` does, and again every
   ANNOUNCE_S for robots that start later (a container started again after a crash); it also
   writes the epoch to DIR/epoch.json, for the host's fault helper (sim.docker.hostfaults);
3. when the scenario's duration is over (at real time x K) and the robots have stopped, it
   stops the recorder and writes the run directory as `pathsync up` does: timeseries.csv,
   events.csv (with the node faults the host applied, from DIR/node_faults.jsonl),
   metrics.json, meta.json; then it puts on pathsync/<fleet>/done, on which the router
   exits, so that `docker compose up` returns by itself.

With `pathsync compose --secure` (sim.docker.secrets) this one container plays two processes of
`pathsync up --secure`: its own sessions log in as the monitor ($PATHSYNC_ZENOH_EXTRA), the
`pathsync record` child as the recorder (--recorder-extra names its file, which becomes the
child's $PATHSYNC_ZENOH_EXTRA); the router's ACL lets the monitor put the done key.

The clocks of all containers are the host's, so one epoch in Unix seconds serves them all.
The files are given to the owner of the folder they are written into (the bind-mounted runs
folder of the host), not left to the container's root.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from agent.messages import done_key
from agent.zconfig import EXTRA_ENV, zenoh_config
from sim.args import positive
from sim.fleet.monitor import ANNOUNCE_S, EPOCH_LEAD_S, FleetMonitor
from sim.fleet.outcome import write_fleet_outputs
from sim.fleet.supervisor import Child, FleetError, Supervisor, cli_command, wait_for_log_line
from sim.results import rundir
from sim.results.summary import summary_line
from sim.scenario import Scenario, load_scenario

DONE_REPEAT = 3
DONE_PAUSE_S = 0.2
RECORDER_DRAIN_S = 0.3  # wall seconds after the run: what is in flight reaches the recorder
RECORDER_STOP_S = 10.0  # the recorder may take this long to close its file after SIGTERM
START_TIMEOUT_S = 180.0  # wall seconds for every robot to come up (containers, Python, Zenoh)
STOP_WAIT_S = 10.0  # wall seconds, after the duration, for the robots to stop by themselves
PROGRESS_S = 5.0
EPOCH_FILE = "epoch.json"
HOST_FAULTS_FILE = "node_faults.jsonl"
OUTPUTS = ("recording.mcap", "timeseries.csv", "events.csv", "metrics.json", "meta.json", EPOCH_FILE,
           HOST_FAULTS_FILE)


class RunError(FleetError):
    """The compose fleet could not be run."""


def read_host_faults(d: Path) -> list[tuple[float, str, str, str]]:
    """The node faults the host applied (sim.docker.hostfaults), one JSON object a line."""
    events = []
    try:
        lines = (d / HOST_FAULTS_FILE).read_text().splitlines()
    except OSError:
        return []
    for line in lines:
        try:
            e = json.loads(line)
            events.append((float(e["t"]), str(e["kind"]), str(e["robot"]), str(e["detail"])))
        except (ValueError, KeyError, TypeError):
            continue
    return events


class Conductor:
    def __init__(self, sc: Scenario, d: Path, connect: list[str], time_scale: float, duration_s: float,
                 recorder_extra: str | None = None) -> None:
        self.sc, self.d, self.connect, self.k, self.duration = sc, d, connect, time_scale, duration_s
        self.recorder_extra = recorder_extra
        self.interrupted = ""
        self.epoch: float | None = None
        self._main: asyncio.Task | None = None

    def _interrupt(self, sig: int) -> None:
        self.interrupted = signal.Signals(sig).name
        if self._main is not None:
            self._main.cancel()

    def progress(self, monitor: FleetMonitor) -> None:
        t, sp = monitor.status()
        print(f"record-run: t = {t:.1f} / {self.duration:g} s, alive {len(monitor.alive)}/{len(self.sc.robots)}, "
              f"spread {'n/a' if math.isnan(sp) else format(sp, '.3g')}", flush=True)

    async def run(self) -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._interrupt, sig)
        logs = self.d / "logs"
        logs.mkdir(exist_ok=True)
        started = time.time()
        env_for = None
        if self.recorder_extra:  # --secure: the child logs in as the recorder, this process as the monitor
            env_for = lambda role, name: {EXTRA_ENV: self.recorder_extra}  # noqa: E731
        sup = Supervisor(env_for)
        try:
            recorder = await sup.spawn("recorder", "recorder", cli_command(
                "record", "--fleet", self.sc.fleet, "--out", str(self.d / "recording.mcap"), "--connect-retry",
                *[a for ep in self.connect for a in ("--connect", ep)]), logs / "recorder.log")
            self._main = asyncio.create_task(self._conduct(recorder, logs))
            try:
                await self._main
            except asyncio.CancelledError:
                if not self.interrupted:
                    raise
                if self.epoch is None:
                    raise RunError(f"stopped ({self.interrupted}) before every robot was up") from None
            await asyncio.sleep(RECORDER_DRAIN_S)  # what is in flight reaches the recorder
        finally:
            await sup.aclose(RECORDER_STOP_S)
        return {"epoch_unix": self.epoch, "time_scale": self.k, "router_endpoint": self.connect[0],
                "mode": "client", "interrupted": self.interrupted or None, "startup_s": None if self.epoch is None
                else self.epoch - EPOCH_LEAD_S - started, "recorder_returncode": recorder.proc.returncode}

    async def _conduct(self, recorder: Child, logs: Path) -> None:
        import zenoh

        sc = self.sc
        try:
            await wait_for_log_line(logs / "recorder.log", "recorder ready", recorder, START_TIMEOUT_S)
        except FleetError as exc:
            raise RunError(str(exc)) from None
        print("record-run: recording; waiting for " + ", ".join(sc.robot_ids), flush=True)
        with zenoh.open(zenoh_config("client", connect=self.connect, connect_retry=True)) as session:
            monitor = FleetMonitor(session, sc.fleet, len(sc.robots), asyncio.get_running_loop())
            try:
                try:
                    await monitor.wait_alive(sc.robot_ids, START_TIMEOUT_S)
                except FleetError as exc:
                    raise RunError(str(exc)) from None
                self.epoch = monitor.announce_epoch()
                rundir.write_json(self.d / EPOCH_FILE, {"epoch_unix": self.epoch, "time_scale": self.k,
                                                        "duration_s": self.duration, "fleet": sc.fleet})
                print(f"record-run: every robot is up: epoch {self.epoch:.3f} (time scale {self.k:g})", flush=True)
                announcing = asyncio.create_task(monitor.keep_announcing())
                try:
                    await self._until_over(monitor)
                finally:
                    announcing.cancel()
                    await asyncio.gather(announcing, return_exceptions=True)
                self.progress(monitor)
            finally:
                monitor.close()

    async def _until_over(self, monitor: FleetMonitor) -> None:
        """Until the duration is over (at real time x K) and the robots have stopped, or STOP_WAIT_S more."""
        assert self.epoch is not None
        end = self.epoch + self.duration / self.k
        while True:
            now = time.time()
            if now >= end and (not monitor.alive or now >= end + STOP_WAIT_S):
                return
            await asyncio.sleep(min(PROGRESS_S, max(ANNOUNCE_S, end - now)))
            if now < end:
                self.progress(monitor)


def finalize(sc: Scenario, d: Path, launch: dict[str, Any], started_unix: float) -> dict[str, Any]:
    """The run directory from the recording, as `pathsync up` writes it (sim.fleet.outcome)."""
    host = read_host_faults(d)
    rec, metrics = write_fleet_outputs(sc, d, host, kind="compose")
    faults = ({"seed": sc.seed, "table": sc.faults.raw, "node_faults": [list(e) for e in host]}
              if sc.faults is not None else None)
    rundir.write_json(d / "meta.json", rundir.meta(sc, kind="compose", started_unix=started_unix,
                                                   wall_time_s=time.time() - started_unix, faults=faults, **launch,
                                                   recording={"messages": rec.messages, "truncated": rec.truncated}))
    return metrics


def secure_summary(connect: list[str], recorder_extra: str | None) -> dict[str, Any] | None:
    """What meta.json records of a secure compose fleet (no secret, no path)."""
    if not os.environ.get(EXTRA_ENV):
        return None
    return {"auth": "usrpwd", "access_control": "default deny, one policy per process (at the router)",
            "tls": all(ep.startswith("tls/") for ep in connect), "users": ["monitor", "recorder"]
            if recorder_extra else ["monitor"], "credentials": "compose secrets, mounted read-only per service"}


def give_to_owner(d: Path) -> None:
    """Files written as the container's root belong to whoever owns the folder they were written
    into (the host's runs folder)."""
    try:
        st = d.parent.stat()
        if os.geteuid() != 0 or (st.st_uid, st.st_gid) == (0, 0):
            return
        for root, dirs, files in os.walk(d):
            for name in [root, *(os.path.join(root, f) for f in dirs + files)]:
                os.chown(name, st.st_uid, st.st_gid, follow_symlinks=False)
    except OSError as exc:
        print(f"record-run: could not hand the run directory to its folder's owner: {exc}", file=sys.stderr)


def run_record_run(scenario: str, out: str, connect: list[str], time_scale: float,
                   duration_s: float | None = None, recorder_extra: str | None = None) -> int:
    import zenoh

    started = time.time()
    sc = load_scenario(scenario)
    if duration_s is not None:
        sc = sc.replace(duration_s=duration_s)
    d = rundir.begin(out)
    for name in OUTPUTS:  # a run directory used before: nothing of the old run may pass for this one
        (d / name).unlink(missing_ok=True)
    rundir.write_scenario(d, sc)
    conductor = Conductor(sc, d, connect, time_scale, sc.duration_s, recorder_extra)
    error = ""
    try:
        launch = asyncio.run(conductor.run())
        launch["secure"] = secure_summary(connect, recorder_extra)
    except FleetError as exc:  # RunError, or a child that did not start
        error = str(exc)
        launch = {"epoch_unix": conductor.epoch, "time_scale": time_scale, "interrupted": conductor.interrupted or None,
                  "error": error}
        print(f"record-run: {error}", file=sys.stderr)
    metrics = finalize(sc, d, launch, started) if (d / "recording.mcap").exists() else {}
    if not error:
        rundir.finish(d)
    give_to_owner(d)
    print(f"record-run: {summary_line(d, metrics)}", flush=True)
    with zenoh.open(zenoh_config("client", connect=connect, connect_retry=True)) as session:
        for _ in range(DONE_REPEAT):  # the router exits: the fleet is over (said more than once: a put just
            session.put(done_key(sc.fleet), b"done")  # before a close can be lost)
            time.sleep(DONE_PAUSE_S)
    return 1 if error else 0 if launch.get("interrupted") is None else 130


def add_subcommand(sub: Any) -> None:
    r = sub.add_parser("record-run", help="a compose fleet's recorder: epoch, recording, run directory")
    r.add_argument("scenario")
    r.add_argument("--connect", action="append", required=True, metavar="ENDPOINT", help="the router")
    r.add_argument("--out", required=True, help="run directory to write")
    r.add_argument("--time-scale", type=positive, default=1.0, metavar="K", help="the agents' time scale")
    r.add_argument("--duration", type=positive, help="simulated seconds (default: the scenario's)")
    r.add_argument("--recorder-extra", metavar="FILE", help="the $PATHSYNC_ZENOH_EXTRA of the `pathsync record` "
                   "child (--secure: its own credentials; this process's are in its own $PATHSYNC_ZENOH_EXTRA)")
    r.set_defaults(func=lambda a: run_record_run(a.scenario, a.out, a.connect, a.time_scale, a.duration,
                                                 a.recorder_extra))
