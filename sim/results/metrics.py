"""Figures of merit of a run, computed from its time series (the same code for every kind of run)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agent.speed import outside_limits
from sim.results.timeseries import Timeseries
from sim.scenario import Scenario

THRESHOLDS = (1e-3, 1e-2)


def spread(ts: Timeseries) -> np.ndarray:
    """Coordination spread max gamma - min gamma at each record (NaN-aware)."""
    g = ts["gamma"]
    with np.errstate(all="ignore"):
        return np.nanmax(g, axis=1) - np.nanmin(g, axis=1)


def settling_time(t: np.ndarray, x: np.ndarray, threshold: float) -> float | None:
    """The first time after which x stays below threshold to the end; None if it never settles."""
    above = ~(x < threshold)
    if above[-1]:
        return None
    idx = np.nonzero(above)[0]
    return float(t[0]) if idx.size == 0 else float(t[idx[-1] + 1])


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def compute_metrics(ts: Timeseries, *, vmin: float, vmax: float, nominal_speed: dict[str, float],
                    vd_out_of_range: int | None = None) -> dict[str, Any]:
    sp = spread(ts)
    last = ts.t.size - 1
    settle = {f"{th:g}": settling_time(ts.t, sp, th) for th in THRESHOLDS}
    t_after = settle["0.01"]
    after = ts.t >= t_after if t_after is not None else np.zeros(ts.t.size, bool)
    path_after = {c: _num(float(np.nanmax(np.abs(ts[c][after])))) if after.any() else None for c in ("x1", "y1", "psi1")}
    vd = ts["vd"]
    if vd_out_of_range is None:
        vd_out_of_range = int(np.count_nonzero(outside_limits(vd, vmin, vmax)))
    final_v = {r: _num(ts["v"][last, i]) for i, r in enumerate(ts.robots)}
    speed_err = [abs(final_v[r] - nominal_speed[r]) for r in ts.robots if final_v[r] is not None]
    return {
        "t_final_s": float(ts.t[last]),
        "final_speed_mps": final_v,
        "nominal_speed_mps": dict(nominal_speed),
        "final_speed_error_max_mps": _num(max(speed_err)) if speed_err else None,
        "final_spread": _num(float(sp[last])),
        "settling_time_s": settle,
        "path_error_max_after_settling": path_after,
        "final_path_error_max": {c: _num(float(np.nanmax(np.abs(ts[c][last])))) for c in ("x1", "y1", "psi1")},
        "vd_out_of_range_count": vd_out_of_range,
        "vd_min_mps": _num(float(np.nanmin(vd))),
        "vd_max_mps": _num(float(np.nanmax(vd))),
        **speed_band(ts, vmin, vmax),
    }


def speed_band(ts: Timeseries, vmin: float, vmax: float) -> dict[str, Any]:
    """The robots' own speed v against [vmin, vmax], which Proposition 1 assumes (v >= vmin > 0): the
    recorded samples (robot x record) outside the band, the last time one was, and each robot's
    minimum and maximum v."""
    v = ts["v"]
    out = outside_limits(v, vmin, vmax)
    rows = np.nonzero(out.any(axis=1))[0]
    return {
        "v_out_of_range_samples": int(np.count_nonzero(out)),
        "v_out_of_range_last_s": float(ts.t[rows[-1]]) if rows.size else None,
        "v_min_mps": {r: _num(float(np.nanmin(v[:, i]))) for i, r in enumerate(ts.robots)},
        "v_max_mps": {r: _num(float(np.nanmax(v[:, i]))) for i, r in enumerate(ts.robots)},
    }


def scenario_metrics(sc: Scenario, ts: Timeseries, vd_out_of_range: int | None = None) -> dict[str, Any]:
    """`compute_metrics` with the scenario's speed limits and nominal speeds."""
    nominal = sc.nominal_speeds()
    if any(getattr(r.path, "offset_m", 0.0) for r in sc.robots) and list(ts.robots) == list(sc.robot_ids):
        s_last = ts["s"][ts.t.size - 1]
        if np.all(np.isfinite(s_last)):
            nominal = sc.nominal_speeds(s_last)  # an offset lane's speed follows its curvature
    return compute_metrics(ts, vmin=sc.speed.vmin_mps, vmax=sc.speed.vmax_mps, nominal_speed=nominal,
                           vd_out_of_range=vd_out_of_range)
