"""A simulator run, start to finish: simulate, then write the run directory."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable

from sim import rundir
from sim.fleet import simulate
from sim.metrics import compute_metrics
from sim.scenario import Scenario


def nominal_speeds(sc: Scenario) -> dict[str, float]:
    """The speeds of (13) on the synchronised manifold: lambda_i * va_hat."""
    return {r.id: r.lam * sc.speed.va_hat for r in sc.robots}


def run_simulation(sc: Scenario, out: str | os.PathLike[str], *, duration_s: float | None = None,
                   progress: Callable[[float], None] | None = None) -> tuple[Path, dict[str, Any]]:
    t0 = time.time()
    d = rundir.begin(out)
    rundir.write_scenario(d, sc if duration_s is None else sc.replace(duration_s=duration_s))
    res = simulate(sc, duration_s=duration_s, progress=progress)
    rundir.write_timeseries(d, res.timeseries)
    rundir.write_events(d, [])
    metrics = compute_metrics(res.timeseries, vmin=sc.speed.vmin_mps, vmax=sc.speed.vmax_mps,
                              nominal_speed=nominal_speeds(sc), vd_out_of_range=res.vd_out_of_range)
    metrics["kind"] = "sim"
    rundir.write_json(d / "metrics.json", metrics)
    rundir.write_json(d / "meta.json", rundir.meta(sc, kind="sim", steps=res.steps, engine=res.engine, started_unix=t0,
                                                   wall_time_s=time.time() - t0))
    rundir.finish(d)
    return d, metrics
