"""The fork server of `pathsync up` (sim.fleet.forkserver): a robot it forks behaves as a subprocess of
the launcher would: the launcher's own child, in its own process group, with its command line in
/proc, its output in its log, and its exit code or signal as its return code."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from agent.lifetime import PARENT_ENV
from sim.fleet import forkserver
from sim.fleet.supervisor import cli_command

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif(not forkserver.available(), reason="needs Linux fork and pidfds")


@pytest.fixture(autouse=True)
def not_a_subreaper_after():
    """ForkServer.start makes this process a child subreaper (as it does the launcher): not beyond a test."""
    yield
    forkserver.become_subreaper(False)


async def _started(tmp_path: Path) -> forkserver.ForkServer:
    fs = forkserver.ForkServer()
    env = dict(os.environ, **{PARENT_ENV: str(os.getpid())})
    env["PYTHONPATH"] = os.pathsep.join((str(REPO), str(tmp_path), env.get("PYTHONPATH", "")))
    (tmp_path / "envprobe.py").write_text("import os, sys\n\ndef main(args):\n"
                                          "    print('mark', os.environ.get('PATHSYNC_TEST_MARK'), sys.argv)\n"
                                          "    return 7\n")
    await fs.start(env, str(tmp_path / "forkserver.log"))
    return fs


def _cmdline(pid: int) -> list[str]:
    return [a for a in Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0") if a]


def test_forked_robot_is_our_child_with_its_exit_code_log_and_command_line(tmp_path):
    async def main() -> None:
        fs = await _started(tmp_path)
        try:
            ok = await fs.spawn(cli_command("check", str(REPO / "scenarios/paper.toml")), str(tmp_path / "ok.log"), {})
            bad = await fs.spawn(cli_command("check", str(tmp_path / "missing.toml")), str(tmp_path / "bad.log"), {})
            assert ok is not None and bad is not None
            assert await asyncio.wait_for(ok.wait(), 30) == 0
            assert await asyncio.wait_for(bad.wait(), 30) == 2
            assert "ok: scenario 'paper', 4 robots" in (tmp_path / "ok.log").read_text()
            assert "missing.toml" in (tmp_path / "bad.log").read_text()
            assert "Traceback" not in (tmp_path / "bad.log").read_text()
            # its extra environment, its arguments, main's return value as its exit code
            probe = await fs.spawn([sys.executable, "-m", "envprobe", "a", "b"], str(tmp_path / "probe.log"),
                                   {"PATHSYNC_TEST_MARK": "r9"})
            assert probe is not None and await asyncio.wait_for(probe.wait(), 30) == 7
            assert (tmp_path / "probe.log").read_text() == "mark r9 ['envprobe', 'a', 'b']\n"
            # a robot waiting for its epoch: the launcher's child, its own session, `sim.cli agent` in /proc
            argv = cli_command("agent", str(REPO / "scenarios/paper.toml"), "--robot", "r2", "--mode", "peer",
                               "--epoch", "announce")
            robot = await fs.spawn(argv, str(tmp_path / "r2.log"), {})
            assert robot is not None
            with open(f"/proc/{robot.pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            assert int(fields[1]) == os.getpid()  # ppid: this process (the subreaper), not the server
            assert int(fields[3]) == robot.pid  # session id: its own
            assert _cmdline(robot.pid) == argv
            time.sleep(0.2)
            robot.send_signal(signal.SIGKILL)
            assert await asyncio.wait_for(robot.wait(), 30) == -signal.SIGKILL
            robot.send_signal(signal.SIGTERM)  # ended: nothing to signal, no error
        finally:
            await fs.aclose(5.0)
        assert fs.proc is not None and fs.proc.returncode is not None

    asyncio.run(main())


def test_no_fork_server_when_it_cannot_start(tmp_path, monkeypatch):
    async def main() -> None:
        fs = forkserver.ForkServer()
        monkeypatch.setattr(forkserver, "server_command", lambda fd: [sys.executable, "-c", "pass"])
        await fs.start(dict(os.environ), str(tmp_path / "forkserver.log"))
        assert await fs.spawn(cli_command("check", "x.toml"), str(tmp_path / "x.log"), {}) is None
        assert fs.failed.startswith("the fork server is gone") or fs.failed == "no reply"
        await fs.aclose(5.0)

    asyncio.run(main())


def test_a_preloaded_scenario_is_read_once_and_again_when_the_file_changes(tmp_path):
    from sim.scenario.load import _PRELOADED, load_scenario, preload_scenario
    from topology.fields import InputError

    path = tmp_path / "paper.toml"
    text = (REPO / "scenarios/paper.toml").read_text()
    (tmp_path / "topologies").symlink_to(REPO / "scenarios/topologies")  # the paper's topology file, relative to it
    path.write_text(text)
    try:
        assert load_scenario(path) is not load_scenario(path)  # not preloaded: read each time
        assert preload_scenario(path)
        first = load_scenario(path)
        assert load_scenario(str(path)) is first and first.duration_s == load_scenario(REPO / "scenarios/paper.toml").duration_s
        path.write_text(text.replace("duration_s = ", "duration_s = 1", 1))  # another size and mtime: read again
        again = load_scenario(path)
        assert again is not first and again.duration_s != first.duration_s
        path.write_text("robots = 3\n")
        assert not preload_scenario(path)  # invalid: load_scenario says why
        with pytest.raises(InputError):
            load_scenario(path)
        assert not preload_scenario(tmp_path / "missing.toml")
    finally:
        _PRELOADED.clear()


def test_a_forked_robot_of_a_missing_scenario_says_so(tmp_path):
    async def main() -> None:
        fs = await _started(tmp_path)
        try:
            robot = await fs.spawn(cli_command("agent", str(tmp_path / "missing.toml"), "--robot", "r1"),
                                   str(tmp_path / "r1.log"), {})
            assert robot is not None and await asyncio.wait_for(robot.wait(), 30) == 2
            assert "missing.toml" in (tmp_path / "r1.log").read_text()
        finally:
            await fs.aclose(5.0)

    asyncio.run(main())


def test_the_lean_parser_is_built_once_and_parses_each_robot_on_its_own():
    import sim.cli

    sim.cli.before_fork()  # what the fork server calls before it forks the robots
    p = sim.cli.lean_parser()
    assert sim.cli.lean_parser() is p
    a = p.parse_args(["agent", "x.toml", "--robot", "r1", "--connect", "tcp/127.0.0.1:1"])
    b = p.parse_args(["agent", "y.toml", "--robot", "r2"])
    assert (a.scenario, a.robot, a.connect) == ("x.toml", "r1", ["tcp/127.0.0.1:1"])
    assert (b.scenario, b.robot, b.connect) == ("y.toml", "r2", None)
    assert a.func is b.func
