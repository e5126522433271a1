"""`--secure`: per-process Zenoh credentials, the router's access-control rules and TLS certificates.

Every process of a fleet logs in to the router with its own username and
password (`transport/auth/usrpwd`); the router holds the dictionary of all of
them and applies `access_control` with `default_permission: "deny"`:

    robot-<id>  puts its own s and telemetry, the fleet's events, and declares its
                own liveliness token; subscribes to its neighbours' s keys and to the
                epoch, and sees the liveliness tokens of its neighbours only
    recorder    subscribes to everything of the fleet (data and liveliness); puts nothing
    monitor     (the launcher's own session) puts the epoch and events; subscribes to
                telemetry and liveliness
    standin-<id> the stand-in of a `kind = "ros2"` robot (`pathsync ros2-robot`, start_standin = true):
                puts its robot's odom, hears its cmd_vel, declares its robot's tokens; nothing of pathsync's

With ROS 2 on ([ros2] or `--ros2`), a robot may also put on its own ROS 2 data keys and declare its own
node and publisher tokens (agent.ros2topics.declared_keys: exact keys, its namespace and topics
only), and the recorder may hear them; no robot may put on another's ROS 2 topics.

A `kind = "ros2"` robot's agent and its stand-in each get the rules of their end of the loop, from
agent.ros2plantkeys.plant_keys (the one place these keys are made): the agent puts on its own
cmd_vel and hears its own odom, the stand-in the other way round, each declares the tokens of its
own end only.  No agent puts on another robot's cmd_vel, no stand-in on another's odom.

ACL flows are seen from the router: `ingress` is what a process sends to the
router (its puts, its declarations), `egress` what the router forwards to it.

`plan(sc, secrets_dir=...)` is pure apart from drawing the passwords: it returns
the Zenoh config entries of the router and of each process, and the text of the
files they name, for any deployment (this machine's `pathsync up`, or a compose
fleet whose containers see `secrets_dir` at another path).  `SecretsDir` writes
them with mode 0600 into a private (0700) temporary directory, makes the TLS
certificates with the `openssl` command, and removes it all at the end.

Credentials come from `secrets`, never from the scenario's seed, and are written
nowhere else: not into the run directory, the logs, or a command line.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.messages import all_keys, alive_key, epoch_key, events_key, s_key, telemetry_key
from agent.ros2plantkeys import ODOMETRY, EndKeys, PlantKeys, plant_keys
from agent.zconfig import EXTRA_ENV
from sim.scenario import Scenario

RECORDER = "recorder"
MONITOR = "monitor"
ROUTER = "router"
DICTIONARY_FILE = "users.txt"
CA_FILE = "ca.pem"
SERVER_CERT_FILE = "router.pem"
SERVER_KEY_FILE = "router.key"
TLS_HOSTS = ("localhost", "127.0.0.1")  # names the router's certificate is valid for


PEER_MODE_MESSAGE = ("--secure needs --mode client: the router enforces the access control, "
                     "and peer mode has no router")


class SecureError(RuntimeError):
    """The secure setup could not be made (no openssl, a certificate that failed)."""


class PeerModeError(ValueError):
    """--secure was asked for in peer mode, where no router could enforce the rules."""


def refuse_peer_mode() -> None:
    raise PeerModeError(PEER_MODE_MESSAGE)


def robot_user(robot: str) -> str:
    """The username of a robot's agent process: prefixed, so that a robot named 'recorder' is not the recorder."""
    return f"robot-{robot}"


def standin_user(robot: str) -> str:
    """The username of a ros2 robot's stand-in: a prefix no other user has ('robot-', 'recorder', 'monitor')."""
    return f"standin-{robot}"


def user_of(role: str, name: str) -> str:
    """The username (or ROUTER) of a launcher's child: role 'router', 'recorder', 'monitor', 'agent' or
    'ros2-robot' (name: the robot)."""
    named = {"router": ROUTER, "recorder": RECORDER, "monitor": MONITOR}
    if role in named:
        return named[role]
    by_robot = {"agent": robot_user, "ros2-robot": standin_user}
    if role not in by_robot:
        raise ValueError(f"--secure has no credentials for a {role!r} process")
    return by_robot[role](name)


def standins(sc: Scenario) -> tuple[str, ...]:
    """The robots whose stand-in `pathsync up` starts (kind = "ros2", start_standin = true)."""
    return tuple(r.id for r in sc.robots if r.plant.kind == "ros2" and r.plant.start_standin)


def _rule(rid: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def access_control(sc: Scenario, monitor_puts: tuple[str, ...] = ()) -> dict[str, Any]:
    """The router's `access_control` table for this scenario's fleet: default deny, one policy per process.

    `monitor_puts`: keys the monitor may put besides the epoch and events (a compose fleet's
    recorder, which plays the monitor, ends the run by a put on pathsync/<fleet>/done)."""
    f = sc.fleet
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def policy(user: str, own: list[dict[str, Any]]) -> None:
        rules.extend(own)
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": user, "rules": [r["id"] for r in own], "subjects": [user]})

    everything = [all_keys(f)]
    ros2 = ros2_keys(sc)
    plants = ros2_plant_keys(sc)
    for robot in sc.robot_ids:
        u = robot_user(robot)
        nb = list(sc.topology.neighbours(robot))
        hear = [s_key(f, j) for j in nb] + [epoch_key(f)]
        send = [s_key(f, robot), telemetry_key(f, robot), events_key(f)]
        policy(u, [
            _rule(f"{u}/send", "ingress", ["put"], send),
            _rule(f"{u}/send_to", "egress", ["declare_subscriber"], everything),
            _rule(f"{u}/token", "ingress", ["liveliness_token"], [alive_key(f, robot)]),
            # the agent's liveliness subscriber is one wildcard declaration (its history=True needs no
            # liveliness_query); the tokens it is sent are filtered below, so it sees only its neighbours
            _rule(f"{u}/declare", "ingress", ["declare_subscriber"], hear),
            _rule(f"{u}/declare_alive", "ingress", ["declare_liveliness_subscriber"],
                  [alive_key(f, "*")]),
            _rule(f"{u}/hear", "egress", ["put"], hear),
            *([_rule(f"{u}/see_alive", "egress", ["liveliness_token"], [alive_key(f, j) for j in nb])] if nb else []),
            *(_ros2_rules(u, *ros2[robot]) if robot in ros2 else []),
            *(_plant_rules(u, plants[robot].controller, plants[robot].robot) if robot in plants else []),
        ])
    for robot in standins(sc):
        u = standin_user(robot)
        policy(u, _plant_rules(u, plants[robot].robot, plants[robot].controller))
    ros2_data = [k for data, _ in ros2.values() for k in data]
    ros2_tokens = [k for _, tokens in ros2.values() for k in tokens]
    policy(RECORDER, [
        _rule(f"{RECORDER}/declare", "ingress", ["declare_subscriber", "declare_liveliness_subscriber"], everything),
        _rule(f"{RECORDER}/hear", "egress", ["put", "liveliness_token"], everything),
        *([_rule(f"{RECORDER}/ros2_declare", "ingress", ["declare_subscriber"], ros2_data),
           # a liveliness subscriber is one wildcard declaration; the tokens it is sent are the fleet's only
           _rule(f"{RECORDER}/ros2_declare_alive", "ingress", ["declare_liveliness_subscriber"],
                 [f"@ros2_lv/{sc.ros2.domain_id}/**" if sc.ros2.mode != "bridge" else "@/*/@ros2_lv/**"]),
           _rule(f"{RECORDER}/ros2_hear", "egress", ["put"], ros2_data),
           _rule(f"{RECORDER}/ros2_see", "egress", ["liveliness_token"], ros2_tokens)] if ros2 else []),
    ])
    telemetry = [telemetry_key(f, "*")]
    policy(MONITOR, [
        _rule(f"{MONITOR}/send", "ingress", ["put"], [epoch_key(f), events_key(f), *monitor_puts]),
        _rule(f"{MONITOR}/send_to", "egress", ["declare_subscriber"], everything),
        _rule(f"{MONITOR}/declare", "ingress", ["declare_subscriber"], telemetry),
        _rule(f"{MONITOR}/declare_alive", "ingress", ["declare_liveliness_subscriber"],
              [alive_key(f, "*")]),
        _rule(f"{MONITOR}/hear", "egress", ["put"], telemetry),
        _rule(f"{MONITOR}/see_alive", "egress", ["liveliness_token"], [alive_key(f, "*")]),
    ])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def ros2_keys(sc: Scenario) -> dict[str, tuple[list[str], list[str]]]:
    """robot -> (its ROS 2 data keys, its ROS 2 liveliness tokens), when the scenario runs ROS 2 (else {})."""
    if not sc.ros2.enabled:
        return {}
    from agent.ros2topics import declared_keys, node_token

    out = {}
    for robot in sc.robot_ids:
        cfg = sc.robot_config(robot)
        keys = declared_keys(cfg, sc.ros2, node_topics(sc, robot))
        node = [] if sc.ros2.mode == "bridge" else [node_token(cfg, sc.ros2).keyexpr]
        out[robot] = ([k for k, _ in keys.values()], node + [t for _, t in keys.values()])
    return out


def node_topics(sc: Scenario, robot: str) -> tuple[str, ...]:
    """The topics a robot's [ros2] node publishes: all of agent.ros2topics.TOPICS, but a ros2 plant's robot
    leaves odom and cmd_vel to its plant (agent.process: its robot's own topics, not the node's)."""
    from agent.ros2topics import TOPICS

    own = ("odom", "cmd_vel") if sc.robot(robot).plant.kind == "ros2" else ()
    return tuple(t for t in TOPICS if t not in own)


def ros2_plant_keys(sc: Scenario) -> dict[str, PlantKeys]:
    """robot -> the keys of both ends of its loop (agent.ros2plantkeys), for each kind = "ros2" robot.

    Their domain and type store are the [ros2] table's, also when [ros2] is not enabled (agent.process)."""
    from agent import ros2msgs

    out = {}
    for r in sc.robots:
        if r.plant.kind == "ros2":
            hashes = {t: ros2msgs.type_hash(t, sc.ros2.distribution) for t in (ODOMETRY, r.plant.cmd_vel_type)}
            out[r.id] = plant_keys(r.id, r.plant, sc.ros2.domain_id, hashes)
    return out


def _plant_rules(u: str, end: EndKeys, other: EndKeys) -> list[dict[str, Any]]:
    """One end of a ros2 robot's loop: it puts on its data key (and is told who listens there: the other
    end's subscriber), subscribes to its hear key and is sent what is put there, declares its own tokens."""
    return [_rule(f"{u}/plant_send", "ingress", ["put"], [end.put]),
            _rule(f"{u}/plant_send_to", "egress", ["declare_subscriber"], sorted({end.put, other.hear})),
            _rule(f"{u}/plant_declare", "ingress", ["declare_subscriber"], [end.hear]),
            _rule(f"{u}/plant_hear", "egress", ["put"], [end.hear]),
            *([_rule(f"{u}/plant_tokens", "ingress", ["liveliness_token"], list(end.tokens))] if end.tokens else [])]


def _ros2_rules(u: str, data: list[str], tokens: list[str]) -> list[dict[str, Any]]:
    """A robot's own ROS 2 keys: it puts on them (and is told who listens), and declares its own tokens."""
    return [_rule(f"{u}/ros2_send", "ingress", ["put"], data),
            _rule(f"{u}/ros2_send_to", "egress", ["declare_subscriber"], data),
            _rule(f"{u}/ros2_tokens", "ingress", ["liveliness_token"], tokens)]


@dataclass(frozen=True)
class SecurePlan:
    """Zenoh config entries (key path -> JSON value) of the router and of each process, and the files they name.

    `clients` is keyed by username: robot_user(id) for each robot, standin_user(id) for each stand-in the
    launcher starts, RECORDER and MONITOR.  `files` maps a file name
    in the secrets directory to its text (the users dictionary and one config file per process);
    the TLS certificates are not in it (`make_certificates` writes them)."""

    secrets_dir: str
    tls: bool
    router: dict[str, Any]
    clients: dict[str, dict[str, Any]]
    users: tuple[str, ...]  # every username (not secret)
    files: dict[str, str] = field(repr=False)

    def __repr__(self) -> str:  # never print a password
        return f"SecurePlan(secrets_dir={self.secrets_dir!r}, tls={self.tls}, users={sorted(self.users)})"

    def config_file(self, user: str) -> str:
        """The path (under secrets_dir) of the JSON config file of a user, or of ROUTER."""
        return os.path.join(self.secrets_dir, f"{user}.json")

    def scheme(self) -> str:
        return "tls" if self.tls else "tcp"

    def summary(self) -> dict[str, Any]:
        """What a run's meta.json records: what was enforced and who logged in, no secret."""
        return {"auth": "usrpwd", "access_control": "default deny, one policy per process", "tls": self.tls,
                "users": sorted(self.users), "credentials": "private temporary directory, removed at the end"}


def plan(sc: Scenario, *, secrets_dir: str, tls: bool = True, monitor_puts: tuple[str, ...] = ()) -> SecurePlan:
    """Credentials (fresh, from `secrets`), the ACL and the config entries of every process of this fleet.

    `secrets_dir` is where the processes will find the files, as they see it."""
    users = (*(robot_user(r) for r in sc.robot_ids), *(standin_user(r) for r in standins(sc)), RECORDER, MONITOR)
    passwords = {user: secrets.token_urlsafe(24) for user in users}  # [A-Za-z0-9_-]: never a ':'
    d = secrets_dir
    router: dict[str, Any] = {
        "transport/auth/usrpwd/dictionary_file": os.path.join(d, DICTIONARY_FILE),
        "access_control": access_control(sc, monitor_puts),
    }
    clients: dict[str, dict[str, Any]] = {
        user: {"transport/auth/usrpwd/user": user, "transport/auth/usrpwd/password": passwords[user]} for user in users}
    if tls:
        router["transport/link/tls/listen_certificate"] = os.path.join(d, SERVER_CERT_FILE)
        router["transport/link/tls/listen_private_key"] = os.path.join(d, SERVER_KEY_FILE)
        for c in clients.values():
            c["transport/link/tls/root_ca_certificate"] = os.path.join(d, CA_FILE)
    files = {DICTIONARY_FILE: "".join(f"{u}:{passwords[u]}\n" for u in users),
             f"{ROUTER}.json": json.dumps(router, indent=1) + "\n",
             **{f"{n}.json": json.dumps(c, indent=1) + "\n" for n, c in clients.items()}}
    return SecurePlan(secrets_dir=d, tls=tls, router=router, clients=clients, users=users, files=files)


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)


def make_certificates(directory: str | os.PathLike[str], hosts: tuple[str, ...] = TLS_HOSTS) -> None:
    """A throw-away CA and a router certificate signed by it, valid for `hosts`, with the `openssl` command.

    Writes CA_FILE, SERVER_CERT_FILE and SERVER_KEY_FILE (0600); the CA's key is deleted once it has signed."""
    openssl = shutil.which("openssl")
    if openssl is None:
        raise SecureError("--secure needs the openssl command to make TLS certificates (not found on PATH)")
    d = Path(directory)
    sans = ",".join(("IP:" if h.replace(".", "").isdigit() or ":" in h else "DNS:") + h for h in hosts)
    ext = d / "router.ext"
    _write_private(ext, f"subjectAltName={sans}\nbasicConstraints=critical,CA:FALSE\n"
                        "keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth\n")
    old = os.umask(0o077)  # every key openssl writes is private
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    steps = [
        [openssl, "req", "-x509", *ec, "-keyout", str(d / "ca.key"), "-out", str(d / CA_FILE), "-days", "2",
         "-subj", "/CN=pathsync run CA", "-addext", "basicConstraints=critical,CA:TRUE",
         "-addext", "keyUsage=critical,keyCertSign"],
        [openssl, "req", *ec, "-keyout", str(d / SERVER_KEY_FILE), "-out", str(d / "router.csr"),
         "-subj", f"/CN={hosts[0]}"],
        [openssl, "x509", "-req", "-in", str(d / "router.csr"), "-CA", str(d / CA_FILE), "-CAkey", str(d / "ca.key"),
         "-set_serial", str(secrets.randbits(63)), "-days", "2", "-extfile", str(ext), "-out", str(d / SERVER_CERT_FILE)],
    ]
    try:
        for cmd in steps:
            res = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True)
            if res.returncode != 0:
                last = (res.stderr.strip().splitlines() or ["no output"])[-1]
                raise SecureError(f"openssl {cmd[1]} failed: {last}")
    finally:
        os.umask(old)
        for tmp in ("ca.key", "router.csr", "router.ext"):
            (d / tmp).unlink(missing_ok=True)


class SecretsDir:
    """A private temporary directory holding a plan's files and certificates, removed on exit.

    `with SecretsDir(sc) as sd:` gives `sd.plan` (its `secrets_dir` is this directory) and
    `sd.env(user)`: the environment entry that points a child process at its own config file."""

    def __init__(self, sc: Scenario, *, tls: bool = True, hosts: tuple[str, ...] = TLS_HOSTS) -> None:
        self.sc = sc
        self.tls = tls
        self.hosts = hosts
        self.path: Path | None = None
        self.plan: SecurePlan | None = None

    def __enter__(self) -> "SecretsDir":
        self.path = Path(tempfile.mkdtemp(prefix="pathsync-secure-"))  # mode 0700, outside the run directory
        try:
            self.plan = plan(self.sc, secrets_dir=str(self.path), tls=self.tls)
            for name, text in self.plan.files.items():
                _write_private(self.path / name, text)
            if self.tls:
                make_certificates(self.path, self.hosts)
        except BaseException:
            self.remove()
            raise
        return self

    def env(self, user: str) -> dict[str, str]:
        assert self.plan is not None
        return {EXTRA_ENV: self.plan.config_file(user)}

    def remove(self) -> None:
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)

    def __exit__(self, *exc: object) -> None:
        self.remove()
