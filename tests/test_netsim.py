"""The networked simulator (sim/engine/network.py, sim/engine/netsim.py): RobotNodes over a faulty simulated network.

Each experiment runs the paper's four robots (ring r1-r2-r3-r4-r1, lambda = radius,
nominal speeds lambda_i * va_hat = 1, 2, 3, 4 m/s) in virtual time; one run of 60-120
simulated seconds takes 1.5-4 s.  Figures measured when these tests were written are
noted beside each assertion.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent.faults import (AgentSettings, Cut, Delay, Duplicate, FaultSchedule, GilbertElliott, Links, Loss,
                          Reorder, Window, parse_link)
from sim.results.metrics import spread
from sim.engine.netsim import simulate_network
from sim.runs import run_netsim
from sim.scenario import load_scenario
from topology.fields import InputError


def load_fault_scenario(path):
    """The scenario and its fault plan (an empty one if it has none)."""
    sc = load_scenario(path)
    return sc, sc.faults if sc.faults is not None else FaultSchedule()

REPO = Path(__file__).resolve().parent.parent
FAULTS = REPO / "scenarios" / "faults"
NOMINAL = {"r1": 1.0, "r2": 2.0, "r3": 3.0, "r4": 4.0}
SPEED_TOL = 0.02
SYNC_TOL = 1e-2


@pytest.fixture(scope="module")
def paper():
    return load_scenario(REPO / "scenarios" / "paper.toml")


def at(ts, t: float) -> int:
    k = int(np.argmin(np.abs(ts.t - t)))
    assert abs(ts.t[k] - t) < 1e-6
    return k


def spread_of(ts, k: int, robots) -> float:
    g = ts["gamma"][k, [ts.robots.index(r) for r in robots]]
    return float(g.max() - g.min())


def speed_errors(ts, k: int, robots) -> dict[str, float]:
    return {r: float(ts["v"][k, ts.robots.index(r)] - NOMINAL[r]) for r in robots}


def kinds(events) -> dict[str, int]:
    out: dict[str, int] = {}
    for e in events:
        out[e[1]] = out.get(e[1], 0) + 1
    return out


def with_agent(sched: FaultSchedule, **changes) -> FaultSchedule:
    return dataclasses.replace(sched, agent=dataclasses.replace(sched.agent, **changes))


# -- the simulator itself -------------------------------------------------------------------------
def test_without_faults_it_converges_like_the_ideal_fleet(paper):
    ts = simulate_network(paper, duration_s=60.0).timeseries
    k = at(ts, 60.0)
    # measured: spread 1.5e-5 (the ideal sim.engine.ideal: 1.5e-5); speeds within 0.011 of nominal, the
    # residue of one tick of transport latency (the ideal fleet couples the robots exactly)
    assert spread(ts)[k] < 1e-4
    assert max(abs(e) for e in speed_errors(ts, k, ts.robots).values()) < SPEED_TOL


RANDOM = FaultSchedule(
    delays=(Delay(Window(), Links.all(), 0.02, 0.01, "uniform"), Delay(Window(2.0, 4.0), Links.of("r1->r2"), 0.0, 0.05, "exponential")),
    losses=(Loss(Window(), Links.all(), 0.2),),
    bursts=(GilbertElliott(Window(), Links.of("r3<->r4"), 0.05, 0.2),),
    duplicates_=(Duplicate(Window(), Links.all(), 0.05),),
    reorders=(Reorder(Window(), Links.all(), 0.05, 0.03),),
    cuts=(Cut(Window(5.0, 6.0), Links.of("r2<->r3"), "cut"),),
)


def _run_dir(paper, tmp: Path, seed: int) -> tuple[bytes, bytes]:
    d, _ = run_netsim(paper.replace(faults=RANDOM), tmp, seed=seed, duration_s=8.0)
    return (d / "timeseries.csv").read_bytes(), (d / "events.csv").read_bytes()


def test_same_seed_gives_byte_identical_output_and_another_seed_differs(paper, tmp_path):
    a = _run_dir(paper, tmp_path / "a", 11)
    b = _run_dir(paper, tmp_path / "b", 11)
    c = _run_dir(paper, tmp_path / "c", 12)
    assert a == b
    assert a[0] != c[0] and a[1] != c[1]
    ev = a[1].decode().splitlines()
    assert ev[0] == "t,kind,robot,detail"
    seen = {line.split(",")[1] for line in ev[1:]}
    assert {"drop", "delay", "duplicate", "reorder", "cut", "uncut"} <= seen


def test_run_directory_has_the_simulators_layout(paper, tmp_path):
    sc, sched = load_fault_scenario(FAULTS / "crash.toml")
    d, metrics = run_netsim(sc.replace(faults=sched), tmp_path / "run", duration_s=25.0)
    for name in ("scenario.toml", "meta.json", "timeseries.csv", "events.csv", "metrics.json"):
        assert (d / name).is_file(), name
    assert not (d / "INCOMPLETE").exists()
    m = json.loads((d / "metrics.json").read_text())
    assert m["kind"] == "netsim" and m["final_status"]["r2"] == "crashed" and m["final_speed_mps"]["r2"] is None
    assert m["events"]["crash"] == 1
    # the resolved scenario keeps its faults and loads back to the same schedule
    sc2, sched2 = load_fault_scenario(d / "scenario.toml")
    assert sched2 == sched and sc2.robot_ids == sc.robot_ids
    # a crashed robot has no rows after its crash
    rows = [l.split(",") for l in (d / "timeseries.csv").read_text().splitlines()[1:]]
    assert max(float(r[0]) for r in rows if r[1] == "r2") < 20.0
    assert max(float(r[0]) for r in rows if r[1] == "r1") == pytest.approx(25.0)


def test_cli_netsim(tmp_path):
    out = tmp_path / "cli"
    p = subprocess.run([sys.executable, "-m", "sim.cli", "netsim", str(FAULTS / "pause.toml"), "--out", str(out),
                        "--duration", "3"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "wrote" in p.stdout and (out / "events.csv").is_file()


def test_fault_scenario_errors_name_file_and_field(tmp_path):
    ring = 'topology = { robots = ["r1", "r2", "r3", "r4"], edges = [["r1", "r2"], ["r2", "r3"], ["r3", "r4"], ["r4", "r1"]] }'
    good = (FAULTS / "crash.toml").read_text().replace('topology = "../topologies/ring4.toml"', ring)
    bad = tmp_path / "bad.toml"
    bad.write_text(good.replace("k4 = 2.0", "k4 = -2.0"))
    with pytest.raises(InputError) as exc:
        load_fault_scenario(bad)
    assert str(exc.value).startswith(f"{bad}: gains.k4: must be positive")
    bad.write_text(good.replace('robot = "r2"', 'robot = "r9"'))
    with pytest.raises(InputError) as exc:
        load_fault_scenario(bad)
    assert str(exc.value).startswith(f"{bad}: faults.crash[0].robot: no robot 'r9'")


@pytest.mark.parametrize("name", ["delay", "loss", "burst", "crash", "partition", "switching", "restart", "pause"])
def test_every_fault_scenario_loads(name):
    sc, sched = load_fault_scenario(FAULTS / f"{name}.toml")
    assert sc.robot_ids == ("r1", "r2", "r3", "r4") and sc.dt_s == 0.01


# -- per directed link ----------------------------------------------------------------------------
def test_one_message_reaches_one_neighbour_and_not_another(paper):
    """r1 sends each s to r2 and r4 on two directed links with independent draws."""
    sched = FaultSchedule(losses=(Loss(Window(), Links.all(), 0.5),))
    res = simulate_network(paper, sched, duration_s=2.0)
    lost = {("r2",): set(), ("r4",): set()}
    for t, kind, robot, detail in res.events:
        if kind == "drop" and detail.startswith("r1->"):
            lost[(robot,)].add(detail.split()[1])
    only_r2, only_r4 = lost[("r2",)] - lost[("r4",)], lost[("r4",)] - lost[("r2",)]
    assert only_r2 and only_r4  # measured: about 50 of 200 messages each way
    assert 0.4 < len(lost[("r2",)]) / 201 < 0.6


def test_a_cut_directed_link_silences_one_direction_only(paper):
    sched = FaultSchedule(cuts=(Cut(Window(), Links.of("r1->r2"), "cut"),))
    res = simulate_network(paper, sched, duration_s=1.0)
    n = res.nodes
    assert n["r2"].count.rx["r1"] == 0 and n["r2"].count.rx["r3"] > 90
    assert n["r4"].count.rx["r1"] > 90 and n["r1"].count.rx["r2"] > 90
    assert [e[1:] for e in res.events] == [("cut", "r2", "r1->r2 cut")]


# -- (1) constant delay ---------------------------------------------------------------------------
@pytest.mark.parametrize("compensate,delay_s,syncs,nominal", [
    # without compensation the fleet stays synchronised (every robot sees the same lag), but each
    # Laplacian row reads deg * va_hat * tau instead of 0, so the whole fleet slows:
    # v_i ~ lambda_i (va_hat - vb_hat tanh(2 va_hat tau)); r4 misses 0.02 m/s past tau ~ 25 ms.
    (False, 0.02, True, True),    # measured: spread 1.5e-5, worst speed error 0.018 (r4)
    (False, 0.05, True, False),   # measured: spread 1.6e-5, worst speed error 0.040: fails on speed
    # with compensation the offset is predicted away; what fails is the time to converge
    (True, 5.0, True, True),      # measured: spread 7.4e-4, speed error 0.005
    (True, 8.0, False, None),     # measured: spread 4.1e-2 at 60 s: not converged in 60 s
])
def test_constant_delay(paper, compensate, delay_s, syncs, nominal):
    sched = FaultSchedule(delays=(Delay(Window(), Links.all(), delay_s),), agent=AgentSettings(compensate_delay=compensate))
    ts = simulate_network(paper, sched, duration_s=60.0).timeseries
    k = at(ts, 60.0)
    assert bool(spread(ts)[k] < SYNC_TOL) is syncs, spread(ts)[k]
    if nominal is not None:
        worst = max(abs(e) for e in speed_errors(ts, k, ts.robots).values())
        assert bool(worst < SPEED_TOL) is nominal, worst


# -- (2) loss --------------------------------------------------------------------------------------
@pytest.mark.parametrize("sched,compensate", [
    (FaultSchedule(losses=(Loss(Window(), Links.all(), 0.9),)), False),
    (FaultSchedule(losses=(Loss(Window(), Links.all(), 0.9),)), True),
    (FaultSchedule(bursts=(GilbertElliott(Window(), Links.all(), 0.05, 0.1, 1.0, 0.0),)), True),
], ids=["bernoulli-0.9", "bernoulli-0.9-compensated", "gilbert-elliott-compensated"])
def test_loss_still_converges(paper, sched, compensate):
    res = simulate_network(paper, with_agent(sched, compensate_delay=compensate), duration_s=60.0)
    ts = res.timeseries
    k = at(ts, 60.0)
    drops = kinds(res.events)["drop"]
    sent = 8 * 6001  # directed links x ticks
    rate = 0.9 if sched.losses else 0.05 / 0.15
    assert abs(drops / sent - rate) < 0.02  # measured: 0.900, 0.330
    # measured: spread 2.1e-3 (Bernoulli, uncompensated), 1.3e-5 / 1.6e-5 compensated
    assert spread(ts)[k] < SYNC_TOL
    worst = max(abs(e) for e in speed_errors(ts, k, ts.robots).values())
    if compensate:
        assert worst < SPEED_TOL  # measured: 0.0036
    else:
        # the held values are ~0.1 s old on average: the same lag as a delay, so speeds sag
        assert worst < 0.1  # measured: 0.053 (r4)


# -- (3) crash ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("detect,liveliness", [(True, True), (True, False), (False, True)],
                         ids=["liveliness", "staleness-only", "no-detection"])
def test_crash(detect, liveliness):
    sc, sched = load_fault_scenario(FAULTS / "crash.toml")  # r2 crashes at 20 s
    res = simulate_network(sc, with_agent(sched, detect_failures=detect, liveliness=liveliness), duration_s=80.0)
    ts = res.timeseries
    k = at(ts, 80.0)
    survivors = ("r1", "r3", "r4")
    assert np.isnan(ts["gamma"][at(ts, 30.0), ts.robots.index("r2")])
    errs = speed_errors(ts, k, survivors)
    ev = kinds(res.events)
    if detect:
        # measured: survivors' spread 9.9e-4, speed errors -0.002, -0.006, -0.008
        assert spread_of(ts, k, survivors) < SYNC_TOL
        assert all(abs(e) < SPEED_TOL for e in errs.values()), errs
        assert ev["neighbour_dropped"] == 2 and "neighbour_readmitted" not in ev
        drop_t = [e[0] for e in res.events if e[1] == "neighbour_dropped"]
        # liveliness tells at once; the staleness timeout after 0.5 s of silence
        assert all(abs(t - (20.0 if liveliness else 20.51)) < 0.015 for t in drop_t), drop_t
    else:
        # Without detection r1 and r3 keep r2's last s forever.  Its gamma is frozen while theirs
        # grows at ~va_hat, so L_i Gamma grows without bound, tanh saturates at 1 and they run at
        # lambda_i (va_hat - vb_hat) = half their nominal speed; r4, between them, is dragged
        # down too.  The survivors never reach nominal speed and drift apart.
        # measured: speed errors r1 -0.50, r3 -1.50, r4 -1.89; survivors' spread 0.95
        assert errs["r1"] == pytest.approx(-0.5, abs=0.01) and errs["r3"] == pytest.approx(-1.5, abs=0.01)
        assert all(e < -0.4 for e in errs.values())
        assert spread_of(ts, k, survivors) > 0.5
        assert ev == {"crash": 1}


# -- (4) partition -----------------------------------------------------------------------------------
def test_partition_into_halves_then_heal():
    sc, sched = load_fault_scenario(FAULTS / "partition.toml")  # {r1, r2} | {r3, r4} for [10, 30)
    res = simulate_network(sc, sched, duration_s=80.0)
    ts = res.timeseries
    k = at(ts, 29.9)
    # measured at 29.9 s: {r1, r2} 1.9e-3, {r3, r4} 1.2e-3, across 0.19
    assert spread_of(ts, k, ("r1", "r2")) < SYNC_TOL and spread_of(ts, k, ("r3", "r4")) < SYNC_TOL
    assert spread_of(ts, k, ts.robots) > 0.1
    k = at(ts, 80.0)
    assert spread(ts)[k] < 1e-3  # measured: 9.5e-6
    assert all(abs(e) < SPEED_TOL for e in speed_errors(ts, k, ts.robots).values())
    ev = kinds(res.events)
    assert ev["cut"] == 4 and ev["uncut"] == 4  # r2<->r3 and r4<->r1, both directions
    assert ev["neighbour_dropped"] == 4 and ev["neighbour_readmitted"] == 4


# -- (5) switching topology --------------------------------------------------------------------------
@pytest.mark.parametrize("compensate", [False, True])
def test_switching_topology_disconnected_at_every_instant_still_converges(compensate):
    sc, sched = load_fault_scenario(FAULTS / "switching.toml")
    edges = sc.topology.edges
    for t in np.arange(0.0, 8.0, 0.05):
        up = [e for e in edges if not sched.is_cut(e, t)]
        assert len(up) == 1  # one edge of four at a time: disconnected
    union = {e for t in np.arange(0.0, 4.0, 0.05) for e in edges if not sched.is_cut(e, t)}
    assert union == set(edges)  # connected over every 4 s
    ts = simulate_network(sc, with_agent(sched, compensate_delay=compensate), duration_s=120.0).timeseries
    k = at(ts, 120.0)
    # measured: spread 2.1e-3 (uncompensated), 2.7e-4 (compensated)
    assert spread(ts)[k] < SYNC_TOL
    worst = max(abs(e) for e in speed_errors(ts, k, ts.robots).values())
    # a value held up to the 0.5 s timeout after its edge goes off lags like a delay; compensation
    # predicts it forward.  measured: 0.033 uncompensated, 0.002 compensated
    assert worst < (SPEED_TOL if compensate else 0.06)


# -- (6) crash and restart ---------------------------------------------------------------------------
@pytest.mark.parametrize("state", ["fresh", "resume"])
def test_crash_then_restart_rejoins(state):
    sc, sched = load_fault_scenario(FAULTS / "restart.toml")  # r3 down from 10 to 15 s
    sched = dataclasses.replace(sched, restarts=(dataclasses.replace(sched.restarts[0], state=state),))
    res = simulate_network(sc, sched, duration_s=90.0)
    ts = res.timeseries
    i3 = ts.robots.index("r3")
    assert np.isnan(ts["gamma"][at(ts, 12.0), i3])
    g15 = ts["gamma"][at(ts, 15.0), i3]
    if state == "fresh":
        assert g15 == pytest.approx(0.0, abs=0.01)  # back at its initial state, s = 0
    else:
        assert g15 == pytest.approx(ts["gamma"][at(ts, 9.9), i3], abs=0.05)  # where it stopped
    k = at(ts, 90.0)
    assert spread(ts)[k] < SYNC_TOL  # measured (fresh): 3.8 at 15 s, 4e-3 at 60 s, 9.9e-6 at 90 s
    assert all(abs(e) < SPEED_TOL for e in speed_errors(ts, k, ts.robots).values())
    ev = kinds(res.events)
    assert ev["crash"] == 1 and ev["restart"] == 1 and ev["neighbour_readmitted"] == 2


# -- (7) pause ----------------------------------------------------------------------------------------
def test_pause_others_carry_on_and_the_paused_robot_recovers():
    sc, sched = load_fault_scenario(FAULTS / "pause.toml")  # r3 paused for [20, 25)
    res = simulate_network(sc, sched, duration_s=70.0)
    ts = res.timeseries
    i3 = ts.robots.index("r3")
    others = ("r1", "r2", "r4")
    k = at(ts, 24.9)
    assert ts["s"][k, i3] == ts["s"][at(ts, 20.5), i3]  # frozen
    # measured at 24.9 s: others' spread 1.0e-2 falling (2.1e-2 at 22 s), speed errors <= 0.016;
    # the paused robot is 1.0 behind in gamma
    assert spread_of(ts, k, others) < 2e-2
    assert all(abs(e) < 0.05 for e in speed_errors(ts, k, others).values())
    assert spread(ts)[k] > 0.9
    k = at(ts, 70.0)
    assert spread(ts)[k] < SYNC_TOL  # measured: 2.0e-4
    assert all(abs(e) < SPEED_TOL for e in speed_errors(ts, k, ts.robots).values())
    ev = kinds(res.events)
    assert ev["pause"] == 1 and ev["unpause"] == 1
    assert ev["neighbour_dropped"] == 2 and ev["neighbour_readmitted"] == 2


def test_metrics_count_each_robots_drops_and_duplicates_become_replays(paper, tmp_path):
    """Every duplicated message's second copy reaches its receiver as a replay, is dropped, and is
    counted in that robot's metrics.json entry; the first copy counts as received."""
    dup = FaultSchedule(duplicates_=(Duplicate(Window(), Links.all(), 0.1),))
    d, m = run_netsim(paper.replace(faults=dup), tmp_path / "dup", seed=3, duration_s=10.0)
    with open(d / "events.csv") as fh:
        rows = [line.rstrip("\n").split(",", 3) for line in fh][1:]
    dups_to = {r: sum(1 for _, kind, _, detail in rows if kind == "duplicate" and detail.split()[0].endswith(f"->{r}"))
               for r in NOMINAL}
    assert min(dups_to.values()) > 100  # about 0.1 * 2 neighbours * 1000 messages
    late = {r: sum(1 for t, kind, _, detail in rows if kind == "duplicate" and float(t) > 9.98
                   and detail.split()[0].endswith(f"->{r}")) for r in NOMINAL}
    for r in NOMINAL:
        # (a copy duplicated in the last step may not be delivered before the end)
        assert set(m["robots"][r]["drops"]) == {"replay"}, r
        assert dups_to[r] - late[r] <= m["robots"][r]["drops"]["replay"] <= dups_to[r], r
        assert sum(m["robots"][r]["rx"].values()) == 2 * 1000  # every control step from each of 2 neighbours
    # and the drops are in events.csv once per robot per simulated second, by sender and reason
    reported = [row for row in rows if row[1] == "messages_dropped"]
    assert 4 * 8 <= len(reported) <= 4 * 10
