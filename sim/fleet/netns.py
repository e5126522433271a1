"""Emulated hosts: one Linux network namespace per host, on a bridge in a namespace of the launcher's own.

    ps-<pid>-<run>-br     the bridge namespace: bridge br0, one port per host (and one for the launcher)
    ps-<pid>-<run>-h<i>   host i: eth0 = 10.77.0.<i>/24 (veth into br0), lo up, no default route
    ps-<pid>m             in the root namespace: 10.77.0.254/24, the launcher's own way to host 1's router

The subnet TEST_SUBNET exists only inside those namespaces (and on the launcher's one veth, as a
connected route with nothing else routed: no default route, no forwarding): nothing the fleet sends
can leave them.  Everything is named after the launcher's pid and the run, so a start can tell a
stale set (its launcher is gone: SIGKILL) from a live one and removes the stale ones first.
Removing a namespace removes its veths and its nftables tables with it.

The kernel faults between hosts (`sim.fleet.kernelfaults`) are nftables rules in table
`inet pathsync` of each host namespace.  tc netem is not in this kernel: there is no kernel delay.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
from dataclasses import dataclass

PREFIX = "ps-"
TEST_SUBNET = "10.77.0.0/24"  # pinned; exists only inside the run's namespaces
NET = "10.77.0."
MONITOR_ADDR = NET + "254"
MAX_HOSTS = 200
NFT_TABLE = "pathsync"
_NAME = re.compile(r"^ps-(\d+)(?:-|m$)")


class NetnsError(RuntimeError):
    """The namespaces cannot be made here (not root, no ip or nft, the subnet taken): one line."""


def host_addr(i: int) -> str:
    """Host i's address (hosts are numbered from 1)."""
    return f"{NET}{i}"


def run(*args: str, netns: str | None = None, check: bool = True, stdin: str | None = None) -> str:
    cmd = (["ip", "netns", "exec", netns] if netns else []) + list(args)
    p = subprocess.run(cmd, capture_output=True, text=True, input=stdin)
    if check and p.returncode != 0:
        raise NetnsError(f"{' '.join(cmd)}: {(p.stderr or p.stdout).strip()}")
    return p.stdout


def check_prerequisites() -> None:
    """NetnsError, one line, unless this process may make namespaces and nft is installed."""
    if os.geteuid() != 0:
        raise NetnsError("needs root (network namespaces, veths and nftables rules)")
    for tool, package in (("ip", "iproute2"), ("nft", "nftables")):
        if shutil.which(tool) is None:
            raise NetnsError(f"needs `{tool}`: install the Debian package {package}")


def _launcher_alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            cmdline = fh.read()
    except OSError:
        return False
    return b"sim.cli" in cmdline or b"pathsync" in cmdline or b"pytest" in cmdline


def list_namespaces() -> list[str]:
    out = run("ip", "netns", "list", check=False)
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def list_root_links() -> list[str]:
    out = run("ip", "-o", "link", "show", check=False)
    return [m.group(1).split("@")[0] for m in re.finditer(r"^\d+: ([^:]+):", out, re.M)]


def owner_pid(name: str) -> int | None:
    m = _NAME.match(name)
    return int(m.group(1)) if m else None


def pids_in(ns: str) -> list[int]:
    """The processes running in namespace ns."""
    return [int(x) for x in run("ip", "netns", "pids", ns, check=False).split() if x.isdigit()]


def kill_all_in(ns: str) -> None:
    """SIGKILL every process left in ns: deleting a namespace does not stop them (a killed launcher's
    routers and agents would run on, orphaned, in a namespace no one can name any more)."""
    for pid in pids_in(ns):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def remove_stale() -> list[str]:
    """Remove every namespace and root veth of ours whose launcher is gone, and every process still
    running in such a namespace; the names removed."""
    gone = []
    for ns in list_namespaces():
        pid = owner_pid(ns)
        if pid is not None and pid != os.getpid() and not _launcher_alive(pid):
            kill_all_in(ns)
            run("ip", "netns", "delete", ns, check=False)
            gone.append(ns)
    for link in list_root_links():
        pid = owner_pid(link)
        if pid is not None and pid != os.getpid() and not _launcher_alive(pid):
            run("ip", "link", "delete", link, check=False)
            gone.append(link)
    return gone


@dataclass(frozen=True)
class Host:
    index: int  # from 1
    netns: str
    addr: str


class HostNet:
    """K host namespaces on one bridge; a context manager that removes all of it on exit."""

    def __init__(self, run_id: str, n_hosts: int) -> None:
        if not 1 <= n_hosts <= MAX_HOSTS:
            raise NetnsError(f"--hosts must be between 1 and {MAX_HOSTS}, not {n_hosts}")
        tag = re.sub(r"[^A-Za-z0-9]", "", run_id)[-8:] or "run"
        self.base = f"{PREFIX}{os.getpid()}-{tag}"
        self.bridge_ns = f"{self.base}-br"
        self.monitor_link = f"{PREFIX}{os.getpid()}m"
        self.hosts = [Host(i, f"{self.base}-h{i}", host_addr(i)) for i in range(1, n_hosts + 1)]
        self._made: list[str] = []

    def names(self) -> list[str]:
        return [self.bridge_ns] + [h.netns for h in self.hosts]

    def __enter__(self) -> "HostNet":
        check_prerequisites()
        remove_stale()
        if TEST_SUBNET.split("/")[0][:-1] in run("ip", "-4", "route", "show", check=False):
            raise NetnsError(f"the test subnet {TEST_SUBNET} is already in use on this machine (another run?)")
        try:
            self._create()
        except BaseException:
            self.remove()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.remove()

    def _create(self) -> None:
        br = self.bridge_ns
        run("ip", "netns", "add", br)
        self._made.append(br)
        run("ip", "link", "set", "lo", "up", netns=br)
        run("ip", "link", "add", "br0", "type", "bridge", netns=br)
        run("ip", "link", "set", "br0", "up", netns=br)
        for h in self.hosts:
            run("ip", "netns", "add", h.netns)
            self._made.append(h.netns)
            run("ip", "link", "set", "lo", "up", netns=h.netns)
            # made inside the namespaces: the names are theirs, nothing appears in the root namespace
            run("ip", "-n", br, "link", "add", f"h{h.index}", "type", "veth", "peer", "name", "eth0",
                "netns", h.netns)
            run("ip", "link", "set", f"h{h.index}", "master", "br0", "up", netns=br)
            run("ip", "addr", "add", f"{h.addr}/24", "dev", "eth0", netns=h.netns)
            run("ip", "link", "set", "eth0", "up", netns=h.netns)
        # the launcher's own port on the bridge: only the test subnet, as a connected route
        run("ip", "link", "add", self.monitor_link, "type", "veth", "peer", "name", "mon", "netns", br)
        self._made.append(self.monitor_link)
        run("ip", "link", "set", "mon", "master", "br0", "up", netns=br)
        run("ip", "addr", "add", f"{MONITOR_ADDR}/24", "dev", self.monitor_link)
        run("ip", "link", "set", self.monitor_link, "up")

    def remove(self) -> None:
        """Remove whatever of this run exists (idempotent)."""
        if self.monitor_link in list_root_links():
            run("ip", "link", "delete", self.monitor_link, check=False)
        present = set(list_namespaces())
        for ns in reversed(self.names()):
            if ns in present:
                kill_all_in(ns)  # none by now, unless the launcher is being torn down abnormally
                run("ip", "netns", "delete", ns, check=False)
        self._made.clear()

    # -- for the kernel faults -----------------------------------------------------------------
    def nft(self, host: Host, script: str) -> None:
        run("nft", "-f", "-", netns=host.netns, stdin=script)

    def link(self, host: Host, up: bool) -> None:
        run("ip", "link", "set", f"h{host.index}", "up" if up else "down", netns=self.bridge_ns)
