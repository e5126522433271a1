"""The paper's figures of a run (Section IV, Figs. 3-6), and the companions it lacks.

- Fig. 3: trajectories over the paths, with formation snapshots every T seconds;
- Fig. 4: speeds v and their references vd of eq. (13);
- Figs. 5 and 6: the normalised pairwise errors s_ij = s^_i - s^_j and v_ij = v^_i - v^_j
  along the topology's edges (s^_i = gamma_i = s_i / lambda_i - phi_i, v^_i = v_i / lambda_i),
  each with a log-scale companion of |.|;
- V2 of eq. (10), the Serret-Frenet path errors x1, y1, psi1 of eq. (1) and the controls F, N of (12), (9).

Each `draw_*` fills one axis (the summary page reuses them), each `fig_*` makes one
figure; every time axis gets the run's faults (figures_faults.draw_faults).
"""

from __future__ import annotations

import math

import numpy as np

from agent.paths import PathSet
from sim.results.figures_faults import FaultMarks, draw_faults, fault_marks
from sim.results.rundata import Run, normalised_speed, pairwise

NICE_PERIODS_S = (1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0)


def colour(i: int) -> str:
    return f"C{i % 10}"


def snapshot_period_s(duration_s: float, most: int = 6) -> float:
    """The smallest nice period that gives at most `most` snapshots after t = 0."""
    return next((p for p in NICE_PERIODS_S if duration_s / p <= most), NICE_PERIODS_S[-1])


def describe_path(path) -> str:
    kind = getattr(path, "kind", type(path).__name__)
    if kind == "circle":
        return f"circle r = {path.radius:g} m, {'ccw' if path.direction > 0 else 'cw'}"
    if kind == "line":
        return f"line, heading {math.degrees(path.heading):.0f} deg"
    if kind == "sine_curvature":
        return f"sine curvature, period {path.period:g} m"
    return str(kind)


def _unit(run: Run) -> tuple[str, str]:
    """Units of s^ and v^: rad and rad/s when every lambda_i is its circle's radius (the paper)."""
    circles = all(getattr(r.path, "kind", "") == "circle" and abs(r.lam - r.path.radius) < 1e-9 for r in run.sc.robots)
    return ("rad", "rad/s") if circles else ("m per unit of lambda", "1/s")


def draw_trajectories(ax, run: Run, *, snapshots: bool = True, legend: bool = True) -> list[float]:
    """Paths (grey, on top, dashed), tracks, formation snapshots with arrows. Returns the snapshot times."""
    ts, sc = run.ts, run.sc
    x, y, psi = ts["x"], ts["y"], ts["psi"]
    nominal = sc.nominal_speeds()
    specs = {r.id: r for r in sc.robots}
    for i, robot in enumerate(ts.robots):
        ax.plot(x[:, i], y[:, i], lw=1.4, color=colour(i), zorder=2,
                label=(f"{robot}: {describe_path(specs[robot].path)}, v = {nominal[robot]:g} m/s"
                       if robot in specs else robot))
    for i, robot in enumerate(ts.robots):
        if robot not in specs:
            continue
        s = ts["s"][:, i]
        path = specs[robot].path
        loop = 2.0 * math.pi * path.radius if getattr(path, "kind", "") == "circle" else 0.0  # a whole circle
        ss = np.linspace(min(float(np.nanmin(s)), 0.0), max(float(np.nanmax(s)), loop), 2000)
        f = PathSet([path]).frame(ss)
        ax.plot(f.px, f.py, color="0.25", lw=0.8, ls=(0, (4, 3)), zorder=3,
                label="paths" if i == 0 else "_nolegend_")
    ax.set_aspect("equal")
    span = max(float(np.nanmax(x) - np.nanmin(x)), float(np.nanmax(y) - np.nanmin(y)), 1e-9)
    times: list[float] = []
    if snapshots:
        period = snapshot_period_s(float(ts.t[-1] - ts.t[0]))
        times = [float(t) for t in np.arange(ts.t[0], ts.t[-1] + 1e-9, period)]
        arrow = 0.05 * span
        for n, t in enumerate(times):
            k = int(np.argmin(np.abs(ts.t - t)))
            ok = ~np.isnan(x[k])
            if not ok.any():
                continue
            ax.plot(x[k, ok], y[k, ok], "-", color="k", lw=0.8, alpha=0.7, zorder=4,
                    label="formation every %g s" % period if n == 0 else "_nolegend_")
            ax.scatter(x[k, ok], y[k, ok], s=22, c=[colour(i) for i in np.nonzero(ok)[0]], edgecolors="k",
                       linewidths=0.6, zorder=5)
            ax.quiver(x[k, ok], y[k, ok], np.cos(psi[k, ok]), np.sin(psi[k, ok]), angles="xy", scale_units="xy",
                      scale=1.0 / arrow, width=0.004, color="k", zorder=6)
            j = int(np.nonzero(ok)[0][-1])
            ax.annotate(f"{t:g} s", (x[k, j], y[k, j]), xytext=(4, -10), textcoords="offset points", fontsize=7)
    for e in fault_marks(run).lines:  # where a robot crashed or paused
        if e.robot in ts.robots and e.kind in ("crash", "pause"):
            i = ts.robots.index(e.robot)
            k = np.nonzero((ts.t <= e.t + 1e-9) & ~np.isnan(x[:, i]))[0]
            if k.size:
                ax.plot(x[k[-1], i], y[k[-1], i], "X", ms=10, color="tab:red" if e.kind == "crash" else "tab:orange",
                        mec="k", zorder=7, gid=f"fault:{e.kind}:{e.robot}", label=f"{e.kind} {e.robot} at {e.t:g} s")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    if legend:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    return times


def fig_trajectories(run: Run):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 6.5))
    draw_trajectories(ax, run)
    ax.set_title(f"{run.sc.name}: coordinated path following (Fig. 3); arrows: heading")
    return fig


def draw_speeds(ax, run: Run, marks: FaultMarks, *, legend: bool = True) -> None:
    ts, sc = run.ts, run.sc
    nominal = sc.nominal_speeds()
    for i, robot in enumerate(ts.robots):
        ax.plot(ts.t, ts["v"][:, i], color=colour(i), lw=1.3, label=f"v {robot}")
        ax.plot(ts.t, ts["vd"][:, i], color=colour(i), lw=0.9, ls="--", label=f"vd {robot}")
        if robot in nominal:
            ax.axhline(nominal[robot], color=colour(i), lw=0.6, ls=":", alpha=0.8)
    ax.axhline(sc.speed.vmin_mps, color="k", lw=0.6, ls="-.", label="vmin, vmax")
    ax.axhline(sc.speed.vmax_mps, color="k", lw=0.6, ls="-.")
    draw_faults(ax, marks)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("speed (m/s)")
    if legend:
        ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)


def fig_speeds(run: Run):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    draw_speeds(ax, run, fault_marks(run))
    ax.set_title(r"speeds $v$ (solid) and $v_d$ of eq. (13) (dashed); dotted: $\lambda_i \hat v_a$ (Fig. 4)")
    return fig


def pairwise_series(run: Run, which: str) -> dict[tuple[str, str], np.ndarray]:
    """The curves of Fig. 5 (which = "s": gamma_i - gamma_j) or Fig. 6 ("v": v_i/lambda_i - v_j/lambda_j)."""
    values = run.ts["gamma"] if which == "s" else normalised_speed(run)
    return pairwise(run.ts, run.edges(), values)


def _tag(robot: str) -> str:
    return robot[1:] if robot[:1] == "r" and robot[1:].isdigit() else robot


def draw_pairwise(ax, run: Run, which: str, marks: FaultMarks, *, log: bool, legend: bool = True) -> None:
    unit = _unit(run)[0 if which == "s" else 1]
    for n, ((a, b), e) in enumerate(pairwise_series(run, which).items()):
        ij = f"{_tag(a)}{_tag(b)}" if len(_tag(a) + _tag(b)) == 2 else f"{_tag(a)},{_tag(b)}"
        name = rf"{which}_{{{ij}}}"
        if log:  # exact zeros (t = 0 in the paper) have no logarithm: not drawn
            with np.errstate(invalid="ignore"):
                mag = np.where(np.abs(e) > 0, np.abs(e), np.nan)
            ax.semilogy(run.ts.t, mag, color=colour(n), lw=1.0, label=f"$|{name}|$", gid=f"pairwise:{which}:{a}:{b}")
        else:
            ax.plot(run.ts.t, e, color=colour(n), lw=1.0,
                    label=rf"${name} = \hat {which}_{{{_tag(a)}}} - \hat {which}_{{{_tag(b)}}}$",
                    gid=f"pairwise:{which}:{a}:{b}")
    draw_faults(ax, marks, labels=not log)
    ax.set_xlabel("t (s)")
    hat = rf"\hat {which}_i - \hat {which}_j"
    ax.set_ylabel(f"$|{hat}|$ ({unit})" if log else f"${hat}$ ({unit})")
    if log:
        ax.grid(True, which="major", lw=0.4, alpha=0.5)
    if legend:
        ax.legend(fontsize=8, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)


def fig_pairwise(run: Run, which: str):
    import matplotlib.pyplot as plt

    fig, (lin, log) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    marks = fault_marks(run)
    draw_pairwise(lin, run, which, marks, log=False)
    draw_pairwise(log, run, which, marks, log=True)
    lin.set_xlabel("")
    what = (r"normalised along-path errors $s_{ij} = \hat s_i - \hat s_j$, $\hat s_i = s_i / \lambda_i - \phi_i$ (Fig. 5)"
            if which == "s" else r"normalised speed errors $v_{ij} = \hat v_i - \hat v_j$, $\hat v_i = v_i / \lambda_i$ (Fig. 6)")
    lin.set_title(f"{what}\nalong the topology's edges; below: |.| on a log scale", fontsize=10)
    return fig


def fig_lyapunov(run: Run):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    for i, robot in enumerate(run.ts.robots):
        ax.semilogy(run.ts.t, np.maximum(run.ts["V2"][:, i], 1e-300), color=colour(i), label=robot)
    draw_faults(ax, fault_marks(run))
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$V_2 = (x_1^2 + y_1^2 + (\psi_1 - \delta)^2 + e^2) / 2$" "\n(m$^2$, rad$^2$, rad$^2$/s$^2$ summed)")
    ax.set_title("path-following Lyapunov function V2, eq. (10)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    return fig


def _rows(run: Run, rows: list[tuple[str, str]], title: str, *, symlog: float | None = None):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.3 * len(rows) + 0.8), sharex=True)
    marks = fault_marks(run)
    for n, (ax, (col, ylabel)) in enumerate(zip(axes, rows)):
        for i, robot in enumerate(run.ts.robots):
            ax.plot(run.ts.t, run.ts[col][:, i], color=colour(i), lw=1.0, label=robot)
        ax.axhline(0.0, color="k", lw=0.5)
        if symlog is not None:
            ax.set_yscale("symlog", linthresh=symlog)
        draw_faults(ax, marks, labels=n == 0)
        ax.set_ylabel(ylabel)
        if n == 0:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(title, fontsize=10)
    return fig


def fig_path_errors(run: Run):
    return _rows(run, [("x1", "$x_1$ (m)"), ("y1", "$y_1$ (m)"), ("psi1", r"$\psi_1$ (rad)")],
                 "Serret-Frenet path errors x1, y1, psi1 of eq. (1) against the virtual target (symlog: linear within 1e-3)", symlog=1e-3)


def fig_controls(run: Run):
    return _rows(run, [("F", "F (N, m = 1 kg)"), ("N", "N (N m, I = 1 kg m^2)")],
                 "controls: force F of eq. (12) and torque N of eq. (9)", symlog=1e-2)
