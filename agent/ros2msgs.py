"""The ROS 2 messages a pathsync robot sends and reads, through rosbags' type store: CDR bytes and
RIHS01 hashes come from the maintained library, not from byte layouts written here.

The store is Jazzy's by default; the four types used (nav_msgs/msg/Odometry, nav_msgs/msg/Path,
geometry_msgs/msg/Twist, std_msgs/msg/Float64) hash the same in rosbags' Humble, Jazzy and Kilted
stores (tests/test_ros2wire.py checks it), so one fleet talks to all three.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Sequence

import numpy as np
from rosbags.typesys import Stores, get_typestore

from agent.ros2wire import WireError

ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"  # Jazzy's TurtleBot 4 (and ros2_control's diff drive) cmd_vel
PATH = "nav_msgs/msg/Path"
FLOAT64 = "std_msgs/msg/Float64"
DISTRIBUTIONS = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED}
DEFAULT_DISTRIBUTION = "jazzy"


@lru_cache(maxsize=None)
def typestore(distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    try:
        return get_typestore(DISTRIBUTIONS[distribution])
    except KeyError:
        raise ValueError(f"unknown ROS 2 distribution {distribution!r}; known: {', '.join(DISTRIBUTIONS)}") from None


@lru_cache(maxsize=None)
def type_hash(ros_type: str, distribution: str = DEFAULT_DISTRIBUTION) -> str:
    """The type's RIHS01 hash, `RIHS01_<64 hex>`, as rosbags computes it from the store's definitions."""
    return typestore(distribution).hash_rihs01(ros_type)


def encode(msg: Any, ros_type: str, distribution: str = DEFAULT_DISTRIBUTION) -> bytes:
    """CDR little-endian with its 4-byte encapsulation header, as rmw_zenoh puts it in a sample."""
    return bytes(typestore(distribution).serialize_cdr(msg, ros_type))


def decode(payload: bytes, ros_type: str, distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    """The message, or WireError("cdr") for bytes that are not a CDR `ros_type`."""
    if len(payload) < 4 or payload[0] != 0 or payload[1] not in (0, 1):
        raise WireError("cdr", f"{len(payload)} bytes without a CDR encapsulation header")
    try:
        return typestore(distribution).deserialize_cdr(payload, ros_type)
    except Exception as exc:  # rosbags raises struct.error, IndexError, ValueError, ... on bad bytes
        raise WireError("cdr", f"not a CDR {ros_type}: {type(exc).__name__}: {exc}") from None


@dataclass(frozen=True)
class Stamp:
    sec: int
    nanosec: int


def stamp_of(stamp_ns: int) -> Stamp:
    """builtin_interfaces/Time of a time in integer nanoseconds (non-negative)."""
    return Stamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


def stamp_ns(epoch_unix: float, t_s: float) -> int:
    """The header stamp of simulated time t_s after the epoch, in ns, without the float sum's loss
    (epoch + t in a double keeps only about 0.2 us)."""
    return round(epoch_unix * 1e9) + round(t_s * 1e9)


def ns_of(stamp: Any) -> int:
    """A builtin_interfaces/Time back in nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _header(ts: Any, stamp_ns: int, frame_id: str) -> Any:
    st = stamp_of(stamp_ns)
    return ts.types["std_msgs/msg/Header"](stamp=ts.types["builtin_interfaces/msg/Time"](sec=st.sec, nanosec=st.nanosec),
                                           frame_id=frame_id)


def _pose(ts: Any, x_m: float, y_m: float, theta_rad: float) -> Any:
    point = ts.types["geometry_msgs/msg/Point"](x=float(x_m), y=float(y_m), z=0.0)
    q = ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(theta_rad / 2), w=math.cos(theta_rad / 2))
    return ts.types["geometry_msgs/msg/Pose"](position=point, orientation=q)


def _vector3(ts: Any, x: float, y: float, z: float) -> Any:
    return ts.types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def twist(v_mps: float, omega_radps: float, distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    """geometry_msgs/Twist of a unicycle: linear.x forward speed, angular.z yaw rate."""
    ts = typestore(distribution)
    return ts.types[TWIST](linear=_vector3(ts, v_mps, 0.0, 0.0), angular=_vector3(ts, 0.0, 0.0, omega_radps))


def twist_stamped(stamp_ns: int, frame_id: str, v_mps: float, omega_radps: float,
                  distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    """geometry_msgs/TwistStamped: the unicycle twist in `frame_id` (the body frame), stamped."""
    ts = typestore(distribution)
    return ts.types[TWIST_STAMPED](header=_header(ts, stamp_ns, frame_id), twist=twist(v_mps, omega_radps, distribution))


def command(ros_type: str, stamp_ns: int, frame_id: str, v_mps: float, omega_radps: float,
            distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    """A cmd_vel of either type: Twist, or TwistStamped with its header."""
    if ros_type == TWIST_STAMPED:
        return twist_stamped(stamp_ns, frame_id, v_mps, omega_radps, distribution)
    return twist(v_mps, omega_radps, distribution)


def twist_values(msg: Any) -> tuple[float, float]:
    """(linear.x, angular.z) of a Twist or a TwistStamped."""
    tw = msg.twist if hasattr(msg, "twist") else msg
    return float(tw.linear.x), float(tw.angular.z)


def odometry(stamp_ns: int, x_m: float, y_m: float, theta_rad: float, v_mps: float, omega_radps: float,
             frame_id: str, child_frame_id: str, distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    """nav_msgs/Odometry: the pose in `frame_id`, the twist in the body frame `child_frame_id` (REP 105).
    The covariances are zero: the fleet publishes the state it measured, with no error model."""
    ts = typestore(distribution)
    pose = ts.types["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(ts, x_m, y_m, theta_rad),
                                                              covariance=np.zeros(36))
    tw = ts.types["geometry_msgs/msg/TwistWithCovariance"](twist=twist(v_mps, omega_radps, distribution),
                                                            covariance=np.zeros(36))
    return ts.types[ODOMETRY](header=_header(ts, stamp_ns, frame_id), child_frame_id=child_frame_id, pose=pose, twist=tw)


def path(stamp_ns: int, poses: Sequence[tuple[float, float, float]], frame_id: str,
         distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    """nav_msgs/Path through the (x, y, heading) poses."""
    ts = typestore(distribution)
    stamped = [ts.types["geometry_msgs/msg/PoseStamped"](header=_header(ts, stamp_ns, frame_id), pose=_pose(ts, x, y, h))
               for x, y, h in poses]
    return ts.types[PATH](header=_header(ts, stamp_ns, frame_id), poses=stamped)


def float64(value: float, distribution: str = DEFAULT_DISTRIBUTION) -> Any:
    return typestore(distribution).types[FLOAT64](data=float(value))


def yaw_of(msg: Any) -> float:
    """The yaw of an Odometry's (or Pose's) orientation quaternion."""
    q = msg.pose.pose.orientation if hasattr(msg, "pose") and hasattr(msg.pose, "pose") else msg.orientation
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
