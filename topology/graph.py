"""An undirected communication graph over named robots, and its sparse Laplacian L = D - A."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class Topology:
    robots: tuple[str, ...]
    edges: tuple[tuple[str, str], ...]

    @cached_property
    def index(self) -> dict[str, int]:
        return {r: i for i, r in enumerate(self.robots)}

    @cached_property
    def adjacency(self) -> sp.csr_matrix:
        """The symmetric 0/1 adjacency matrix A, sparse."""
        n = len(self.robots)
        if not self.edges:
            return sp.csr_matrix((n, n))
        ij = np.array([(self.index[a], self.index[b]) for a, b in self.edges], dtype=np.int64)
        rows = np.concatenate([ij[:, 0], ij[:, 1]])
        cols = np.concatenate([ij[:, 1], ij[:, 0]])
        return sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))

    @cached_property
    def degree(self) -> np.ndarray:
        return np.asarray(self.adjacency.sum(axis=1)).ravel()

    @cached_property
    def laplacian(self) -> sp.csr_matrix:
        """L = D - A (sparse): row i is robot i's disagreement L_i."""
        return (sp.diags(self.degree) - self.adjacency).tocsr()

    def neighbours(self, robot: str) -> tuple[str, ...]:
        A = self.adjacency
        i = self.index[robot]
        return tuple(self.robots[j] for j in sorted(A.indices[A.indptr[i]:A.indptr[i + 1]]))

    @cached_property
    def components(self) -> list[list[str]]:
        """The connected components, each in robot order, ordered by their first robot."""
        n_comp, labels = connected_components(self.adjacency, directed=False)
        groups: dict[int, list[str]] = {}
        for robot, lab in zip(self.robots, labels):
            groups.setdefault(int(lab), []).append(robot)
        return list(groups.values())

    @property
    def connected(self) -> bool:
        return len(self.components) <= 1

