"""A ROS 2 node on rmw_zenoh's wire over an open Zenoh session: its node token, and its publishers and
subscriptions, each with its own liveliness token, so that `ros2 node list` and `ros2 topic info`
list them.  The wire format itself (keys, tokens, QoS strings, attachments, gids, CDR) is
agent.ros2wire's and agent.ros2msgs'; this module only declares and moves samples.

A publisher sends each sample with rmw_zenoh's 33-byte attachment (sequence number from 1, the source
timestamp from the injected clock, its gid).  A subscription listens on its topic under *any* type and
hash (`<domain>/<topic>/*/*`), so that a sample under the wrong type or RIHS01 hash reaches it and is
dropped and counted, not silently missed; samples wait in a bounded ring that the owner drains
(`take`) on its own loop: no Python callback runs on Zenoh's threads for them, and none can block it.
Every received sample is checked in turn (key, attachment, CDR) and either returned as
(message, attachment) or counted in `dropped` by reason; nothing a peer sends can raise out of `take`.

On the bridge's wire (`Ros2Node(..., wire="bridge")`: a DDS robot behind zenoh-bridge-ros2dds) the
same node puts and hears on the bridge's plain keys (agent.ros2wire.bridge_data_key), CDR without an
attachment; a sample is then checked for its size and its CDR alone (the key carries no type, and
rosbags refuses bytes whose size is not the type's).  Such a node declares no rmw_zenoh token; with
`announce` it declares a bridge's route tokens instead (the stand-in, in a bridge's place).
"""

from __future__ import annotations

import asyncio
from collections import Counter, deque
from typing import Any, Callable

import zenoh

from agent import ros2msgs
from agent.ros2wire import (BRIDGE_SLASH, DEFAULT_QOS, Attachment, EntityKind, QoS, Token, TopicInfo, WireError,
                            bridge_data_key, bridge_qos_keyexpr, data_key, decode_attachment, dds_type_name,
                            encode_attachment, parse_data_key)

RING_CAPACITY = 256  # samples held per subscription between two drains (the oldest go first): 1.4 s of odom at 100 Hz and 80 more a second
MAX_SAMPLE_BYTES = 64 * 1024  # an Odometry is 700 bytes, a Twist 52: anything this large is dropped unread


def warm_up(ros_type: str, distribution: str) -> None:
    """rosbags generates a type's (de)serializer at its first use (tens of ms): before any tick, not at one."""
    ts = ros2msgs.typestore(distribution)
    blank = ros2msgs.encode(ros2msgs.twist(0.0, 0.0, distribution), ros2msgs.TWIST, distribution) \
        if ros_type == ros2msgs.TWIST else None
    if ros_type == ros2msgs.ODOMETRY:
        blank = ros2msgs.encode(ros2msgs.odometry(0, 0.0, 0.0, 0.0, 0.0, 0.0, "odom", "base_link", distribution),
                                ros2msgs.ODOMETRY, distribution)
    if blank is not None:
        ts.deserialize_cdr(blank, ros_type)


def topic_name(namespace: str, topic: str) -> str:
    """The fully qualified ROS name of a relative topic in a namespace: ('r1', 'odom') -> '/r1/odom'."""
    ns = namespace.strip("/")
    return "/" + "/".join(p for p in (ns, topic.strip("/")) if p)


class Ros2Publisher:
    def __init__(self, node: "Ros2Node", topic: str, ros_type: str, token: Token, qos: QoS = DEFAULT_QOS) -> None:
        self.node, self.topic, self.ros_type, self.token = node, topic, ros_type, token
        self.gid = token.gid
        self.keyexpr = node.data_keyexpr(topic, ros_type)
        self._pub = node.session.declare_publisher(self.keyexpr, express=True)
        warm_up(ros_type, node.distribution)
        live = node.token_keyexpr(token, EntityKind.PUBLISHER, self.keyexpr, ros_type, qos)
        self._live = None if live is None else node.session.liveliness().declare_token(live)
        self.sequence_number = 0

    def publish(self, msg: Any) -> None:
        """One message, CDR, with its attachment (sequence number, source timestamp, gid); on the bridge's
        wire the CDR alone."""
        self.sequence_number += 1
        payload = ros2msgs.encode(msg, self.ros_type, self.node.distribution)
        if self.node.bridge:
            self._pub.put(payload)
            return
        att = Attachment(self.sequence_number, self.node.now_ns(), self.gid)
        self._pub.put(payload, attachment=encode_attachment(att))

    def close(self) -> None:
        if self._live is not None:
            self._live.undeclare()
        self._pub.undeclare()


class Ros2Subscription:
    """Samples wait in Zenoh's ring (drained by `take` at the owner's tick), or, with `handover`, are
    copied out on Zenoh's thread and handed to the owner's event loop, which stamps their arrival
    (`arrivals`) and sets `arrived`: for an owner that must know when a sample came, not only that it did."""

    def __init__(self, node: "Ros2Node", topic: str, ros_type: str, token: Token,
                 handover: tuple[asyncio.AbstractEventLoop, Callable[[], float]] | None = None,
                 qos: QoS = DEFAULT_QOS) -> None:
        self.node, self.topic, self.ros_type = node, topic, ros_type
        self.dds_type = dds_type_name(ros_type)
        self.type_hash = ros2msgs.type_hash(ros_type, node.distribution)
        own = node.data_keyexpr(topic, ros_type)
        # rmw_zenoh's wire: under any type and hash, to count the wrong ones; the bridge's: its one plain key
        self.keyexpr = own if node.bridge else own.rsplit("/", 2)[0] + "/*/*"
        warm_up(ros_type, node.distribution)
        self.arrived = asyncio.Event()
        self._queue: deque[tuple[float, str, bytes | None, bytes | None]] = deque(maxlen=RING_CAPACITY)
        self.arrivals: list[float] = []  # the arrival times of the samples the last take() returned
        self._handover = handover
        if handover is None:
            self._sub = node.session.declare_subscriber(self.keyexpr, zenoh.handlers.RingChannel(RING_CAPACITY))
        else:
            self._sub = node.session.declare_subscriber(self.keyexpr, self._on_sample)
        live = node.token_keyexpr(token, EntityKind.SUBSCRIPTION, own, ros_type, qos)
        self._live = None if live is None else node.session.liveliness().declare_token(live)
        self.received = 0
        self.dropped: Counter[str] = Counter()  # reason -> samples dropped
        self.last_seq: dict[bytes, int] = {}  # publisher gid -> its last sequence number accepted

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """On Zenoh's thread: copy the bytes out and hand them over; never blocks, never raises."""
        try:
            payload = sample.payload.to_bytes() if len(sample.payload) <= MAX_SAMPLE_BYTES else None
            att = None if sample.attachment is None else sample.attachment.to_bytes()
            assert self._handover is not None
            self._handover[0].call_soon_threadsafe(self._arrive, str(sample.key_expr), payload, att)
        except Exception:  # the loop has closed: the process is exiting
            return

    def _arrive(self, keyexpr: str, payload: bytes | None, attachment: bytes | None) -> None:
        assert self._handover is not None
        self._queue.append((self._handover[1](), keyexpr, payload, attachment))
        self.arrived.set()

    def take(self) -> list[tuple[Any, Attachment | None]]:
        """Every sample that arrived since the last take, checked, in order of arrival."""
        out = []
        if self._handover is not None:
            self.arrived.clear()
            self.arrivals = []
            while self._queue:
                t, key, payload, att = self._queue.popleft()
                got = self.check(key, payload, att)
                if got is not None:
                    out.append(got)
                    self.arrivals.append(t)
            return out
        while (sample := self._sub.try_recv()) is not None:
            got = self.check(str(sample.key_expr), sample.payload.to_bytes() if len(sample.payload) <= MAX_SAMPLE_BYTES
                             else None, None if sample.attachment is None else sample.attachment.to_bytes())
            if got is not None:
                out.append(got)
        return out

    def check(self, keyexpr: str, payload: bytes | None,
              attachment: bytes | None) -> tuple[Any, Attachment | None] | None:
        """(message, attachment) of one sample (the attachment None on the bridge's wire), or None and the
        reason counted in `dropped`."""
        if self.node.bridge:
            return self._check_bridged(keyexpr, payload)
        try:
            if payload is None:
                raise WireError("oversized", f"more than {MAX_SAMPLE_BYTES} bytes")
            key = parse_data_key(keyexpr)
            if key.dds_type != self.dds_type:
                raise WireError("type-name", f"{key.dds_type} on a {self.dds_type} topic")
            if key.type_hash != self.type_hash:
                raise WireError("type-hash", f"{key.type_hash} is not {self.ros_type}'s {self.type_hash}")
            att = decode_attachment(attachment)
            if att.sequence_number <= self.last_seq.get(att.gid, 0):
                raise WireError("sequence", f"sequence number {att.sequence_number} after "
                                f"{self.last_seq.get(att.gid, 0)} from the same publisher")
            msg = ros2msgs.decode(payload, self.ros_type, self.node.distribution)
        except WireError as exc:
            self.dropped[exc.reason] += 1
            return None
        self.last_seq[att.gid] = att.sequence_number
        self.received += 1
        return msg, att

    def _check_bridged(self, keyexpr: str, payload: bytes | None) -> tuple[Any, None] | None:
        try:
            if payload is None:
                raise WireError("oversized", f"more than {MAX_SAMPLE_BYTES} bytes")
            if keyexpr != self.keyexpr:
                raise WireError("data-key", f"{keyexpr!r} is not {self.keyexpr!r}")
            msg = ros2msgs.decode(payload, self.ros_type, self.node.distribution)
        except WireError as exc:
            self.dropped[exc.reason] += 1
            return None
        self.received += 1
        return msg, None

    def close(self) -> None:
        if self._live is not None:
            self._live.undeclare()
        self._sub.undeclare()


class Ros2Node:
    """One ROS 2 node (namespace, name) in a domain, on a Zenoh session that stays the caller's.
    `now_ns`: the source timestamps of what it publishes (injected; the wall clock in a process)."""

    def __init__(self, session: zenoh.Session, domain_id: int, namespace: str, name: str,
                 now_ns: Callable[[], int], *, node_id: int = 0,
                 distribution: str = ros2msgs.DEFAULT_DISTRIBUTION, wire: str = "rmw_zenoh",
                 bridge_namespace: str = "", announce: bool = False) -> None:
        """wire "bridge": zenoh-bridge-ros2dds' keys (under `bridge_namespace`), no rmw_zenoh token;
        `announce`: declare a bridge's route tokens for its publishers and subscriptions."""
        self.session, self.domain_id, self.name, self.now_ns = session, domain_id, name, now_ns
        self.namespace = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self.distribution = distribution
        self.node_id = node_id
        self.zid = str(session.info.zid())
        self.bridge = wire == "bridge"
        self.bridge_namespace = "/" + bridge_namespace.strip("/")
        self.announce = announce
        self._entities = 0
        self._closing: list[Any] = []
        node = self._token(EntityKind.NODE, None).keyexpr
        self._node_token = None if self.bridge else session.liveliness().declare_token(node)

    def data_keyexpr(self, topic: str, ros_type: str) -> str:
        """Where a topic's samples go on this node's wire."""
        if self.bridge:
            return bridge_data_key(topic, self.bridge_namespace)
        return data_key(self.domain_id, topic, ros_type, ros2msgs.type_hash(ros_type, self.distribution)).keyexpr

    def token_keyexpr(self, token: Token, kind: EntityKind, keyexpr: str, ros_type: str, qos: QoS) -> str | None:
        """The liveliness token an entity declares: rmw_zenoh's, a bridge's route (announce), or none."""
        if not self.bridge:
            return token.keyexpr
        if not self.announce:
            return None
        return (f"@/{self.zid}/@ros2_lv/{kind.value}/{keyexpr.replace('/', BRIDGE_SLASH)}/"
                f"{ros_type.replace('/', BRIDGE_SLASH)}/{bridge_qos_keyexpr(qos, self._user_data_hash(ros_type))}")

    def _user_data_hash(self, ros_type: str) -> str | None:
        """The type hash a bridge's route token carries: the DDS USER_DATA that rmw writes from Iron on."""
        return None if self.distribution == "humble" else ros2msgs.type_hash(ros_type, self.distribution)

    def _token(self, kind: EntityKind, topic: TopicInfo | None) -> Token:
        """The next entity's token: the node is entity 0, its publishers and subscriptions 1, 2, ..."""
        entity_id = self._entities
        self._entities += 1
        return Token(self.domain_id, self.zid, self.node_id, entity_id, kind, "/", self.namespace, self.name, topic)

    def _info(self, topic: str, ros_type: str, qos: QoS) -> TopicInfo:
        return TopicInfo(topic, dds_type_name(ros_type), ros2msgs.type_hash(ros_type, self.distribution), qos)

    def publisher(self, topic: str, ros_type: str, qos: QoS = DEFAULT_QOS) -> Ros2Publisher:
        """A publisher on a fully qualified topic ('/r1/cmd_vel')."""
        pub = Ros2Publisher(self, topic, ros_type, self._token(EntityKind.PUBLISHER, self._info(topic, ros_type, qos)),
                            qos)
        self._closing.append(pub)
        return pub

    def subscription(self, topic: str, ros_type: str, qos: QoS = DEFAULT_QOS,
                     handover: tuple[asyncio.AbstractEventLoop, Callable[[], float]] | None = None) -> Ros2Subscription:
        sub = Ros2Subscription(self, topic, ros_type, self._token(EntityKind.SUBSCRIPTION,
                                                                  self._info(topic, ros_type, qos)), handover, qos)
        self._closing.append(sub)
        return sub

    def close(self) -> None:
        for entity in reversed(self._closing):
            entity.close()
        self._closing.clear()
        if self._node_token is not None:
            self._node_token.undeclare()
