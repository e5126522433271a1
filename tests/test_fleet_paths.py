"""The distributed fleet on a generalized path: `pathsync up scenarios/racetrack.toml` (real router, recorder
and four agent processes over Zenoh on loopback) converges like the simulator.

60 s simulated at time scale 5 (12 s of wall time plus start-up): at 10, with the machine shared, the robots
missed over half their 1 ms tick deadlines in one run and the spread stayed above 0.01 until 53 s.  Run it
under the heavy-run lock.

With --compensate-delay: here gamma runs at va_hat = 2 m/s (the paper's normalised 0.2 rad/s is ten times
slower), so the age of a held neighbour value (up to one publish period, 1/50 s, plus transport, times the
time scale) is worth centimetres of gamma; uncompensated, every robot sees its neighbours behind it and the
fleet settles about 1.5 % below va_hat (measured at time scale 10: speeds 1.963-1.979 m/s, spread 0.011
at 60 s).  The
compensation predicts each s_j forward from its timestamp, and the fleet then converges as the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from fleetutil import alive, pathsync, read_json
from sim.engine.ideal import simulate
from sim.results.metrics import settling_time, spread
from sim.results.recording import read_recording
from sim.scenario import load_scenario

RACETRACK = "scenarios/racetrack.toml"
T_S = 60.0


@pytest.mark.slow
def test_racetrack_fleet_converges_like_the_simulator(procs, tmp_path):
    out = tmp_path / "racetrack"
    p = procs.start(pathsync("up", RACETRACK, "--out", str(out), "--time-scale", "5", "--duration", str(T_S),
                              "--compensate-delay"))
    output, _ = p.communicate(timeout=240)
    assert p.returncode == 0, output.decode(errors="replace")
    sc = load_scenario(out / "scenario.toml")
    ids = sc.robot_ids
    # read back from the recording itself
    rec = read_recording(out / "recording.mcap")
    assert not rec.truncated
    ts = rec.timeseries(ids)
    k = int(np.argmin(np.abs(ts.t - T_S)))
    assert abs(ts.t[k] - T_S) < 1e-6
    sim = simulate(sc, duration_s=T_S, accelerate=True).timeseries  # compiled (procs' fixture): 1 s, not 11
    ks = int(np.argmin(np.abs(sim.t - T_S)))
    # converged: spread and path errors small, every speed at va_hat = 2 m/s, as in the simulator
    assert spread(ts)[k] < 1e-2 and spread(sim)[ks] < 1e-6
    for c in ("x1", "y1", "psi1"):
        assert np.abs(ts[c][k]).max() < 1e-2, c
    np.testing.assert_allclose(ts["v"][k], 2.0, atol=0.02)
    # like the simulator: the spread and the path errors settle at the same times (within half a second)
    for th in (1.0, 0.1, 0.01):
        a, b = settling_time(ts.t, spread(ts), th), settling_time(sim.t, spread(sim), th)
        assert a is not None and abs(a - b) < 0.5, (th, a, b)
    for c in ("x1", "y1", "psi1"):
        a, b = (settling_time(x.t, np.abs(x[c]).max(axis=1), 1e-3) for x in (ts, sim))
        assert a is not None and abs(a - b) < 0.5, (c, a, b)
    metrics = read_json(out / "metrics.json")
    diff = metrics["difference_from_sim"]
    assert diff["t_compared_s"] == pytest.approx(T_S)
    assert max(abs(v) for v in diff["final_speed_diff_mps"].values()) < 0.02
    assert metrics["v_out_of_range_samples"] == 0 and set(metrics["v_min_mps"]) == set(ids)
    meta = read_json(out / "meta.json")
    assert sorted(q["name"] for q in meta["processes"] if q["role"] == "agent") == list(ids)
    assert not [q["pid"] for q in meta["processes"] if alive(q["pid"])]
