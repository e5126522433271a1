"""Container healthchecks that cost next to nothing: read this network namespace's TCP table.

    python -m sim.docker.health listening 7447   # healthy: a socket listens on port 7447 (the router)
    python -m sim.docker.health connected 7447   # healthy: a connection to port 7447 is established
                                          #   (an agent or the recorder linked to its router)

It imports neither Zenoh nor numpy (a healthcheck runs every few seconds in every container of a
fleet on a small machine) and reads /proc/net/tcp and /proc/net/tcp6, which in a container show
the container's own network namespace.  Exit 0 if healthy, 1 if not (with one line saying why).
"""

from __future__ import annotations

import sys
from typing import Iterable, Sequence

ESTABLISHED = "01"
LISTEN = "0A"
TABLES = ("/proc/net/tcp", "/proc/net/tcp6")


def sockets(lines: Iterable[str]) -> list[tuple[int, int, str]]:
    """(local port, remote port, state) of each row of a /proc/net/tcp table (header skipped)."""
    out = []
    for line in lines:
        f = line.split()
        if len(f) < 4 or ":" not in f[1] or ":" not in f[2]:
            continue
        try:
            out.append((int(f[1].rsplit(":", 1)[1], 16), int(f[2].rsplit(":", 1)[1], 16), f[3].upper()))
        except ValueError:  # the header line
            continue
    return out


def healthy(check: str, port: int, rows: list[tuple[int, int, str]]) -> bool:
    if check == "listening":
        return any(lp == port and st == LISTEN for lp, _, st in rows)
    if check == "connected":
        return any(rp == port and st == ESTABLISHED for _, rp, st in rows)
    raise ValueError(f"unknown check {check!r}")


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2 or args[0] not in ("listening", "connected") or not args[1].isdigit():
        print("usage: python -m sim.docker.health listening|connected PORT", file=sys.stderr)
        return 2
    check, port = args[0], int(args[1])
    rows: list[tuple[int, int, str]] = []
    for table in TABLES:
        try:
            with open(table) as fh:
                rows += sockets(fh)
        except OSError:
            pass
    if healthy(check, port, rows):
        return 0
    print(f"unhealthy: nothing {'listens on' if check == 'listening' else 'is connected to'} port {port}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
