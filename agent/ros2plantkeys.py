"""The Zenoh keys of a ROS 2 robot's loop (`[plant] kind = "ros2"`), on either wire, without any I/O:
what the robot process (the controller) and the robot (its stand-in, or the bridge in front of a DDS
robot) each put on, listen on, and declare as liveliness tokens.  agent.ros2plant and agent.ros2robot
open exactly these; sim.fleet.secure turns them into each one's access-control rules.

    wire        controller puts       controller hears          robot puts   robot hears
    rmw_zenoh   <d>/<ns>/cmd_vel/T/H  <d>/<ns>/odom/*/*         odom/...     <d>/<ns>/cmd_vel/*/*
    bridge      [<bns>/]<ns>/cmd_vel  [<bns>/]<ns>/odom         ...odom      ...cmd_vel

On rmw_zenoh's wire a subscription listens under any type and hash, so that a sample of the wrong
type reaches it and is dropped and counted rather than missed.  Token patterns leave out what a
session chooses for itself (its Zenoh id, node and entity ids, the QoS string) and fix the rest: the
namespace, the node name, the topic, its type and hash.  On the bridge's wire the controller declares
no token (a bridge's routes answer plain Zenoh publishers and subscribers), while the stand-in, in a
bridge's place, announces its routes as the bridge does (`@/<zid>/@ros2_lv/MP|MS/<key>/<type>/<qos>`).
"""

from __future__ import annotations

from dataclasses import dataclass

from agent.plant import PlantSpec
from agent.ros2wire import (ADMIN_SPACE, BRIDGE_SLASH, EntityKind, bridge_data_key, data_key, dds_type_name,
                            mangle)

CONTROLLER_NODE = "pathsync_controller"  # the robot process's node (agent.ros2plant)
ROBOT_NODE = "ros2_robot"  # the stand-in's node (agent.ros2robot)
ODOMETRY = "nav_msgs/msg/Odometry"


@dataclass(frozen=True)
class EndKeys:
    """One end of the loop: the data key it puts on, the key expression it subscribes to, and the key
    expressions its liveliness tokens fall under."""

    put: str
    hear: str
    tokens: tuple[str, ...]


@dataclass(frozen=True)
class PlantKeys:
    controller: EndKeys
    robot: EndKeys


def topic_of(namespace: str, topic: str) -> str:
    """'/r1/odom' of ('r1', 'odom'); '/odom' of ('', 'odom')."""
    return "/" + "/".join(p for p in (namespace.strip("/"), topic.strip("/")) if p)


def _rmw_token(domain_id: int, kind: EntityKind, ns: str, node: str, topic: str | None = None,
               ros_type: str | None = None, type_hash: str | None = None) -> str:
    parts = [ADMIN_SPACE, str(domain_id), "*", "*", "*", kind.value, mangle("/"), mangle(ns), mangle(node)]
    if topic is not None:
        assert ros_type is not None and type_hash is not None
        parts += [mangle(topic), mangle(dds_type_name(ros_type)), mangle(type_hash), "*"]
    return "/".join(parts)


def _bridge_token(kind: EntityKind, key: str, ros_type: str) -> str:
    return f"@/*/@ros2_lv/{kind.value}/{key.replace('/', BRIDGE_SLASH)}/{ros_type.replace('/', BRIDGE_SLASH)}/*"


def plant_keys(robot: str, spec: PlantSpec, domain_id: int, hashes: dict[str, str]) -> PlantKeys:
    """The loop's keys for one robot.  `hashes`: ROS type -> RIHS01 hash (agent.ros2msgs.type_hash) of
    the odom and cmd_vel types."""
    ns = "/" + spec.namespace(robot) if spec.namespace(robot) else "/"
    odom, cmd = topic_of(ns, spec.odom_topic), topic_of(ns, spec.cmd_vel_topic)
    cmd_type = spec.cmd_vel_type
    if spec.wire == "bridge":
        bns = "/" + spec.bridge_namespace.strip("/")
        odom_key, cmd_key = bridge_data_key(odom, bns), bridge_data_key(cmd, bns)
        return PlantKeys(
            controller=EndKeys(cmd_key, odom_key, ()),
            robot=EndKeys(odom_key, cmd_key, (_bridge_token(EntityKind.PUBLISHER, odom_key, ODOMETRY),
                                              _bridge_token(EntityKind.SUBSCRIPTION, cmd_key, cmd_type))))

    def any_type(topic: str, ros_type: str) -> str:
        return data_key(domain_id, topic, ros_type, hashes[ros_type]).keyexpr.rsplit("/", 2)[0] + "/*/*"

    cmd_put = data_key(domain_id, cmd, cmd_type, hashes[cmd_type]).keyexpr
    odom_put = data_key(domain_id, odom, ODOMETRY, hashes[ODOMETRY]).keyexpr
    return PlantKeys(
        controller=EndKeys(cmd_put, any_type(odom, ODOMETRY), (
            _rmw_token(domain_id, EntityKind.NODE, ns, CONTROLLER_NODE),
            _rmw_token(domain_id, EntityKind.PUBLISHER, ns, CONTROLLER_NODE, cmd, cmd_type, hashes[cmd_type]),
            _rmw_token(domain_id, EntityKind.SUBSCRIPTION, ns, CONTROLLER_NODE, odom, ODOMETRY, hashes[ODOMETRY]))),
        robot=EndKeys(odom_put, any_type(cmd, cmd_type), (
            _rmw_token(domain_id, EntityKind.NODE, ns, ROBOT_NODE),
            _rmw_token(domain_id, EntityKind.PUBLISHER, ns, ROBOT_NODE, odom, ODOMETRY, hashes[ODOMETRY]),
            _rmw_token(domain_id, EntityKind.SUBSCRIPTION, ns, ROBOT_NODE, cmd, cmd_type, hashes[cmd_type]))))
