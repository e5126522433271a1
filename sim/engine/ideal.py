"""The deterministic in-process fleet simulator.

All robots are integrated together, vectorised over the fleet: the state is a
(6, N) array and the neighbour sums of eq. (13) are one sparse mat-vec with the
adjacency matrix, so there is no Python loop over robots in a step.  The laws
are those of `agent.closedloop.evaluate`, the same function the robot process
calls.  With an ideal network, every robot sees its neighbours' current s at
every RK4 stage: the coupled closed loop is integrated exactly as the paper
writes it.

With numba installed, large fleets run in the compiled kernel of sim/engine/kernel.py
instead: the same law functions, compiled from the same source, called robot by
robot (on both cores) with no numpy temporaries.  It agrees with the numpy path
to round-off (tests/test_kernel.py); which path ran is in the run's meta.json.
`PATHSYNC_JIT=0` forces the numpy path, `PATHSYNC_JIT=1` the kernel.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from agent.closedloop import S, Evaluation, evaluate
from agent.coordination import coordination_state
from agent.rk4 import rk4_step
from agent.speed import outside_limits
from sim.scenario import Scenario
from agent.record import record_values
from sim.results.timeseries import COLUMNS, Timeseries


@dataclass
class SimResult:
    timeseries: Timeseries
    final_state: np.ndarray
    vd_out_of_range: int
    steps: int
    engine: str = "numpy"  # or "numba": which implementation integrated the fleet


JIT_MIN_ROBOTS = 64  # auto: fleets this large run in the compiled kernel, if numba is installed


def use_kernel(n_robots: int, accelerate: bool | None = None) -> bool:
    """Whether `simulate` runs the compiled kernel: `accelerate`, else PATHSYNC_JIT, else by fleet size."""
    if accelerate is None:
        env = os.environ.get("PATHSYNC_JIT", "")
        accelerate = {"0": False, "1": True}.get(env, n_robots >= JIT_MIN_ROBOTS)
    if not accelerate:
        return False
    try:
        import sim.engine.kernel  # noqa: F401
    except ImportError:
        return False
    return True


def kernel_cached() -> bool:
    """Whether the compiled kernel is installed and already compiled in the disk cache (`kernel.cached`)."""
    try:
        from sim.engine import kernel
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    return kernel.cached()


def simulate(sc: Scenario, *, duration_s: float | None = None, record_every: int | None = None,
             record: bool = True, progress: Callable[[float], None] | None = None,
             accelerate: bool | None = None) -> SimResult:
    """Run the fleet from its initial state for duration_s (default: the scenario's).

    accelerate: True runs the compiled kernel (if numba is installed), False the numpy path,
    None decides by fleet size (`use_kernel`)."""
    duration = sc.duration_s if duration_s is None else duration_s
    dt = sc.dt_s
    steps = int(round(duration / dt))
    every = sc.record_every if record_every is None else record_every
    paths = sc.path_set()
    coord = sc.coordination()
    A = sc.topology.adjacency
    deg = sc.topology.degree
    gains = sc.gains
    vmin, vmax = sc.speed.vmin_mps, sc.speed.vmax_mps

    def rhs(y: np.ndarray) -> tuple[np.ndarray, Evaluation]:
        gamma = coordination_state(y[S], coord.lam, coord.phi)
        ev = evaluate(y, paths, gains, coord, deg, A @ gamma)
        return ev.deriv, ev

    n_rec = steps // every + 1 if record else 0
    times = np.empty(n_rec)
    cols = {c: np.empty((n_rec, len(sc.robots))) for c in COLUMNS}
    out_of_range = 0
    y = sc.initial_state()
    k = 0
    progress_every = max(1, steps // 100)
    if use_kernel(len(sc.robots), accelerate):
        from sim.engine.kernel import FleetKernel, fleet_arrays

        kern = FleetKernel(fleet_arrays(paths, A, deg, coord, gains, vmin, vmax), dt)
        y = np.array(y, dtype=np.float64, order="C")
        kern.start(y)
        n = 0
        while True:
            rec_now = record and n % every == 0
            y_at_n = y.copy() if rec_now else y
            chunk = 0
            if n < steps:
                chunk = min(steps, (n // every + 1) * every, (n // progress_every + 1) * progress_every) - n
            out_of_range += kern.advance(y, chunk, rec_now)
            if rec_now:
                times[k] = n * dt
                ev = Evaluation(None, *kern.rec)
                for c, vals in zip(COLUMNS, record_values(y_at_n, ev, coord.lam, coord.phi)):
                    cols[c][k] = vals
                k += 1
            if progress is not None and n % progress_every == 0:
                progress(n * dt)
            if n == steps:
                break
            n += chunk
        ts = Timeseries(times[:k], sc.robot_ids, {c: a[:k] for c, a in cols.items()})
        return SimResult(ts, y, out_of_range, steps, "numba")
    for n in range(steps + 1):
        if n < steps:
            y_next, ev = rk4_step(rhs, y, dt)
        else:
            _, ev = rhs(y)
            y_next = y
        out_of_range += int(np.count_nonzero(outside_limits(ev.vd, vmin, vmax)))
        if record and n % every == 0:
            times[k] = n * dt
            for c, vals in zip(COLUMNS, record_values(y, ev, coord.lam, coord.phi)):
                cols[c][k] = vals
            k += 1
        if progress is not None and n % progress_every == 0:
            progress(n * dt)
        y = y_next
    ts = Timeseries(times[:k], sc.robot_ids, {c: a[:k] for c, a in cols.items()})
    return SimResult(ts, y, out_of_range, steps)
