"""Helpers for the integration tests that start real processes (router, recorder, agents) on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def pathsync(*args: str) -> list[str]:
    return [sys.executable, "-m", "sim.cli", *args]


def children_of(pid: int) -> set[int]:
    """Direct children of pid, from /proc (Linux)."""
    out: set[int] = set()
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out.update(int(x) for x in fh.read().split())
    except (FileNotFoundError, ProcessLookupError):
        pass
    return out


def alive(pid: int) -> bool:
    """True while pid exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            state = fh.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def wait_gone(pids: set[int], timeout_s: float) -> set[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        left = {p for p in pids if alive(p)}
        if not left:
            return set()
        time.sleep(0.1)
    return {p for p in pids if alive(p)}


def kill_all(pids: set[int]) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


class Procs:
    """Processes a test started; all are SIGKILLed at teardown, whatever happened."""

    def __init__(self) -> None:
        self.popens: list[subprocess.Popen] = []
        self.extra: set[int] = set()

    def start(self, args: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("cwd", REPO)
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.STDOUT)
        p = subprocess.Popen(args, **kw)
        self.popens.append(p)
        return p

    def cleanup(self) -> None:
        pids = set(self.extra)
        for p in self.popens:
            pids |= children_of(p.pid)
        for p in self.popens:
            if p.poll() is None:
                p.kill()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        kill_all(pids)
