"""A ros2 robot behind zenoh-bridge-ros2dds (`wire = "bridge"`), commanded with TwistStamped, its odom
frame starting where it stands (`odom_origin = "start"`): the plant table's checks, the keys both ends
declare (agent.ros2plantkeys, which --secure's rules are made of), what crosses the wire (plain keys,
CDR, no attachment), the malformed samples dropped, and the loop through a stand-in over real Zenoh
sessions.  The bridge itself is not run (no ROS install here): its key mapping and route tokens are
taken from eclipse-zenoh/zenoh-plugin-ros2dds' sources (ros2_utils.rs, liveliness_mgt.rs)."""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from agent import ros2msgs
from agent.clock import ScaledWallClock, wall_ns
from agent.plant import PlantSpec
from agent.ros2plant import OdomAnchor, Ros2Drive, Ros2Plant, odom_state
from agent.ros2plantkeys import plant_keys
from agent.ros2robot import StandIn, StandInOptions
from agent.zconfig import zenoh_config
from test_ros2_robots import check

REPO = Path(__file__).resolve().parent.parent
ODOM = ros2msgs.ODOMETRY
STAMPED = ros2msgs.TWIST_STAMPED
BRIDGED = PlantSpec(kind="ros2", interface="velocity", wire="bridge", bridge_namespace="lab", cmd_vel_type=STAMPED,
                    odom_origin="start", speed_lag_s=0.05, yaw_rate_lag_s=0.05)
HASHES = {t: ros2msgs.type_hash(t) for t in (ODOM, ros2msgs.TWIST, STAMPED)}


@pytest.mark.parametrize("plant, line", [
    ('kind = "ros2"\nwire = "dds"\n', "plant.wire: must be one of 'rmw_zenoh', 'bridge', got 'dds'"),
    ('kind = "ros2"\ncmd_vel_type = "geometry_msgs/msg/TwistStampd"\n', "plant.cmd_vel_type: must be one of "
     "'geometry_msgs/msg/Twist', 'geometry_msgs/msg/TwistStamped', got 'geometry_msgs/msg/TwistStampd' (did you "
     "mean 'geometry_msgs/msg/TwistStamped'?)"),
    ('kind = "ros2"\nbridge_namespace = "lab"\n', 'plant.bridge_namespace: applies to wire = "bridge" only'),
    ('kind = "ros2"\nwire = "bridge"\nbridge_namespace = "lab/2x"\n', "plant.bridge_namespace: must be a ROS name"),
    ('kind = "ros2"\nodom_origin = "boot"\n', "plant.odom_origin: must be one of 'scenario', 'start', got 'boot'"),
    ('kind = "sampled"\nwire = "bridge"\n', 'plant.wire: does not apply to kind = "sampled"'),
])
def test_a_bad_bridge_field_is_one_line_and_exit_2(tmp_path: Path, plant: str, line: str) -> None:
    r = check(tmp_path, plant)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{tmp_path / 's.toml'}: {line}"), lines


def test_the_scenario_reads_the_bridge_fields_and_resolves_them() -> None:
    from sim.scenario import load_scenario

    sc = load_scenario(REPO / "scenarios/plants/turtlebot4.toml")
    spec = sc.robot("r2").plant
    assert (spec.kind, spec.wire, spec.bridge_namespace, spec.cmd_vel_type, spec.odom_origin) == \
        ("ros2", "bridge", "", STAMPED, "start")
    assert sc.to_dict()["robots"]["r2"]["plant"]["wire"] == "bridge"


def test_the_keys_of_both_ends_on_each_wire() -> None:
    k = plant_keys("r1", BRIDGED, 0, HASHES)
    assert (k.controller.put, k.controller.hear, k.controller.tokens) == ("lab/r1/cmd_vel", "lab/r1/odom", ())
    assert (k.robot.put, k.robot.hear) == ("lab/r1/odom", "lab/r1/cmd_vel")
    assert k.robot.tokens == ("@/*/@ros2_lv/MP/lab§r1§odom/nav_msgs§msg§Odometry/*",
                              "@/*/@ros2_lv/MS/lab§r1§cmd_vel/geometry_msgs§msg§TwistStamped/*")
    r = plant_keys("r1", PlantSpec(kind="ros2", interface="velocity", ros_namespace="tb4_1"), 7, HASHES)
    assert r.controller.put == f"7/tb4_1/cmd_vel/geometry_msgs::msg::dds_::Twist_/{HASHES[ros2msgs.TWIST]}"
    assert r.controller.hear == "7/tb4_1/odom/*/*" and r.robot.hear == "7/tb4_1/cmd_vel/*/*"
    assert r.controller.tokens[0] == "@ros2_lv/7/*/*/*/NN/%/%tb4_1/pathsync_controller"


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def sessions():
    """Two peer sessions on loopback, the second connected to the first's free port; closed even on failure."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = zenoh.open(zenoh_config("peer", listen=[ep]))
    try:
        b = zenoh.open(zenoh_config("peer", connect=[ep]))
        try:
            time.sleep(0.2)
            yield a, b
        finally:
            b.close()
    finally:
        a.close()


@pytest.mark.parametrize("spec", [BRIDGED, PlantSpec(kind="ros2", interface="velocity", cmd_vel_type=STAMPED)],
                         ids=["bridge", "rmw_zenoh"])
def test_each_end_declares_what_plant_keys_says(sessions, spec: PlantSpec) -> None:
    a, b = sessions
    seen: set[str] = set()
    probes = [a.liveliness().declare_subscriber(k, lambda s: seen.add(str(s.key_expr)), history=True)
              for k in ("@ros2_lv/**", "@/*/@ros2_lv/**")]  # no wildcard matches a chunk that starts with "@"
    keys = plant_keys("r1", spec, 0, HASHES)
    patterns = keys.controller.tokens + keys.robot.tokens
    drive = Ros2Drive(b, "r1", spec, 0, Ros2Plant((0.0,) * 5), wall_ns)
    assert (drive.cmd.keyexpr, drive.odom.keyexpr) == (keys.controller.put, keys.controller.hear)
    standin = StandIn(StandInOptions("r1", "r1", replace(spec, kind="sampled"), (0.0,) * 5, rate_hz=50.0),
                      ScaledWallClock(time.time()))

    async def main() -> None:
        task = asyncio.create_task(standin.run(b))
        for _ in range(200):
            if len(seen) >= len(patterns):
                break
            await asyncio.sleep(0.02)
        standin.stop.set()
        await task

    asyncio.run(main())
    drive.close()
    for p in probes:
        p.undeclare()
    assert len(seen) == len(patterns), seen
    for pattern in patterns:
        assert any(zenoh.KeyExpr(pattern).includes(zenoh.KeyExpr(k)) for k in seen), (pattern, seen)
    for k in seen:
        assert any(zenoh.KeyExpr(p).includes(zenoh.KeyExpr(k)) for p in patterns), k


def test_on_the_bridge_wire_cmd_vel_is_plain_cdr_and_malformed_odom_is_dropped(sessions) -> None:
    a, b = sessions
    got: list[tuple[str, bytes, object]] = []
    raw = a.declare_subscriber("lab/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes(), s.attachment)))
    drive = Ros2Drive(b, "r1", BRIDGED, 0, Ros2Plant((10.0, 5.0, 1.0, 0.0, 0.0)), lambda: 1_500_000_000)
    time.sleep(0.3)
    drive.command(0.75, -0.25)
    for _ in range(100):
        if got:
            break
        time.sleep(0.02)
    key, payload, att = got[0]
    assert key == "lab/r1/cmd_vel" and att is None
    msg = ros2msgs.decode(payload, STAMPED)
    assert ros2msgs.twist_values(msg) == (0.75, -0.25) and msg.header.frame_id == "base_link"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    sub = drive.odom
    good = ros2msgs.encode(ros2msgs.odometry(0, 1.0, 0.0, 0.5, 0.2, 0.0, "odom", "base_link"), ODOM)
    twist = ros2msgs.encode(ros2msgs.twist(1.0, 0.0), ros2msgs.TWIST)
    assert sub.check("lab/r1/odom", twist, None) is None  # a Twist on odom: rosbags refuses its size
    assert sub.check("lab/r1/odom", good[:-9], None) is None
    assert sub.check("lab/r1/odom", None, None) is None
    assert sub.check("lab/r2/odom", good, None) is None
    assert dict(sub.dropped) == {"cdr": 2, "oversized": 1, "data-key": 1}
    msg, none = sub.check("lab/r1/odom", good, b"\x01" * 33)  # an attachment is not looked at
    assert none is None and odom_state(msg) == pytest.approx((1.0, 0.0, 0.5, 0.2, 0.0))
    raw.undeclare()
    drive.close()


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-100, 100)] * 2, st.floats(-3.1, 3.1)),
       st.tuples(*[st.floats(-100, 100)] * 2, st.floats(-3.1, 3.1)),
       st.tuples(*[st.floats(-50, 50)] * 2, st.floats(-3.1, 3.1)))
def test_the_odom_anchor_puts_the_first_odom_at_the_start_and_is_rigid(start, first, later) -> None:
    anchor = OdomAnchor.of(start, first)
    at = anchor.apply((*first, 1.0, 0.5))
    assert at[:2] == pytest.approx(start[:2], abs=1e-9) and math.remainder(at[2] - start[2], 2 * math.pi) == \
        pytest.approx(0.0, abs=1e-9)
    assert at[3:] == (1.0, 0.5)  # the twist is the body's: untouched
    p, q = anchor.apply((*first, 0, 0)), anchor.apply((*later, 0, 0))
    assert math.dist(p[:2], q[:2]) == pytest.approx(math.dist(first[:2], later[:2]), abs=1e-9)
    back = anchor.inverse(q[:3])
    assert back[:2] == pytest.approx(later[:2], abs=1e-9)


def test_the_loop_through_a_bridged_standin_measures_the_robot_in_the_scenarios_frame(sessions) -> None:
    """The stand-in publishes odom from (0, 0, 0) (a robot booted where it stands); the controller reads
    it back at the robot's scenario pose and drives it; what it measures is the stand-in's true state."""
    a, b = sessions
    initial = (3.0, -2.0, 2.5, 0.0, 0.0)
    odoms: list[tuple[float, float, float]] = []
    raw = a.declare_subscriber("lab/r1/odom", lambda s: odoms.append(odom_state(ros2msgs.decode(
        s.payload.to_bytes(), ODOM))[:3]))
    opts = StandInOptions("r1", "r1", replace(BRIDGED, kind="sampled"), initial, rate_hz=50.0, duration_s=1.5)

    async def main() -> tuple[StandIn, Ros2Plant, Ros2Drive]:
        standin = StandIn(opts, ScaledWallClock(time.time()))
        plant = Ros2Plant(initial)
        drive = Ros2Drive(b, "r1", BRIDGED, 0, plant, wall_ns)
        task = asyncio.create_task(standin.run(a))
        try:
            for _ in range(200):
                await asyncio.sleep(0.01)
                if drive.poll(0.0):
                    break
            assert plant.state()[:3] == pytest.approx(initial[:3], abs=1e-9)
            for _ in range(int(1.5 * 50)):
                drive.command(1.0, 0.4)
                await asyncio.sleep(0.02)
                drive.poll(0.0)
            await asyncio.wait_for(task, 5.0)
            await asyncio.sleep(0.1)
            drive.poll(0.0)
        finally:
            drive.close()
        return standin, plant, drive

    standin, plant, drive = asyncio.run(main())
    raw.undeclare()
    assert odoms[0] == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    truth = standin.plant.state()
    measured = plant.state()
    assert math.dist(truth[:2], initial[:2]) > 0.8  # it drove
    anchor = drive.anchor  # the controller's, from its first odom: the stand-in's own frame
    assert (anchor.X0, anchor.Y0, anchor.psi0) == pytest.approx(initial[:3], abs=1e-9)
    last = anchor.apply((*odoms[-1], 0.0, 0.0))
    assert measured[:2] == pytest.approx(last[:2], abs=1e-9)
    assert math.remainder(measured[2] - last[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # the last odom is the state before the stand-in's last step: one step of 1 m/s at 50 Hz behind
    assert 0.0 < math.dist(measured[:2], truth[:2]) <= 1.0 / 50 + 1e-3
    assert standin.cmd == (1.0, 0.4)


@pytest.mark.parametrize("args, line", [
    (["--router-listen", "tcp/0.0.0.0:99999"], "pathsync up: --router-listen: 'tcp/0.0.0.0:99999' is not an endpoint "
     "PROTOCOL/HOST:PORT (tcp, udp, tls or quic; e.g. tcp/0.0.0.0:7447)"),
    (["--router-listen", "0.0.0.0:7447"], "pathsync up: --router-listen: '0.0.0.0:7447' is not an endpoint"),
    (["--router-listen", "tcp/127.0.0.1:7447", "--mode", "peer"], "pathsync up: --router-listen: needs the one "
     "router of client mode, without --secure"),
])
def test_a_bad_router_listen_is_one_line_and_exit_2_before_anything_starts(tmp_path: Path, args: list[str],
                                                                          line: str) -> None:
    r = subprocess.run([sys.executable, "-m", "sim.cli", "up", "scenarios/paper.toml", "--out", str(tmp_path / "o"),
                        *args], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(line), lines
    assert not (tmp_path / "o").exists()
