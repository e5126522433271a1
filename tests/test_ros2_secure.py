"""`pathsync up --secure --ros2`: a robot may publish only its own ROS 2 topics and declare only its own
ROS 2 tokens.  A real router with the fleet's access control, real sessions with the fleet's credentials."""

from __future__ import annotations

import json
import os
import re
import subprocess
import time

import pytest
import zenoh

from agent import ros2msgs
from agent.messages import all_keys, s_key
from agent.config import Ros2Settings
from agent.ros2plantkeys import ODOMETRY, plant_keys
from agent.ros2topics import declared_keys, node_token
from fleetutil import REPO, pathsync, read_json
from sim.fleet.launcher import free_port
from sim.fleet.secure import (MONITOR, RECORDER, ROUTER, SecretsDir, access_control, node_topics, plan, robot_user,
                              ros2_keys, ros2_plant_keys, standin_user, standins, user_of)
from sim.scenario import load_scenario
from test_fleet import PAPER
from test_secure import client, open_when_up


def ros2_paper(mode: str = "rmw_zenoh"):
    sc = load_scenario(PAPER)
    return sc.replace(ros2=Ros2Settings(enabled=True, mode=mode))


def test_the_acl_lets_each_robot_put_only_its_own_ros2_keys():
    sc = ros2_paper()
    rules = {r["id"]: r for r in access_control(sc)["rules"]}
    for robot in sc.robot_ids:
        keys = declared_keys(sc.robot_config(robot), sc.ros2)
        assert sorted(rules[f"{robot_user(robot)}/ros2_send"]["key_exprs"]) == sorted(k for k, _ in keys.values())
        assert all(k.startswith(f"0/{robot}/") for k in rules[f"{robot_user(robot)}/ros2_send"]["key_exprs"])
        assert rules[f"{robot_user(robot)}/ros2_tokens"]["key_exprs"] == (
            [node_token(sc.robot_config(robot), sc.ros2).keyexpr] + [t for _, t in keys.values()])
    assert "robot-r1/ros2_send" not in {r["id"] for r in access_control(load_scenario(PAPER))["rules"]}
    bridge = ros2_paper("bridge")
    keys = {r["id"]: r for r in access_control(bridge)["rules"]}["robot-r2/ros2_send"]["key_exprs"]
    assert sorted(keys) == sorted(f"r2/{t}" for t in ("odom", "cmd_vel", "gamma", "s", "path"))


def test_r2_cannot_publish_on_r1s_ros2_topics_nor_claim_its_node(procs):
    sc = ros2_paper()
    r1_keys = declared_keys(sc.robot_config("r1"), sc.ros2)
    odom_key, odom_token = r1_keys["odom"]
    node = node_token(sc.robot_config("r1"), sc.ros2).keyexpr
    with SecretsDir(sc) as sd:
        ep = f"tls/127.0.0.1:{free_port()}"
        procs.start(pathsync("router", "--listen", ep), env=dict(os.environ, **sd.env(ROUTER)))
        heard: list[tuple[str, bytes]] = []
        tokens: list[str] = []
        with (open_when_up(client(sd, ep, RECORDER)) as rec, zenoh.open(client(sd, ep, robot_user("r1"))) as r1,
              zenoh.open(client(sd, ep, robot_user("r2"))) as r2):
            rec.declare_subscriber(odom_key, lambda s: heard.append((str(s.key_expr), s.payload.to_bytes())))
            rec.liveliness().declare_subscriber("@ros2_lv/0/**", lambda s: tokens.append(str(s.key_expr)), history=True)
            time.sleep(0.5)
            forged = r2.declare_publisher(odom_key)
            fake = [r2.liveliness().declare_token(node), r2.liveliness().declare_token(odom_token)]
            for _ in range(20):
                forged.put(b"forged")
                time.sleep(0.01)
            time.sleep(0.5)
            assert heard == [] and tokens == []  # refused at the router
            real = r1.declare_publisher(odom_key)
            own = [r1.liveliness().declare_token(node), r1.liveliness().declare_token(odom_token)]
            time.sleep(0.5)
            for _ in range(20):
                real.put(b"real")
                time.sleep(0.01)
            time.sleep(0.5)
            for t in fake + own:
                t.undeclare()
    assert [p for _, p in heard] == [b"real"] * 20
    assert sorted(set(tokens)) == sorted({node, odom_token})


# -- kind = "ros2" robots under --secure: the agent's end and the stand-in's end of each loop -----------
PLANTS = REPO / "scenarios" / "plants"
PAPER_ROS2, TURTLEBOT4 = PLANTS / "paper-ros2.toml", PLANTS / "turtlebot4.toml"


def rules_of(acl: dict, user: str) -> dict[str, dict]:
    """user's rules by id, without the user's prefix ('plant_send', ...)."""
    ids = next(p["rules"] for p in acl["policies"] if p["id"] == user)
    by_id = {r["id"]: r for r in acl["rules"]}
    return {rid.split("/", 1)[1]: by_id[rid] for rid in ids}


def ingress_puts(acl: dict, user: str) -> list[str]:
    return [k for r in rules_of(acl, user).values() if r["flows"] == ["ingress"] and "put" in r["messages"]
            for k in r["key_exprs"]]


@pytest.mark.parametrize("path", [PAPER_ROS2, TURTLEBOT4], ids=["rmw_zenoh", "bridge"])
def test_each_end_of_a_ros2_loop_gets_the_rules_of_its_own_keys(path):
    sc = load_scenario(path)
    acl = access_control(sc)
    plants = ros2_plant_keys(sc)
    assert sorted(plants) == list(sc.robot_ids)
    for robot in sc.robot_ids:
        spec = sc.robot(robot).plant
        hashes = {t: ros2msgs.type_hash(t, sc.ros2.distribution) for t in (ODOMETRY, spec.cmd_vel_type)}
        k = plant_keys(robot, spec, sc.ros2.domain_id, hashes)
        assert plants[robot] == k
        agent, standin = rules_of(acl, robot_user(robot)), rules_of(acl, standin_user(robot))
        for rules, end, other in ((agent, k.controller, k.robot), (standin, k.robot, k.controller)):
            assert rules["plant_send"]["key_exprs"] == [end.put]
            assert rules["plant_declare"]["key_exprs"] == [end.hear]
            assert rules["plant_hear"]["key_exprs"] == [end.hear]
            assert sorted(rules["plant_send_to"]["key_exprs"]) == sorted({end.put, other.hear})
            assert rules.get("plant_tokens", {"key_exprs": []})["key_exprs"] == list(end.tokens)
        # the stand-in has its loop's rules and nothing else: none of pathsync's keys
        assert sorted(standin) == ["plant_declare", "plant_hear", "plant_send", "plant_send_to", "plant_tokens"]
        assert not any(key.startswith("pathsync/") for r in standin.values() for key in r["key_exprs"])
    if path == TURTLEBOT4:  # plain keys behind the bridge; the agent declares no token there
        assert rules_of(acl, "robot-r3")["plant_send"]["key_exprs"] == ["r3/cmd_vel"]
        assert rules_of(acl, "standin-r3")["plant_send"]["key_exprs"] == ["r3/odom"]
        assert "plant_tokens" not in rules_of(acl, "robot-r3")
        assert rules_of(acl, "standin-r3")["plant_tokens"]["key_exprs"] == [
            "@/*/@ros2_lv/MP/r3§odom/nav_msgs§msg§Odometry/*",
            "@/*/@ros2_lv/MS/r3§cmd_vel/geometry_msgs§msg§TwistStamped/*"]
    else:
        assert rules_of(acl, "robot-r3")["plant_hear"]["key_exprs"] == ["0/r3/odom/*/*"]


@pytest.mark.parametrize("path, ros2", [(PAPER_ROS2, None), (TURTLEBOT4, None), (PAPER_ROS2, "rmw_zenoh"),
                                        (TURTLEBOT4, "bridge")])
def test_no_process_may_put_on_another_robots_loop_nor_on_its_own_robots_end(path, ros2):
    """Every put a user may make (its ingress put rules), against every data key of every loop: robot-i
    and standin-i reach only their own end of loop i; with [ros2] on, the agent's node is left without
    odom and cmd_vel (agent.process), so its node's keys do not take in its robot's odom."""
    sc = load_scenario(path)
    if ros2:
        sc = sc.replace(ros2=Ros2Settings(enabled=True, mode=ros2))
    acl = access_control(sc)
    plants = ros2_plant_keys(sc)
    for user in (u for s in acl["subjects"] for u in s["usernames"]):
        mine = ingress_puts(acl, user)
        for robot, k in plants.items():
            for key, owner in ((k.controller.put, robot_user(robot)), (k.robot.put, standin_user(robot))):
                may = any(zenoh.KeyExpr(m).intersects(zenoh.KeyExpr(key)) for m in mine)
                assert may == (user == owner), (user, key, mine)
    if ros2:
        assert sorted(ros2_keys(sc)["r1"][0]) == sorted(k for k, _ in declared_keys(
            sc.robot_config("r1"), sc.ros2, ("gamma", "s", "path")).values())
        assert node_topics(sc, "r1") == ("gamma", "s", "path")


def turtlebot4_text() -> str:
    """turtlebot4.toml's text, its topology named by an absolute path (for a copy elsewhere)."""
    ring = repr(str(REPO / "scenarios/topologies/ring4.toml"))
    return TURTLEBOT4.read_text().replace('"../topologies/ring4.toml"', ring)


def test_the_plan_makes_a_login_for_each_standin_it_starts(tmp_path):
    sc = load_scenario(TURTLEBOT4)
    p = plan(sc, secrets_dir="x")
    assert sorted(p.users) == sorted([MONITOR, RECORDER, *(f"{pre}-r{i}" for pre in ("robot", "standin")
                                                             for i in range(1, 5))])
    assert len({c["transport/auth/usrpwd/password"] for c in p.clients.values()}) == 10
    assert "standin-r2.json" in p.files and "standin-r2:" in p.files["users.txt"]
    assert user_of("ros2-robot", "r2") == "standin-r2" and user_of("agent", "r2") == "robot-r2"
    assert (user_of("router", "router"), user_of("recorder", "recorder")) == (ROUTER, RECORDER)
    with pytest.raises(ValueError, match=r"^--secure has no credentials for a 'live' process$"):
        user_of("live", "live")
    # r2 a real robot: no stand-in of it is started, none logs in
    text = turtlebot4_text()
    real = tmp_path / "real.toml"
    real.write_text(text + "\n[robots.r2.plant]\nstart_standin = false\n")
    sc = load_scenario(real)
    assert standins(sc) == ("r1", "r3", "r4")
    assert standin_user("r2") not in plan(sc, secrets_dir="x").users
    assert standin_user("r2") not in {s["id"] for s in access_control(sc)["subjects"]}


def test_secure_refuses_a_real_ros2_robot_in_one_line(tmp_path):
    text = turtlebot4_text()
    real = tmp_path / "real.toml"
    real.write_text(text.replace("start_standin = true ", "start_standin = false"))
    r = subprocess.run([*pathsync("up", str(real), "--secure", "--out", str(tmp_path / "run"))],
                       capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.splitlines() == [
        f"{real}: robots.r1.plant.start_standin: is false: --secure makes this run's credentials in a temporary "
        "directory, removed at the end, and a real robot's bridge or router cannot log in with them (run without "
        "--secure, or start_standin = true)"]
    assert not (tmp_path / "run").exists()
    r = subprocess.run([*pathsync("up", str(TURTLEBOT4), "--mode", "peer", "--out", str(tmp_path / "run"))],
                       capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.splitlines() == [f'{TURTLEBOT4}: robots.r1.plant: kind = "ros2" robots run in client mode on '
                                     "one host (not --mode peer, not --netns)"]


def until(cond, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.02)
    return cond()


def tell_everyone_of_every_subscriber(sd: SecretsDir) -> None:
    """The router's rules, plus: every user is told of every subscriber.  A session then sends its puts
    to the router whoever listens, as a client that ignores what it is told could: what is refused is
    refused by the ingress rules, not only because the forger never learnt that anyone listens."""
    assert sd.path is not None
    f = sd.path / f"{ROUTER}.json"
    router = json.loads(f.read_text())
    acl = router["access_control"]
    acl["rules"].append({"id": "told", "permission": "allow", "flows": ["egress"], "messages": ["declare_subscriber"],
                         "key_exprs": ["**"]})
    for p in acl["policies"]:
        p["rules"].append("told")
    f.write_text(json.dumps(router))


@pytest.mark.parametrize("path, told", [(PAPER_ROS2, False), (TURTLEBOT4, False), (TURTLEBOT4, True)],
                         ids=["rmw_zenoh", "bridge", "bridge-told-of-every-subscriber"])
def test_through_a_real_router_each_end_reaches_only_its_own_robots_other_end(procs, path, told):
    """robot-r1's cmd_vel reaches standin-r1, and its forged cmd_vel for r2 does not reach standin-r2;
    standin-r2's odom reaches robot-r2, standin-r1's forged odom for r2 does not; a stand-in's put on
    pathsync's s keys reaches neither the recorder nor the robot's neighbour.  Sessions subscribe as the
    two ends do (the patterns of agent.ros2plantkeys)."""
    sc = load_scenario(path)
    f, k1, k2 = sc.fleet, *(ros2_plant_keys(sc)[r] for r in ("r1", "r2"))
    heard: dict[str, list[tuple[str, bytes]]] = {n: [] for n in ("standin-r1", "standin-r2", "robot-r2", "recorder")}

    def into(name: str):
        return lambda s: heard[name].append((str(s.key_expr), s.payload.to_bytes()))

    def put_all(pubs, payload: bytes) -> None:
        for _ in range(20):
            for p in pubs:
                p.put(payload)
            time.sleep(0.01)

    with SecretsDir(sc) as sd:
        if told:
            tell_everyone_of_every_subscriber(sd)
        ep = f"tls/127.0.0.1:{free_port()}"
        procs.start(pathsync("router", "--listen", ep), env=dict(os.environ, **sd.env(ROUTER)))
        with (open_when_up(client(sd, ep, RECORDER)) as rec, zenoh.open(client(sd, ep, robot_user("r1"))) as r1,
              zenoh.open(client(sd, ep, robot_user("r2"))) as r2, zenoh.open(client(sd, ep, standin_user("r1"))) as s1,
              zenoh.open(client(sd, ep, standin_user("r2"))) as s2):
            subs = [s1.declare_subscriber(k1.robot.hear, into("standin-r1")),
                    s2.declare_subscriber(k2.robot.hear, into("standin-r2")),
                    r2.declare_subscriber(k2.controller.hear, into("robot-r2")),
                    r2.declare_subscriber(s_key(f, "r1"), into("robot-r2")),  # r1 is r2's neighbour
                    rec.declare_subscriber(all_keys(f), into("recorder"))]
            time.sleep(0.5)
            forged = [r1.declare_publisher(k2.controller.put),  # r2's cmd_vel
                      s1.declare_publisher(k2.robot.put),  # r2's odom
                      s1.declare_publisher(s_key(f, "r1")), s1.declare_publisher(s_key(f, "r2"))]
            time.sleep(0.5)
            put_all(forged, b"forged")
            time.sleep(0.5)
            assert heard == {n: [] for n in heard}  # refused at the router
            real = [r1.declare_publisher(k1.controller.put), s2.declare_publisher(k2.robot.put),
                    r1.declare_publisher(s_key(f, "r1"))]
            time.sleep(0.5)
            put_all(real, b"real")
            until(lambda: [len(heard[n]) for n in ("standin-r1", "robot-r2", "recorder")] == [20, 40, 20])
            for x in subs + forged + real:
                x.undeclare()
    assert heard["standin-r1"] == [(k1.controller.put, b"real")] * 20
    assert heard["standin-r2"] == []
    assert set(heard["robot-r2"]) == {(s_key(f, "r1"), b"real"), (k2.robot.put, b"real")}
    assert len(heard["robot-r2"]) == 40
    assert heard["recorder"] == [(s_key(f, "r1"), b"real")] * 20


TB4_SPEEDS = {"r1": 0.05, "r2": 0.10, "r3": 0.15, "r4": 0.20}  # r_i * va_hat (m/s)


def test_the_turtlebot4_fleet_converges_with_secure(procs, tmp_path):
    """`pathsync up scenarios/plants/turtlebot4.toml --secure`: four stand-ins on the bridge's wire, each
    logged in as its own user; the loops close through the router's rules and the fleet converges
    (spread 5e-3 at 60 s in the run this bound was set from, speeds within 0.3 %)."""
    out = tmp_path / "tb4"
    p = procs.start(pathsync("up", str(TURTLEBOT4), "--secure", "--time-scale", "5", "--duration", "60",
                             "--out", str(out)))
    output, _ = p.communicate(timeout=120)
    text = output.decode(errors="replace")
    assert p.returncode == 0, text
    metrics = read_json(out / "metrics.json")
    print("secure turtlebot4 fleet:", metrics["final_spread"], metrics["final_speed_mps"])
    assert metrics["final_spread"] < 1e-2, text
    for r, v in TB4_SPEEDS.items():
        assert abs(metrics["final_speed_mps"][r] - v) < 0.02 * v, (r, metrics["final_speed_mps"])
    meta = read_json(out / "meta.json")
    assert meta["secure"]["users"] == sorted([MONITOR, RECORDER, *(f"{pre}-{r}" for pre in ("robot", "standin")
                                                                  for r in TB4_SPEEDS)])
    assert meta["router_endpoint"].startswith("tls/127.0.0.1:")
    assert all(c["returncode"] in (0, -15) for c in meta["processes"]), meta["processes"]
    for r in TB4_SPEEDS:  # each stand-in took its robot's commands, 20 a second for 60 s
        log = (out / "logs" / f"{r}.ros2-robot.log").read_text()
        got = re.search(r"(\d+) cmd_vel received, dropped \{\}", log)
        assert got is not None and int(got.group(1)) > 1150, log
