"""The closed loop of one robot, or of many at once: dynamics (2) under the laws (6), (9), (12), (13).

The robot state is the 6-row array [X, Y, psiB, v, r, s] (one column per robot):
inertial pose, forward speed, yaw rate and the path parameter of its virtual
target.  `closed_loop` is the one place where the laws are composed, elementwise:
`evaluate` calls it on all robots at once (numpy arrays, with neighbour sums from
the sparse Laplacian) for the fleet simulator, and on one robot (floats, with the
latest values received) for the robot process; the compiled fleet kernel
(sim/engine/kernel.py) calls the same function on each robot's floats.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from agent import xp
from agent.jit import law

from agent.coordination import coordination_state, desired_speed, desired_speed_rate, disagreement
from agent.frenet import frenet_errors
from agent.pathfollowing import Gains, path_following, target_speed
from agent.paths import Frame, PathOf, PathSet
from agent.speed import speed_force

X, Y, PSI, V, R, S = range(6)


class Coordination(NamedTuple):
    """Per-robot coordination parameters (arrays) and the fleet's speed profile of (13)."""

    lam: np.ndarray
    phi: np.ndarray
    va_hat: float
    vb_hat: float


class Evaluation(NamedTuple):
    """Everything the laws compute at one state; `deriv` is the state's time derivative."""

    deriv: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    psi1: np.ndarray
    gamma: np.ndarray
    u: np.ndarray
    vd: np.ndarray
    F: np.ndarray
    N: np.ndarray
    sdot: np.ndarray
    V2: np.ndarray


class Laws(NamedTuple):
    """The closed loop at one state, elementwise: the state's rates (dX .. ds) and what the laws computed."""

    dX: np.ndarray
    dY: np.ndarray
    dpsi: np.ndarray
    dv: np.ndarray
    dr: np.ndarray
    ds: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    psi1: np.ndarray
    gamma: np.ndarray
    u: np.ndarray
    vd: np.ndarray
    F: np.ndarray
    N: np.ndarray
    sdot: np.ndarray
    V2: np.ndarray


@law
def closed_loop(Xq, Yq, psiB, v, r, s, f: Frame, gains: Gains, coord: Coordination, degree, neighbour_sum) -> Laws:
    """The laws (6), (9), (12), (13) and the dynamics (2) at state (Xq, Yq, psiB, v, r, s), target frame f = p(s).

    `neighbour_sum` is sum_j a_ij gamma_j over robot i's neighbours and `degree` their count:
    the only information robot i has about the others."""
    x1, y1, psi1 = frenet_errors(Xq, Yq, psiB, f)
    gamma = coordination_state(s, coord.lam, coord.phi)
    u = disagreement(gamma, degree, neighbour_sum)
    # On an offset lane s is the base path's arc length and the target moves J = dsigma/ds times faster
    # along its own path: (13) sets ds/dt, so the speed wanted along the lane is J times it (J = 1 else).
    vd_s = desired_speed(u, coord.lam, coord.va_hat, coord.vb_hat)  # (13)
    vd = f.J * vd_s
    sdot_law = target_speed(x1, psi1, v, gains.k1)  # (6), needed by vd-dot before the torque
    s_rate = sdot_law / f.J
    vd_dot = f.J * desired_speed_rate(u, s_rate / coord.lam, degree, coord.lam, coord.va_hat, coord.vb_hat)
    vd_dot = xp.where(f.dJ == 0.0, vd_dot, vd_dot + f.dJ * s_rate * vd_s)  # (no + 0.0: it would turn -0.0 into 0.0)
    F = speed_force(v, vd, vd_dot, gains.k4)  # (12)
    pf = path_following(x1, y1, psi1, v, r, F, f.cc, f.gc, f.hc, gains)  # (6), (9)
    return Laws(v * xp.cos(psiB), v * xp.sin(psiB), r, F, pf.N, pf.sdot / f.J,  # (2)
                x1, y1, psi1, gamma, u, vd, F, pf.N, pf.sdot, pf.V2)


def rates_one(y: tuple[float, ...], path: PathOf, gains: Gains, coord: Coordination, degree: float,
              neighbour_sum: float) -> Laws:
    """The closed loop of one robot at state y (the 6 floats [X, Y, psiB, v, r, s]): `evaluate` without
    numpy arrays; Laws' first six fields are y's rates."""
    return closed_loop(*y, path.frame(y[S]), gains, coord, degree, neighbour_sum)


def evaluation_of(q: Laws) -> Evaluation:
    """The Evaluation (deriv as an array) of one robot's Laws, as `evaluate` returns it."""
    return Evaluation(xp.stack(q[:6]), *q[6:])


def evaluate(state: np.ndarray, paths: PathSet | PathOf, gains: Gains, coord: Coordination,
             degree: np.ndarray, neighbour_sum: np.ndarray) -> Evaluation:
    """The closed-loop vector field at `state` (6 rows; one column per robot, or a 1-D state for one robot).

    `neighbour_sum[i]` is sum_j a_ij gamma_j over robot i's neighbours and `degree[i]`
    their count: the only information robot i has about the others.
    """
    # one robot: plain floats, several times faster than numpy scalars
    Xq, Yq, psiB, v, r, s = state.tolist() if state.ndim == 1 else state
    q = closed_loop(Xq, Yq, psiB, v, r, s, paths.frame(s), gains, coord, degree, neighbour_sum)
    # Laws is (dX, dY, dpsi, dv, dr, ds) followed by Evaluation's fields after `deriv`, in order
    return Evaluation(xp.stack(q[:6]), *q[6:])
