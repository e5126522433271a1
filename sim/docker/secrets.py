"""`pathsync compose SCENARIO --secure`: the compose fleet with `pathsync up --secure`'s protections.

The same plan as `pathsync up --secure` (sim.fleet.secure): per-process usrpwd credentials, the
router's access control (default deny, one policy per process) and TLS, with a certificate
valid for the router's service name, `router`.  What differs is where the secrets live:

- `write_secrets` draws fresh credentials and makes the certificates into a folder of the
  host (default: `secrets/<fleet>/` beside the compose file, git-ignored; docker/.dockerignore
  keeps it out of the build context), the folder 0700 and every file 0600;
- the compose file holds no secret: it names those files as compose `secrets:` (file-based,
  bind-mounted read-only at /run/secrets/<name>) and gives each service only its own:

      router     router.json (its config: the users dictionary's path, the ACL, its key and
                 certificate), users.txt, router.pem, router.key
      <robot>    robot-<robot>.json (its username and password, the CA's path), ca.pem
      recorder   monitor.json (record-run's own sessions: the epoch, the end of the run),
                 recorder.json (its `pathsync record` child: subscribes to everything, puts
                 nothing), ca.pem: this one container plays two processes of `pathsync up`

  and $PATHSYNC_ZENOH_EXTRA names the service's own file (agent.zconfig reads it).

The containers run as root (docker/Dockerfile has no USER), which reads the 0600 files of
any owner; under rootless Docker the container's root is the host user who owns them.  Only
a daemon with user-namespace remapping (userns-remap) would need the files made readable to
the remapped uid.  Every `pathsync compose --secure` draws new passwords and certificates:
regenerate, then `up`, to rotate them; the folder is not removed (it is the fleet's).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

from agent.zconfig import EXTRA_ENV
from agent.messages import done_key
from sim.scenario import Scenario
from sim.fleet.secure import (CA_FILE, DICTIONARY_FILE, MONITOR, RECORDER, ROUTER, SERVER_CERT_FILE, SERVER_KEY_FILE,
                        _write_private, make_certificates, plan, robot_user)
from topology.fields import InputError, Problem

SECRETS_MOUNT = "/run/secrets"  # where compose mounts file-based secrets in a container
ROUTER_HOSTS = ("router",)  # the router's certificate is valid for its service name
WHERE = "pathsync compose"


def _refuse(message: str) -> InputError:
    return InputError([Problem(WHERE, "", message)])


def service_secrets(sc: Scenario) -> dict[str, list[str]]:
    """The secret files each service mounts (file names in the secrets folder), its own first."""
    out = {"router": [f"{ROUTER}.json", DICTIONARY_FILE, SERVER_CERT_FILE, SERVER_KEY_FILE],
           "recorder": [f"{MONITOR}.json", f"{RECORDER}.json", CA_FILE]}
    for robot in sc.robot_ids:
        out[robot] = [f"{robot_user(robot)}.json", CA_FILE]
    return out


def in_container(name: str) -> str:
    return f"{SECRETS_MOUNT}/{name}"


def secure_services(sc: Scenario, services: dict[str, Any]) -> None:
    """Give each service (of sim.docker.compose.compose_spec) its secrets and its $PATHSYNC_ZENOH_EXTRA, in place."""
    own = service_secrets(sc)
    for name, svc in services.items():
        svc["environment"] = {EXTRA_ENV: in_container(own[name][0])}
        svc["secrets"] = own[name]
    services["recorder"]["command"] += ["--recorder-extra", in_container(f"{RECORDER}.json")]


def top_level_secrets(sc: Scenario, secrets_ref: str) -> dict[str, Any]:
    """The compose file's `secrets:`: each file of the folder, by its path relative to the compose file."""
    names = dict.fromkeys(n for files in service_secrets(sc).values() for n in files)
    return {n: {"file": f"{secrets_ref}/{n}"} for n in names}


def default_secrets_dir(output: str, fleet: str) -> str:
    return os.path.join(os.path.dirname(output) or ".", "secrets", fleet)


def _git_tracks(path: Path) -> bool:
    """True if `path` lies in a git work tree and git does not ignore it (it could be committed)."""
    git = shutil.which("git")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if git is None or not probe.is_dir():
        return False
    inside = subprocess.run([git, "-C", str(probe), "rev-parse", "--is-inside-work-tree"], capture_output=True, text=True)
    if inside.returncode != 0 or inside.stdout.strip() != "true":
        return False
    # a path that may not exist yet: the trailing '/' says it is a folder, so folder patterns match
    ignored = subprocess.run([git, "-C", str(probe), "check-ignore", "-q", "--no-index", str(path) + "/"],
                             capture_output=True)
    return ignored.returncode == 1


def check_secrets_dir(directory: str) -> Path:
    path = Path(os.path.abspath(directory))
    if path.exists() and not path.is_dir():
        raise _refuse(f"--secrets {directory}: not a folder")
    if _git_tracks(path):
        raise _refuse(f"--secrets {directory}: inside a git work tree and not ignored by git; credentials must "
                      "never be committed (choose an ignored folder)")
    return path


def write_secrets(sc: Scenario, directory: str | os.PathLike[str], *, mount: str = SECRETS_MOUNT,
                  hosts: tuple[str, ...] = ROUTER_HOSTS) -> list[str]:
    """Fresh credentials, the ACL and TLS certificates for this fleet, written into `directory` (0700, files 0600).

    `mount` is the folder the processes see the files in (the containers' /run/secrets).  The
    files of an earlier generation are replaced; other files are left alone.  Returns the names written."""
    d = Path(directory)
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    p = plan(sc, secrets_dir=mount, tls=True, monitor_puts=(done_key(sc.fleet),))
    names = list(p.files) + [CA_FILE, SERVER_CERT_FILE, SERVER_KEY_FILE]
    for name in names:
        (d / name).unlink(missing_ok=True)
    for name, text in p.files.items():
        _write_private(d / name, text)
    make_certificates(d, hosts)
    return names
