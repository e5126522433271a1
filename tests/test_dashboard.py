"""The terminal live table of `pathsync up`: a pure function of the latest telemetry."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings, strategies as st

from sim.fleet.dashboard import HOME_CLEAR, frame, render

ORDER = ("r1", "r2", "r3", "r4")
NEIGHBOURS = {r: 2 for r in ORDER}


def sample(t: float, s: float, v: float, vd: float, gamma: float, degree: int = 2, drops=None, misses: int = 0):
    return {"t": t, "s": s, "v": v, "vd": vd, "gamma": gamma, "degree": degree, "drops": drops or {},
            "deadline_misses": misses}


def test_the_table_shows_each_robot_and_the_fleet():
    latest = {"r1": sample(12.3, 12.345, 1.0, 1.0004, 2.469), "r2": sample(12.2, 24.69, 2.0, 2.0, 2.4695),
              "r3": sample(12.3, 37.0, 3.0, 3.0, 2.4667, degree=1, drops={"r2": {"jump": 1}, "r4": 3}, misses=7)}
    text = render(latest, {"r1", "r2", "r3"}, ORDER, NEIGHBOURS, 60.0)
    assert text.splitlines() == [
        "t =   12.30 / 60 s   spread 0.0028   alive 3/4",
        "robot            s        v       vd   nbrs  drops  misses",
        "r1           12.35    1.000    1.000    2/2      0       0",
        "r2           24.69    2.000    2.000    2/2      0       0",
        "r3           37.00    3.000    3.000    1/2      3       7",
        "r4               -        -        -    -/2      0       0  down",
    ]


def test_a_down_robot_is_left_out_of_the_spread():
    latest = {"r1": sample(1.0, 1.0, 1.0, 1.0, 0.5), "r2": sample(1.0, 1.0, 1.0, 1.0, 0.7),
              "r3": sample(0.5, 1.0, 1.0, 1.0, 9.0)}
    first = render(latest, {"r1", "r2"}, ORDER, NEIGHBOURS, 10.0).splitlines()[0]
    assert "spread 0.2 " in first and "alive 2/4" in first


def test_a_frame_is_drawn_over_the_previous_one():
    assert frame("a\nb") == HOME_CLEAR + "a\nb\n"


def test_a_large_fleet_is_cut_to_max_rows():
    order = [f"r{i}" for i in range(100)]
    lines = render({}, set(order), order, {}, 5.0, max_rows=10).splitlines()
    assert len(lines) == 2 + 10 + 1 and lines[-1] == "... and 90 more robots"


values = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(), st.text(max_size=5),
                   st.dictionaries(st.text(max_size=3), st.integers(), max_size=3))
telemetry = st.dictionaries(st.sampled_from(["t", "s", "v", "vd", "gamma", "degree", "drops", "deadline_misses"]),
                            values)


@settings(suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(st.dictionaries(st.sampled_from(ORDER), telemetry), st.sets(st.sampled_from(ORDER)))
def test_any_telemetry_renders_one_line_per_robot(latest, alive):
    lines = render(latest, alive, ORDER, NEIGHBOURS, 60.0).splitlines()
    assert len(lines) == 2 + len(ORDER)
    assert [ln.split()[0] for ln in lines[2:]] == list(ORDER)
    assert "nan" not in "".join(lines).lower()  # missing or non-finite numbers read "-"


def test_up_on_a_tty_draws_the_table_and_on_a_pipe_the_plain_lines(tmp_path):
    """A real paper fleet (time scale 10, 20 simulated s) with stderr on a pseudo-terminal. Heavy-run lock."""
    import os
    import pty
    import subprocess
    import sys
    from pathlib import Path

    from sim.fleet.dashboard import HOME_CLEAR

    repo = Path(__file__).resolve().parent.parent
    master, slave = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "sim.cli", "up", "scenarios/paper.toml", "--out", str(tmp_path / "run"),
                          "--time-scale", "5", "--duration", "20", "--no-compare", "--allow-lag"], cwd=repo, stdout=subprocess.PIPE,
                         stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    chunks = []
    try:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every writer has closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        stdout, _ = p.communicate(timeout=120)
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0
    assert stdout.decode().startswith(f"wrote {tmp_path / 'run'}: final spread")  # stdout is a pipe: plain lines
    frames = [f for f in b"".join(chunks).decode(errors="replace").split(HOME_CLEAR) if "robot" in f]
    assert len(frames) >= 5, len(frames)  # about 4 a second over 4 s of wall time
    tables = [f.replace("\r\n", "\n").splitlines() for f in frames]
    for table in tables:
        assert table[1].split() == ["robot", "s", "v", "vd", "nbrs", "drops", "misses"]
        assert [ln.split()[0] for ln in table[2:6]] == ["r1", "r2", "r3", "r4"]
    # the last table with every robot up: near the end of the run, each holding its two neighbours
    # (once the agents stop, the tables that follow say so: alive 0/4, and "down" on each row)
    last = [t for t in tables if "alive 4/4" in t[0]][-1]
    assert all(ln.split()[4] == "2/2" for ln in last[2:6])
    t = float(last[0].split()[2])
    assert 15.0 <= t <= 20.5
    for table in tables:  # as the agents stop, their rows say "down", as many as the header says are not alive
        alive = int(table[0].split("alive ")[1].split("/")[0])
        assert sum(ln.endswith("down") for ln in table[2:6]) == 4 - alive
