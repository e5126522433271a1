"""The communication graph (topology files, neighbour sets, the sparse Laplacian) and the reading of
user files field by field (fields.py).  Imports nothing of this project's."""
