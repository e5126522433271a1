"""What crosses the wire, and how a received s message is checked before any controller sees it.

Key layout of a fleet (fleet = the scenario's `fleet` field):

    pathsync/<fleet>/<robot>/s           s messages, robot to its neighbours
    pathsync/<fleet>/<robot>/telemetry   full state, for recorders and monitors only
    pathsync/<fleet>/alive/<robot>       liveliness token of a running robot
    pathsync/<fleet>/events              events (faults, liveness changes)
    pathsync/<fleet>/epoch               the start epoch, announced by a launcher

An s message is a msgpack map with exactly four fields:

    {"id": "r1", "seq": 1234, "s": 12.5, "t": 12.34}

id is the sender (it must match the key), seq increases strictly (it is the
sender's control-tick index, so it keeps increasing across restarts), s is the
path parameter (m) and t the sender's simulated time (s) when it was sent.

`decode_s` makes the checks one message allows (size, msgpack, fields, types,
finite values, sender); `agent.node.RobotNode.receive` adds those that need
what came before (future time stamps, replays, jumps, strangers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import msgpack

MAX_S_BYTES = 128  # a valid s message packs to about 40 bytes
S_FIELDS = ("id", "seq", "s", "t")


def s_key(fleet: str, robot: str) -> str:
    return f"pathsync/{fleet}/{robot}/s"


def telemetry_key(fleet: str, robot: str) -> str:
    return f"pathsync/{fleet}/{robot}/telemetry"


def alive_key(fleet: str, robot: str) -> str:
    return f"pathsync/{fleet}/alive/{robot}"


def events_key(fleet: str) -> str:
    return f"pathsync/{fleet}/events"


def epoch_key(fleet: str) -> str:
    """Where a launcher announces the shared start epoch: msgpack {"epoch": unix seconds}."""
    return f"pathsync/{fleet}/epoch"


def done_key(fleet: str) -> str:
    """Where a compose fleet's recorder says the run directory is written (the router exits on it)."""
    return f"pathsync/{fleet}/done"


def all_keys(fleet: str) -> str:
    """Every key of the fleet (recorders, access control)."""
    return f"pathsync/{fleet}/**"


def all_s_keys(fleet: str) -> str:
    return s_key(fleet, "*")


def all_telemetry_keys(fleet: str) -> str:
    return telemetry_key(fleet, "*")


def all_alive_keys(fleet: str) -> str:
    return alive_key(fleet, "*")


def robot_of_key(key: str) -> str:
    """The robot segment of pathsync/<fleet>/<robot>/s or pathsync/<fleet>/alive/<robot>."""
    parts = key.split("/")
    return parts[3] if len(parts) >= 4 and parts[2] == "alive" else parts[2] if len(parts) >= 3 else ""


@dataclass(frozen=True)
class SMessage:
    robot: str
    seq: int
    s: float
    t: float

    def encode(self) -> bytes:
        return msgpack.packb({"id": self.robot, "seq": self.seq, "s": self.s, "t": self.t})


class Drop(str, Enum):
    """Why a received s message was dropped."""

    OVERSIZED = "oversized"
    NOT_MSGPACK = "not_msgpack"
    NOT_MAP = "not_map"
    MISSING_FIELD = "missing_field"
    EXTRA_FIELD = "extra_field"
    WRONG_TYPE = "wrong_type"
    NON_FINITE = "non_finite"
    SENDER_MISMATCH = "sender_mismatch"
    REPLAY = "replay"
    JUMP = "jump"
    FUTURE = "future"
    NOT_NEIGHBOUR = "not_neighbour"


def decode_s(payload: bytes, sender: str) -> SMessage | Drop:
    """Decode one s message received on `sender`'s key; stateless checks only."""
    if len(payload) > MAX_S_BYTES:
        return Drop.OVERSIZED
    try:
        obj: Any = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:  # msgpack raises several types (ExtraData, ValueError, UnicodeDecodeError...)
        return Drop.NOT_MSGPACK
    if not isinstance(obj, dict):
        return Drop.NOT_MAP
    keys = set(obj)
    if not keys.issuperset(S_FIELDS):
        return Drop.MISSING_FIELD
    if len(keys) != len(S_FIELDS):
        return Drop.EXTRA_FIELD
    rid, seq, s, t = obj["id"], obj["seq"], obj["s"], obj["t"]
    if not isinstance(rid, str) or isinstance(seq, bool) or not isinstance(seq, int):
        return Drop.WRONG_TYPE
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (s, t)):
        return Drop.WRONG_TYPE
    s, t = float(s), float(t)
    if not (math.isfinite(s) and math.isfinite(t)):
        return Drop.NON_FINITE
    if rid != sender:
        return Drop.SENDER_MISMATCH
    return SMessage(rid, seq, s, t)
