"""The speed law (12): F = vd-dot - k4 (v - vd)."""

from __future__ import annotations

import numpy as np

from agent.jit import law


@law
def speed_force(v, vd, vd_dot, k4) -> np.ndarray:
    """Force F of eq. (12) (m = 1) driving v to the desired speed vd."""
    return vd_dot - k4 * (v - vd)  # (12)


LIMIT_TOL_MPS = 1e-9  # a saturated tanh may land one ulp past lambda * (va_hat + vb_hat)


@law
def outside_limits(vd, vmin, vmax):
    """True where vd leaves [vmin, vmax] by more than round-off."""
    return (vd < vmin - LIMIT_TOL_MPS) | (vd > vmax + LIMIT_TOL_MPS)
