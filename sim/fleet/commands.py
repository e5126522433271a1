"""The fleet's subcommands: `pathsync agent`, `router`, `record`, `up` and `live`, their arguments and
what each does with them.  Registered by `sim.cli.build_parser`; light at import, since every robot,
router and recorder process parses its command line through it."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

from agent.plant import CMD_VEL_TYPES, ODOM_ORIGINS, ROS2_WIRES
from agent.zconfig import DEFAULT_ROUTER
from sim.args import positive, robot_seconds
from sim.fleet.live import DEFAULT_LIVE, host_port
from sim.results.summary import summary_line
from topology.fields import InputError, Problem


def cmd_agent(args: argparse.Namespace) -> int:
    from agent.process import AgentOptions, run_agent
    from sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    if args.robot not in sc.topology.index:
        raise InputError([Problem(args.scenario, "robots", f"no robot {args.robot!r} in this scenario "
                                  f"(robots: {', '.join(sc.robot_ids)})")])
    mode = args.mode
    if args.epoch == "now":
        epoch: float | None = time.time()
    elif args.epoch == "announce":
        epoch = None
    else:
        try:
            epoch = float(args.epoch)
        except ValueError:
            raise InputError([Problem("--epoch", "", f"expected Unix seconds, 'now' or 'announce', got {args.epoch!r}")]) from None
    if not 0.0 <= args.tick_offset < sc.dt_s:
        raise InputError([Problem("--tick-offset", "", f"must be at least 0 and below the control step dt_s = "
                                  f"{sc.dt_s:g}, got {args.tick_offset:g}")])
    connect = tuple(args.connect) if args.connect else (() if mode == "peer" else (DEFAULT_ROUTER,))
    resume = resume_file = None
    if args.resume_state is not None and args.resume_state.startswith("@"):
        resume_file = args.resume_state[1:]
    elif args.resume_state is not None:
        import json

        from agent.process import RESUME_KEYS

        try:
            resume = json.loads(args.resume_state)
            ok = isinstance(resume, dict) and all(isinstance(resume.get(k), (int, float)) and
                                                  not isinstance(resume.get(k), bool) for k in RESUME_KEYS)
        except ValueError:
            ok = False
        if not ok:
            raise InputError([Problem("--resume-state", "", "expected a JSON object with numbers "
                                      + ", ".join(RESUME_KEYS))])
    opts = AgentOptions(robot=args.robot, mode=mode, connect=connect, listen=tuple(args.listen or ()),
                        time_scale=args.time_scale, epoch_unix=epoch, duration_s=args.duration,
                        compensate_delay=args.compensate_delay, resume_state=resume, resume_file=resume_file,
                        start_at_s=args.start_at, tick_offset_s=args.tick_offset, connect_retry=args.connect_retry,
                        **({"publish_rate_hz": args.publish_rate} if args.publish_rate else {}))
    return run_agent(ros2_run(sc, args).robot_config(args.robot), opts)


def ros2_run(sc, args: argparse.Namespace):
    """The scenario with `--ros2 [MODE]` and `--domain N` applied (sim.scenario.ros2.ros2_override)."""
    if args.ros2 is None and args.domain is None:
        return sc
    from sim.scenario.ros2 import ros2_override

    return sc.replace(ros2=ros2_override(sc.ros2, sc.source or args.scenario, sc.fleet, sc.robot_ids, args.ros2,
                                         args.domain))


def add_ros2_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ros2", nargs="?", const="rmw_zenoh", choices=("rmw_zenoh", "bridge"), metavar="MODE",
                   help="every robot also a ROS 2 node: on rmw_zenoh's wire (the default), or `bridge` for DDS "
                        "robots behind zenoh-bridge-ros2dds (docs/ros2.md; the scenario's [ros2] table otherwise)")
    p.add_argument("--domain", type=int, metavar="N", help="the ROS 2 domain id (ROS_DOMAIN_ID, 0-232; default: "
                   "the scenario's [ros2] domain_id, else 0)")


def cmd_ros2_robot(args: argparse.Namespace) -> int:
    """A stand-in ROS 2 robot (agent.ros2robot): the scenario's robot if --scenario, else one at the origin."""
    from agent.plant import PlantSpec
    from agent.ros2robot import StandInOptions, run_standin

    spec, initial, rate, ns, odom, cmd = PlantSpec(kind="sampled", interface="velocity"), (0.0,) * 5, 50.0, \
        args.robot, "odom", "cmd_vel"
    domain, distribution = 0, "jazzy"
    if args.scenario:
        from sim.scenario import load_scenario

        sc = load_scenario(args.scenario)
        if args.robot not in sc.topology.index:
            raise InputError([Problem(args.scenario, "robots", f"no robot {args.robot!r} in this scenario "
                                      f"(robots: {', '.join(sc.robot_ids)})")])
        spec = sc.robot(args.robot).plant
        initial = tuple(float(x) for x in sc.robot_config(args.robot).initial_state[:5])
        rate = spec.odom_rate_hz or 1.0 / sc.dt_s
        domain, distribution = sc.ros2.domain_id, sc.ros2.distribution  # the [ros2] table's, as the agents'
        if spec.kind == "ros2":
            ns, odom, cmd = spec.namespace(args.robot), spec.odom_topic, spec.cmd_vel_topic
    own = spec.standin if spec.kind == "ros2" else spec.kind if spec.kind in ("sampled", "mujoco") else "sampled"
    spec = replace(spec, kind=args.plant or own, interface="velocity",
                   **{k: getattr(args, k) for k in ("wire", "bridge_namespace", "cmd_vel_type", "odom_origin")
                      if getattr(args, k) is not None})
    if args.rate:
        rate = args.rate
    opts = StandInOptions(robot=args.robot, namespace=args.namespace or ns, plant=spec, initial=initial,  # type: ignore[arg-type]
                          rate_hz=rate, time_scale=args.time_scale,
                          domain_id=domain if args.ros_domain is None else args.ros_domain, odom_topic=odom,
                          cmd_vel_topic=cmd, duration_s=args.duration, distribution=distribution)
    connect = tuple(args.connect) if args.connect else (DEFAULT_ROUTER,)
    return run_standin(opts, connect)


def cmd_router(args: argparse.Namespace) -> int:
    from sim.fleet.router import run_router

    return run_router(tuple(args.listen or (DEFAULT_ROUTER,)), exit_on=args.exit_on,
                      connect=tuple(args.connect or ()), lease_ms=args.lease_ms, max_links=args.max_links,
                      start_at_unix=args.start_at)


def cmd_record(args: argparse.Namespace) -> int:
    from sim.fleet.recorder import run_recorder

    return run_recorder(args.fleet, list(args.connect or ()), args.out, mode=args.mode, listen=list(args.listen or ()),
                        connect_retry=args.connect_retry, scenario=args.scenario, start_at_unix=args.start_at)


ENDPOINT_RE = r"(tcp|udp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):[0-9]{1,5}"


def _router_listen(args: argparse.Namespace) -> tuple[str, ...]:
    """--router-listen ENDPOINT...: checked here (one line and exit 2), for client mode without --secure."""
    import re

    eps = tuple(args.router_listen or ())
    if not eps:
        return ()
    if args.mode == "peer" or args.netns or args.secure:
        raise InputError([Problem("pathsync up", "--router-listen", "needs the one router of client mode, without "
                                  "--secure (the run's credentials are made for its own processes) and without "
                                  "--netns")])
    for ep in eps:
        m = re.fullmatch(ENDPOINT_RE, ep)
        if m is None or not 0 < int(ep.rsplit(":", 1)[1]) < 65536:
            raise InputError([Problem("pathsync up", "--router-listen", f"{ep!r} is not an endpoint "
                                      "PROTOCOL/HOST:PORT (tcp, udp, tls or quic; e.g. tcp/0.0.0.0:7447)")])
    return eps


def _hosts_options(args: argparse.Namespace) -> dict[str, object]:
    """--hosts K --netns [--transport]: checked here, one line and exit 2 when it cannot run."""
    if not args.netns:
        if args.hosts or args.transport != "tcp":
            raise InputError([Problem("pathsync up", "--hosts", "--hosts and --transport need --netns "
                                      "(the hosts are network namespaces)")])
        return {}
    from sim.fleet.netns import MAX_HOSTS, NetnsError, check_prerequisites

    if args.hosts is not None and not 1 <= args.hosts <= MAX_HOSTS:
        raise InputError([Problem("pathsync up", "--hosts", f"must be between 1 and {MAX_HOSTS}, got {args.hosts}")])

    if args.mode == "peer" or args.secure:
        raise InputError([Problem("pathsync up", "--netns", "runs a router per host: not with --mode peer "
                                  "or --secure")])
    try:
        check_prerequisites()
    except NetnsError as exc:
        raise InputError([Problem("pathsync up", "--netns", str(exc))]) from None
    return {"hosts": args.hosts or 1, "netns": True, "transport": args.transport}


def cmd_up(args: argparse.Namespace) -> int:
    from sim.fleet.launcher import FleetError, FleetOptions, run_fleet
    from sim.scenario import load_scenario

    sc = ros2_run(load_scenario(args.scenario), args)
    late = dict(args.late or ())
    unknown = [r for r in late if r not in sc.topology.index]
    if unknown:
        raise InputError([Problem(args.scenario, "robots", f"--late names no robot of this scenario: {unknown[0]!r}")])
    if args.secure and args.mode == "peer":
        from sim.fleet.secure import PEER_MODE_MESSAGE

        raise InputError([Problem("pathsync up", "", PEER_MODE_MESSAGE)])
    opts = FleetOptions(time_scale=args.time_scale, duration_s=args.duration, mode=args.mode, port=args.port,
                        late_s=late, compare_sim=not args.no_compare, publish_rate_hz=args.publish_rate,
                        compensate_delay=args.compensate_delay, stagger=args.stagger, secure=args.secure,
                        live=args.live, allow_lag=args.allow_lag, fork_server=args.fork_server,
                        rosbag=args.rosbag or sc.ros2.enabled, router_listen=_router_listen(args),
                        **_hosts_options(args))
    if args.live:
        try:
            host_port(args.live)
        except argparse.ArgumentTypeError as exc:
            raise InputError([Problem("pathsync up", "--live", str(exc))]) from None
    if sc.faults is not None and sc.faults.routers and (args.mode == "peer" or args.netns):
        raise InputError([Problem(args.scenario, "faults.router", "needs the one router of client mode on one host "
                                  "(not --mode peer, not --netns)")])
    ros2 = [r.id for r in sc.robots if r.plant.kind == "ros2"]
    if ros2 and (args.mode == "peer" or args.netns):
        raise InputError([Problem(args.scenario, f"robots.{ros2[0]}.plant", 'kind = "ros2" robots run in client mode '
                                  "on one host (not --mode peer, not --netns)")])
    real = [r.id for r in sc.robots if r.plant.kind == "ros2" and not r.plant.start_standin]
    if real and args.secure:
        raise InputError([Problem(args.scenario, f"robots.{real[0]}.plant.start_standin", "is false: --secure makes "
                                  "this run's credentials in a temporary directory, removed at the end, and a real "
                                  "robot's bridge or router cannot log in with them (run without --secure, or "
                                  "start_standin = true)")])
    if args.live and (args.secure or args.mode == "peer"):
        raise InputError([Problem("pathsync up", "--live", "works in client mode without --secure only")])
    if opts.netns and sc.hosts:  # the scenario places its robots itself
        k = max(sc.hosts.values())
        if args.hosts and args.hosts != k:
            raise InputError([Problem(args.scenario, "hosts", f"places the robots on {k} hosts: --hosts "
                                      f"{args.hosts} disagrees (leave it out)")])
        opts = replace(opts, hosts=k)
    if opts.netns:  # the kernel faults between hosts, checked before anything starts
        from sim.fleet.kernelfaults import parse_net_faults

        parse_net_faults(sc.faults.raw if sc.faults else None, args.scenario, opts.hosts)
    from sim.fleet.netns import NetnsError
    from sim.fleet.secure import SecureError

    try:
        d, metrics, complete = run_fleet(sc, args.out, opts)
    except FleetError as exc:
        print(f"pathsync up: {exc} (logs in {args.out}/logs)", file=sys.stderr)
        return 1
    except SecureError as exc:  # before any process started
        print(f"pathsync up: {exc}", file=sys.stderr)
        return 1
    except NetnsError as exc:  # the hosts' namespaces could not be made (nothing of them is left)
        print(f"pathsync up: --netns: {exc}", file=sys.stderr)
        return 2
    print(summary_line(d, metrics))
    from sim.fleet.judge import EXIT_LAG, OVERRAN, verdict_lines

    realtime = metrics.get("realtime") or {}
    if not complete and realtime.get("interrupted") != OVERRAN:  # Ctrl-C, SIGTERM
        return 130
    for line in verdict_lines(realtime):
        print(line, file=sys.stderr)
    if realtime.get("held") and not sys.stderr.isatty():  # the last of the phase lines (sim.fleet.launcher)
        print(f"pathsync up: verdict: the run held real time x {realtime.get('time_scale', 1):g}", file=sys.stderr)
    return EXIT_LAG if not realtime.get("held", False) and not args.allow_lag else 0


def cmd_live(args: argparse.Namespace) -> int:
    from sim.fleet.live import run_live

    return run_live(args.fleet, list(args.connect or ()), args.listen, scenario=args.scenario, mode=args.mode)


def add_agent(sub) -> None:
    a = sub.add_parser("agent", help="run one robot process")
    a.add_argument("scenario")
    a.add_argument("--robot", required=True, help="robot id")
    a.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help=f"Zenoh endpoint to connect to (repeatable; default {DEFAULT_ROUTER} in client mode)")
    a.add_argument("--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on (peer mode)")
    a.add_argument("--mode", choices=("client", "peer"), default="client")
    a.add_argument("--time-scale", type=positive, default=1.0, metavar="K", help="run at real time x K")
    a.add_argument("--epoch", help="shared start epoch: Unix seconds, 'now', or 'announce' to wait for a "
                   "launcher to announce it (default: now)", default="now")
    a.add_argument("--duration", type=positive, help="simulated seconds (default: the scenario's)")
    a.add_argument("--publish-rate", type=positive, metavar="HZ", help="s messages per simulated second "
                   "(default: the scenario's [comm] rate_hz, else every control step; at most one per step)")
    a.add_argument("--compensate-delay", action="store_true",
                   help="predict each neighbour's s forward from its timestamp at the nominal rate")
    a.add_argument("--resume-state", metavar="JSON", help="start from this state (a restart that resumes): "
                   '{"x", "y", "psi", "v", "r", "s"} as in telemetry, or @FILE holding it, read at the start')
    a.add_argument("--start-at", type=float, metavar="T", help="stay off the wire until simulated time T "
                   "(a restarted process started ahead of time; needs --epoch)")
    a.add_argument("--tick-offset", type=float, default=0.0, metavar="T",
                   help="run each control tick T simulated seconds after its time n dt (0 <= T < dt)")
    a.add_argument("--connect-retry", action="store_true", help="wait, retrying, until a --connect endpoint "
                   "answers (a container started before its router)")
    add_ros2_args(a)
    a.set_defaults(func=cmd_agent)


def add_ros2_robot(sub) -> None:
    r = sub.add_parser("ros2-robot", help="run a stand-in ROS 2 differential-drive robot on rmw_zenoh's wire, "
                       "or on zenoh-bridge-ros2dds' (cmd_vel in, odom out)")
    r.add_argument("robot", metavar="ROBOT_ID")
    r.add_argument("--scenario", help="take the robot's initial state, plant and ROS names from this scenario "
                   "(default: a robot at the origin, at rest, on the sampled velocity plant's defaults)")
    r.add_argument("--plant", choices=("sampled", "mujoco"), help="what it integrates (default: the scenario's "
                   "standin, else sampled)")
    r.add_argument("--namespace", help="its ROS namespace (default: the scenario's, else ROBOT_ID)")
    r.add_argument("--wire", choices=ROS2_WIRES, help="rmw_zenoh's wire, or a DDS robot as zenoh-bridge-ros2dds "
                   "presents it: plain keys, no attachment (default: the scenario's plant wire, else rmw_zenoh)")
    r.add_argument("--bridge-namespace", metavar="NS", help="with --wire bridge: the bridge's namespace, the "
                   "first chunks of its keys (default: the scenario's, else none)")
    r.add_argument("--cmd-vel-type", choices=CMD_VEL_TYPES, help="what it takes on cmd_vel (default: the "
                   "scenario's, else geometry_msgs/msg/Twist)")
    r.add_argument("--odom-origin", choices=ODOM_ORIGINS, help="start: its odom frame starts at its initial pose, "
                   "as a robot booted there (default: the scenario's, else scenario: odom in the scenario's frame)")
    r.add_argument("--rate", type=positive, metavar="HZ", help="odom per simulated second (default: the "
                   "scenario's odom_rate_hz, else one per control step; 50 without a scenario)")
    r.add_argument("--time-scale", type=positive, default=1.0, metavar="K", help="run at real time x K")
    r.add_argument("--duration", type=positive, help="simulated seconds after its first cmd_vel (default: "
                   "until SIGTERM)")
    r.add_argument("--ros-domain", type=int, metavar="N", help="ROS 2 domain id (default: the scenario's [ros2] "
                   "domain_id, else 0)")
    r.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help=f"Zenoh router to connect to (repeatable; default {DEFAULT_ROUTER})")
    r.set_defaults(func=cmd_ros2_robot)


def add_router(sub) -> None:
    ro = sub.add_parser("router", help="run a Zenoh router (mode router)")
    ro.add_argument("--listen", action="append", metavar="ENDPOINT", help=f"default {DEFAULT_ROUTER}")
    ro.add_argument("--exit-on", metavar="KEY", help="exit when something is put on this key")
    ro.add_argument("--connect", action="append", metavar="ENDPOINT",
                    help="another router to link to (a mesh of routers, one per host), retried until it answers")
    ro.add_argument("--lease-ms", type=int, metavar="MS", help="a silent link is lost after this long "
                    "(default: Zenoh's)")
    ro.add_argument("--max-links", type=int, metavar="N", help="links per Zenoh transport (2: tcp and udp "
                    "to the same router, best-effort traffic on udp)")
    ro.add_argument("--start-at", type=float, metavar="UNIX", help="open the listeners only at this wall time "
                    "(Unix seconds): a restart started ahead of its time")
    ro.set_defaults(func=cmd_router)


def add_record(sub) -> None:
    rc = sub.add_parser("record", help="record a fleet to MCAP (started by `up`)")
    rc.add_argument("--fleet", required=True)
    rc.add_argument("--connect", action="append", metavar="ENDPOINT")
    rc.add_argument("--listen", action="append", metavar="ENDPOINT")
    rc.add_argument("--mode", choices=("client", "peer"), default="client")
    rc.add_argument("--out", required=True, help="the .mcap file to write")
    rc.add_argument("--connect-retry", action="store_true", help="wait, retrying, until a --connect endpoint answers")
    rc.add_argument("--scenario", help="also record the Foxglove scene of this scenario's fleet (default: the "
                                       "scenario.toml beside --out, if any)")
    rc.add_argument("--start-at", type=float, metavar="UNIX", help="subscribe only at this wall time (Unix "
                    "seconds): a restart started ahead of its time records nothing before it")
    rc.set_defaults(func=cmd_record)


def add_up(sub) -> None:
    u = sub.add_parser("up", help="run the fleet: router, recorder and one process per robot")
    u.add_argument("scenario")
    u.add_argument("--out", required=True, help="run directory to write")
    u.add_argument("--time-scale", type=positive, default=1.0, metavar="K", help="run at real time x K")
    u.add_argument("--duration", type=positive, help="simulated seconds (default: the scenario's)")
    u.add_argument("--mode", choices=("client", "peer"), default="client",
                   help="client: every robot links to one router (default); peer: robots link only to their "
                        "neighbours")
    u.add_argument("--port", type=int, help="router port (default: a free port)")
    u.add_argument("--router-listen", action="append", metavar="ENDPOINT", help="the router also listens here, "
                   "for robots and bridges off this machine (repeatable; e.g. tcp/0.0.0.0:7447; default: loopback "
                   "only; client mode, not with --secure)")
    u.add_argument("--late", type=robot_seconds, action="append", metavar="ROBOT=SECONDS",
                   help="start this robot's process that many simulated seconds after the others")
    u.add_argument("--no-compare", action="store_true", help="skip the comparison with `pathsync sim`")
    u.add_argument("--publish-rate", type=positive, metavar="HZ",
                   help="s messages per simulated second (default: the scenario's [comm] rate_hz, else every "
                        "control step, as in the simulators; at most one per step)")
    u.add_argument("--compensate-delay", action="store_true",
                   help="agents predict each neighbour's s forward from its timestamp")
    u.add_argument("--stagger", action="store_true",
                   help="spread the robots' ticks over the first half of each control step, so that they do "
                        "not all compute and send at the same instant")
    u.add_argument("--fork-server", action=argparse.BooleanOptionalAction, default=True,
                   help="fork the robots from one process that imported the agent once (the default: start-up 5x "
                        "faster, PSS 24 -> 9 MiB per robot, CPU per tick no higher, docs/benchmarks.md); "
                        "--no-fork-server: one fresh Python process each")
    u.add_argument("--allow-lag", action="store_true",
                   help="exit 0 even if the run did not hold real time (metrics.json's realtime section says why)")
    u.add_argument("--secure", action="store_true",
                   help="per-process Zenoh credentials, default-deny access control at the router, TLS links "
                        "(client mode only)")
    u.add_argument("--live", nargs="?", const=DEFAULT_LIVE, metavar="HOST:PORT",
                   help=f"serve the fleet to Foxglove over WebSocket (`pathsync live`; default {DEFAULT_LIVE})")
    u.add_argument("--hosts", type=int, metavar="K", help="with --netns: place the robots round-robin on K "
                   "hosts, each a network namespace with its own router")
    u.add_argument("--netns", action="store_true", help="emulate the hosts as Linux network namespaces "
                   "(needs root and nft; the test subnet 10.77.0.0/24 exists only inside them)")
    u.add_argument("--transport", choices=("tcp", "udp"), default="tcp",
                   help="with --netns: the links to and between the routers (udp: best effort)")
    add_ros2_args(u)
    u.add_argument("--rosbag", action="store_true", help="also write the run's ROS 2 bag, rosbag2/ (always with "
                   "--ros2 or [ros2] enabled; docs/ros2.md)")
    u.set_defaults(func=cmd_up)


def add_live(sub) -> None:
    lv = sub.add_parser("live", help="serve a fleet's scene, plots and events to Foxglove (started by `up --live`)")
    lv.add_argument("--fleet", required=True)
    lv.add_argument("--connect", action="append", metavar="ENDPOINT")
    lv.add_argument("--mode", choices=("client", "peer"), default="client")
    lv.add_argument("--listen", type=host_port, default=DEFAULT_LIVE, metavar="HOST:PORT",
                    help=f"the WebSocket server's address (default {DEFAULT_LIVE})")
    lv.add_argument("--scenario", help="the fleet's scenario: its paths are drawn in the scene")
    lv.set_defaults(func=cmd_live)
