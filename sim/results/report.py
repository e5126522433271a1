"""Figures of a run directory, like the paper's Figs. 3-6, plus each robot's V2 of eq. (10)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from agent.paths import PathSet
from sim.scenario import load_scenario
from sim.results.timeseries import Timeseries
from topology.fields import InputError, Problem

FIGURES = ("fig3_trajectories.png", "fig4_speeds.png", "fig5_path_parameter_errors.png",
           "fig6_speed_errors.png", "fig7_lyapunov_V2.png")


def write_report(run_dir: str | os.PathLike[str]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(run_dir)
    for name in ("scenario.toml", "timeseries.csv"):
        if not (d / name).is_file():
            raise InputError([Problem(os.fspath(d / name), "", "missing: not a pathsync run directory")])
    sc = load_scenario(d / "scenario.toml")
    ts = Timeseries.read_csv(d / "timeseries.csv")
    if ts.t.size == 0:
        raise InputError([Problem(os.fspath(d / "timeseries.csv"), "", "no samples")])
    lam = {r.id: r.lam for r in sc.robots}
    va = sc.speed.va_hat
    t = ts.t
    out: list[Path] = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        p = d / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(p)

    # Fig. 3: trajectories over their paths
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    s_hi = np.nanmax(ts["s"], axis=0)
    s_lo = np.nanmin(ts["s"], axis=0)
    for i, robot in enumerate(ts.robots):
        j = sc.topology.index.get(robot)
        if j is not None:
            ss = np.linspace(min(s_lo[i], 0.0), s_hi[i], 2000)
            f = PathSet([sc.robots[j].path]).frame(ss)
            ax.plot(f.px, f.py, color="0.75", lw=3, zorder=1)
        line, = ax.plot(ts["x"][:, i], ts["y"][:, i], lw=1.2, label=robot, zorder=2)
        ok = ~np.isnan(ts["x"][:, i])
        if ok.any():
            k0 = np.argmax(ok)
            ax.plot(ts["x"][k0, i], ts["y"][k0, i], "o", color=line.get_color(), zorder=3)
    ax.set_aspect("equal")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title(f"{sc.name}: trajectories (grey: paths; o: start)")
    ax.legend(loc="best", fontsize=8)
    save(fig, FIGURES[0])

    # Fig. 4: speeds
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, robot in enumerate(ts.robots):
        ax.plot(t, ts["v"][:, i], label=f"v {robot}")
        ax.plot(t, np.full_like(t, lam.get(robot, np.nan) * va), "--", color="0.6", lw=0.8)
    ax.axhline(sc.speed.vmin_mps, color="r", lw=0.6, ls=":")
    ax.axhline(sc.speed.vmax_mps, color="r", lw=0.6, ls=":", label="vmin, vmax")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("v (m/s)")
    ax.set_title("speeds (dashed: lambda_i * va_hat)")
    ax.legend(fontsize=8, ncol=2)
    save(fig, FIGURES[1])

    # Fig. 5: normalised path-parameter errors gamma_i - mean(gamma)
    fig, ax = plt.subplots(figsize=(7, 4))
    g = ts["gamma"]
    with np.errstate(all="ignore"):
        mean = np.nanmean(g, axis=1)
    for i, robot in enumerate(ts.robots):
        ax.plot(t, g[:, i] - mean, label=robot)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("gamma_i - mean gamma")
    ax.set_title("normalised path-parameter errors")
    ax.legend(fontsize=8)
    save(fig, FIGURES[2])

    # Fig. 6: normalised speed errors v_i / lambda_i - va_hat
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, robot in enumerate(ts.robots):
        ax.plot(t, ts["v"][:, i] / lam.get(robot, np.nan) - va, label=robot)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("v_i / lambda_i - va_hat")
    ax.set_title("normalised speed errors")
    ax.legend(fontsize=8)
    save(fig, FIGURES[3])

    # Fig. 7: Lyapunov function V2 of eq. (10), log scale
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, robot in enumerate(ts.robots):
        ax.semilogy(t, np.maximum(ts["V2"][:, i], 1e-300), label=robot)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("V2")
    ax.set_title("path-following Lyapunov function V2, eq. (10)")
    ax.legend(fontsize=8)
    save(fig, FIGURES[4])
    return out
