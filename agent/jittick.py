"""A robot's control tick compiled by numba: RK4 over its closed loop, from the same @law functions.

Opt-in (PATHSYNC_JIT_TICK=1 in the fork server's environment), because it is NOT bit-identical to
the float tick: `RobotNode.step` integrates one robot on floats (agent.rk4.rk4_step_floats over
agent.closedloop.rates_one), and `_tick` here is that same step written out for numba (the path
kind's own @law frame function, `closed_loop` four times, the RK4 stage and combination laws element
by element, in the same order).  The laws' integer powers (`tanh(u) ** 2` in agent.coordination,
`h ** 3` in agent.pathfollowing) are where the bits part: CPython computes `x ** 2` with the C
library's pow(), numba with multiplications (x * x), and the two differ in the last bit for about
0.1 % of arguments (x ** 3: a quarter).  On the paper scenario the state then differs by one ulp
at some ticks (docs/benchmarks.md, issue 18 session 6).  Everything else (sin, cos, tanh, atan2,
sqrt, + - * /) gives the same bits.

A robot process never imports numba itself (its import costs a fifth of a second and 40 MiB): the
fleet's fork server calls `prepare` before it forks the robots of a scenario, which loads the
compiled tick from numba's disk cache (or compiles it once, under `agent.jit.cache_dir()`), and the
forked robots share it.  `compiled_tick(config)` gives it to a robot whose argument types were
prepared, else None: a robot started as a plain subprocess, or without PATHSYNC_JIT_TICK=1, runs the
float path.
"""

from __future__ import annotations

import os
from typing import Callable, Iterable

from agent.closedloop import Coordination, Laws, closed_loop
from agent.config import RobotConfig
from agent.pathfollowing import Gains
from agent.paths import (CircleParams, LineParams, SineCurvatureParams, TableParams, circle_frame, line_frame,
                         scalar_params, sine_curvature_frame, table_frame)
from agent.rk4 import rk4_combine, rk4_stage

Tick = Callable[..., tuple[tuple[float, ...], Laws]]
_state: dict[str, object] = {}


ENV = "PATHSYNC_JIT_TICK"  # 1: the fork server prepares the compiled tick (opt-in: not bit-identical, see above)


def enabled() -> bool:
    return os.environ.get(ENV, "") == "1"


_FRAMES = {CircleParams: circle_frame, LineParams: line_frame, SineCurvatureParams: sine_curvature_frame,
           TableParams: table_frame}


def frame_of(p, s):
    """The frame of a path with scalar parameters p (CircleParams, ...) at s: its kind's frame law."""
    return _FRAMES[type(p)](p, s)


def _tick(p, y0, y1, y2, y3, y4, y5, gains, coord, degree, nsum, dt):
    """One RK4 step of the robot at (y0 .. y5): the new state and the Laws at its start (rk4_step_floats
    over rates_one, written out for numba)."""
    h = 0.5 * dt
    q1 = closed_loop(y0, y1, y2, y3, y4, y5, frame_of(p, y5), gains, coord, degree, nsum)
    a0, a1, a2 = rk4_stage(y0, q1.dX, h), rk4_stage(y1, q1.dY, h), rk4_stage(y2, q1.dpsi, h)
    a3, a4, a5 = rk4_stage(y3, q1.dv, h), rk4_stage(y4, q1.dr, h), rk4_stage(y5, q1.ds, h)
    q2 = closed_loop(a0, a1, a2, a3, a4, a5, frame_of(p, a5), gains, coord, degree, nsum)
    b0, b1, b2 = rk4_stage(y0, q2.dX, h), rk4_stage(y1, q2.dY, h), rk4_stage(y2, q2.dpsi, h)
    b3, b4, b5 = rk4_stage(y3, q2.dv, h), rk4_stage(y4, q2.dr, h), rk4_stage(y5, q2.ds, h)
    q3 = closed_loop(b0, b1, b2, b3, b4, b5, frame_of(p, b5), gains, coord, degree, nsum)
    c0, c1, c2 = rk4_stage(y0, q3.dX, dt), rk4_stage(y1, q3.dY, dt), rk4_stage(y2, q3.dpsi, dt)
    c3, c4, c5 = rk4_stage(y3, q3.dv, dt), rk4_stage(y4, q3.dr, dt), rk4_stage(y5, q3.ds, dt)
    q4 = closed_loop(c0, c1, c2, c3, c4, c5, frame_of(p, c5), gains, coord, degree, nsum)
    return ((rk4_combine(y0, q1.dX, q2.dX, q3.dX, q4.dX, dt), rk4_combine(y1, q1.dY, q2.dY, q3.dY, q4.dY, dt),
             rk4_combine(y2, q1.dpsi, q2.dpsi, q3.dpsi, q4.dpsi, dt), rk4_combine(y3, q1.dv, q2.dv, q3.dv, q4.dv, dt),
             rk4_combine(y4, q1.dr, q2.dr, q3.dr, q4.dr, dt), rk4_combine(y5, q1.ds, q2.ds, q3.ds, q4.ds, dt)), q1)


def _build(numba) -> object:
    from numba.extending import overload

    from agent.jit import cache_dir

    @overload(frame_of)
    def _frame_of(p, s):
        fn = _FRAMES.get(getattr(p, "instance_class", None))
        if fn is not None:
            return lambda p, s: fn(p, s)

    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache_dir())  # read once, when the dispatcher's cache is set up
    try:
        return numba.njit(cache=True, error_model="numpy")(_tick)
    finally:
        numba.config.CACHE_DIR = saved


def _arguments(config: RobotConfig) -> tuple:
    """What RobotNode passes the tick besides the state: the path's parameters, gains, coordination."""
    return (scalar_params(config.path), config.gains,
            Coordination(config.lam, config.phi, config.speed.va_hat, config.speed.vb_hat))


def _load() -> object:
    if "tick" not in _state:
        from agent.jit import compile_laws

        numba = compile_laws()
        _state["tick"] = None if numba is None else _build(numba)
    return _state["tick"]


def before_fork() -> None:
    """The fork server's hook (sim.fleet.forkserver PRELOAD): with PATHSYNC_JIT_TICK=1, import numba and
    make the tick's dispatcher at the server's start, before the first robot is asked for."""
    if enabled():
        _load()


def prepare(configs: Iterable[RobotConfig]) -> bool:
    """Compile (or load from numba's disk cache) the tick for the robots of `configs`, with the
    argument types they will call it with; after this, the tick compiles nothing more in this process
    or its forks (a robot whose arguments have other types runs the float path).  Returns whether the
    compiled tick is available."""
    if not enabled():
        return False
    tick = _load()
    if tick is None:
        return False
    tick.disable_compile(False)
    try:
        for config in configs:
            p, gains, coord = _arguments(config)
            tick(p, *config.initial_state, gains, coord, 1.0, 0.0, config.dt_s)
    finally:
        tick.disable_compile()
    return True


def compiled_tick(config: RobotConfig) -> tuple[Tick, tuple] | None:
    """(the compiled tick, its arguments after the state) for a robot of `config`, if `prepare` loaded it
    in this process with these argument types; else None."""
    tick = _state.get("tick")
    if tick is None or not enabled():
        return None
    args = _arguments(config)
    try:
        tick(args[0], *config.initial_state, args[1], args[2], 1.0, 0.0, config.dt_s)
    except TypeError:  # compilation is disabled and these types were not prepared
        return None
    return tick, args  # type: ignore[return-value]
