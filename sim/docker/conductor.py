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
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import msgpack

from agent.messages import done_key, epoch_key, robot_of_key
from agent.lifetime import PARENT_ENV
from agent.zconfig import EXTRA_ENV, zenoh_config
from sim.args import positive
from sim.results import rundir
from sim.results.summary import summary_line
from sim.scenario import Scenario, load_scenario

EPOCH_LEAD_S = 0.5  # wall seconds between the announcement and the epoch
ANNOUNCE_S = 0.25
START_TIMEOUT_S = 180.0  # wall seconds for every robot to come up (containers, Python, Zenoh)
STOP_WAIT_S = 10.0  # wall seconds, after the duration, for the robots to stop by themselves
PROGRESS_S = 5.0
EPOCH_FILE = "epoch.json"
HOST_FAULTS_FILE = "node_faults.jsonl"
OUTPUTS = ("recording.mcap", "timeseries.csv", "events.csv", "metrics.json", "meta.json", EPOCH_FILE,
           HOST_FAULTS_FILE)


class RunError(RuntimeError):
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
        self.alive: set[str] = set()
        self.stop = asyncio.Event()
        self.interrupted = ""
        self.epoch: float | None = None
        self.latest: dict[str, dict[str, Any]] = {}

    def on_alive(self, robot: str, alive: bool) -> None:
        (self.alive.add if alive else self.alive.discard)(robot)

    def _interrupt(self, sig: int) -> None:
        self.interrupted = signal.Signals(sig).name
        self.stop.set()

    async def pause(self, s: float) -> None:
        try:
            await asyncio.wait_for(self.stop.wait(), s)
        except asyncio.TimeoutError:
            pass

    def progress(self, sub) -> None:
        while (sample := sub.try_recv()) is not None:
            try:
                m = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            except Exception:
                continue
            if isinstance(m, dict):
                self.latest[robot_of_key(str(sample.key_expr))] = m
        ts = [m["t"] for m in self.latest.values() if isinstance(m.get("t"), (int, float))]
        gs = [m["gamma"] for m in self.latest.values() if isinstance(m.get("gamma"), (int, float))]
        sp = f"{max(gs) - min(gs):.3g}" if len(gs) > 1 else "n/a"
        print(f"record-run: t = {max(ts, default=0.0):.1f} / {self.duration:g} s, alive {len(self.alive)}/"
              f"{len(self.sc.robots)}, spread {sp}", flush=True)

    async def run(self) -> dict[str, Any]:
        import zenoh

        sc, d = self.sc, self.d
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._interrupt, sig)
        logs = d / "logs"
        logs.mkdir(exist_ok=True)
        log = logs / "recorder.log"
        env = dict(os.environ, **{PARENT_ENV: str(os.getpid())})
        if self.recorder_extra:  # --secure: the child logs in as the recorder, this process as the monitor
            env[EXTRA_ENV] = self.recorder_extra
        with open(log, "wb") as fh:
            recorder = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "sim.cli", "record", "--fleet", sc.fleet, "--out", str(d / "recording.mcap"),
                "--connect-retry", *[a for ep in self.connect for a in ("--connect", ep)],
                stdout=fh, stderr=fh, stdin=asyncio.subprocess.DEVNULL, env=env)
        started = time.time()
        try:
            while "recorder ready" not in log.read_text(errors="replace"):
                if recorder.returncode is not None or self.stop.is_set():
                    raise RunError(f"the recorder did not start (see {log})")
                if time.time() - started > START_TIMEOUT_S:
                    raise RunError(f"the recorder was not ready within {START_TIMEOUT_S:g} s (see {log})")
                await asyncio.sleep(0.05)
            print("record-run: recording; waiting for " + ", ".join(sc.robot_ids), flush=True)
            with zenoh.open(zenoh_config("client", connect=self.connect, connect_retry=True)) as session:
                live = session.liveliness().declare_subscriber(
                    f"pathsync/{sc.fleet}/alive/*", lambda s: loop.call_soon_threadsafe(
                        self.on_alive, robot_of_key(str(s.key_expr)), s.kind == zenoh.SampleKind.PUT), history=True)
                telemetry = session.declare_subscriber(f"pathsync/{sc.fleet}/*/telemetry",
                                                       zenoh.handlers.RingChannel(4 * len(sc.robots) + 16))
                epoch_pub = session.declare_publisher(epoch_key(sc.fleet))
                while not self.alive >= set(sc.robot_ids):
                    if self.stop.is_set():
                        raise RunError(f"stopped ({self.interrupted}) before every robot was up")
                    if time.time() - started > START_TIMEOUT_S:
                        missing = sorted(set(sc.robot_ids) - self.alive)
                        raise RunError(f"robots did not come up within {START_TIMEOUT_S:g} s: {', '.join(missing[:10])}")
                    await asyncio.sleep(0.02)
                self.epoch = time.time() + EPOCH_LEAD_S
                rundir.write_json(d / EPOCH_FILE, {"epoch_unix": self.epoch, "time_scale": self.k,
                                                   "duration_s": self.duration, "fleet": sc.fleet})
                announce = msgpack.packb({"epoch": self.epoch})
                print(f"record-run: every robot is up: epoch {self.epoch:.3f} (time scale {self.k:g})", flush=True)
                end = self.epoch + self.duration / self.k
                last_progress = time.time()
                while not self.stop.is_set():
                    epoch_pub.put(announce)
                    now = time.time()
                    if now >= end and (not self.alive or now >= end + STOP_WAIT_S):
                        break
                    if now - last_progress >= PROGRESS_S:
                        self.progress(telemetry)
                        last_progress = now
                    await self.pause(ANNOUNCE_S)
                self.progress(telemetry)
                for sub in (live, telemetry):
                    sub.undeclare()
                epoch_pub.undeclare()
            await asyncio.sleep(0.3)  # what is in flight reaches the recorder
        finally:
            if recorder.returncode is None:
                recorder.send_signal(signal.SIGTERM)
                try:
                    await asyncio.wait_for(recorder.wait(), 10.0)
                except asyncio.TimeoutError:
                    recorder.kill()
                    await recorder.wait()
        return {"epoch_unix": self.epoch, "time_scale": self.k, "router_endpoint": self.connect[0],
                "mode": "client", "interrupted": self.interrupted or None, "startup_s": None if self.epoch is None
                else self.epoch - EPOCH_LEAD_S - started, "recorder_returncode": recorder.returncode}


def finalize(sc: Scenario, d: Path, launch: dict[str, Any], started_unix: float) -> dict[str, Any]:
    """The run directory from the recording, as `pathsync up` writes it (sim.fleet.launcher.run_fleet)."""
    from sim.fleet.launcher import compare_with_sim, fleet_metrics
    from sim.results.recording import read_recording

    rec = read_recording(d / "recording.mcap")
    ts = rec.timeseries(sc.robot_ids)
    rundir.write_timeseries(d, ts)
    host = read_host_faults(d)
    seen = set(rec.events)
    rundir.write_events(d, sorted(list(rec.events) + [e for e in host if e not in seen], key=lambda e: e[0]))
    metrics = fleet_metrics(sc, rec, ts)
    metrics["kind"] = "compose"
    if ts.t.size:
        metrics["difference_from_sim"] = compare_with_sim(sc, ts, sc.duration_s)
    rundir.write_json(d / "metrics.json", metrics)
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
    except RunError as exc:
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
        for _ in range(3):  # the router exits: the fleet is over (said thrice: a put just before a close
            session.put(done_key(sc.fleet), b"done")  # can be lost)
            time.sleep(0.2)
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
