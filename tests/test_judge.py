"""sim.fleet.judge on synthetic counters: what each check catches, at its limit, and what it excuses.

The counters are built as an honest robot process would report them in its telemetry
(agent.node.RobotNode.telemetry): one sample per record period with t, ticks,
deadline_misses, published and rx per neighbour.  The fleet end to end is in
tests/test_realtime.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.fleet import judge
from sim.fleet.judge import (MAX_DEADLINE_MISS_FRACTION, MAX_LAG_WALL_S, LagWatch, RobotWindow, cumulative,
                             judge_run, lag_wall_s, link_fraction, robot_windows, verdict_lines)
from sim.results.metrics import compute_metrics, final_row, spread
from sim.results.timeseries import COLUMNS, Timeseries
from sim.scenario import load_scenario

PAPER = load_scenario("scenarios/paper.toml")  # 4 robots on a ring, dt 0.01 s, a sample every 10 ticks, 60 s
DURATION = PAPER.duration_s
K = 5.0


def honest(sc=PAPER, *, duration_s: float = DURATION, publish_every: int = 2) -> dict[str, list[dict]]:
    """The telemetry of a run that held: every tick on time, every message received."""
    every = sc.record_every
    n_end = int(round(duration_s / sc.dt_s))
    out = {}
    for r in sc.robot_ids:
        samples = []
        for n in range(0, n_end + 1, every):
            published = n // publish_every  # s(t + dt) goes out after the step; the sample comes before it
            samples.append({"t": n * sc.dt_s, "ticks": n + 1, "deadline_misses": 0, "published": published,
                            "rx": {j: published for j in sc.topology.neighbours(r)}})
        out[r] = samples
    return out


def with_misses(tel, robot, fraction):
    for m in tel[robot]:
        m["deadline_misses"] = int(fraction * m["ticks"])
    return tel


def with_loss(tel, receiver, sender, fraction):
    for m in tel[receiver]:
        m["rx"][sender] = int((1 - fraction) * m["rx"][sender])
    return tel


def cut_after(tel, robot, t_s):
    tel[robot] = [m for m in tel[robot] if m["t"] <= t_s]
    return tel


def thin(tel, robot, keep_every):
    tel[robot] = tel[robot][::keep_every] + [tel[robot][-1]]
    return tel


def without(tel, robot):
    del tel[robot]
    return tel


CASES = [
    # (id, telemetry, max lag per robot, interrupted, the reasons' beginnings (empty: held))
    ("honest", honest(), {}, None, []),
    ("misses at the limit", with_misses(honest(), "r3", MAX_DEADLINE_MISS_FRACTION), {}, None, []),
    ("misses over the limit", with_misses(honest(), "r3", 0.21), {}, None,
     ["deadline misses: 1 of 4 robots missed more than 20 % of their ticks (worst r3: 1260 of 6001, 21.0 %, "
      "by its last telemetry sample at t = 60 s)"]),
    ("a link loses a fifth", with_loss(honest(), "r1", "r2", 0.2), {}, None,
     ["messages lost: 1 of 8 links received less than 90 % of what the sender published (worst r2->r1: "
      "2400 of 3000, 80.0 %)"]),
    ("a link loses a twentieth", with_loss(honest(), "r1", "r2", 0.05), {}, None, []),
    ("telemetry ends early", cut_after(honest(), "r4", 30.0), {}, None,
     ["telemetry: 1 robots' recording ends before the end of their run (worst r4: 30 s of 60 s)"]),
    ("last sample lost", cut_after(honest(), "r4", 59.9), {}, None, []),
    ("telemetry sparse", thin(honest(), "r1", 3), {}, None,
     ["telemetry: the recording holds less than 90 % of the samples of 1 robots (worst r1: 202 of 601)"]),
    ("no telemetry", without(honest(), "r4"), {}, None,
     ["no counters at all from 1 robots (r4)", "telemetry: 1 of 4 robots have none in the recording (r4)"]),
    ("fell behind", honest(), {"r2": 0.8, "r1": 0.1}, None,
     ["fell behind real time x 5: 1 of 4 robots more than 0.5 s of wall time behind (worst r2: 0.80 s)"]),
    ("lag at the limit", honest(), {"r2": MAX_LAG_WALL_S}, None, []),
    ("overran", honest(), {}, judge.OVERRAN,
     ["the agents overran their duration: their loops ended well after epoch + duration / K"]),
]


@pytest.mark.parametrize("tel, lag, interrupted, expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_check_catches_its_failure_and_only_it(tel, lag, interrupted, expected):
    lags = {r: lag.get(r, 0.0) for r in PAPER.robot_ids}
    v = judge_run(PAPER, K, tel, duration_s=DURATION, max_lag_wall_s=lags, interrupted=interrupted)
    assert list(v.reasons) == expected
    assert v.held is (not expected)
    d = v.as_dict()
    assert d["held"] is v.held and d["reasons"] == expected
    assert d["limits"]["max_deadline_miss_fraction"] == MAX_DEADLINE_MISS_FRACTION


def test_the_numbers_of_an_honest_run():
    v = judge_run(PAPER, K, honest(), duration_s=DURATION, max_lag_wall_s={r: 0.01 for r in PAPER.robot_ids})
    n = v.numbers
    assert n["received_fraction_min"] == pytest.approx(1.0)
    assert set(n["received_fraction"]) == {"r1->r2", "r1->r4", "r2->r1", "r2->r3", "r3->r2", "r3->r4", "r4->r1",
                                           "r4->r3"}
    assert n["deadline_miss_fraction_max"] == 0.0 and n["max_lag_wall_s"] == 0.01
    assert n["robots"]["r1"]["telemetry_recorded"] == n["robots"]["r1"]["telemetry_expected"] == 601
    assert verdict_lines(v.as_dict()) == []


def test_the_monitors_latest_sample_completes_a_recording_that_lost_the_end():
    """Counters come from the latest sample anyone saw; the recording's end is still judged on its own."""
    full = with_misses(honest(), "r1", 0.04)  # under the limit
    tel = cut_after(honest(), "r1", 10.0)  # the recording lost r1 after 10 s, when it had missed nothing yet
    latest = {"r1": full["r1"][-1]}  # the monitor saw its last sample
    v = judge_run(PAPER, K, tel, duration_s=DURATION, latest=latest)
    assert v.numbers["robots"]["r1"]["deadline_misses"] == 240 and v.numbers["robots"]["r1"]["ticks"] == 6001
    assert v.reasons == ("telemetry: 1 robots' recording ends before the end of their run (worst r1: 10 s of 60 s)",)


def test_verdict_lines_say_what_failed_and_what_to_do():
    v = judge_run(PAPER, K, with_misses(honest(), "r2", 0.5), duration_s=DURATION)
    lines = verdict_lines(v.as_dict())
    assert lines[0] == "pathsync up: the run did not hold real time x 5:"
    assert lines[1].startswith("  - deadline misses: 1 of 4 robots")
    assert lines[-1] == "  try a lower --time-scale or fewer robots (or --allow-lag to accept the run as it is)"


# -- scheduled faults are not lag ----------------------------------------------------------------
def test_a_crash_without_restart_ends_the_robots_window():
    sc = load_scenario("scenarios/faults/crash.toml")  # r2 crashes at 20 s of 80
    w = robot_windows(sc, sc.duration_s)
    assert w["r2"] == RobotWindow(0.0, 20.0, 20.0) and w["r1"] == RobotWindow(0.0, 80.0)
    tel = cut_after(honest(sc, duration_s=sc.duration_s), "r2", 20.0)
    v = judge_run(sc, K, tel, duration_s=sc.duration_s, windows=w, max_lag_wall_s={r: 0.0 for r in sc.robot_ids})
    assert v.held, v.reasons
    assert v.numbers["links_not_judged"] == ["r1->r2", "r2->r1", "r2->r3", "r3->r2"]
    assert judge.live_at_end(w, sc.duration_s) == ("r1", "r3", "r4")


def test_a_restart_keeps_its_window_and_sums_its_counters():
    sc = load_scenario("scenarios/faults/restart.toml")  # r3 crashes at 10 s, restarts fresh at 15 s
    w = robot_windows(sc, sc.duration_s)
    assert w["r3"] == RobotWindow(0.0, sc.duration_s, 10.0)
    tel = honest(sc, duration_s=sc.duration_s)
    first = [m for m in tel["r3"] if m["t"] <= 10.0]
    second = [dict(m, ticks=m["ticks"] - 1500, deadline_misses=1) for m in tel["r3"] if m["t"] >= 15.0]
    tel["r3"] = first + second
    v = judge_run(sc, K, tel, duration_s=sc.duration_s, windows=w)
    assert v.held, v.reasons
    assert v.numbers["robots"]["r3"]["ticks"] == 1001 + (9001 - 1500)  # both processes' ticks
    assert v.numbers["robots"]["r3"]["deadline_misses"] == 1


def test_links_are_not_judged_when_the_scenario_injects_link_faults():
    sc = load_scenario("scenarios/faults/loss.toml")
    tel = with_loss(honest(sc, duration_s=sc.duration_s), "r1", "r2", 0.5)
    v = judge_run(sc, K, tel, duration_s=sc.duration_s)
    assert v.held, v.reasons
    assert v.numbers["links_not_judged"] == "the scenario injects link faults"


def test_a_late_robot_and_its_neighbours_start_late():
    """Its neighbours wait for it before their first tick (agent.process); the others do not."""
    w = robot_windows(PAPER, DURATION, {"r3": 15.0})
    assert {r: x.start_s for r, x in w.items()} == {"r1": 0.0, "r2": 15.0, "r3": 15.0, "r4": 15.0}
    tel = honest()
    for r in ("r2", "r3", "r4"):  # in their loops 1.5 s of simulated time after 15 s
        tel[r] = [m for m in tel[r] if m["t"] >= 16.5]
    v = judge_run(PAPER, K, tel, duration_s=DURATION, windows=w)
    assert v.held, v.reasons
    assert v.numbers["robots"]["r3"]["telemetry_expected"] == 436


# -- the watch while the run goes on --------------------------------------------------------------
W = RobotWindow(0.0, 60.0)


@pytest.mark.parametrize("wall_s, t_s, window, lag", [
    (2.0, 10.0 - 0.1, W, 0.0),           # on time: one record period behind is what a sample is
    (2.0, 5.0, W, (10.0 - 5.0 - 0.1) / K),
    (2.0, None, W, (10.0 - 0.1) / K),     # nothing heard yet
    (20.0, 59.0, W, (60.0 - 59.0 - 0.1) / K),  # due is capped at the end of the run
    (20.0, 60.0, W, 0.0),
    (1.0, None, RobotWindow(10.0, 60.0), 0.0),   # not started yet
    (3.0, None, RobotWindow(10.0, 60.0), 0.0),   # a late robot's process is starting (START_GRACE_WALL_S)
    (9.0, None, RobotWindow(10.0, 60.0), (45.0 - 10.0 - 0.1) / K),
    (9.0, 30.0, RobotWindow(0.0, 60.0, 20.0), 0.0),  # after its first node fault: excused
])
def test_lag_wall_s(wall_s, t_s, window, lag):
    assert lag_wall_s(wall_s, t_s, K, window, 0.1) == pytest.approx(lag)


def test_the_watch_warns_once_as_soon_as_a_robot_is_behind():
    w = LagWatch(PAPER, K, {r: W for r in PAPER.robot_ids})
    assert w.observe(1.0, {r: 4.9 for r in PAPER.robot_ids}) is None
    warning = w.observe(2.0, dict({r: 9.9 for r in PAPER.robot_ids}, r3=6.0))
    assert warning == ("warning: the fleet is falling behind real time x 5: 1 of 4 robots more than 0.5 s of wall "
                       "time behind (worst r3: 0.78 s); this run will not count as real time (try a lower "
                       "--time-scale or fewer robots)")
    assert w.observe(3.0, dict({r: 14.9 for r in PAPER.robot_ids}, r3=6.0, r4=11.0)) is None  # once
    assert w.behind == {"r3", "r4"}
    assert w.max_lag_wall_s["r3"] == pytest.approx((15.0 - 6.0 - 0.1) / K)


def test_the_watch_keeps_the_furthest_time_a_robot_reported():
    """A sample stamped with an old t (forged on the robot's telemetry key) does not set it back."""
    w = LagWatch(PAPER, K, {r: W for r in PAPER.robot_ids})
    assert w.observe(2.0, {r: 9.9 for r in PAPER.robot_ids}) is None
    assert w.observe(2.1, dict({r: 10.4 for r in PAPER.robot_ids}, r1=0.0)) is None
    assert w.max_lag_wall_s["r1"] == pytest.approx((10.5 - 9.9 - 0.1) / K)


# -- laws on any input -----------------------------------------------------------------------------
@given(st.lists(st.lists(st.integers(0, 50), min_size=1, max_size=20), min_size=1, max_size=5))
def test_cumulative_sums_every_process_of_a_robot(increments):
    """Processes one after another, each counting from zero: the cumulative count ends at the sum of
    their last counts and never goes down."""
    samples, t = [], 0.0
    for proc in increments:
        count = 0
        for k, inc in enumerate(proc):
            count += inc if k else max(inc, 0)
            if k == 0 and samples and count >= samples[-1]["ticks"]:
                count = 0  # a new process starts below where the old one ended
            samples.append({"t": t, "ticks": count})
            t += 0.1
    _, c = cumulative(samples, "ticks")
    assert np.all(np.diff(c) >= 0)
    ends = [samples[0]["ticks"]]
    for a, b in zip(samples, samples[1:]):
        ends.append(ends[-1] + (b["ticks"] - a["ticks"] if b["ticks"] >= a["ticks"] else b["ticks"]))
    assert c[-1] == ends[-1]


@settings(max_examples=50)
@given(st.floats(0.0, 0.9), st.integers(0, 30), st.integers(0, 30))
def test_link_fraction_is_the_received_share_over_the_time_both_ran(loss, start_rx, end_tx):
    """Whatever part of the run each side's telemetry covers, the fraction is what was lost."""
    tel = with_loss(honest(), "r1", "r2", loss)
    rx, tx = tel["r1"][start_rx:], tel["r2"][: len(tel["r2"]) - end_tx]
    got = link_fraction(rx, "r2", tx)
    assert got is not None
    assert got[0] / got[1] == pytest.approx(1 - loss, abs=0.02)


# -- the metrics of a partial fleet ------------------------------------------------------------------
def grid(last_rows: dict[str, int | None], n: int = 10) -> Timeseries:
    """A time series of n records in which each robot has data up to its last row (None: no data)."""
    robots = tuple(last_rows)
    data = {c: np.full((n, len(robots)), np.nan) for c in COLUMNS}
    for i, r in enumerate(robots):
        k = last_rows[r]
        if k is None:
            continue
        data["gamma"][: k + 1, i] = 1.0 + 0.1 * i * np.exp(-np.arange(k + 1))
        data["v"][: k + 1, i] = 2.0
        for c in ("x1", "y1", "psi1", "vd"):
            data[c][: k + 1, i] = 0.0
    return Timeseries(np.arange(n) * 0.5, robots, data)


@pytest.mark.parametrize("last_rows, live, row, reason, without_data", [
    ({"a": 9, "b": 9, "c": 9}, None, 9, "the end of the run", []),
    ({"a": 9, "b": 9, "c": 4}, None, 9, "the end of the run", []),  # the simulators: c is down (crashed)
    ({"a": 9, "b": 9, "c": 4}, ("a", "b", "c"), 4,
     "the last time every live robot reached: c's data ends at t = 2 s of 4.5 s", []),
    ({"a": 9, "b": 9, "c": None}, ("a", "b", "c"), 9, "the end of the run", ["c"]),
    ({"a": 9, "b": 9}, ("a", "b", "z"), 9, "the end of the run", ["z"]),
    ({"a": None, "b": None}, ("a", "b"), 9, "no live robot has data", ["a", "b"]),
])
def test_final_row(last_rows, live, row, reason, without_data):
    assert final_row(grid(last_rows), live) == (row, reason, without_data)


def test_a_spread_over_fewer_than_two_robots_is_none_with_a_reason():
    ts = grid({"a": 9, "b": 2})
    sp = spread(ts)
    assert np.isnan(sp[3:]).all() and np.isfinite(sp[:3]).all()
    m = compute_metrics(ts, vmin=0.1, vmax=6.0, nominal_speed={"a": 2.0, "b": 2.0})
    assert m["final_spread"] is None
    assert m["final_spread_reason"] == "1 robot with data at t_final_s: a spread needs two"
    assert m["settling_time_s"] == {"0.001": None, "0.01": None}  # no spread at the end: not settled


def test_partial_fleet_metrics_are_taken_where_every_live_robot_has_data():
    ts = grid({"a": 9, "b": 9, "c": 4})
    m = compute_metrics(ts, vmin=0.1, vmax=6.0, nominal_speed=dict.fromkeys("abc", 2.0), live=("a", "b", "c"))
    assert m["t_final_s"] == 2.0 and m["t_final_reason"].startswith("the last time every live robot reached")
    assert m["final_speed_mps"] == {"a": 2.0, "b": 2.0, "c": 2.0}
    assert m["final_spread"] == pytest.approx(0.2 * math.exp(-4))
    assert m["robots_without_data"] == []
