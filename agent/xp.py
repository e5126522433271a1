"""The few elementwise functions the laws use, for a single robot (floats) or a fleet (arrays).

The control laws are written once.  The fleet simulator calls them on numpy
arrays over all robots; the robot process calls them on plain floats, where
numpy's per-call overhead would cost ten times the arithmetic.  Each function
here picks the `math` version for a float and the numpy ufunc for an array.  In
the compiled fleet kernel (sim/engine/kernel.py), `agent.jit` gives each its `math`
version on one robot's floats.
"""

from __future__ import annotations

import cmath
import math

import numpy as np

pi = math.pi


def cos(x):
    return math.cos(x) if isinstance(x, float) else np.cos(x)


def sin(x):
    return math.sin(x) if isinstance(x, float) else np.sin(x)


def sqrt(x):
    return math.sqrt(x) if isinstance(x, float) else np.sqrt(x)


def tanh(x):
    return math.tanh(x) if isinstance(x, float) else np.tanh(x)


def arctan2(y, x):
    return math.atan2(y, x) if isinstance(y, float) and isinstance(x, float) else np.arctan2(y, x)


def sign(x):
    if isinstance(x, float):
        return 0.0 if x == 0.0 else math.copysign(1.0, x)
    return np.sign(x)


def where(cond, a, b):
    if isinstance(cond, (bool, np.bool_)):
        return a if cond else b
    return np.where(cond, a, b)


def mod(x, y):
    """x % y (Python's, numpy's: the sign of y) for y > 0."""
    return x % y


def floor(x):
    return float(math.floor(x)) if isinstance(x, float) else np.floor(x)


def cexp(z):
    """exp of a complex argument."""
    return cmath.exp(z) if isinstance(z, complex) else np.exp(z)


def index(x, upper: int):
    """min(int(x), upper) for x >= 0."""
    return min(int(x), upper) if isinstance(x, float) else np.minimum(x.astype(np.int64), upper)


def stack(rows):
    return np.array(rows) if isinstance(rows[0], float) else np.stack(rows)


def clamp(x, lo, hi):
    """x limited to [lo, hi]."""
    if isinstance(x, float):
        return min(max(x, float(lo)), float(hi))
    return np.minimum(np.maximum(x, lo), hi)


def take(table, row, n):
    """table[row, n]; a Python float for one robot (row an int), whose arithmetic is several times faster
    than numpy scalars'."""
    if isinstance(row, int):
        return float(table[row, n])
    return table[row, n]


def take3(table, row, n, j):
    """table[row, n, j], as `take`."""
    if isinstance(row, int):
        return float(table[row, n, j])
    return table[row, n, j]


def locate(knots, row, u, count):
    """The segment n (0 <= n <= count - 2) with knots[row, n] <= u < knots[row, n + 1], for u inside
    [knots[row, 0], knots[row, count - 1]]: a binary search along each row (the same answer as
    np.searchsorted(..., side='right') - 1, clipped)."""
    if isinstance(u, float):
        n = int(np.searchsorted(knots[row, :count], u, side="right")) - 1
        return min(max(n, 0), int(count) - 2)
    lo = np.zeros(np.shape(u), dtype=np.int64)
    hi = np.asarray(count, dtype=np.int64) - 1 + lo
    for _ in range(int(knots.shape[1]).bit_length() + 1):
        mid = (lo + hi) // 2
        go = knots[row, mid] <= u
        lo = np.where(go, mid, lo)
        hi = np.where(go, hi, mid)
    return lo
