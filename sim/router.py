"""`pathsync router`: a Zenoh router run from Python (mode router), the fleet's embedded default."""

from __future__ import annotations

import signal
import sys
import threading
from typing import Sequence

from agent.process import die_with_parent
from agent.zconfig import DEFAULT_ROUTER, zenoh_config


def run_router(listen: Sequence[str] = (DEFAULT_ROUTER,), extra: dict[str, object] | None = None) -> int:
    import zenoh

    die_with_parent()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with zenoh.open(zenoh_config("router", listen=listen, extra=extra)) as session:
        print(f"router {session.zid()} listening on {', '.join(listen)}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(run_router(sys.argv[1:] or (DEFAULT_ROUTER,)))
