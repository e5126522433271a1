"""Zenoh session configurations: explicit endpoints, multicast scouting off."""

from __future__ import annotations

import json
from typing import Sequence

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"

RETRY = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}  # with connect_retry
LEASE_MS = 1000  # a frozen (SIGSTOPped) robot's token goes after about 0.75 s instead of 9 s


def zenoh_config(mode: str, *, listen: Sequence[str] = (), connect: Sequence[str] = (),
                 extra: dict[str, object] | None = None, connect_retry: bool = False) -> zenoh.Config:
    """A config for mode 'router', 'peer' or 'client', reaching only the endpoints named.

    With `connect_retry`, opening the session waits, retrying, until one of the connect endpoints
    answers, instead of failing at once: for containers started before their router is up (a
    name that does not resolve yet is retried like a refused connection)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # peers must link only to the endpoints they are given, not to whatever gossip finds
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if mode != "router":
        conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    if connect_retry:
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/retry", json.dumps(RETRY))
    for key, value in (extra or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf
