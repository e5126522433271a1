"""`pathsync compose-faults SCENARIO -f COMPOSE --run-dir DIR`: a compose fleet's node faults, from the host.

The node faults of the scenario's [faults] table (agent.faults) happen to containers, done
by the host's docker client, never from inside the fleet (no container gets the Docker
socket).  Each at wall time epoch + t / K, the epoch and K read from DIR/epoch.json as the
recorder wrote them (sim.docker.conductor):

    crash     docker kill (SIGKILL) of the robot's container
    pause     docker pause (the cgroup freezer), and at the window's end docker unpause, then
              SIGCONT through the container's init to the agent, which then goes on from the
              current tick with the state it held, as after SIGSTOP/SIGCONT in `pathsync up`
    restart   docker start of the robot's container: the agent starts from its initial state
              at the current tick (the recorder announces the epoch again and again); a
              restart with state = "resume" is started fresh too, and says so

`--crash ROBOT=T` adds a crash to the scenario's schedule.  Every fault applied is appended
to DIR/node_faults.jsonl ({"t", "kind", "robot", "detail"}), which the recorder merges into
the run's events.csv.  Container ids are looked up once, before the first fault, so that a
fault costs one `docker` call (tens of milliseconds), not a compose project load.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from agent.faults import NodeChange
from sim.docker.conductor import EPOCH_FILE, HOST_FAULTS_FILE
from sim.args import robot_at
from sim.engine.nodefaults import apply, planned_changes
from topology.fields import InputError, Problem


class HostFaultError(RuntimeError):
    """A docker command failed or the fleet did not start."""


def docker(*args: str, timeout_s: float = 30.0) -> str:
    res = subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout_s)
    if res.returncode != 0:
        raise HostFaultError(f"docker {' '.join(args)}: {res.stderr.strip() or res.stdout.strip()}")
    return res.stdout.strip()


def wait_for_epoch(run_dir: Path, since_unix: float, timeout_s: float) -> dict[str, Any]:
    """DIR/epoch.json of this run: an epoch after `since_unix` (an older file is a former run's)."""
    deadline = time.monotonic() + timeout_s
    path = run_dir / EPOCH_FILE
    while time.monotonic() < deadline:
        try:
            e = json.loads(path.read_text())
            if float(e["epoch_unix"]) > since_unix:
                return e
        except (OSError, ValueError, KeyError, TypeError):
            pass
        time.sleep(0.05)
    raise HostFaultError(f"no epoch in {path} after {timeout_s:g} s: is the fleet up?")


def plan(sc, extra_crashes: Sequence[tuple[str, float]] = ()) -> list[NodeChange]:
    """The scenario's node changes up to its duration, plus `--crash` ones, in the one order."""
    return planned_changes(sc.faults, sc.duration_s, (NodeChange(t, "crash", r) for r, t in extra_crashes))


class DockerFaults:
    """Node faults on a compose fleet's containers, by the host's docker client (a
    sim.engine.nodefaults back-end)."""

    def __init__(self, containers: dict[str, str]) -> None:
        self.containers = containers  # robot -> container id

    def crash(self, ch: NodeChange, t: float) -> str:
        docker("kill", "--signal", "SIGKILL", self.containers[ch.robot])
        return "docker kill"

    def pause(self, ch: NodeChange, t: float) -> str:
        docker("pause", self.containers[ch.robot])
        return "docker pause"

    def unpause(self, ch: NodeChange, t: float) -> str:
        cid = self.containers[ch.robot]
        docker("unpause", cid)
        docker("kill", "--signal", "SIGCONT", cid)  # the agent learns it was stopped, as after SIGCONT
        return "docker unpause, SIGCONT"

    def restart(self, ch: NodeChange, t: float) -> str:
        docker("start", self.containers[ch.robot])
        return "docker start, fresh" + (" (resume is not supported in compose)" if ch.state == "resume" else "")


def container_ids(compose_file: str, project: str | None, robots: Sequence[str]) -> dict[str, str]:
    """Each robot's container id, looked up once, so that a fault costs one docker call."""
    base = ["compose", "-f", compose_file, *(["-p", project] if project else [])]
    ids = {}
    for robot in sorted(set(robots)):
        cid = docker(*base, "ps", "-a", "-q", robot)
        if not cid:
            raise HostFaultError(f"no container for service {robot!r} in {compose_file}")
        ids[robot] = cid.splitlines()[0]
    return ids


def run_host_faults(sc, compose_file: str, run_dir: str, *, project: str | None = None, since_unix: float,
                    extra_crashes: Sequence[tuple[str, float]] = (), timeout_s: float = 300.0) -> int:
    changes = plan(sc, extra_crashes)
    if not changes:
        print("compose-faults: no node fault in this scenario")
        return 0
    d = Path(run_dir)
    e = wait_for_epoch(d, since_unix, timeout_s)
    epoch, k = float(e["epoch_unix"]), float(e["time_scale"])
    backend = DockerFaults(container_ids(compose_file, project, [c.robot for c in changes]))
    print(f"compose-faults: epoch {epoch:.3f}, time scale {k:g}: " + ", ".join(f"{c.kind} {c.robot} at {c.t:g} s"
                                                                              for c in changes), flush=True)
    for ch in changes:
        delay = epoch + ch.t / k - time.time()
        if delay > 0:
            time.sleep(delay)
        t = (time.time() - epoch) * k
        t_wall = time.monotonic()
        detail = apply(backend, ch, t)
        took = f"{(time.monotonic() - t_wall) * 1000:.0f} ms"
        line = {"t": round(t, 6), "kind": ch.kind, "robot": ch.robot,
                "detail": f"{detail} {backend.containers[ch.robot][:12]} ({took}) at_s={ch.t:g}"}
        with open(d / HOST_FAULTS_FILE, "a") as fh:
            fh.write(json.dumps(line) + "\n")
        print(f"compose-faults: t = {t:.3f} s: {ch.kind} {ch.robot} ({detail}, {took})", flush=True)
    return 0


def cmd_compose_faults(args: argparse.Namespace) -> int:
    from sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    for robot, _ in args.crash or ():
        if robot not in sc.topology.index:
            raise InputError([Problem(args.scenario, "robots", f"--crash names no robot of this scenario: {robot!r}")])
    since = args.since if args.since is not None else time.time() - 10.0
    try:
        return run_host_faults(sc, args.file, args.run_dir, project=args.project, since_unix=since,
                               extra_crashes=args.crash or (), timeout_s=args.timeout)
    except (HostFaultError, subprocess.TimeoutExpired, FileNotFoundError) as exc:
        print(f"pathsync compose-faults: {exc}", file=sys.stderr)
        return 1


def add_subcommand(sub: Any) -> None:
    f = sub.add_parser("compose-faults", help="apply a compose fleet's node faults from the host (docker kill, "
                       "pause, start)")
    f.add_argument("scenario")
    f.add_argument("-f", "--file", required=True, metavar="COMPOSE", help="the fleet's compose file")
    f.add_argument("--run-dir", required=True, help="the run directory the fleet's recorder writes")
    f.add_argument("-p", "--project", help="compose project name (default: the file's)")
    f.add_argument("--crash", type=robot_at, action="append", metavar="ROBOT=SECONDS", help="crash this robot too")
    f.add_argument("--since", type=float, metavar="UNIX", help="ignore an epoch older than this (default: 10 s "
                   "before now)")
    f.add_argument("--timeout", type=float, default=300.0, help="wall seconds to wait for the epoch")
    f.set_defaults(func=cmd_compose_faults)
