"""A 10^4-robot ring runs on the sparse Laplacian: no dense n x n matrix is ever materialised."""

from __future__ import annotations

import time

import numpy as np
import pytest
import scipy.sparse as sp

from agent.coordination import coordination_state
from sim.engine.ideal import simulate
from sim.scenario import load_scenario_dict

N = 10_000
PERTURBED = {"r1": 3.0, "r2": -2.0, "r5000": 4.0, "r5001": 4.0, "r10000": -1.5}  # s0 of a few robots


def _all_sparse_classes():
    seen, todo = set(), [sp._base._spbase]
    while todo:
        cls = todo.pop()
        if cls not in seen:
            seen.add(cls)
            todo.extend(cls.__subclasses__())
    return seen


class Densified(AssertionError):
    pass


@pytest.fixture
def no_dense(monkeypatch):
    def refuse(self, *args, **kwargs):
        raise Densified(f"{type(self).__name__} of shape {self.shape} densified")

    for cls in _all_sparse_classes():
        for name in ("toarray", "todense"):
            if name in vars(cls):
                monkeypatch.setattr(cls, name, refuse)
    monkeypatch.setattr(sp._base._spbase, "toarray", refuse, raising=False)
    monkeypatch.setattr(sp._base._spbase, "todense", refuse, raising=False)
    yield


def _scenario_dict(duration: float) -> dict:
    return {
        "name": "ring10k", "duration_s": duration, "dt_s": 0.01, "record_rate_hz": 1.0,
        "topology": {"generate": {"kind": "ring", "n": N, "prefix": "r"}},
        "speed": {"vmin_mps": 0.1, "vmax_mps": 6.0, "va_hat": 2.0, "vb_hat": 1.0},
        "gains": {"k0": 1.0, "epsilon": 2.0, "k1": 3.0, "k2": 3.0, "k3": 3.0, "k4": 2.0},
        # every robot on the same line, lambda = 1: a column formation with offsets phi = 0
        "robot_defaults": {
            "lambda": 1.0,
            "path": {"kind": "line", "point": [0.0, 0.0], "heading_rad": 0.0},
            "initial": {"s0": 0.0, "x1": 0.5, "y1": -0.5, "psi1_rad": 0.1, "v_mps": 2.0},
        },
        "robots": {rid: {"initial": {"s0": s0, "x1": 1.0, "y1": 1.0, "psi1_rad": -0.2, "v_mps": 1.0}}
                   for rid, s0 in PERTURBED.items()},
    }


def test_patch_is_effective(no_dense):
    A = sp.csr_matrix(np.eye(3))
    for m in (A, A.tocoo(), A.tocsc(), sp.diags([1.0, 2.0]), sp.csr_array(np.eye(2)), sp.lil_matrix((2, 2))):
        with pytest.raises(Densified):
            m.toarray()
        with pytest.raises(Densified):
            m.todense()


def test_ring_10k_is_sparse_throughout(no_dense):
    t0 = time.perf_counter()
    sc = load_scenario_dict(_scenario_dict(10.0))
    top = sc.topology
    assert len(sc.robots) == N and top.connected
    A, L = top.adjacency, top.laplacian
    assert sp.issparse(A) and sp.issparse(L)
    assert A.nnz == 2 * N and L.nnz == 3 * N
    assert top.neighbours("r1") == ("r2", "r10000")  # the ring closes
    assert A.shape == L.shape == (N, N)
    # robots without an entry took robot_defaults; the listed ones kept their own s0
    s0 = sc.initial_state()[5]
    assert np.count_nonzero(s0) == len(PERTURBED)
    for rid, v in PERTURBED.items():
        assert s0[top.index[rid]] == v

    res = simulate(sc, record=False)
    elapsed = time.perf_counter() - t0
    assert res.steps == 1000
    assert res.timeseries.t.size == 0
    y = res.final_state
    assert y.shape == (6, N) and np.all(np.isfinite(y))
    assert res.vd_out_of_range == 0
    # the coordination works on this graph: the perturbed robots' disagreement shrank
    gamma0 = coordination_state(s0, 1.0, 0.0)
    gamma1 = coordination_state(y[5], 1.0, 0.0)
    u0, u1 = L @ gamma0, L @ gamma1
    idx = [top.index[r] for r in PERTURBED]
    assert np.abs(u1).max() < 0.5 * np.abs(u0).max()
    assert np.abs(u1[idx]).max() < np.abs(u0[idx]).max()
    # unperturbed robots far from the perturbed ones moved as one column at nominal speed
    far = top.index["r2500"]
    assert y[5, far] == pytest.approx(y[5, far + 1], abs=1e-9)
    assert y[3, far] == pytest.approx(2.0, abs=1e-3)
    assert elapsed < 60.0, f"took {elapsed:.1f} s"


def test_recorded_run_is_sparse_too(no_dense):
    """A coarse record (1 Hz) of a shorter run also goes through without densifying anything."""
    sc = load_scenario_dict(_scenario_dict(2.0))
    res = simulate(sc, record_every=100)
    ts = res.timeseries
    assert ts.t.tolist() == [0.0, 1.0, 2.0]
    assert ts["V2"].shape == (3, N)
    assert np.all(np.isfinite(ts["V2"]))
