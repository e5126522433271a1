"""The robot's compiled tick (agent.jittick, opt-in with PATHSYNC_JIT_TICK=1): where it agrees with the
float tick, where and why it does not, and that the fork server hands it to the robots it forks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agent import jittick
from agent.messages import SMessage
from agent.node import RobotNode
from sim.scenario import load_scenario

SCENARIOS = ["paper", "figure8", "offset_convoy", "racetrack", "rosette8"]


@pytest.fixture
def jit_tick(monkeypatch):
    monkeypatch.setenv(jittick.ENV, "1")


def _pair(sc, rid: str) -> tuple[RobotNode, RobotNode]:
    nodes = []
    for _ in range(2):
        node = RobotNode(sc.robot_config(rid), lambda b: None, lambda b: None)
        for j in sc.topology.neighbours(rid):
            node.receive(j, SMessage(j, 1, sc.robot(j).initial.s0, 0.0).encode(), 0.0)
        nodes.append(node)
    nodes[0].compiled = None  # the float tick
    return nodes[0], nodes[1]


def test_off_by_default(monkeypatch):
    monkeypatch.delenv(jittick.ENV, raising=False)
    sc = load_scenario("scenarios/paper.toml")
    assert not jittick.prepare([sc.robot_config(sc.robot_ids[0])])
    assert jittick.compiled_tick(sc.robot_config(sc.robot_ids[0])) is None


@pytest.mark.parametrize("name", SCENARIOS)
def test_compiled_tick_follows_the_float_tick(name, jit_tick):
    """Within 1e-12 (relative) over 300 ticks of two robots, with the same counts of everything."""
    sc = load_scenario(f"scenarios/{name}.toml")
    assert jittick.prepare(sc.robot_config(rid) for rid in sc.robot_ids)
    for rid in sc.robot_ids[:2]:
        floats, compiled = _pair(sc, rid)
        assert compiled.compiled is not None
        for n in range(300):
            ev_f, ev_c = floats.step(n), compiled.step(n)
            scale = np.maximum(1.0, np.abs(floats.state))
            assert np.all(np.abs(compiled.state - floats.state) <= 1e-12 * scale), (rid, n)
            for a, b in zip(ev_f, ev_c):
                assert np.all(np.abs(np.asarray(a) - np.asarray(b)) <= 1e-12 * np.maximum(1.0, np.abs(a))), (rid, n)
        assert compiled.count == floats.count


def test_why_it_is_not_bit_identical():
    """CPython's x ** 2 is the C library's pow(x, 2.0); numba's is x * x.  They differ in the last bit
    for some x, which is what keeps the compiled tick opt-in.  If this test fails, the two agree and
    the compiled tick can be checked for bit identity (and made the default)."""
    import numba

    square = numba.njit(lambda x: x ** 2)
    xs = np.random.default_rng(1).uniform(-3.0, 3.0, 20_000).tolist()
    differ = [x for x in xs if square(x) != x ** 2]
    assert differ
    x = differ[0]
    assert square(x) == x * x and abs(x ** 2 - x * x) <= math.ulp(x * x)


def test_other_argument_types_fall_back_to_floats(jit_tick):
    """Compilation is off after `prepare`: a robot whose arguments have types not prepared (an integer
    gain here) runs the float tick instead of compiling in its own process."""
    sc = load_scenario("scenarios/paper.toml")
    cfg = sc.robot_config(sc.robot_ids[0])
    assert jittick.prepare([cfg])
    odd = dataclasses.replace(cfg, gains=cfg.gains._replace(k1=3))
    assert jittick.compiled_tick(cfg) is not None
    assert jittick.compiled_tick(odd) is None
    assert RobotNode(odd, lambda b: None, lambda b: None).compiled is None


def test_the_fork_server_prepares_it_for_the_robots_it_forks(tmp_path, monkeypatch):
    """With PATHSYNC_JIT_TICK=1, a process forked after a robot of the scenario was asked for runs the
    compiled tick without compiling anything itself (compilation is disabled in the fork)."""
    import asyncio
    import os
    import signal
    import sys
    from pathlib import Path

    from agent.lifetime import PARENT_ENV
    from sim.fleet import forkserver
    from sim.fleet.supervisor import cli_command

    if not forkserver.available():
        pytest.skip("needs Linux fork and pidfds")
    repo = Path(__file__).resolve().parent.parent
    paper = str(repo / "scenarios/paper.toml")
    (tmp_path / "tickprobe.py").write_text(
        "import sys\nfrom agent import jittick\nfrom agent.node import RobotNode\nfrom sim.scenario import load_scenario\n\n"
        "def main(args):\n    sc = load_scenario(args[0])\n    node = RobotNode(sc.robot_config('r1'), print, print)\n"
        "    print('numba' in sys.modules, node.compiled is not None, jittick._state['tick']._can_compile)\n"
        "    return 0\n")

    async def main() -> None:
        fs = forkserver.ForkServer()
        env = dict(os.environ, **{PARENT_ENV: str(os.getpid()), jittick.ENV: "1"})
        env["PYTHONPATH"] = os.pathsep.join((str(repo), str(tmp_path), env.get("PYTHONPATH", "")))
        await fs.start(env, str(tmp_path / "forkserver.log"))
        try:
            robot = await fs.spawn(cli_command("agent", paper, "--robot", "r1", "--mode", "peer", "--epoch", "announce"),
                                   str(tmp_path / "r1.log"), {})  # the server prepares the tick before this fork
            assert robot is not None
            robot.send_signal(signal.SIGKILL)
            await asyncio.wait_for(robot.wait(), 60)
            probe = await fs.spawn([sys.executable, "-m", "tickprobe", paper], str(tmp_path / "probe.log"), {})
            assert probe is not None and await asyncio.wait_for(probe.wait(), 60) == 0
            assert (tmp_path / "probe.log").read_text() == "True True False\n"
        finally:
            await fs.aclose(5.0)
            forkserver.become_subreaper(False)

    asyncio.run(main())
