"""The fleet simulator's compiled kernel: RK4 over all robots, robot by robot, in numba.

Nothing here is a law.  Each robot's rates are `agent.closedloop.closed_loop`,
the function the robot process and the numpy simulator call, compiled by numba
from the same source on the robot's floats (`agent.jit`); its target's frame is
the path's own `frame_many` on a float s; the RK4 stages and combination are
`agent.rk4`'s.  What this module adds is the loop over robots (over the cores
with `prange`), the neighbour sums of eq. (13) as a CSR row walk in the order
scipy's `A @ gamma` sums them, and the dispatch from a robot to its kind of path.

Import it only when numba is installed: `sim.engine.ideal.use_kernel` tries the import and
falls back to the numpy path when it fails.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from agent.jit import cache_dir, compile_laws

# OpenMP's threads (numba's threading layer here) wait for the next parallel loop spinning briefly, then
# asleep: GOMP_SPINCOUNT spins (libgomp's guess: 100 per microsecond), unless OMP_WAIT_POLICY or
# GOMP_SPINCOUNT is set.  libgomp's default (300 000 spins) takes the core from the very thread it waits
# for on a shared machine (at load ~10 the RK4 phase of a 256-robot tick ran 17-30 x slower on two threads
# than on one); asleep (OMP_WAIT_POLICY=PASSIVE) every parallel loop pays a wake-up of the sleeping
# thread (this machine's vCPUs: the RK4 phase of a 256-robot netsim tick 780 ns per robot on two threads,
# 850 on one).  20 000 spins outlast the serial part of such a tick (~40-50 us), so the thread is still
# awake for the next one.  bench/netsim_throughput.py --sizes= --compiled-only 256 --repeat 3, quiet
# machine, robot-steps/s: 10 000 spins 0.81-1.22 M over six runs, 20 000 1.15-1.25 M and 30 000
# 1.03-1.25 M; with two busy loops beside it, 0.85, 0.80 and 0.78 M against 0.89 M asleep (the price of
# the spin on a loaded machine; busy machines are otherwise the netsim's timed choice's business,
# `_Modes`, and sweeps and chaos run one thread per worker).  Read when OpenMP is first loaded.
if "OMP_WAIT_POLICY" not in os.environ:
    os.environ.setdefault("GOMP_SPINCOUNT", "20000")
numba = compile_laws()
if numba is None:  # pragma: no cover - numba is a dependency
    raise ImportError("sim.engine.kernel needs numba")

from agent.closedloop import Coordination, closed_loop  # noqa: E402
from agent.coordination import coordination_state  # noqa: E402
from agent.paths import (Circle, CircleParams, Line, LineParams, PathSet, SineCurvature,  # noqa: E402
                         SineCurvatureParams, Tabulated, TableParams, _TABLE_NODES, circle_frame, line_frame,
                         sine_curvature_frame, table_frame)
from agent.pathfollowing import Gains  # noqa: E402
from agent.rk4 import rk4_combine, rk4_stage  # noqa: E402
from agent.speed import outside_limits  # noqa: E402

CIRCLE, LINE, SINE, TABLE = 0, 1, 2, 3
# rows of the recorded evaluation, in agent.closedloop.Evaluation's order after `deriv`
RECORD_ROWS = ("x1", "y1", "psi1", "gamma", "u", "vd", "F", "N", "sdot", "V2")

prange = numba.prange
_cache = os.environ.get("PATHSYNC_JIT_CACHE", "1") != "0"  # 0: compile afresh in every process


def _jit(fn=None, *, parallel: bool = False):
    """numba.njit, cached on disk under agent.jit.cache_dir() (keyed by the laws' source).

    error_model="numpy": 0/0 gives nan, as on the numpy path, rather than raising."""
    def wrap(f):
        saved = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = str(cache_dir())  # read once, when the dispatcher's cache is set up
        try:
            return numba.njit(cache=_cache, error_model="numpy", parallel=parallel)(f)
        finally:
            numba.config.CACHE_DIR = saved
    return wrap if fn is None else wrap(fn)



class Fleet(NamedTuple):
    """Everything the kernel needs to know about the fleet, as arrays (one entry per robot)."""

    kind: np.ndarray  # CIRCLE, LINE, SINE or TABLE
    slot: np.ndarray  # the robot's index in its kind's parameter arrays
    circles: CircleParams
    lines: LineParams
    sines: SineCurvatureParams
    tables: TableParams
    indptr: np.ndarray  # the adjacency matrix, CSR
    indices: np.ndarray
    weights: np.ndarray
    degree: np.ndarray
    lam: np.ndarray
    phi: np.ndarray
    va_hat: float
    vb_hat: float
    gains: Gains
    vmin: float
    vmax: float


def _empty(cls: type) -> tuple:
    if cls is Tabulated:
        i, f = np.empty(0, dtype=np.int64), np.empty(0)
        return TableParams(f, f, f, f, i, i, np.empty((0, 2)), np.empty((0, 2, 6)), np.empty((0, 2)), np.empty((0, 2)),
                           np.empty((0, 2)))
    values: list[np.ndarray] = [np.empty(0) for name in cls.Params._fields if name not in ("table", "row")]
    if cls is SineCurvature:
        values += [np.empty((0, _TABLE_NODES + 1), dtype=np.complex128), np.empty(0, dtype=np.int64)]
    return cls.Params(*values)


def fleet_arrays(paths: PathSet, adjacency, degree: np.ndarray, coord: Coordination, gains: Gains,
                 vmin: float, vmax: float) -> Fleet:
    n = paths.n
    kind = np.empty(n, dtype=np.int64)
    slot = np.empty(n, dtype=np.int64)
    groups = {c: _empty(c) for c in (Circle, Line, SineCurvature, Tabulated)}
    for cls, idx, params in paths.groups:
        members = np.arange(n) if idx is None else idx
        kind[members] = {Circle: CIRCLE, Line: LINE, SineCurvature: SINE, Tabulated: TABLE}[cls]
        slot[members] = np.arange(members.size)
        groups[cls] = params
    A = adjacency.tocsr()
    f64 = lambda a: np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), (n,)))  # noqa: E731
    return Fleet(kind, slot, groups[Circle], groups[Line], groups[SineCurvature], groups[Tabulated],
                 A.indptr.astype(np.int64), A.indices.astype(np.int64), A.data.astype(np.float64), f64(degree),
                 f64(coord.lam), f64(coord.phi), float(coord.va_hat), float(coord.vb_hat),
                 Gains(*(float(g) for g in gains)), float(vmin), float(vmax))


# The parallel loop (a numba gufunc) takes only arrays and scalars, so the fleet travels flattened
# (`flatten`), in the order of the arguments of `stage` after `dt`.
def flatten(fl: Fleet) -> tuple:
    return (fl.kind, fl.slot, *fl.circles, *fl.lines, *fl.sines, *fl.tables, fl.indptr, fl.indices, fl.weights, fl.degree,
            fl.lam, fl.phi, fl.va_hat, fl.vb_hat, *fl.gains, fl.vmin, fl.vmax)


@_jit(parallel=True)
def _stage(which, update, y, ys, K, g_in, g_out, rec, record, dt,
           kind, slot, cx, cy, radius, direction, start_angle, lx0, ly0, lheading,
           qx0, qy0, qheading, qc0, qamplitude, qperiod, qtable, qrow,
           tclosed, tlength, tturn, toffset, tcount, trow, tknots, tcoef, tpsi, tpx, tpy,
           indptr, indices, weights, degree, lam, phi, va_hat, vb_hat, k0, eps, k1, k2, k3, k4, eta, vmin, vmax):
    """RK4 stage `which` (0..3) for every robot: rates at ys (y for stage 0) with the neighbours' gamma
    g_in; then the next stage's state (or, after stage 3, the new y) and its gamma into g_out.
    Stage 0 also counts vd outside [vmin, vmax] and, if `record`, writes the evaluation into rec.

    The loop body passes the laws only floats (and tuples of floats): an array handed to a
    function costs its reference count, an atomic operation, per robot."""
    n = y.shape[1]
    src = y if which == 0 else ys
    gains = Gains(k0, eps, k1, k2, k3, k4, eta)
    bad = 0
    for i in prange(n):
        nsum = 0.0  # sum_j a_ij gamma_j, in the order scipy's A @ gamma sums
        for k in range(indptr[i], indptr[i + 1]):
            nsum += weights[k] * g_in[indices[k]]
        s = src[5, i]
        j = slot[i]
        if kind[i] == CIRCLE:
            f = circle_frame(CircleParams(cx[j], cy[j], radius[j], direction[j], start_angle[j]), s)
        elif kind[i] == LINE:
            f = line_frame(LineParams(lx0[j], ly0[j], lheading[j]), s)
        elif kind[i] == SINE:
            f = sine_curvature_frame(SineCurvatureParams(qx0[j], qy0[j], qheading[j], qc0[j], qamplitude[j],
                                                         qperiod[j], qtable, qrow[j]), s)
        else:
            f = table_frame(TableParams(tclosed[j], tlength[j], tturn[j], toffset[j], tcount[j], trow[j], tknots,
                                        tcoef, tpsi, tpx, tpy), s)
        coord = Coordination(lam[i], phi[i], va_hat, vb_hat)
        q = closed_loop(src[0, i], src[1, i], src[2, i], src[3, i], src[4, i], s, f, gains, coord, degree[i], nsum)
        K[which, 0, i] = q.dX
        K[which, 1, i] = q.dY
        K[which, 2, i] = q.dpsi
        K[which, 3, i] = q.dv
        K[which, 4, i] = q.dr
        K[which, 5, i] = q.ds
        if which == 0:
            bad += 1 if outside_limits(q.vd, vmin, vmax) else 0
            if record:
                rec[0, i] = q.x1
                rec[1, i] = q.y1
                rec[2, i] = q.psi1
                rec[3, i] = q.gamma
                rec[4, i] = q.u
                rec[5, i] = q.vd
                rec[6, i] = q.F
                rec[7, i] = q.N
                rec[8, i] = q.sdot
                rec[9, i] = q.V2
        if update:
            if which < 3:
                h = 0.5 * dt if which < 2 else dt
                for c in range(6):
                    ys[c, i] = rk4_stage(y[c, i], K[which, c, i], h)
                g_out[i] = coordination_state(ys[5, i], lam[i], phi[i])
            else:
                for c in range(6):
                    y[c, i] = rk4_combine(y[c, i], K[0, c, i], K[1, c, i], K[2, c, i], K[3, c, i], dt)
                g_out[i] = coordination_state(y[5, i], lam[i], phi[i])
    return bad


@_jit
def _advance(y, steps, dt, rec, record, ys, K, ga, gb, fleet):
    """`steps` RK4 steps of the fleet, y in place; rec gets the evaluation at the first step's start
    (if `record`; with steps == 0, at y).  ga holds the gamma of y on entry and on return.
    Returns the count of vd outside [vmin, vmax] at the start of each step."""
    if steps == 0:
        return _stage(0, False, y, ys, K, ga, gb, rec, record, dt, *fleet)
    bad = 0
    for n in range(steps):
        bad += _stage(0, True, y, ys, K, ga, gb, rec, record and n == 0, dt, *fleet)
        _stage(1, True, y, ys, K, gb, ga, rec, False, dt, *fleet)
        _stage(2, True, y, ys, K, ga, gb, rec, False, dt, *fleet)
        _stage(3, True, y, ys, K, gb, ga, rec, False, dt, *fleet)
    return bad


def cached() -> bool:
    """Whether the kernel's compiled code is in numba's disk cache, valid for today's source, so that
    running it costs a load (under a second) rather than a compile (tens of seconds).  Reads numba's
    cache index (its FunctionCache, not a public API): anything unexpected answers False."""
    try:
        return all(bool(fn._cache._cache_file._load_index()) for fn in (_stage, _advance))
    except Exception:  # noqa: BLE001 - a changed numba internals means "do not count on the cache"
        return False


PARALLEL_MIN_ROBOTS = 1000  # below this a second thread gains little, and loses much on a busy machine


def threads_for(n_robots: int, min_robots: int = PARALLEL_MIN_ROBOTS) -> int:
    """Threads a kernel uses for a fleet of n_robots: one for fleets under min_robots, else
    $PATHSYNC_JIT_THREADS (a sweep's worker processes set 1), else numba's default (every core)."""
    if n_robots < min_robots:
        return 1
    env = os.environ.get("PATHSYNC_JIT_THREADS", "")
    default = numba.config.NUMBA_NUM_THREADS
    return max(1, min(int(env), default)) if env.isdigit() and int(env) > 0 else default


class FleetKernel:
    """RK4 steps of a fleet, compiled; `y` (6, N) is advanced in place."""

    def __init__(self, fleet: Fleet, dt: float, parallel: bool | None = None) -> None:
        self.fleet = fleet
        self._flat = flatten(fleet)
        self.dt = float(dt)
        n = fleet.kind.size
        self.threads = threads_for(n) if parallel is None else (numba.config.NUMBA_NUM_THREADS if parallel else 1)
        self._ys = np.empty((6, n))
        self._K = np.empty((4, 6, n))
        self._ga = np.empty(n)
        self._gb = np.empty(n)
        self.rec = np.empty((len(RECORD_ROWS), n))

    def start(self, y: np.ndarray) -> None:
        """Prepare for stepping from y (its gamma)."""
        self._ga[:] = coordination_state(y[5], self.fleet.lam, self.fleet.phi)

    def advance(self, y: np.ndarray, steps: int, record: bool) -> int:
        """`steps` steps (0: only evaluate at y); `rec` holds the evaluation at the start if `record`."""
        threads = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        try:
            return int(_advance(y, steps, self.dt, self.rec, record, self._ys, self._K, self._ga, self._gb,
                                self._flat))
        finally:
            numba.set_num_threads(threads)
