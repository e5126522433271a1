"""Serret-Frenet errors of the robot Q against its virtual target P, and their kinematics (1)."""

from __future__ import annotations

import numpy as np

from agent import xp
from agent.jit import law

from agent.paths import Frame


@law
def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi]."""
    w = xp.pi - xp.mod(xp.pi - a, 2.0 * xp.pi)
    return xp.where(w <= -xp.pi, w + 2.0 * xp.pi, w)  # (pi - a) mod 2 pi may round up to 2 pi


@law
def continuous_heading_error(a: np.ndarray) -> np.ndarray:
    """psi1 = psiB - psiF, NOT wrapped: continuous along the motion (psiB is the integral of r, psiF a
    continuous function of s), so z = psi1 - delta, the torque (9) and V2 have no jump where the heading
    error passes +-pi, and the law steers psi1 back to 0 the way V2 decreases (the initial state puts
    psi1 in (-pi, pi]: the short way; `initial_heading`).

    Inside (-pi, pi] the value is still passed through wrap_angle, which is the identity there up to
    one rounding: runs that never leave that range keep their results bit for bit."""
    return xp.where(abs(a) <= xp.pi, wrap_angle(a), a)


@law
def frenet_errors(X: np.ndarray, Y: np.ndarray, psiB: np.ndarray, f: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """[x1, y1] = R(psiF)^T (Q - p(s)),  psi1 = psiB - psiF (continuous); y1 is to the left of the tangent."""
    dx = X - f.px
    dy = Y - f.py
    c = xp.cos(f.psiF)
    s = xp.sin(f.psiF)
    x1 = c * dx + s * dy
    y1 = -s * dx + c * dy
    psi1 = continuous_heading_error(psiB - f.psiF)
    return x1, y1, psi1


def initial_heading(psiB: np.ndarray, psiF: np.ndarray) -> np.ndarray:
    """psiB moved by whole turns so that psiB - psiF lies in (-pi, pi] (unchanged where it does already):
    a robot that starts facing backwards turns the short way."""
    a = psiB - psiF
    return np.where(np.abs(a) <= np.pi, psiB, psiF + wrap_angle(a))


@law
def pose_from_frenet(x1: np.ndarray, y1: np.ndarray, psi1: np.ndarray, f: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of `frenet_errors`: the inertial pose at Frenet errors (x1, y1, psi1) from P."""
    c = xp.cos(f.psiF)
    s = xp.sin(f.psiF)
    X = f.px + c * x1 - s * y1
    Y = f.py + s * x1 + c * y1
    return X, Y, f.psiF + psi1


@law
def frenet_rates(x1, y1, psi1, v, r, sdot, cc):
    """Eq. (1): the time derivatives of (x1, y1, psi1) for speed v, yaw rate r and target speed sdot."""
    x1dot = -sdot * (1.0 - cc * y1) + v * xp.cos(psi1)  # (1)
    y1dot = -cc * sdot * x1 + v * xp.sin(psi1)  # (1)
    psi1dot = r - cc * sdot  # (1)
    return x1dot, y1dot, psi1dot
