"""The communication graph and its Laplacian L = D - A (sparse).

Lemma 1: S^T L S = sum over edges (s_i - s_j)^2, so L is positive semi-definite.
Lemma 2: for a connected graph, 0 is a simple eigenvalue of L with eigenvector 1.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from topology.graph import Topology
from topology.load import generate

ZERO = 1e-9


def names(n):
    return tuple(f"r{i + 1}" for i in range(n))


def edge_index(top: Topology) -> np.ndarray:
    return np.array([(top.index[a], top.index[b]) for a, b in top.edges], dtype=np.int64).reshape(-1, 2)


def eig(top: Topology):
    L = top.laplacian.toarray()  # small graphs only: the test may densify, the code must not
    return np.linalg.eigh(L)


@st.composite
def connected_graphs(draw, min_n=2, max_n=12):
    """A random spanning tree (each node i > 0 hangs from a random earlier node, under a random
    relabelling) plus random extra edges."""
    n = draw(st.integers(min_n, max_n))
    perm = draw(st.permutations(range(n)))
    edges = set()
    for i in range(1, n):
        j = draw(st.integers(0, i - 1))
        a, b = perm[i], perm[j]
        edges.add((min(a, b), max(a, b)))
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if (i, j) not in edges]
    if pairs:
        extra = draw(st.lists(st.sampled_from(pairs), max_size=len(pairs), unique=True))
        edges.update(extra)
    robots = names(n)
    ordered = draw(st.permutations(sorted(edges)))
    return Topology(robots, tuple((robots[a], robots[b]) for a, b in ordered))


NON_REGULAR = Topology(names(6), (("r1", "r2"), ("r2", "r3"), ("r3", "r1"), ("r3", "r4"), ("r4", "r5"),
                                  ("r5", "r6"), ("r2", "r5")))  # degrees 2, 3, 3, 2, 3, 1

NAMED = {
    "ring5": generate("ring", 5),
    "ring2": generate("ring", 2),
    "path7": generate("path", 7),
    "star6": generate("star", 6),
    "complete5": generate("complete", 5),
    "ring4": generate("ring", 4),
    "non-regular": NON_REGULAR,
}


def check_lemmas(top: Topology, rng: np.random.Generator) -> None:
    n = len(top.robots)
    L, A = top.laplacian, top.adjacency
    assert sp.issparse(L) and sp.issparse(A)
    assert L.shape == A.shape == (n, n)
    Ld = L.toarray()
    np.testing.assert_array_equal(Ld, Ld.T)
    np.testing.assert_array_equal(Ld.sum(axis=1), 0.0)
    np.testing.assert_array_equal(np.diag(Ld), top.degree)
    ij = edge_index(top)
    # L = D - A with 0/1 adjacency from the edges
    expect = np.zeros((n, n))
    for i, j in ij:
        expect[i, j] = expect[j, i] = -1.0
        expect[i, i] += 1.0
        expect[j, j] += 1.0
    np.testing.assert_array_equal(Ld, expect)
    # Lemma 1
    for _ in range(5):
        S = rng.normal(size=n) * 10
        quad = S @ (L @ S)
        direct = np.sum((S[ij[:, 0]] - S[ij[:, 1]]) ** 2) if ij.size else 0.0
        assert quad == pytest.approx(direct, rel=1e-12, abs=1e-12)
        assert quad >= -1e-12
    w, vecs = np.linalg.eigh(Ld)
    assert w.min() > -ZERO  # PSD
    # Lemma 2
    assert top.connected
    zero = np.abs(w) < ZERO
    assert zero.sum() == 1
    v0 = vecs[:, np.argmin(np.abs(w))]
    np.testing.assert_allclose(np.abs(v0), 1.0 / np.sqrt(n), rtol=0, atol=1e-10)
    np.testing.assert_allclose(L @ np.ones(n), 0.0, atol=0)
    if n > 1:
        assert w[1] > 1e-6  # algebraic connectivity


@pytest.mark.parametrize("name", list(NAMED))
def test_lemmas_on_named_graphs(name):
    check_lemmas(NAMED[name], np.random.default_rng(0))


@settings(max_examples=100, deadline=None)
@given(top=connected_graphs(), seed=st.integers(0, 2 ** 32 - 1))
def test_lemmas_on_random_connected_graphs(top, seed):
    check_lemmas(top, np.random.default_rng(seed))


def test_random_graphs_include_non_regular():
    """The generator is not degenerate: over a few draws, non-regular graphs do occur."""
    seen = []

    @settings(max_examples=30, deadline=None)
    @given(top=connected_graphs(min_n=4))
    def collect(top):
        seen.append(np.ptp(top.degree) > 0)

    collect()
    assert any(seen)
    assert NAMED["non-regular"].degree.tolist() == [2, 3, 3, 2, 3, 1]


@pytest.mark.parametrize("kind,n,expected_eigs", [
    ("ring", 4, [0, 2, 2, 4]),
    ("path", 3, [0, 1, 3]),
    ("star", 5, [0, 1, 1, 1, 5]),
    ("complete", 4, [0, 4, 4, 4]),
    ("ring", 6, [0, 1, 1, 3, 3, 4]),
])
def test_known_spectra(kind, n, expected_eigs):
    w, _ = eig(generate(kind, n))
    np.testing.assert_allclose(w, expected_eigs, atol=1e-12)


def test_paper_ring_laplacian():
    top = generate("ring", 4)
    np.testing.assert_array_equal(top.laplacian.toarray(),
                                  [[2, -1, 0, -1], [-1, 2, -1, 0], [0, -1, 2, -1], [-1, 0, -1, 2]])


@pytest.mark.parametrize("kind,n,edges", [
    ("ring", 1, 0), ("ring", 2, 1), ("ring", 3, 3), ("ring", 10, 10), ("path", 1, 0), ("path", 6, 5),
    ("star", 1, 0), ("star", 7, 6), ("complete", 1, 0), ("complete", 6, 15),
])
def test_generate_edge_counts(kind, n, edges):
    top = generate(kind, n, prefix="x")
    assert top.robots == tuple(f"x{i + 1}" for i in range(n))
    assert len(top.edges) == edges
    assert len({frozenset(e) for e in top.edges}) == edges  # no duplicates, no self-loops
    assert all(a != b for a, b in top.edges)
    assert top.adjacency.nnz == 2 * edges
    assert top.connected


@settings(max_examples=60, deadline=None)
@given(parts=st.lists(connected_graphs(min_n=1, max_n=6), min_size=1, max_size=5), seed=st.integers(0, 1000))
def test_disconnected_zero_eigenvalues_match_components(parts, seed):
    """The disjoint union of k connected graphs (robots interleaved) has k zero eigenvalues and k components."""
    rng = np.random.default_rng(seed)
    labels = [(p, r) for p, g in enumerate(parts) for r in g.robots]
    order = rng.permutation(len(labels))
    robots = tuple(f"g{labels[k][0]}_{labels[k][1]}" for k in order)
    edges = tuple((f"g{p}_{a}", f"g{p}_{b}") for p, g in enumerate(parts) for a, b in g.edges)
    top = Topology(robots, edges)
    w, vecs = eig(top)
    k = len(parts)
    assert np.sum(np.abs(w) < ZERO) == k
    assert w.min() > -ZERO
    comps = top.components
    assert len(comps) == k
    assert top.connected == (k == 1)
    # components: each in robot order, ordered by their first robot, partitioning the robots
    assert sorted(r for c in comps for r in c) == sorted(robots)
    pos = {r: i for i, r in enumerate(robots)}
    for c in comps:
        assert [pos[r] for r in c] == sorted(pos[r] for r in c)
        assert len({r.split("_")[0] for r in c}) == 1  # one original part each
    assert [pos[c[0]] for c in comps] == sorted(pos[c[0]] for c in comps)
    # the null space is spanned by the component indicator vectors
    null = vecs[:, np.abs(w) < ZERO]
    for c in comps:
        ind = np.zeros(len(robots))
        ind[[pos[r] for r in c]] = 1.0
        proj = null @ (null.T @ ind)
        np.testing.assert_allclose(proj, ind, atol=1e-9)


def test_components_and_neighbours_explicit():
    top = Topology(("a", "b", "c", "d", "e", "f"), (("d", "a"), ("e", "c"), ("a", "b")))
    assert top.components == [["a", "b", "d"], ["c", "e"], ["f"]]
    assert not top.connected
    assert top.neighbours("a") == ("b", "d")
    assert top.neighbours("b") == ("a",)
    assert top.neighbours("c") == ("e",)
    assert top.neighbours("d") == ("a",)
    assert top.neighbours("f") == ()
    np.testing.assert_array_equal(top.degree, [2, 1, 1, 1, 1, 0])
    w, _ = eig(top)
    assert np.sum(np.abs(w) < ZERO) == 3


def test_isolated_robots():
    top = Topology(("a", "b", "c"), ())
    assert sp.issparse(top.adjacency) and top.adjacency.nnz == 0
    np.testing.assert_array_equal(top.laplacian.toarray(), np.zeros((3, 3)))
    assert top.components == [["a"], ["b"], ["c"]]
    assert top.neighbours("b") == ()
    assert Topology(("solo",), ()).connected


@settings(max_examples=60, deadline=None)
@given(top=connected_graphs(max_n=10))
def test_neighbours_match_edges(top):
    for r in top.robots:
        expect = {b for a, b in top.edges if a == r} | {a for a, b in top.edges if b == r}
        got = top.neighbours(r)
        assert set(got) == expect
        assert list(got) == sorted(got, key=top.index.__getitem__)  # in robot order
        assert top.degree[top.index[r]] == len(expect)
    assert top.components == [list(top.robots)]


def test_neighbour_sum_is_laplacian_row():
    """deg_i gamma_i - (A gamma)_i == (L gamma)_i: the split the simulator uses."""
    top = NON_REGULAR
    g = np.random.default_rng(1).normal(size=6)
    np.testing.assert_allclose(top.degree * g - top.adjacency @ g, top.laplacian @ g, rtol=0, atol=1e-14)
    assert sp.issparse(generate("ring", 1000).laplacian)
    assert generate("ring", 1000).laplacian.nnz == 3000
