"""`pathsync compose SCENARIO [-o FILE]`: a docker-compose file for the scenario's fleet.

One image (docker/Dockerfile) plays every part:

    router     a Zenoh router (`pathsync router`), listening on the fleet network only
    recorder   `pathsync record-run` (sim.docker.conductor): waits for every robot's liveliness
               token, announces the one start epoch, records the fleet and writes the run
               directory (recording.mcap, timeseries.csv, events.csv, metrics.json, meta.json)
               to a folder of the host bind-mounted at /runs
    <robot>    one service per robot (`pathsync agent --epoch announce`), a Zenoh client of
               the router

Every endpoint is explicit and names a service (multicast scouting does not cross container
networks, and it is off anyway: agent.zconfig); clients retry until the router answers.
Every service has `init: true` (signals reach Python, so `down` does not wait 10 s per
container), a healthcheck (sim.docker.health: a socket listening, or linked to the router) and
`pull_policy: never` (the image is built here, from wheels: see docker/README.md).  The
services share one network that compose creates, internal (no route out), on one pinned
subnet.  The resolved scenario (defaults filled in, topology embedded) travels inside the
compose file as a config, so the file is all a fleet needs besides the image.

Two values are left to the environment of `docker compose up`: PATHSYNC_TIME_SCALE (real
time x K, default ComposeOptions.time_scale) and PATHSYNC_BASE_IMAGE (the image's base,
default python:3.11-slim).  Node faults of the scenario (crash, pause, restart) are applied
from the host by `pathsync compose-faults` (sim.docker.hostfaults), never from a container; link
faults apply in the agents, from the scenario's [faults] table, as in every fleet.

The YAML is written here (a few lines, deterministic), not by a library: strings that could
read as anything but a string are double-quoted, with YAML's escapes.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from agent.messages import done_key
from sim.args import positive
from sim.scenario import Scenario
from topology.fields import InputError, Problem

IMAGE = "pathsync:local"
# private; docker hands out its own networks as whole /16s from 172.17.0.0 upwards (then /20s of
# 192.168), so this /24 clashes only on a daemon that already holds a dozen networks
SUBNET = "172.29.56.0/24"
ROUTER_PORT = 7447
SCENARIO_IN_CONTAINER = "/pathsync/scenario.toml"
RUNS_IN_CONTAINER = "/runs"
INFRA = ("router", "recorder")
SERVICE_NAME = re.compile(r"[a-z0-9][a-z0-9_-]*")
TIME_SCALE_VAR = "PATHSYNC_TIME_SCALE"
BASE_IMAGE_VAR = "PATHSYNC_BASE_IMAGE"
RUNS_VAR = "PATHSYNC_RUNS"
BASE_IMAGE = "python:3.11-slim"


@dataclass(frozen=True)
class ComposeOptions:
    time_scale: float = 1.0  # the default of ${PATHSYNC_TIME_SCALE}
    image: str = IMAGE
    subnet: str = SUBNET
    router_port: int = ROUTER_PORT
    runs_dir: str = "runs"  # the host folder mounted at /runs (relative to the working directory)
    build_context: str = "docker"  # the folder with the Dockerfile and wheels/ (relative likewise)
    run_name: str | None = None  # the run directory under runs_dir (default: compose-<scenario name>)
    project: str | None = None  # the compose project name (default: pathsync-<fleet>)
    healthcheck_interval_s: float = 2.0  # the router's: the other services start once it is healthy
    client_healthcheck_interval_s: float = 10.0  # the others' (each check is a process exec'd in the
    #                                              container: not free on a small machine)
    extra_agent_args: tuple[str, ...] = field(default_factory=tuple)
    secure: bool = False  # credentials, access control and TLS (sim.docker.secrets)
    secrets_dir: str | None = None  # with secure: the host folder of the secrets (relative to the working directory)


def _problem(where: str, fieldname: str, message: str) -> InputError:
    return InputError([Problem(where, fieldname, message)])


def check_options(opts: ComposeOptions) -> None:
    try:
        net = ipaddress.ip_network(opts.subnet)
    except ValueError:
        raise _problem("--subnet", "", f"not a network: {opts.subnet!r}") from None
    if not net.is_private or net.version != 4 or net.num_addresses < 16:
        raise _problem("--subnet", "", f"{opts.subnet} must be a private IPv4 network of at least 16 addresses")
    if not 0 < opts.router_port < 65536:
        raise _problem("--router-port", "", f"must be 1-65535, got {opts.router_port}")


def project_name(sc: Scenario, opts: ComposeOptions) -> str:
    return opts.project or "pathsync-" + re.sub(r"[^a-z0-9_-]", "-", sc.fleet.lower())


def run_name(sc: Scenario, opts: ComposeOptions) -> str:
    return opts.run_name or "compose-" + re.sub(r"[^A-Za-z0-9_.-]", "-", sc.name)


def _seconds(x: float) -> str:
    return f"{x:g}s"


def _rel(target: str, out_dir: str) -> str:
    """`target` (relative to the working directory, or absolute) as seen from the compose file's
    folder: compose resolves relative paths against it."""
    rel = os.path.relpath(os.path.abspath(target), os.path.abspath(out_dir))
    return rel if rel.startswith(".") else "./" + rel


def compose_spec(sc: Scenario, opts: ComposeOptions = ComposeOptions(), out_dir: str = ".") -> dict[str, Any]:
    """The compose file as a dict, in the order it is written."""
    check_options(opts)
    for robot in sc.robot_ids:
        if not SERVICE_NAME.fullmatch(robot):
            raise _problem(sc.source or sc.name, "topology.robots", f"robot id {robot!r} cannot name a compose "
                           "service (lowercase letters, digits, '_' or '-', starting with a letter or digit)")
        if robot in INFRA:
            raise _problem(sc.source or sc.name, "topology.robots", f"robot id {robot!r} is the name of the "
                           f"fleet's {robot} service; rename the robot")
    if opts.secure and not opts.secrets_dir:
        raise _problem("pathsync compose", "", "--secure needs the folder of its secrets")
    scheme = "tls" if opts.secure else "tcp"
    router_ep = f"{scheme}/router:{opts.router_port}"
    k = f"${{{TIME_SCALE_VAR}:-{opts.time_scale:g}}}"
    port = str(opts.router_port)

    def health(check: str) -> dict[str, Any]:
        every = opts.healthcheck_interval_s if check == "listening" else opts.client_healthcheck_interval_s
        return {"test": ["CMD", "python", "-m", "sim.docker.health", check, port], "interval": _seconds(every),
                "timeout": "5s", "retries": 30, "start_period": "60s"}

    def base(command: list[str], check: str) -> dict[str, Any]:
        return {"image": opts.image, "pull_policy": "never", "init": True, "command": command,
                "healthcheck": health(check), "networks": ["fleet"]}

    scenario_mount = [{"source": "scenario", "target": SCENARIO_IN_CONTAINER}]
    after_router = {"router": {"condition": "service_healthy"}}
    router = base(["pathsync", "router", "--listen", f"{scheme}/0.0.0.0:{opts.router_port}",
                   "--exit-on", done_key(sc.fleet)], "listening")
    router["build"] = {"context": _rel(opts.build_context, out_dir), "network": "none",
                       "args": {"BASE_IMAGE": f"${{{BASE_IMAGE_VAR}:-{BASE_IMAGE}}}"}}
    recorder = base(["pathsync", "record-run", SCENARIO_IN_CONTAINER, "--connect", router_ep,
                     "--out", f"{RUNS_IN_CONTAINER}/{run_name(sc, opts)}", "--time-scale", k], "connected")
    recorder.update(configs=scenario_mount, depends_on=after_router,
                    volumes=[{"type": "bind", "source": f"${{{RUNS_VAR}:-{_rel(opts.runs_dir, out_dir)}}}",
                              "target": RUNS_IN_CONTAINER, "bind": {"create_host_path": True}}])
    services: dict[str, Any] = {"router": router, "recorder": recorder}
    for robot in sc.robot_ids:
        agent = base(["pathsync", "agent", SCENARIO_IN_CONTAINER, "--robot", robot, "--connect", router_ep,
                      "--connect-retry", "--epoch", "announce", "--time-scale", k, *opts.extra_agent_args],
                     "connected")
        agent.update(configs=scenario_mount, depends_on=after_router)
        services[robot] = agent
    spec = {"name": project_name(sc, opts), "services": services,
            "configs": {"scenario": {"content": scenario_text(sc)}}}
    if opts.secure:
        from sim.docker.secrets import secure_services, top_level_secrets

        secure_services(sc, services)
        spec["secrets"] = top_level_secrets(sc, _rel(opts.secrets_dir or "", out_dir))
    spec["networks"] = {"fleet": {"driver": "bridge", "internal": True, "ipam": {"config": [{"subnet": opts.subnet}]}}}
    return spec


def scenario_text(sc: Scenario) -> str:
    """The resolved scenario as TOML, with '$' doubled (compose interpolates a config's content)."""
    return tomli_w.dumps(sc.to_dict()).replace("$", "$$")


# -- YAML ---------------------------------------------------------------------------------------
_PLAIN = re.compile(r"(?:[A-Za-z_/.]|-[A-Za-z_/.-])[A-Za-z0-9_./-]*")  # never read as a number, a bool or null
_NOT_PLAIN = {"y", "n", "yes", "no", "on", "off", "true", "false", "null", "~", ".inf", ".nan"}


def yaml_scalar(value: Any) -> str:
    if value is True or value is False:
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        if _PLAIN.fullmatch(value) and value.lower() not in _NOT_PLAIN:
            return value
        return '"' + "".join(_quoted_char(c) for c in value) + '"'
    raise TypeError(f"no YAML scalar for {type(value).__name__}")


def _printable(o: int) -> bool:
    """Printable in YAML and no line break for YAML 1.1 (NEL, LS, PS are)."""
    return (0x20 <= o <= 0x7E or 0xA0 <= o <= 0xD7FF or 0xE000 <= o <= 0xFFFD or 0x10000 <= o <= 0x10FFFF) \
        and o not in (0x2028, 0x2029)


def _quoted_char(c: str) -> str:
    if c in '"\\':
        return "\\" + c
    o = ord(c)
    if _printable(o):
        return c
    return f"\\x{o:02x}" if o <= 0xFF else f"\\u{o:04x}" if o <= 0xFFFF else f"\\U{o:08x}"


def _is_scalar(value: Any) -> bool:
    return not isinstance(value, (dict, list))


def _block(value: Any, indent: int) -> list[str]:
    pad = " " * indent
    lines: list[str] = []
    if isinstance(value, dict):
        for key, v in value.items():
            k = yaml_scalar(str(key))
            if isinstance(v, str) and "\n" in v and all(c == "\n" or _printable(ord(c)) for c in v):
                body = v if v.endswith("\n") else v + "\n"
                if body.strip() == "" or body[0] in " \t":
                    raise ValueError("a block scalar must start with text")
                lines.append(f"{pad}{k}: |{'' if v.endswith(chr(10)) else '-'}")
                lines += [f"{pad}  {ln}" if ln else "" for ln in body[:-1].split("\n")]
            elif _is_scalar(v) or not v:
                lines.append(f"{pad}{k}: {_flow(v)}")
            elif isinstance(v, list) and all(_is_scalar(x) for x in v):
                lines.append(f"{pad}{k}: {_flow(v)}")
            else:
                lines.append(f"{pad}{k}:")
                lines += _block(v, indent + 2)
    elif isinstance(value, list):
        for item in value:
            if _is_scalar(item):
                lines.append(f"{pad}- {yaml_scalar(item)}")
            else:
                sub = _block(item, indent + 2)
                lines.append(f"{pad}- {sub[0][indent + 2:]}")
                lines += sub[1:]
    else:
        lines.append(pad + yaml_scalar(value))
    return lines


def _flow(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{yaml_scalar(str(k))}: {_flow(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    return yaml_scalar(value)


def to_yaml(spec: dict[str, Any], header: str = "") -> str:
    out = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    return "\n".join(out + _block(spec, 0)) + "\n"


def header(sc: Scenario, argv_text: str, opts: ComposeOptions) -> str:
    return (f"Generated by `{argv_text}`: do not edit, regenerate.\n"
            f"The fleet of scenario {sc.name!r}: a Zenoh router, a recorder and {len(sc.robots)} robots "
            f"({', '.join(sc.robot_ids[:8])}{', ...' if len(sc.robots) > 8 else ''}).\n"
            "Build the wheels and the image, then run (see docker/README.md):\n"
            "  bash docker/wheels.sh && docker compose -f FILE build && docker compose -f FILE up\n"
            f"The run directory appears in {RUNS_VAR} (default {opts.runs_dir}/, relative to the repository) as "
            f"{run_name(sc, opts)}/.\n"
            f"{TIME_SCALE_VAR}=K runs at real time x K (default {opts.time_scale:g}); node faults: "
            "pathsync compose-faults."
            + ("\nSecure: usrpwd per process, the router's access control (default deny) and TLS; each service "
               "mounts only its own\nsecret files, from the folder named under `secrets:` (made 0700/0600 with "
               "this file; no secret is in it).\nRegenerate to draw new credentials." if opts.secure else ""))


def render(sc: Scenario, opts: ComposeOptions, out_dir: str, argv_text: str) -> str:
    return to_yaml(compose_spec(sc, opts, out_dir), header(sc, argv_text, opts))


# -- the command line ---------------------------------------------------------------------------
def _display_path(path: str) -> str:
    rel = os.path.relpath(os.path.abspath(path))
    return path if rel.startswith("..") else rel


def cmd_compose(args: argparse.Namespace) -> int:
    from sim.docker.secrets import check_secrets_dir, default_secrets_dir, write_secrets
    from sim.scenario import load_scenario
    from sim.fleet.secure import SecureError

    if args.secrets and not args.secure:
        raise _problem("pathsync compose", "", "--secrets DIR goes with --secure")
    if args.secure and not args.secrets and not args.output:
        raise _problem("pathsync compose", "", "--secure needs -o FILE (its secrets go to secrets/FLEET/ beside it) "
                       "or --secrets DIR")
    sc = load_scenario(args.scenario)
    secrets_dir = None
    if args.secure:
        secrets_dir = args.secrets or default_secrets_dir(args.output, sc.fleet)
        check_secrets_dir(secrets_dir)
    opts = ComposeOptions(time_scale=args.time_scale, subnet=args.subnet, runs_dir=args.runs_dir,
                          build_context=args.build_context, project=args.project, run_name=args.run_name,
                          secure=args.secure, secrets_dir=secrets_dir)
    argv_text = "pathsync compose " + _display_path(args.scenario)
    if args.secure:
        argv_text += " --secure" + (f" --secrets {_display_path(args.secrets)}" if args.secrets else "")
    for flag, value, default in (("--time-scale", f"{args.time_scale:g}", "1"), ("--subnet", args.subnet, SUBNET),
                                 ("--runs-dir", args.runs_dir, "runs"), ("--build-context", args.build_context, "docker"),
                                 ("--project", args.project, None), ("--run-name", args.run_name, None)):
        if value is not None and value != default:
            argv_text += f" {flag} {value}"
    text = render(sc, opts, os.path.dirname(args.output) or "." if args.output else ".",
                  argv_text + (f" -o {_display_path(args.output)}" if args.output else ""))
    if secrets_dir is not None:
        try:
            write_secrets(sc, secrets_dir)
        except SecureError as exc:
            raise _problem("pathsync compose", "", str(exc)) from None
        except OSError as exc:
            raise _problem(secrets_dir, "--secrets", f"cannot write: {exc.strerror}") from None
        print(f"wrote the secrets of {len(sc.robots) + 3} processes to {secrets_dir}/ (0700, files 0600)",
              file=sys.stderr if not args.output else sys.stdout)
    if args.output:
        out = Path(args.output)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(out.name + ".tmp")
            tmp.write_text(text)
            os.replace(tmp, out)
        except OSError as exc:
            raise _problem(args.output, "-o", f"cannot write: {exc.strerror}") from None
        print(f"wrote {args.output}: {len(sc.robots)} robots, router, recorder; network {opts.subnet}"
              + ("; tls, usrpwd, access control" if args.secure else ""))
    else:
        print(text, end="")
    return 0


def add_subcommand(sub: Any) -> None:
    c = sub.add_parser("compose", help="write a docker-compose file for the scenario's fleet")
    c.add_argument("scenario")
    c.add_argument("-o", "--output", metavar="FILE", help="write here (default: standard output)")
    c.add_argument("--time-scale", type=positive, default=1.0, metavar="K",
                   help=f"the default of ${TIME_SCALE_VAR} (real time x K)")
    c.add_argument("--subnet", default=SUBNET, help=f"the fleet network (default {SUBNET})")
    c.add_argument("--runs-dir", default="runs", metavar="DIR", help="host folder for run directories (default runs)")
    c.add_argument("--build-context", default="docker", metavar="DIR",
                   help="the folder with the Dockerfile and wheels/ (default docker)")
    c.add_argument("--project", help="compose project name (default pathsync-FLEET)")
    c.add_argument("--run-name", help="run directory name under the runs folder (default compose-NAME)")
    c.add_argument("--secure", action="store_true",
                   help="as pathsync up --secure: usrpwd per process, the router's access control, TLS; fresh "
                        "secrets are written to --secrets DIR, mounted per service, never into the compose file")
    c.add_argument("--secrets", metavar="DIR", help="with --secure: the folder for the secrets "
                                                    "(default: secrets/FLEET/ beside -o FILE; must be git-ignored)")
    c.set_defaults(func=cmd_compose)
