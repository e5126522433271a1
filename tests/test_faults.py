"""The fault model (agent/faults.py): predicates, Gilbert-Elliott statistics, seeding, parsing."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from agent import faults as F
from agent.faults import (INF, AgentSettings, Cut, Delay, Duplicate, FaultSchedule, GilbertElliott,
                          GilbertElliottState, Links, LinkChannel, Loss, Reorder, SwitchedEdge, Switching, Window,
                          parse_link)
from sim.scenario.faults import parse_faults
from topology.fields import Errors, InputError, Table

ROBOTS = ("r1", "r2", "r3", "r4")



@pytest.mark.parametrize("window,t,active", [
    (Window(), 0.0, True), (Window(), 1e9, True), (Window(2.0, 5.0), 1.99, False), (Window(2.0, 5.0), 2.0, True),
    (Window(2.0, 5.0), 4.999, True), (Window(2.0, 5.0), 5.0, False), (Window(0.0, INF), -0.1, False)])
def test_window_is_half_open(window, t, active):
    assert window.active(t) is active


@pytest.mark.parametrize("spec,links", [
    ("r1->r2", {("r1", "r2")}), ("r1<->r2", {("r1", "r2"), ("r2", "r1")}), (" r3 -> r4 ", {("r3", "r4")})])
def test_parse_link(spec, links):
    assert parse_link(spec) == links


@pytest.mark.parametrize("spec", ["r1", "r1->r1", "->r2", "r1->r2->r3", "r1<->", ""])
def test_parse_link_rejects(spec):
    with pytest.raises(ValueError):
        parse_link(spec)


@pytest.mark.parametrize("sel,link,covered", [
    (Links.all(), ("r4", "r1"), True), (Links.of("r1->r2"), ("r1", "r2"), True),
    (Links.of("r1->r2"), ("r2", "r1"), False), (Links.of("r1<->r2"), ("r2", "r1"), True),
    (Links.of("r1->r2", "r3<->r4"), ("r4", "r3"), True), (Links(frozenset()), ("r1", "r2"), False)])
def test_link_selector(sel, link, covered):
    assert sel.covers(link) is covered


CUT = FaultSchedule(cuts=(Cut(Window(10.0, 20.0), Links.of("r1->r2")),))
SW = FaultSchedule(switching=(Switching(Window(0.0, 100.0), (SwitchedEdge(F.parse_link("r1<->r2"), None, 1.0),),
                                        period_s=4.0, on_s=1.0),))
LISTED = FaultSchedule(switching=(Switching(Window(), (SwitchedEdge(F.parse_link("r2->r3"), ((0.0, 5.0), (10.0, 15.0))),)),))


@pytest.mark.parametrize("sched,link,t,cut", [
    (CUT, ("r1", "r2"), 9.99, False), (CUT, ("r1", "r2"), 10.0, True), (CUT, ("r1", "r2"), 19.99, True),
    (CUT, ("r1", "r2"), 20.0, False), (CUT, ("r2", "r1"), 15.0, False),  # one direction only
    (SW, ("r1", "r2"), 0.5, True),    # phase 1: on for t mod 4 in [1, 2)
    (SW, ("r1", "r2"), 1.0, False), (SW, ("r2", "r1"), 1.5, False), (SW, ("r1", "r2"), 2.0, True),
    (SW, ("r1", "r2"), 5.5, False), (SW, ("r2", "r3"), 0.5, False),  # unlisted edges are untouched
    (SW, ("r1", "r2"), 100.5, False),  # outside the window
    (LISTED, ("r2", "r3"), 4.9, False), (LISTED, ("r2", "r3"), 5.0, True), (LISTED, ("r2", "r3"), 12.0, False),
    (LISTED, ("r2", "r3"), 15.0, True), (LISTED, ("r3", "r2"), 7.0, False)])
def test_is_cut(sched, link, t, cut):
    assert sched.is_cut(link, t) is cut


@pytest.mark.parametrize("shape,expected", [
    (F.halves(ROBOTS), {("r1", "r3"), ("r1", "r4"), ("r2", "r3"), ("r2", "r4")}),
    (F.isolate(ROBOTS, "r2"), {("r2", "r1"), ("r2", "r3"), ("r2", "r4")}),
    (F.bridge(ROBOTS), {("r1", "r4"), ("r2", "r4")}),  # r3 (first of the second half) talks to both sides
    (F.bridge(ROBOTS, "r1"), {("r2", "r3"), ("r2", "r4")}),  # others [r2] | [r3, r4] around r1
    (F.groups_cut(ROBOTS, [["r1", "r3"], ["r2", "r4"]]), {("r1", "r2"), ("r1", "r4"), ("r3", "r2"), ("r3", "r4")}),
])
def test_partition_shapes_are_symmetric_cut_sets(shape, expected):
    sym = expected | {(b, a) for a, b in expected}
    assert shape == sym


LINK = ("r1", "r2")


def chan(s: FaultSchedule, seed: int = 0, link=LINK) -> LinkChannel:
    return LinkChannel(s, link, seed)


def keys(seed: int = 0, link=LINK) -> tuple[int, int]:
    return F.seed_key(seed), F.link_key(link)


@pytest.mark.parametrize("p,t,window,expected_rate", [
    (0.0, 1.0, Window(), 0.0), (1.0, 1.0, Window(), 1.0), (0.3, 1.0, Window(), 0.3), (0.9, 1.0, Window(), 0.9),
    (0.9, 1.0, Window(2.0, 3.0), 0.0)])
def test_bernoulli_drops(p, t, window, expected_rate):
    s = FaultSchedule(losses=(Loss(window, Links.all(), p),))
    ch, n = chan(s, 1), 20000
    lost = sum(bool(s.drops(LINK, t, seq, ch.ge)) for seq in range(1, n + 1))
    assert abs(lost / n - expected_rate) < 4 * math.sqrt(max(expected_rate * (1 - expected_rate), 1e-9) / n) + 1e-12


@pytest.mark.parametrize("d,jitter,dist,lo,hi,mean", [
    (0.05, 0.0, "none", 0.05, 0.05, 0.05), (0.05, 0.01, "uniform", 0.04, 0.06, 0.05),
    (0.05, 0.01, "normal", 0.0, 1.0, 0.05), (0.05, 0.02, "exponential", 0.05, 10.0, 0.07),
    (0.0, 0.05, "normal", 0.0, 1.0, None)])  # clipped at 0: never negative
def test_delay_distributions(d, jitter, dist, lo, hi, mean):
    s = FaultSchedule(delays=(Delay(Window(), Links.all(), d, jitter, dist),))
    sk, lk = keys(2)
    x = np.array([s.delay_s(LINK, 0.0, seq, sk, lk) for seq in range(20000)])
    assert x.min() >= lo - 1e-12 and x.max() <= hi + 1e-12
    if mean is not None:
        assert abs(x.mean() - mean) < 1e-3
    if dist == "normal" and d > 0:  # Box-Muller gives the normal's spread
        assert abs(x.std() - jitter) < 3e-4
    # the second copy of a duplicate draws its own delay
    y = np.array([s.delay_s(LINK, 0.0, seq, sk, lk, 1) for seq in range(2000)])
    assert jitter == 0.0 or not np.array_equal(x[:2000], y)


def test_delays_add_and_respect_windows_and_links():
    s = FaultSchedule(delays=(Delay(Window(), Links.all(), 0.01), Delay(Window(5.0, 6.0), Links.of("r1->r2"), 0.1)))
    sk, lk = keys()
    assert s.delay_s(("r1", "r2"), 5.5, 1, sk, lk) == pytest.approx(0.11)
    assert s.delay_s(("r2", "r1"), 5.5, 1, sk, lk) == pytest.approx(0.01)
    assert s.delay_s(("r1", "r2"), 6.0, 1, sk, lk) == pytest.approx(0.01)


@pytest.mark.parametrize("p", [0.0, 0.25, 1.0])
def test_duplicates_and_reorder(p):
    s = FaultSchedule(duplicates_=(Duplicate(Window(), Links.all(), p),), reorders=(Reorder(Window(), Links.all(), p, 0.05),))
    sk, lk = keys(3)
    n = 20000
    dup = np.mean([s.duplicates(LINK, 0.0, seq, sk, lk) for seq in range(n)])
    hold = np.array([s.reorder_hold_s(LINK, 0.0, seq, sk, lk) for seq in range(n)])
    assert abs(dup - p) < 0.02 and abs(np.mean(hold > 0) - p) < 0.02
    assert set(np.unique(hold)) <= {0.0, 0.05}
    if 0 < p < 1:  # duplicate and reorder draw from their own streams: independent
        both = np.mean(np.array([s.duplicates(LINK, 0.0, seq, sk, lk) for seq in range(n)]) & (hold > 0))
        assert abs(both - p * p) < 0.02


def test_fate_cut_then_loss_then_copies():
    s = FaultSchedule(cuts=CUT.cuts, duplicates_=(Duplicate(Window(), Links.all(), 1.0),),
                      delays=(Delay(Window(), Links.all(), 0.02),))
    ch = chan(s)
    assert ch.fate(15.0, 7).cut
    f = ch.fate(25.0, 8)
    assert not f.cut and not f.dropped and f.delays_s == (0.02, 0.02)
    c2 = chan(FaultSchedule(losses=(Loss(Window(), Links.all(), 1.0),)))
    assert c2.fate(0.0, 1).dropped == "loss" and not c2.fate(0.0, 2).delivered


def ge_losses(ge: GilbertElliott, n: int, seed: int) -> np.ndarray:
    st = GilbertElliottState(*keys(seed))
    return np.fromiter((st.lost(0, ge, seq) for seq in range(1, n + 1)), bool, n)


@pytest.mark.parametrize("p,r,h,k", [(0.05, 0.2, 1.0, 0.0), (0.01, 0.1, 0.8, 0.02), (0.2, 0.3, 0.5, 0.1)])
def test_gilbert_elliott_long_run_loss_matches_stationary_value(p, r, h, k):
    ge = GilbertElliott(Window(), Links.all(), p, r, h, k)
    lost = ge_losses(ge, 100_000, 4)
    expected = (r / (p + r)) * k + (p / (p + r)) * h
    assert ge.stationary_loss == pytest.approx(expected)
    # bursts make the samples correlated: allow several times the Bernoulli standard error
    assert abs(lost.mean() - expected) < 0.01, (lost.mean(), expected)


def test_gilbert_elliott_bursts_last_one_over_r():
    ge = GilbertElliott(Window(), Links.all(), 0.02, 0.1, 1.0, 0.0)  # simple Gilbert: lose all in bad
    lost = ge_losses(ge, 100_000, 5)
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    runs = np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]
    assert abs(runs.mean() - 1 / 0.1) < 0.7  # geometric burst length, mean 1/r


def test_fates_depend_on_seed_link_and_seq_only():
    s = FaultSchedule(losses=(Loss(Window(), Links.all(), 0.5),))
    a = [chan(s, 7).fate(0.0, q).dropped for q in range(64)]
    assert a == [chan(s, 7).fate(0.0, q).dropped for q in range(64)]
    assert a != [chan(s, 8).fate(0.0, q).dropped for q in range(64)]
    assert a != [chan(s, 7, ("r2", "r1")).fate(0.0, q).dropped for q in range(64)]  # each direction its own
    # other links' fates asked first change nothing (no shared, order-dependent state)
    for link in [("r3", "r4"), ("r4", "r3")]:
        [chan(s, 7, link).fate(0.0, q) for q in range(100)]
    assert a == [chan(s, 7).fate(0.0, q).dropped for q in range(64)]


def test_link_channels_are_independent():
    s = FaultSchedule(losses=(Loss(Window(), Links.all(), 0.5),))
    c12, c13 = LinkChannel(s, ("r1", "r2"), 3), LinkChannel(s, ("r1", "r3"), 3)
    f12 = [c12.fate(0.0, q).delivered for q in range(2000)]
    f13 = [c13.fate(0.0, q).delivered for q in range(2000)]
    assert f12 != f13
    both = np.mean(np.array(f12) & np.array(f13))
    assert abs(both - 0.25) < 0.04  # independent: P(both) = P(a) P(b)


def parse(text: str) -> FaultSchedule:
    errors = Errors("f.toml")
    sched = parse_faults(Table(tomllib.loads(text).get("faults", {}), "faults", errors), ROBOTS)
    errors.raise_if_any()
    assert sched is not None
    return sched


def test_parse_every_kind():
    s = parse("""
[faults.agent]
detect_failures = false
stale_timeout_s = 0.25
compensate_delay = true
liveliness = false
[[faults.delay]]
link = "r1->r2"
delay_s = 0.05
jitter_s = 0.01
distribution = "normal"
[[faults.loss]]
links = ["r1<->r2", "r3->r4"]
p = 0.3
start_s = 1
end_s = 2
[[faults.gilbert_elliott]]
p = 0.05
[[faults.duplicate]]
p = 0.1
[[faults.reorder]]
p = 0.1
hold_s = 0.05
[[faults.cut]]
link = "r4<->r1"
[[faults.partition]]
shape = "isolate"
robot = "r2"
[[faults.partition]]
shape = "groups"
groups = [["r1", "r2"], ["r3", "r4"]]
[[faults.switching]]
edges = [{ link = "r1<->r2", on = [[0, 5]] }]
[[faults.crash]]
robot = "r2"
at_s = 20
[[faults.restart]]
robot = "r2"
at_s = 30
state = "resume"
[[faults.pause]]
robot = "r3"
start_s = 5
end_s = 10
""")
    assert s.agent == AgentSettings(False, 0.25, True, False)
    assert s.delays[0] == Delay(Window(), Links.of("r1->r2"), 0.05, 0.01, "normal")
    assert s.losses[0].links == Links.of("r1<->r2", "r3->r4") and s.losses[0].window == Window(1.0, 2.0)
    ge = s.bursts[0]
    assert (ge.p, ge.r, ge.loss_bad, ge.loss_good) == (0.05, 0.95, 1.0, 0.0)  # netem's defaults r = 1 - p, 1-h = 1, 1-k = 0
    assert [c.label for c in s.cuts] == ["cut", "partition isolate r2", "partition groups"]
    assert [(c.kind, c.robot, c.t) for c in s.node_changes()] == [
        ("pause", "r3", 5.0), ("unpause", "r3", 10.0), ("crash", "r2", 20.0), ("restart", "r2", 30.0)]


@pytest.mark.parametrize("text,message", [
    ('[[faults.loss]]\np = 1.5', "f.toml: faults.loss[0].p: must be a probability in [0, 1], got 1.5"),
    ('[[faults.loss]]\np = 0.1\nprob = 3', "f.toml: faults.loss[0].prob: unknown key"),
    ('[[faults.delay]]\ndelay_s = 0.1\nlink = "r1->r9"', "f.toml: faults.delay[0].link: no robot 'r9'"),
    ('[[faults.delay]]\ndistribution = "pareto"', "f.toml: faults.delay[0].distribution: must be one of"),
    ('[[faults.cut]]\nstart_s = 1', "f.toml: faults.cut[0].links: missing"),
    ('[[faults.partition]]\nshape = "halves"\nstart_s = 5\nend_s = 5', "f.toml: faults.partition[0].end_s: must be after"),
    ('[[faults.pause]]\nrobot = "r1"\nstart_s = 5', "f.toml: faults.pause[0].end_s: missing"),
    ('[[faults.restart]]\nrobot = "r1"\nat_s = 5', "f.toml: faults.restart: r1 cannot restart at t = 5 s: it is up"),
    ('[[faults.switching]]\nperiod_s = 2\non_s = 3\nedges = [{link = "r1<->r2"}]', "f.toml: faults.switching[0].on_s"),
    ('[faults.misc]\nx = 1', "f.toml: faults.misc: unknown key"),
])
def test_parse_errors_are_one_line_file_field_message(text, message):
    with pytest.raises(InputError) as exc:
        parse(text)
    assert any(str(p).startswith(message) for p in exc.value.problems), str(exc.value)
