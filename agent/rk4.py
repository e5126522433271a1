"""A fixed-step classical Runge-Kutta integrator."""

from __future__ import annotations

from typing import Callable, TypeVar

import numpy as np

E = TypeVar("E")


def rk4_step(f: Callable[[np.ndarray], tuple[np.ndarray, E]], y: np.ndarray, dt: float) -> tuple[np.ndarray, E]:
    """One RK4 step of y' = f(y).  f returns (y', extra); the extra of the first
    stage (the evaluation at the start of the step) is returned with the new state."""
    k1, first = f(y)
    k2, _ = f(y + (0.5 * dt) * k1)
    k3, _ = f(y + (0.5 * dt) * k2)
    k4, _ = f(y + dt * k3)
    return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), first
