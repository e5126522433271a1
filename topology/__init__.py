"""The communication graph: topology files, neighbour sets and the sparse Laplacian."""
