"""The line-of-sight "helmsman" heading reference, eqs. (3)-(4).

Note on (4): as printed, Delta = k0 |cc| + eps grows with curvature, while the
paper's text says a sharp curve wants a *small* look-ahead Delta.  pathsync
implements (4) as printed (EQUATIONS.md, ambiguity 3).  When cc varies along the
path, Delta varies with s, and its rates enter delta-dot and delta-ddot.
"""

from __future__ import annotations

import numpy as np

from agent import xp
from agent.jit import law


@law
def lookahead(cc, gc, hc, sdot, sddot, k0, eps, eta=0.0):
    """Delta of eq. (4) and its first two time derivatives along the motion of the target.

    eta = 0: the paper's Delta = k0 |cc| + eps (4), whose derivative jumps where cc changes sign.
    eta > 0: the smooth form Delta = k0 sqrt(cc^2 + eta^2) + eps (a stated deviation, helmsman.delta =
    "smooth"): C-infinity in cc, within k0 eta of (4), so Delta-dot and Delta-ddot are continuous."""
    if eta > 0.0:
        q = xp.sqrt(cc * cc + eta * eta)
        Delta = k0 * q + eps  # smooth (4)
        qdot = cc * gc * sdot / q
        Delta_dot = k0 * qdot
        Delta_ddot = k0 * ((gc * gc * sdot * sdot + cc * hc * sdot * sdot + cc * gc * sddot) - qdot * qdot) / q
        return Delta, Delta_dot, Delta_ddot
    sign = xp.sign(cc)
    Delta = k0 * abs(cc) + eps  # (4)
    Delta_dot = k0 * sign * gc * sdot
    Delta_ddot = k0 * sign * (hc * sdot * sdot + gc * sddot)
    return Delta, Delta_dot, Delta_ddot


@law
def los_angle(y1, y1dot, y1ddot, Delta, Delta_dot, Delta_ddot):
    """delta = arctan(-y1 / Delta) of eq. (3), with its exact first and second time derivatives."""
    delta = xp.arctan2(-y1, Delta)  # (3); Delta > 0
    num = -y1dot * Delta + y1 * Delta_dot
    den = Delta * Delta + y1 * y1
    num_dot = -y1ddot * Delta + y1 * Delta_ddot
    den_dot = 2.0 * (Delta * Delta_dot + y1 * y1dot)
    delta_dot = num / den
    delta_ddot = (num_dot * den - num * den_dot) / (den * den)
    return delta, delta_dot, delta_ddot
