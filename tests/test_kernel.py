"""The compiled fleet kernel (sim/engine/kernel.py) against the numpy path: same laws, same trajectory.

Both run the one source of the laws (agent/*.py): numpy over the fleet's arrays, numba
robot by robot on floats.  They may differ only by round-off (libm versus numpy's SIMD
sin/cos, a few ulps), so each column is compared to ~1e-12 after thousands of RK4 steps on a
mixed fleet: circles both ways, lines, closed and open sine-curvature paths, unequal degrees.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("numba")

from agent.jit import laws_digest  # noqa: E402
from sim.engine.ideal import simulate, use_kernel  # noqa: E402
from sim.scenario import load_scenario_dict  # noqa: E402
from sim.results.timeseries import COLUMNS  # noqa: E402

PATHS = [
    {"kind": "circle", "center": [0.0, 0.0], "radius_m": 10.0, "start_angle_rad": -math.pi / 2},
    {"kind": "circle", "center": [5.0, -3.0], "radius_m": 6.0, "direction": "cw", "start_angle_rad": 0.4},
    {"kind": "line", "point": [0.0, -5.0], "heading_rad": 0.3},
    {"kind": "sine_curvature", "start": [0.0, 0.0], "heading_rad": 0.0, "lobes": 4, "amplitude_per_m": 0.05,
     "period_m": 25.0},
    {"kind": "sine_curvature", "start": [2.0, 1.0], "heading_rad": -0.5, "c0_per_m": 0.01,
     "amplitude_per_m": 0.04, "period_m": 30.0},
]


def mixed_fleet(n: int, duration_s: float) -> object:
    robots = {}
    for i in range(n):
        robots[f"r{i}"] = {
            "lambda": 1.0 + 0.25 * (i % 3), "phi": -1.5 * i, "path": PATHS[i % len(PATHS)],
            "initial": {"s0": -1.2 * i, "x1": 1.0 - 0.3 * (i % 4), "y1": 0.5 * ((i % 3) - 1),
                        "psi1_rad": 0.2 * ((i % 5) - 2), "v_mps": 0.8 + 0.1 * (i % 4)},
        }
    edges = [[f"r{i}", f"r{(i + 1) % n}"] for i in range(n)] + [["r0", f"r{k}"] for k in range(2, n - 1, 3)]
    return load_scenario_dict({
        "name": "mixed", "duration_s": duration_s, "dt_s": 0.01, "record_rate_hz": 10.0,
        "topology": {"robots": list(robots), "edges": edges},
        "speed": {"vmin_mps": 0.1, "vmax_mps": 6.0, "va_hat": 1.0, "vb_hat": 0.5},
        "gains": {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0},
        "robots": robots,
    })


@pytest.fixture(scope="module")
def both():
    sc = mixed_fleet(17, 30.0)
    return sc, simulate(sc, accelerate=False), simulate(sc, accelerate=True)


def test_kernel_ran_and_numpy_ran(both):
    _, plain, fast = both
    assert (plain.engine, fast.engine) == ("numpy", "numba")


def test_mixed_fleet_same_trajectory(both):
    _, plain, fast = both
    assert plain.steps == fast.steps == 3000
    a, b = plain.timeseries, fast.timeseries
    np.testing.assert_array_equal(a.t, b.t)
    for c in COLUMNS:
        scale = max(1.0, float(np.abs(a[c]).max()))
        assert np.abs(a[c] - b[c]).max() <= 1e-12 * scale, c
    assert np.abs(plain.final_state - fast.final_state).max() <= 1e-11  # s grows to tens of metres
    assert plain.vd_out_of_range == fast.vd_out_of_range


def test_mixed_fleet_is_not_trivial(both):
    """The comparison means something: the robots moved, the paths differ, the coordination worked."""
    sc, plain, _ = both
    ts = plain.timeseries
    assert {type(r.path).__name__ for r in sc.robots} == {"Circle", "Line", "SineCurvature"}
    assert np.ptp(ts["s"][-1]) > 10.0
    gamma0, gamma1 = ts["gamma"][0], ts["gamma"][-1]
    assert np.ptp(gamma1) < 0.1 * np.ptp(gamma0)


def test_kernel_counts_vd_out_of_range_like_numpy():
    """A speed band too narrow for the transient: both paths count the same violations."""
    sc = mixed_fleet(6, 3.0)
    sc = sc.replace(speed=dataclasses.replace(sc.speed, vmin_mps=0.9, vmax_mps=1.1))
    plain, fast = simulate(sc, accelerate=False), simulate(sc, accelerate=True)
    assert plain.vd_out_of_range > 0
    assert fast.vd_out_of_range == plain.vd_out_of_range


@pytest.mark.parametrize("every", [1, 7])
def test_records_and_progress_match(every):
    sc = mixed_fleet(5, 1.0)
    seen: dict[str, list[float]] = {"numpy": [], "numba": []}
    plain = simulate(sc, record_every=every, accelerate=False, progress=seen["numpy"].append)
    fast = simulate(sc, record_every=every, accelerate=True, progress=seen["numba"].append)
    np.testing.assert_array_equal(plain.timeseries.t, fast.timeseries.t)
    assert seen["numpy"] == seen["numba"] and len(seen["numpy"]) == 101
    for c in COLUMNS:
        np.testing.assert_allclose(fast.timeseries[c], plain.timeseries[c], rtol=0, atol=1e-12, err_msg=c)


def test_parallel_and_serial_kernels_agree_exactly():
    from sim.engine.kernel import FleetKernel, fleet_arrays

    sc = mixed_fleet(40, 1.0)
    out = []
    for parallel in (False, True):
        k = FleetKernel(fleet_arrays(sc.path_set(), sc.topology.adjacency, sc.topology.degree, sc.coordination(),
                                     sc.gains, 0.1, 6.0), sc.dt_s, parallel=parallel)
        y = np.array(sc.initial_state(), order="C")
        k.start(y)
        k.advance(y, 50, False)
        out.append(y)
    np.testing.assert_array_equal(out[0], out[1])  # each robot's arithmetic is the same on any thread


def test_choice_of_engine(monkeypatch):
    monkeypatch.delenv("PATHSYNC_JIT", raising=False)
    assert not use_kernel(4) and use_kernel(10_000)
    assert use_kernel(4, accelerate=True) and not use_kernel(10_000, accelerate=False)
    monkeypatch.setenv("PATHSYNC_JIT", "0")
    assert not use_kernel(10_000)
    monkeypatch.setenv("PATHSYNC_JIT", "1")
    assert use_kernel(4)


def test_cache_key_follows_the_laws_source(monkeypatch, tmp_path):
    """numba's own cache would not notice an edited law in another file; our cache directory does."""
    import agent.helmsman
    from agent import jit

    before = laws_digest()
    real = jit.Path.read_bytes

    def edited(self):
        data = real(self)
        return data + b"\n# edited\n" if self.name == "helmsman.py" else data

    monkeypatch.setattr(jit.Path, "read_bytes", edited)
    assert agent.helmsman.__file__.endswith("helmsman.py")
    assert laws_digest() != before
