"""`pathsync compose SCENARIO --secure`: per-service secrets, no secret in the compose file, and the fleet on loopback.

The first tests read the generated file (PyYAML) and the secrets folder that `pathsync compose`
writes; no Docker engine.  The last one runs the generated services' commands as real
processes on loopback, each with the environment its service gets (its $PATHSYNC_ZENOH_EXTRA,
the container's /run/secrets/ replaced by the host folder the secrets were written to, as a
compose engine mounts them): a real router enforcing the ACL over TLS, `pathsync record-run`
(the monitor, with its `pathsync record` child logged in as the recorder) and four agents.
The only change from the containers: the router's certificate is also valid for 127.0.0.1
(in the containers it is valid for the service name `router` only; docker/e2e.sh runs those,
and this module checks the certificate names `router`).  The real engine, its secrets
mounts and a wrong password refused from inside a robot's container: docker/e2e.sh.
"""

from __future__ import annotations

import json
import os
import re
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from agent.zconfig import EXTRA_ENV, zenoh_config
from fleetutil import read_json
from sim.docker.compose import ComposeOptions, compose_spec
from agent.messages import done_key
from sim.docker.secrets import SECRETS_MOUNT, service_secrets, write_secrets
from sim.fleet.supervisor import free_port
from sim.scenario import load_scenario
from sim.fleet.secure import MONITOR, access_control
from test_cli import assert_no_traceback
from test_cli import pathsync as pathsync_exe
from test_fleet import check_paper_convergence
from test_secure import refused

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.toml"
K = "5"  # real time x 5: at x 10 the fleet missed a third of its deadlines on this shared 2-core machine
SECRET_FILES = sorted(["users.txt", "router.json", "recorder.json", "monitor.json", "ca.pem", "router.pem",
                       "router.key", *(f"robot-r{i}.json" for i in range(1, 5))])


def passwords(secrets: Path) -> list[str]:
    return [line.split(":", 1)[1] for line in (secrets / "users.txt").read_text().splitlines()]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """`pathsync compose scenarios/paper.toml --secure -o OUT/compose.yaml`: the file, parsed, and its secrets folder."""
    d = tmp_path_factory.mktemp("secure")
    res = pathsync_exe("compose", str(PAPER), "--secure", "-o", str(d / "compose.yaml"), cwd=d)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines() == [
        f"wrote the secrets of 7 processes to {d / 'secrets' / 'paper'}/ (0700, files 0600)",
        f"wrote {d / 'compose.yaml'}: 4 robots, router, recorder; network 172.29.56.0/24; tls, usrpwd, access control"]
    text = (d / "compose.yaml").read_text()
    return d, text, yaml.safe_load(text), d / "secrets" / "paper"


def test_each_service_mounts_only_its_own_secrets(generated):
    _, _, spec, _ = generated
    svc = spec["services"]
    assert sorted(spec["secrets"]) == SECRET_FILES
    assert {n: s["file"] for n, s in spec["secrets"].items()} == {n: f"./secrets/paper/{n}" for n in SECRET_FILES}
    for robot in ("r1", "r2", "r3", "r4"):
        assert svc[robot]["secrets"] == [f"robot-{robot}.json", "ca.pem"]
        assert svc[robot]["environment"] == {EXTRA_ENV: f"/run/secrets/robot-{robot}.json"}
    assert svc["router"]["secrets"] == ["router.json", "users.txt", "router.pem", "router.key"]
    assert svc["router"]["environment"] == {EXTRA_ENV: "/run/secrets/router.json"}
    # the recorder container runs two processes of `pathsync up`: record-run (the monitor) and its recorder
    assert svc["recorder"]["secrets"] == ["monitor.json", "recorder.json", "ca.pem"]
    assert svc["recorder"]["environment"] == {EXTRA_ENV: "/run/secrets/monitor.json"}
    assert svc["recorder"]["command"][-2:] == ["--recorder-extra", "/run/secrets/recorder.json"]
    # no one but the router holds the dictionary, the router's key or another robot's credentials
    holders = {n: [s for s, v in svc.items() if n in v["secrets"]] for n in SECRET_FILES}
    assert holders["users.txt"] == holders["router.key"] == holders["router.json"] == ["router"]
    assert holders["ca.pem"] == ["recorder", "r1", "r2", "r3", "r4"]
    assert all(holders[f"robot-r{i}.json"] == [f"r{i}"] for i in range(1, 5))


def test_every_endpoint_is_tls_to_the_router_service(generated):
    _, _, spec, secrets = generated
    svc = spec["services"]
    assert svc["router"]["command"][:4] == ["pathsync", "router", "--listen", "tls/0.0.0.0:7447"]
    for name in ("recorder", "r1", "r2", "r3", "r4"):
        cmd = svc[name]["command"]
        assert cmd[cmd.index("--connect") + 1] == "tls/router:7447"
        assert not [a for a in cmd if a.startswith("tcp/")]
    # the router's certificate is for the service name, signed by the CA the clients are given
    san = subprocess.run(["openssl", "x509", "-noout", "-ext", "subjectAltName", "-in", str(secrets / "router.pem")],
                         capture_output=True, text=True, check=True).stdout
    assert san.split()[-1] == "DNS:router"
    subprocess.run(["openssl", "verify", "-CAfile", str(secrets / "ca.pem"), str(secrets / "router.pem")],
                   capture_output=True, check=True)


def test_the_secrets_are_private_and_never_in_the_compose_file(generated):
    d, text, _, secrets = generated
    assert stat.S_IMODE(secrets.stat().st_mode) == 0o700
    assert sorted(p.name for p in secrets.iterdir()) == SECRET_FILES
    assert {p.name: stat.S_IMODE(p.stat().st_mode) for p in secrets.iterdir()} == {n: 0o600 for n in SECRET_FILES}
    pw = passwords(secrets)
    assert len(pw) == len(set(pw)) == 6 and all(len(p) >= 32 for p in pw)
    assert not [p for p in pw if p in text]
    assert "BEGIN" not in text and str(d) not in text  # no key, no certificate, no path of this machine
    # the files name one another at the containers' mount point
    router = json.loads((secrets / "router.json").read_text())
    assert router["transport/auth/usrpwd/dictionary_file"] == "/run/secrets/users.txt"
    assert router["transport/link/tls/listen_private_key"] == "/run/secrets/router.key"
    r1 = json.loads((secrets / "robot-r1.json").read_text())
    assert r1["transport/auth/usrpwd/user"] == "robot-r1"
    assert r1["transport/link/tls/root_ca_certificate"] == "/run/secrets/ca.pem"


def test_regenerating_draws_new_secrets_and_the_same_file(tmp_path):
    d = tmp_path
    out = tmp_path / "compose.yaml"
    first = subprocess.run([sys.executable, "-m", "sim.cli", "compose", str(PAPER), "--secure", "-o", str(out)],
                           cwd=d, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    before = passwords(tmp_path / "secrets" / "paper")
    ca = (tmp_path / "secrets" / "paper" / "ca.pem").read_text()
    text = out.read_text()
    again = subprocess.run([sys.executable, "-m", "sim.cli", "compose", str(PAPER), "--secure", "-o", str(out)],
                           cwd=d, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert not set(before) & set(passwords(tmp_path / "secrets" / "paper"))
    assert (tmp_path / "secrets" / "paper" / "ca.pem").read_text() != ca
    assert out.read_text() == text  # the compose file itself names files, not their content


def test_the_monitor_may_end_a_compose_run_and_only_there():
    sc = load_scenario(PAPER)
    sends = {r["id"]: r["key_exprs"] for r in access_control(sc, (done_key("paper"),))["rules"]}
    assert sends[f"{MONITOR}/send"] == ["pathsync/paper/epoch", "pathsync/paper/events", "pathsync/paper/done"]
    assert {r["id"]: r["key_exprs"] for r in access_control(sc)["rules"]}[f"{MONITOR}/send"] == [
        "pathsync/paper/epoch", "pathsync/paper/events"]  # pathsync up --secure: unchanged


def test_the_plain_compose_file_is_unchanged_by_the_option():
    sc = load_scenario(PAPER)
    plain = compose_spec(sc, ComposeOptions(), out_dir="docker")
    assert "secrets" not in plain and not [s for s in plain["services"].values() if "secrets" in s or "environment" in s]
    assert compose_spec(sc, ComposeOptions(secure=False, secrets_dir="x"), out_dir="docker") == plain


# -- refused: one line, exit 2, nothing written ----------------------------------------------------
def _git_repo(tmp_path: Path, ignore: str | None) -> None:
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    if ignore is not None:
        (tmp_path / ".gitignore").write_text(ignore)


@pytest.mark.parametrize("name, args, line", [
    ("secure-to-stdout", ("--secure",),
     "pathsync compose: --secure needs -o FILE (its secrets go to secrets/FLEET/ beside it) or --secrets DIR"),
    ("secrets-without-secure", ("-o", "c.yaml", "--secrets", "sec"), "pathsync compose: --secrets DIR goes with --secure"),
    ("secrets-a-file", ("--secure", "-o", "c.yaml", "--secrets", "afile"), "pathsync compose: --secrets afile: not a folder"),
    ("secrets-in-git", ("--secure", "-o", "c.yaml", "--secrets", "sec"),
     "pathsync compose: --secrets sec: inside a git work tree and not ignored by git; credentials must never be "
     "committed (choose an ignored folder)"),
    ("default-in-git", ("--secure", "-o", "c.yaml"),
     "pathsync compose: --secrets secrets/paper: inside a git work tree and not ignored by git; credentials must "
     "never be committed (choose an ignored folder)"),
])
def test_combinations_that_cannot_work_are_refused(tmp_path, name, args, line):
    if "git" in name:
        _git_repo(tmp_path, ignore=None)
    (tmp_path / "afile").write_text("")
    res = pathsync_exe("compose", str(PAPER), *args, cwd=tmp_path)
    assert_no_traceback(res)
    if name == "default-in-git":  # the default is reported by the path it would have
        line = line.replace("--secrets secrets/paper", f"--secrets {os.path.join('.', 'secrets', 'paper')}")
    assert (res.returncode, res.stdout, res.stderr) == (2, "", line + "\n")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != ".git") == ["afile"]


def test_an_ignored_folder_of_a_git_work_tree_is_fine(tmp_path):
    _git_repo(tmp_path, ignore="secrets/\n")
    res = pathsync_exe("compose", str(PAPER), "--secure", "-o", "c.yaml", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "secrets" / "paper" / "users.txt").is_file()
    status = subprocess.run(["git", "status", "--porcelain"], cwd=tmp_path, capture_output=True, text=True).stdout
    assert status.split() == ["??", ".gitignore", "??", "c.yaml"]


def test_this_repository_ignores_the_default_folders():
    for folder in ("docker/secrets/paper/", "secrets/paper/"):
        assert subprocess.run(["git", "check-ignore", "-q", "--no-index", folder], cwd=REPO).returncode == 0, folder
    assert "secrets/" in (REPO / "docker" / ".dockerignore").read_text().split()  # nor sent to a build


# -- the secure fleet's processes on loopback ------------------------------------------------------
def service_runs(sc_path: Path, port: int, scenario_file: Path, runs: Path, secrets: Path):
    """Each service's command and the environment entries it gets, with the container's paths made local."""
    spec = compose_spec(load_scenario(sc_path), ComposeOptions(router_port=port, secure=True, secrets_dir="s"))
    local = {"tls/router:": "tls/127.0.0.1:", "tls/0.0.0.0:": "tls/127.0.0.1:", "${PATHSYNC_TIME_SCALE:-1}": K,
             "/pathsync/scenario.toml": str(scenario_file), "/runs/": f"{runs}/", SECRETS_MOUNT + "/": f"{secrets}/"}

    def here(a: str) -> str:
        for old, new in local.items():
            a = a.replace(old, new)
        return a

    out = {}
    for name, svc in spec["services"].items():
        out[name] = ([sys.executable, "-m", "sim.cli", *(here(a) for a in svc["command"][1:])],
                     {k: here(v) for k, v in svc["environment"].items()})
    return out


def test_the_secure_compose_fleet_converges_on_loopback_and_refuses_a_wrong_password(procs, tmp_path):
    sc = load_scenario(PAPER)
    from sim.results import rundir

    rundir.write_scenario(tmp_path, sc)
    secrets = tmp_path / "secrets"
    write_secrets(sc, secrets, mount=str(secrets), hosts=("router", "127.0.0.1"))
    port = free_port()
    runs = tmp_path / "runs"
    services = service_runs(PAPER, port, tmp_path / "scenario.toml", runs, secrets)
    for name, files in service_secrets(sc).items():  # each process is pointed at its own file, which exists
        assert services[name][1] == {EXTRA_ENV: f"{secrets}/{files[0]}"} and (secrets / files[0]).is_file()
    logs = {}

    def start(name: str):
        cmd, env = services[name]
        logs[name] = tmp_path / f"{name}.log"
        with open(logs[name], "wb") as fh:
            return procs.start(cmd, stdout=fh, stderr=fh, env=dict(os.environ, **env))

    agents = {r: start(r) for r in sc.robot_ids}  # before the router, as compose may start them
    recorder = start("recorder")
    router = start("router")
    ep = f"tls/127.0.0.1:{port}"
    r1 = json.loads((secrets / "robot-r1.json").read_text())
    r2 = json.loads((secrets / "robot-r2.json").read_text())
    deadline = time.monotonic() + 30
    while "listening on" not in logs["router"].read_text():
        assert router.poll() is None and time.monotonic() < deadline, logs["router"].read_text()
        time.sleep(0.1)
    # while the fleet runs: r1's name with a wrong password, with r2's password, and no credentials at all
    assert refused(zenoh_config("client", connect=[ep], extra={**r1, "transport/auth/usrpwd/password": "x" * 32}))
    assert refused(zenoh_config("client", connect=[ep], extra={
        **r1, "transport/auth/usrpwd/password": r2["transport/auth/usrpwd/password"]}))
    assert refused(zenoh_config("client", connect=[ep], extra={
        "transport/link/tls/root_ca_certificate": r1["transport/link/tls/root_ca_certificate"]}))

    assert recorder.wait(120) == 0, logs["recorder"].read_text()
    # the recorder's monitor put the end of the run, which the router's ACL lets through: the router exits
    assert router.wait(20) == 0, logs["router"].read_text()
    assert "router: pathsync/paper/done said the run is over" in logs["router"].read_text()
    assert all(agents[r].wait(20) == 0 for r in sc.robot_ids)

    run = runs / "compose-paper"
    conv = check_paper_convergence(run)
    meta = read_json(run / "meta.json")
    assert meta["secure"]["auth"] == "usrpwd" and meta["secure"]["tls"] is True
    assert meta["router_endpoint"] == ep
    m = read_json(run / "metrics.json")
    assert m["final_spread"] < 1e-2 and conv["spread"] < 1e-2
    # through the ACL'd router each robot heard exactly its neighbours (the ring r1 - r2 - r3 - r4 - r1)
    for r in sc.robot_ids:
        rx = m["robots"][r]["rx"]
        assert sorted(rx) == sorted(sc.topology.neighbours(r)) and min(rx.values()) > 100, (r, rx)
    # no secret reached the run directory or a log
    pw = passwords(secrets)
    leaked = [p.name for p in [*run.rglob("*"), *logs.values()] if p.is_file()
              and any(s.encode() in p.read_bytes() for s in pw)]
    assert leaked == []
    assert not re.search(r"BEGIN (EC )?PRIVATE KEY", "".join(p.read_text() for p in logs.values()))
