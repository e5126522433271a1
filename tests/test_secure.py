"""`pathsync up --secure`: credentials, the router's access control and TLS, with real processes on loopback.

A real router (`pathsync router`, given its config file by $PATHSYNC_ZENOH_EXTRA
as the launcher does) runs on a free port with a fresh `SecretsDir` of the paper
scenario; the test opens real Zenoh sessions with the credentials of the fleet's
processes, and starts a real agent process.  The last tests run the whole secure
fleet with `pathsync up --secure`.
"""

from __future__ import annotations

import json
import os
import queue
import re
import stat
import time
from pathlib import Path

import msgpack
import pytest
import zenoh

from agent.messages import SMessage, alive_key, epoch_key, s_key, telemetry_key
from agent.zconfig import EXTRA_ENV, ExtraConfigError, env_extra, zenoh_config
from fleetutil import children_of, pathsync, read_json
from sim.fleet.launcher import FleetOptions, free_port, run_fleet
from sim.scenario import load_scenario
from sim.fleet.secure import (CA_FILE, MONITOR, PEER_MODE_MESSAGE, RECORDER, ROUTER, PeerModeError, SecretsDir,
                        access_control, plan, robot_user)
from test_fleet import PAPER, check_paper_convergence

FLEET = "paper"  # scenarios/paper.toml: the ring r1 - r2 - r3 - r4 - r1


def client(sd: SecretsDir, ep: str, name: str | None, **changes) -> zenoh.Config:
    """A client config with the credentials of process `name` (None: only the CA, no credentials)."""
    assert sd.plan is not None
    entries = dict(sd.plan.clients[name]) if name else {"transport/link/tls/root_ca_certificate": str(sd.path / CA_FILE)}
    entries.update(changes)
    entries = {k: v for k, v in entries.items() if v is not None}
    return zenoh_config("client", connect=[ep], extra=entries)


def open_when_up(conf: zenoh.Config, timeout_s: float = 20.0) -> zenoh.Session:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


@pytest.fixture
def secure_router(procs):
    sc = load_scenario(PAPER)
    with SecretsDir(sc) as sd:
        ep = f"tls/127.0.0.1:{free_port()}"
        procs.start(pathsync("router", "--listen", ep), env=dict(os.environ, **sd.env(ROUTER)))
        # the router is up once the recorder's credentials get in
        open_when_up(client(sd, ep, RECORDER)).close()
        yield sc, sd, ep


def refused(conf: zenoh.Config) -> bool:
    try:
        zenoh.open(conf).close()
    except zenoh.ZError as exc:
        assert str(exc).startswith("Unable to connect to any of"), str(exc)
        return True
    return False


def test_a_session_without_credentials_cannot_connect(secure_router):
    _, sd, ep = secure_router
    assert refused(client(sd, ep, None))  # TLS is fine (it has the CA), but no username
    # the same with a password and no user, and with a user the router does not know
    assert refused(client(sd, ep, None, **{"transport/auth/usrpwd/password": sd.plan.clients[robot_user("r1")][
        "transport/auth/usrpwd/password"]}))
    assert refused(client(sd, ep, None, **{"transport/auth/usrpwd/user": "robot-r9",
                                           "transport/auth/usrpwd/password": "x"}))
    # with its own credentials r1 gets in, over TLS
    with zenoh.open(client(sd, ep, robot_user("r1"))) as session:
        assert [str(link.dst) for link in session.info.links()] == [ep]


def test_a_wrong_password_is_refused(secure_router):
    _, sd, ep = secure_router
    r1_password = sd.plan.clients[robot_user("r1")]["transport/auth/usrpwd/password"]
    assert refused(client(sd, ep, robot_user("r1"), **{"transport/auth/usrpwd/password": r1_password + "x"}))
    # another process's password does not open r1's account either
    assert refused(client(sd, ep, robot_user("r1"), **{"transport/auth/usrpwd/password":
                                           sd.plan.clients[robot_user("r2")]["transport/auth/usrpwd/password"]}))
    # and plain TCP, or TLS without our CA, does not reach the router at all
    assert refused(zenoh_config("client", connect=[ep.replace("tls/", "tcp/")], extra={
        k: v for k, v in sd.plan.clients[robot_user("r1")].items() if "tls" not in k}))
    assert refused(client(sd, ep, robot_user("r1"), **{"transport/link/tls/root_ca_certificate": None}))


def test_r2_publishing_on_r1s_key_reaches_no_one(procs, secure_router):
    """r2's real credentials, from an outside session, forge r1's s messages.  Listeners: the recorder
    (subscribed to the whole fleet), a real agent process r4 (r1's neighbour: it subscribes to r1's s),
    and r3 (not r1's neighbour).  Then r1's own credentials send the same kind of messages: those arrive."""
    sc, sd, ep = secure_router
    rec_q: queue.Queue = queue.Queue()
    tel_q: queue.Queue = queue.Queue()
    r3_q: queue.Queue = queue.Queue()
    with (open_when_up(client(sd, ep, RECORDER)) as rec, zenoh.open(client(sd, ep, MONITOR)) as mon,
          zenoh.open(client(sd, ep, robot_user("r1"))) as r1, zenoh.open(client(sd, ep, robot_user("r2"))) as r2,
          zenoh.open(client(sd, ep, robot_user("r3"))) as r3):
        rec.declare_subscriber(f"pathsync/{FLEET}/**", lambda s: rec_q.put((str(s.key_expr), s.payload.to_bytes())))
        rec_alive: list[str] = []
        rec.liveliness().declare_subscriber(alive_key(FLEET, "*"), lambda s: rec_alive.append(str(s.key_expr)),
                                            history=True)
        r2_alive: list[str] = []
        r2.liveliness().declare_subscriber(alive_key(FLEET, "*"), lambda s: r2_alive.append(str(s.key_expr)),
                                           history=True)
        mon.declare_subscriber(telemetry_key(FLEET, "r4"), lambda s: tel_q.put(s.payload.to_bytes()))
        r3.declare_subscriber(s_key(FLEET, "r1"), lambda s: r3_q.put(s.payload.to_bytes()))
        # r4's neighbours are r1 and r3: their tokens, each under its own name, let it start
        tokens = [r1.liveliness().declare_token(alive_key(FLEET, "r1")),
                  r3.liveliness().declare_token(alive_key(FLEET, "r3"))]
        agent = procs.start(pathsync("agent", PAPER, "--robot", "r4", "--connect", ep, "--epoch", "now",
                                     "--duration", "600"), env=dict(os.environ, **sd.env(robot_user("r4"))))
        first = msgpack.unpackb(tel_q.get(timeout=30), raw=False)  # r4 runs its control loop
        seen = time.monotonic()

        def now_s() -> float:  # r4's simulated time (time scale 1), for plausible time stamps
            return first["t"] + time.monotonic() - seen

        forged = r2.declare_publisher(s_key(FLEET, "r1"))
        forged_token = r2.liveliness().declare_token(alive_key(FLEET, "r9"))  # r2 may declare only its own token
        for k in range(100):
            t = now_s()
            # well-formed and plausible: r4 would take them, were they delivered
            forged.put(SMessage("r1", round(t / 0.01), 1.0 * t, t).encode())
            r2.put(epoch_key(FLEET), msgpack.packb({"epoch": 0.0}))  # and an epoch, which only the launcher may send
            time.sleep(0.01)
        real = r1.declare_publisher(s_key(FLEET, "r1"))
        real_seqs = []
        time.sleep(0.5)
        for k in range(50):
            t = now_s()
            real_seqs.append(max(round(t / 0.01), real_seqs[-1] + 1 if real_seqs else 0))
            real.put(SMessage("r1", real_seqs[-1], 1.0 * t, t).encode())
            time.sleep(0.01)
        time.sleep(1.5)
        last = first
        while not tel_q.empty():
            last = msgpack.unpackb(tel_q.get(), raw=False)
        got = []
        while not rec_q.empty():
            got.append(rec_q.get())
        # nor can r2 query its way to r4's token: the answer holds only what its session already knows
        r2_query = [str(r.ok.key_expr) for r in r2.liveliness().get(alive_key(FLEET, "*"), timeout=1.0) if r.ok]
        forged_token.undeclare()
        for tok in tokens:
            tok.undeclare()
        agent.terminate()
        assert agent.wait(timeout=15) == 0
    r1_seqs = [msgpack.unpackb(p, raw=False)["seq"] for k, p in got if k == s_key(FLEET, "r1")]
    # the recorder heard r1's 50 messages and not one of r2's 100, nor r2's epoch
    assert r1_seqs == real_seqs
    assert not [k for k, _ in got if k == epoch_key(FLEET)]
    # it did hear the agent r4, whose keys its rules allow
    assert any(k == s_key(FLEET, "r4") for k, _ in got)
    # r4 took r1's 50 and nothing else: r2's forgeries never reached its receive path, not even to be dropped
    assert last["rx"] == {"r1": 50}, (last["rx"], last["drops"])
    assert last["drops"] == {}
    # r3 is not r1's neighbour: it may not even subscribe to r1's s
    assert r3_q.empty()
    # r2's token under another name was refused at the router; the real ones came through
    assert alive_key(FLEET, "r9") not in rec_alive
    assert {alive_key(FLEET, r) for r in ("r1", "r3", "r4")} <= set(rec_alive)
    # and r2 sees the liveliness of its neighbours r1 and r3 only (and its own forgery, locally), not r4's
    assert set(r2_alive) == {alive_key(FLEET, r) for r in ("r1", "r3", "r9")}
    assert alive_key(FLEET, "r4") not in r2_query and set(r2_query) <= set(r2_alive)


def test_the_access_control_table_names_only_own_and_neighbour_keys():
    sc = load_scenario(PAPER)
    acl = access_control(sc)
    assert acl["default_permission"] == "deny"
    assert [s["usernames"] for s in acl["subjects"]] == [[robot_user(r)] for r in sc.robot_ids] + [[RECORDER], [MONITOR]]
    rules = {r["id"]: r for r in acl["rules"]}
    for robot in sc.robot_ids:
        u = robot_user(robot)
        puts = [k for r in rules.values() if r["id"].startswith(u + "/") and r["flows"] == ["ingress"]
                and "put" in r["messages"] for k in r["key_exprs"]]
        assert sorted(puts) == sorted([s_key(FLEET, robot), telemetry_key(FLEET, robot), f"pathsync/{FLEET}/events"])
        heard = rules[f"{u}/hear"]["key_exprs"]
        assert sorted(heard) == sorted([s_key(FLEET, j) for j in sc.topology.neighbours(robot)] + [epoch_key(FLEET)])
    # the recorder puts nothing
    assert not [r for r in acl["rules"] if r["id"].startswith(RECORDER + "/") and r["flows"] == ["ingress"]
                and "put" in r["messages"]]


def test_plans_draw_fresh_passwords_and_never_show_them():
    sc = load_scenario(PAPER)
    a, b = plan(sc, secrets_dir="x"), plan(sc, secrets_dir="x")  # same scenario, same seed
    pw = [c["transport/auth/usrpwd/password"] for c in a.clients.values()]
    assert len(set(pw)) == len(pw) == 6
    assert not set(pw) & {c["transport/auth/usrpwd/password"] for c in b.clients.values()}
    assert all(len(p) >= 32 and ":" not in p for p in pw)
    assert not any(p in repr(a) or p in json.dumps(a.summary()) for p in pw)
    assert not any(p in json.dumps(a.router) for p in pw)  # the router has the dictionary file, by path


def test_robots_named_like_the_other_processes_get_their_own_accounts(tmp_path):
    from test_agent_wire import scenario

    text = scenario(tmp_path).read_text()
    for old, new in (("r1", "recorder"), ("r2", "monitor"), ("r3", "router")):
        text = text.replace(f'"{old}"', f'"{new}"').replace(f"robots.{old}", f"robots.{new}")
    (tmp_path / "named.toml").write_text(text)
    sc = load_scenario(tmp_path / "named.toml")
    assert sc.robot_ids == ("recorder", "monitor", "router")
    p = plan(sc, secrets_dir="x")
    assert sorted(p.clients) == sorted(p.users) == ["monitor", "recorder", "robot-monitor", "robot-recorder",
                                                    "robot-router"]
    assert len(p.files) == 1 + 1 + 5  # users.txt, router.json and one file per user
    assert len({c["transport/auth/usrpwd/password"] for c in p.clients.values()}) == 5


def test_secrets_dir_is_private_and_removed(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    with SecretsDir(load_scenario(PAPER)) as sd:
        assert sd.path.parent == tmp_path
        assert stat.S_IMODE(sd.path.stat().st_mode) == 0o700
        names = sorted(p.name for p in sd.path.iterdir())
        assert names == sorted(["users.txt", "router.json", "recorder.json", "monitor.json", "ca.pem", "router.pem",
                                "router.key", *(f"robot-r{i}.json" for i in range(1, 5))])
        assert {p.name: stat.S_IMODE(p.stat().st_mode) for p in sd.path.iterdir()} == {n: 0o600 for n in names}
        path = sd.path
    assert not path.exists()


def test_a_bad_extra_config_file_is_one_clear_error(tmp_path, monkeypatch):
    bad = tmp_path / "x.json"
    bad.write_text("[1, 2]")
    monkeypatch.setenv(EXTRA_ENV, str(bad))
    with pytest.raises(ExtraConfigError, match=rf"^PATHSYNC_ZENOH_EXTRA: {re.escape(str(bad))} is not a JSON object$"):
        env_extra()
    monkeypatch.setenv(EXTRA_ENV, str(tmp_path / "missing.json"))
    with pytest.raises(ExtraConfigError, match=r"^PATHSYNC_ZENOH_EXTRA: cannot read .*missing\.json: \[Errno 2\]"):
        env_extra()


def test_peer_mode_with_secure_is_refused(procs, tmp_path):
    p = procs.start(pathsync("up", PAPER, "--secure", "--mode", "peer", "--out", str(tmp_path / "run")))
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 2
    assert out.decode() == f"pathsync up: {PEER_MODE_MESSAGE}\n"
    assert not (tmp_path / "run").exists()
    with pytest.raises(PeerModeError, match=r"^--secure needs --mode client: the router enforces the access "
                                            r"control, and peer mode has no router$"):
        run_fleet(load_scenario(PAPER), tmp_path / "run", FleetOptions(mode="peer", secure=True))


def test_the_secure_fleet_converges_and_keeps_its_secrets_out_of_the_run(procs, tmp_path):
    secrets_tmp = tmp_path / "tmp"  # the launcher's private directory lands here: we can watch it
    secrets_tmp.mkdir()
    out = tmp_path / "run"
    p = procs.start(pathsync("up", PAPER, "--secure", "--out", str(out), "--time-scale", "5"),
                    env=dict(os.environ, TMPDIR=str(secrets_tmp)))
    seen: dict[str, int] = {}
    passwords: list[str] = []
    cmdlines: list[bytes] = []
    while p.poll() is None:
        dirs = list(secrets_tmp.glob("pathsync-secure-*"))
        if dirs and not passwords:
            d = dirs[0]
            try:
                seen = {f.name: stat.S_IMODE(f.stat().st_mode) for f in d.iterdir()} | {
                    ".": stat.S_IMODE(d.stat().st_mode)}
                passwords = [line.split(":", 1)[1] for line in (d / "users.txt").read_text().splitlines()]
            except FileNotFoundError:
                pass
        if passwords and len(cmdlines) < 7:
            kids = children_of(p.pid)
            if len(kids) == 7:  # router, recorder, the fork server, 4 agents
                try:
                    cmdlines = [Path(f"/proc/{k}/cmdline").read_bytes() for k in kids]
                except OSError:
                    pass
        time.sleep(0.1)
    output = p.stdout.read().decode(errors="replace")
    assert p.returncode == 0, output
    conv = check_paper_convergence(out)
    print("secure fleet:", conv)
    metrics = read_json(out / "metrics.json")
    assert metrics["final_spread"] < 1e-2
    assert all(abs(metrics["final_speed_mps"][r] - v) < 0.02 for r, v in zip(("r1", "r2", "r3", "r4"), (1, 2, 3, 4)))
    # every robot heard exactly its ring neighbours, through the router's rules
    sc = load_scenario(out / "scenario.toml")
    for r in sc.robot_ids:
        rx = metrics["robots"][r]["rx"]
        assert set(rx) == set(sc.topology.neighbours(r)) and min(rx.values()) > 1000, (r, rx)
    # the credentials were private files, outside the run directory, and are gone
    assert len(passwords) == 6, seen
    assert seen["."] == 0o700 and set(seen.values()) <= {0o700, 0o600} and "users.txt" in seen, seen
    assert list(secrets_tmp.iterdir()) == []
    assert len(cmdlines) == 7  # router, recorder, the fork server and 4 agents, seen running
    assert not any(pw.encode() in c for pw in passwords for c in cmdlines)
    meta = read_json(out / "meta.json")
    assert meta["secure"]["tls"] is True and meta["router_endpoint"].startswith("tls/127.0.0.1:")
    assert meta["secure"]["users"] == sorted([MONITOR, RECORDER, *(robot_user(r) for r in sc.robot_ids)])
    for f in [*out.rglob("*")]:
        if f.is_file():
            data = f.read_bytes()
            assert not any(pw.encode() in data for pw in passwords), f


def test_without_openssl_secure_says_so_and_leaves_nothing(tmp_path, monkeypatch):
    import tempfile

    from sim.fleet.secure import SecureError

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    with pytest.raises(SecureError, match=r"^--secure needs the openssl command to make TLS certificates "
                                          r"\(not found on PATH\)$"):
        with SecretsDir(load_scenario(PAPER)):
            pass
    assert list(tmp_path.iterdir()) == []
