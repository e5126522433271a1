"""One robot's state as a record: the columns of timeseries.csv and of its telemetry, in one place.

Every engine records through `record_values`: the ideal simulator (all robots at once, arrays), the
networked simulator and the robot process (one robot, floats), so that a column means the same in
every run directory."""

from __future__ import annotations

from agent.closedloop import PSI, S, V, R, X, Y, Evaluation
from agent.coordination import coordination_state
from agent.frenet import wrap_angle

RECORD_COLUMNS = ("x", "y", "psi", "s", "gamma", "x1", "y1", "psi1", "v", "vd", "r", "F", "N", "V2")


def record_values(y, ev: Evaluation, lam, phi) -> tuple:
    """The RECORD_COLUMNS of state y (rows [X, Y, psiB, v, r, s]) with `ev`, the evaluation of the laws
    at y (or, for a paused robot, the last one it made); gamma from y itself (eq. 10)."""
    return (y[X], y[Y], wrap_angle(y[PSI]), y[S], coordination_state(y[S], lam, phi), ev.x1, ev.y1, ev.psi1,
            y[V], ev.vd, y[R], ev.F, ev.N, ev.V2)
