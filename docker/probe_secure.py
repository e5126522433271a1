"""Run inside a robot's container of a `pathsync compose --secure` fleet (docker/e2e.sh):

    docker compose -f FILE exec -T r1 python - < docker/probe_secure.py

Prints one JSON line: the secret files this container sees (its own credentials and the CA,
nothing of the router's or of another process), and what the router answers to sessions
opened from here with this robot's username and a wrong password, with another robot's
username and this one's password, without credentials, and over plain TCP.  Each must be
refused, and this robot's own credentials accepted (the control: the router answers); the fleet
itself, with the right credentials, is checked from its recorded run (docker/check_run.py).
"""

import json
import os

import zenoh

from agent.zconfig import EXTRA_ENV, env_extra, zenoh_config

TLS, TCP = "tls/router:7447", "tcp/router:7447"
own = env_extra()  # this container's $PATHSYNC_ZENOH_EXTRA: its own credentials file
del os.environ[EXTRA_ENV]  # or zenoh_config would add them to every attempt below


def attempt(endpoint: str, **changes: str | None) -> str:
    entries = {k: v for k, v in {**own, **changes}.items() if v is not None}
    try:
        zenoh.open(zenoh_config("client", connect=[endpoint], extra=entries)).close()
    except zenoh.ZError:
        return "refused"
    return "accepted"


user = own["transport/auth/usrpwd/user"]
other = "robot-r2" if user != "robot-r2" else "robot-r1"
print(json.dumps({
    "user": user,
    "secrets_seen": sorted(os.listdir("/run/secrets")),
    "own_credentials": attempt(TLS),  # the control: from here, with its own file, the router answers
    "wrong_password": attempt(TLS, **{"transport/auth/usrpwd/password": "wrong-" + "x" * 20}),
    "other_user_own_password": attempt(TLS, **{"transport/auth/usrpwd/user": other}),
    "no_credentials": attempt(TLS, **{"transport/auth/usrpwd/user": None, "transport/auth/usrpwd/password": None}),
    "plain_tcp": attempt(TCP),
}))
