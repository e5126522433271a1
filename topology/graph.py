"""An undirected communication graph over named robots, and its sparse Laplacian L = D - A.

Neighbours and connected components come from plain adjacency lists; scipy is imported only
for the sparse matrices (the simulator's), so that a robot process, which loads a scenario
and needs only its own neighbours, does not pay scipy's import time and memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp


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
        import scipy.sparse as sp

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
        import scipy.sparse as sp

        return (sp.diags(self.degree) - self.adjacency).tocsr()

    @cached_property
    def _adjacent(self) -> list[set[int]]:
        """Each robot's neighbour indices."""
        adj: list[set[int]] = [set() for _ in self.robots]
        for a, b in self.edges:
            i, j = self.index[a], self.index[b]
            adj[i].add(j)
            adj[j].add(i)
        return adj

    def neighbours(self, robot: str) -> tuple[str, ...]:
        """robot's neighbours, in robot order."""
        return tuple(self.robots[j] for j in sorted(self._adjacent[self.index[robot]]))

    @cached_property
    def components(self) -> list[list[str]]:
        """The connected components, each in robot order, ordered by their first robot."""
        adj = self._adjacent
        label = [-1] * len(self.robots)
        groups: list[list[int]] = []
        for start in range(len(self.robots)):
            if label[start] >= 0:
                continue
            label[start] = len(groups)
            members, todo = [start], [start]
            while todo:
                for j in adj[todo.pop()]:
                    if label[j] < 0:
                        label[j] = label[start]
                        members.append(j)
                        todo.append(j)
            groups.append(members)
        return [[self.robots[i] for i in sorted(g)] for g in groups]

    @property
    def connected(self) -> bool:
        return len(self.components) <= 1

