"""Zenoh session configurations: explicit endpoints, multicast scouting off."""

from __future__ import annotations

import json
from typing import Sequence

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"

LEASE_MS = 1000  # a frozen (SIGSTOPped) robot's token goes after about 0.75 s instead of 9 s


def zenoh_config(mode: str, *, listen: Sequence[str] = (), connect: Sequence[str] = (),
                 extra: dict[str, object] | None = None) -> zenoh.Config:
    """A config for mode 'router', 'peer' or 'client', reaching only the endpoints named."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # peers must link only to the endpoints they are given, not to whatever gossip finds
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if mode != "router":
        conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    for key, value in (extra or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf
