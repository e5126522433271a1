"""A fixed-step classical Runge-Kutta integrator."""

from __future__ import annotations

from typing import Callable, TypeVar

import numpy as np

from agent.jit import law

E = TypeVar("E")


@law
def rk4_stage(y, k, h):
    """The state at which RK4 evaluates its next stage: y + h k."""
    return y + h * k


@law
def rk4_combine(y, k1, k2, k3, k4, dt):
    """The RK4 step from the four stage rates."""
    return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_step_floats(f: Callable[[tuple[float, ...]], tuple[tuple[float, ...], E]], y: tuple[float, ...],
                    dt: float) -> tuple[tuple[float, ...], E]:
    """`rk4_step` for one robot whose state is a tuple of floats: the same laws element by element (the
    same operations in the same order, so the same bits), without a numpy array per stage."""
    h = 0.5 * dt
    k1, first = f(y)
    k2, _ = f(tuple(rk4_stage(a, b, h) for a, b in zip(y, k1)))
    k3, _ = f(tuple(rk4_stage(a, b, h) for a, b in zip(y, k2)))
    k4, _ = f(tuple(rk4_stage(a, b, dt) for a, b in zip(y, k3)))
    return tuple(rk4_combine(a, b, c, d, e, dt) for a, b, c, d, e in zip(y, k1, k2, k3, k4)), first


def rk4_step(f: Callable[[np.ndarray], tuple[np.ndarray, E]], y: np.ndarray, dt: float) -> tuple[np.ndarray, E]:
    """One RK4 step of y' = f(y).  f returns (y', extra); the extra of the first
    stage (the evaluation at the start of the step) is returned with the new state."""
    k1, first = f(y)
    k2, _ = f(rk4_stage(y, k1, 0.5 * dt))
    k3, _ = f(rk4_stage(y, k2, 0.5 * dt))
    k4, _ = f(rk4_stage(y, k3, dt))
    return rk4_combine(y, k1, k2, k3, k4, dt), first
