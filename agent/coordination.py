"""Decentralized speed adaptation, eq. (13), in its general form.

Each robot i has a scale lambda_i and offset phi_i; its coordination state is
gamma_i = s_i / lambda_i - phi_i, and its desired speed is

    vd_i = lambda_i (va_hat - vb_hat tanh(L_i Gamma))                       (13)

where L_i Gamma = sum_j a_ij (gamma_i - gamma_j) uses only the neighbours' s_j.
The paper's Section IV is lambda_i = r_i (the radius), phi_i = 0.
"""

from __future__ import annotations

import numpy as np

from agent import xp
from agent.jit import law


@law
def coordination_state(s, lam, phi) -> np.ndarray:
    """gamma_i = s_i / lambda_i - phi_i."""
    return s / lam - phi


@law
def disagreement(gamma_i, degree, neighbour_sum) -> np.ndarray:
    """L_i Gamma = deg_i gamma_i - sum_{j in N_i} gamma_j (the Laplacian row of robot i)."""
    return degree * gamma_i - neighbour_sum


@law
def desired_speed(u, lam, va_hat, vb_hat) -> np.ndarray:
    """vd_i = lambda_i (va_hat - vb_hat tanh(u_i)), u_i = L_i Gamma: eq. (13)."""
    return lam * (va_hat - vb_hat * xp.tanh(u))  # (13)


@law
def desired_speed_rate(u, gamma_dot_i, degree, lam, va_hat, vb_hat) -> np.ndarray:
    """vd-dot of (13) from local information only (EQUATIONS.md, ambiguity 4).

    d/dt L_i Gamma = sum_j a_ij (gamma-dot_i - gamma-dot_j).  The neighbours' rates are
    never sent, so each gamma-dot_j is taken at its nominal value va_hat: the estimate is
    exact on the synchronised manifold, where every gamma-dot equals va_hat, and so
    leaves no steady-state speed error; the robot's own gamma-dot_i = s-dot_i / lambda_i
    is known exactly.
    """
    sech2 = 1.0 - xp.tanh(u) ** 2
    return -lam * vb_hat * sech2 * degree * (gamma_dot_i - va_hat)
