"""Path following of one unicycle: the kinematic law (6) and the backstepping torque (8)-(9).

psi-ddot-d, the time derivative of (6) that the torque (9) needs, is computed
exactly: every intermediate quantity is carried with its time derivative along
the closed-loop vector field (forward-mode differentiation in t, written out),
using the force F of the speed law, which is known before the torque.  Nothing
is differenced from past samples (EQUATIONS.md, ambiguity 5).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from agent import xp
from agent.jit import law

from agent.frenet import frenet_rates
from agent.helmsman import lookahead, los_angle


class Gains(NamedTuple):
    """Gains of eqs. (4), (6), (8) and (12); k0, eps set the helmsman look-ahead Delta, and eta > 0
    selects its smooth form k0 sqrt(cc^2 + eta^2) + eps (helmsman.delta = "smooth"; 0: the paper's)."""

    k0: float
    eps: float
    k1: float
    k2: float
    k3: float
    k4: float
    eta: float = 0.0


class PathFollowing(NamedTuple):
    sdot: np.ndarray
    delta: np.ndarray
    Delta: np.ndarray
    psi1dot_d: np.ndarray
    e: np.ndarray
    N: np.ndarray
    V2: np.ndarray


@law
def target_speed(x1, psi1, v, k1):
    """s-dot of the kinematic law (6): the virtual target's speed along the path."""
    return k1 * x1 + v * xp.cos(psi1)  # (6)


@law
def _sinc(h):
    """sin(h)/h and its derivative, with no 0/0 at h = 0."""
    small = abs(h) < 1e-4
    hs = xp.where(small, 1.0, h)
    sin_h, cos_h = xp.sin(hs), xp.cos(hs)
    sinc = xp.where(small, 1.0 - h * h / 6.0, sin_h / hs)
    dsinc = xp.where(small, -h / 3.0 + h ** 3 / 30.0, (hs * cos_h - sin_h) / (hs * hs))
    return sinc, dsinc


@law(inline=True)  # closed_loop's only callee left a call: inlined, cos(psi1) is computed once (agent.jit)
def path_following(x1, y1, psi1, v, r, F, cc, gc, hc, g: Gains) -> PathFollowing:
    """The kinematic law (6) and the torque N of (9), for speed rate v-dot = F."""
    sdot = target_speed(x1, psi1, v, g.k1)  # (6)
    x1dot, y1dot, psi1dot = frenet_rates(x1, y1, psi1, v, r, sdot, cc)  # (1)
    cos_psi1, sin_psi1 = xp.cos(psi1), xp.sin(psi1)
    sddot = g.k1 * x1dot + F * cos_psi1 - v * sin_psi1 * psi1dot
    ccdot = gc * sdot
    y1ddot = -(ccdot * sdot * x1 + cc * sddot * x1 + cc * sdot * x1dot) + F * sin_psi1 + v * cos_psi1 * psi1dot

    Delta, Delta_dot, Delta_ddot = lookahead(cc, gc, hc, sdot, sddot, g.k0, g.eps, g.eta)  # (4)
    delta, delta_dot, delta_ddot = los_angle(y1, y1dot, y1ddot, Delta, Delta_dot, Delta_ddot)  # (3)

    # (sin psi1 - sin delta)/(psi1 - delta) = cos(m) sinc(h), m = (psi1+delta)/2, h = (psi1-delta)/2
    z = psi1 - delta
    zdot = psi1dot - delta_dot
    m = 0.5 * (psi1 + delta)
    mdot = 0.5 * (psi1dot + delta_dot)
    sinc, dsinc = _sinc(0.5 * z)
    cos_m = xp.cos(m)
    S = cos_m * sinc
    Sdot = -xp.sin(m) * mdot * sinc + cos_m * dsinc * 0.5 * zdot

    psi1dot_d = delta_dot - y1 * v * S - g.k2 * z  # (6)
    psi1ddot_d = delta_ddot - (y1dot * v * S + y1 * F * S + y1 * v * Sdot) - g.k2 * zdot

    e = psi1dot - psi1dot_d  # yaw-rate error of (8)
    N = psi1ddot_d + cc * sddot + gc * sdot * sdot - z - g.k3 * e  # (9)
    V2 = 0.5 * (x1 * x1 + y1 * y1 + z * z + e * e)  # (10)
    return PathFollowing(sdot, delta, Delta, psi1dot_d, e, N, V2)
