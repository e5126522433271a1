"""Process lifetime, for every process a launcher starts (robots, router, recorder): die with the parent."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PARENT_ENV = "PATHSYNC_PARENT_PID"  # set by a launcher in its children's environment
PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """If a launcher started us, exit when it dies, even if it is SIGKILLed (PR_SET_PDEATHSIG)."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != int(parent):  # the launcher died before prctl took effect
        os._exit(1)


def parent_pid() -> int:
    """The launcher's PID from the environment (0: none)."""
    return int(os.environ.get(PARENT_ENV, "0") or 0)
