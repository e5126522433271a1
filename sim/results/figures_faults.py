"""Faults on the figures: windows shaded and node events drawn as lines on every time plot,
and each robot's up / paused / down bars.

Node events (crash, restart, pause, unpause) come from events.csv, so a fleet run shows
the times at which the launcher really sent its signals.  Link-fault windows come from
events.csv too where the run logs them (cut / uncut: partitions, cuts, switching), and
otherwise from the scenario's [faults] table (delay, loss, bursts, duplicates, reorders,
which log no start or end).  Every artist carries a gid "fault:KIND[:WHO]" so that a
reader (and the tests) can find them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.results.rundata import Event, Run

NODE_EVENTS = ("crash", "restart", "pause", "unpause")
# black and grey, so that no event line reads as one of the robots' or edges' curves (C0-C9)
LINE_STYLE = {"crash": ("k", "-"), "restart": ("k", "-."), "pause": ("0.3", "--"), "unpause": ("0.3", ":")}
WINDOW_COLOUR = {"down": "tab:red", "paused": "tab:orange", "cut": "tab:purple", "delay": "tab:blue",
                 "loss": "tab:brown", "gilbert_elliott": "tab:brown", "duplicate": "tab:cyan",
                 "reorder": "tab:cyan"}
# link faults that log no start or end: their windows come from the fault plan (kind -> FaultSchedule field)
TABLE_WINDOWS = {"delay": "delays", "loss": "losses", "gilbert_elliott": "bursts", "duplicate": "duplicates_",
                 "reorder": "reorders"}
LIFE_COLOUR = {"up": "tab:green", "paused": "tab:orange", "down": "tab:red"}


@dataclass(frozen=True)
class Window:
    start_s: float
    end_s: float
    kind: str   # down, paused, cut, delay, loss, ...
    who: str    # a robot, a link, or a link selector


@dataclass
class FaultMarks:
    windows: list[Window] = field(default_factory=list)
    lines: list[Event] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.windows or self.lines)


def _union(iv: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for a, b in sorted(iv):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def fault_marks(run: Run) -> FaultMarks:
    t_end = float(run.ts.t[-1])
    marks = FaultMarks(lines=[e for e in run.events if e.kind in NODE_EVENTS])
    opened: dict[tuple[str, str], float] = {}  # (state, who) -> since
    cuts: list[tuple[float, float]] = []
    for e in run.events:
        if e.kind in ("crash", "pause"):
            opened[("down" if e.kind == "crash" else "paused", e.robot)] = e.t
        elif e.kind in ("restart", "unpause"):
            state = "down" if e.kind == "restart" else "paused"
            t0 = opened.pop((state, e.robot), None)
            if t0 is not None:
                marks.windows.append(Window(t0, e.t, state, e.robot))
        elif e.kind in ("cut", "uncut"):
            link = e.detail.split(" ")[0]
            if e.kind == "cut":
                opened.setdefault(("cut", link), e.t)
            elif ("cut", link) in opened:
                cuts.append((opened.pop(("cut", link)), e.t))
    for (state, who), t0 in opened.items():
        if state == "cut":
            cuts.append((t0, t_end))
        else:
            marks.windows.append(Window(t0, t_end, state, who))
    marks.windows += [Window(a, b, "cut", "links") for a, b in _union(cuts)]
    plan = run.sc.faults  # the scenario's fault plan (agent.faults.FaultSchedule), or None
    for kind, attr in TABLE_WINDOWS.items():
        for f in getattr(plan, attr, ()) if plan is not None else ():
            links = getattr(getattr(f, "links", None), "links", None)
            who = "all" if links is None else ", ".join(f"{a}->{b}" for a, b in sorted(links))
            a, b = float(f.window.start_s), min(float(f.window.end_s), t_end)
            if b > a:
                marks.windows.append(Window(a, b, kind, who if len(who) < 40 else f"{len(links)} links"))
    return marks


def draw_faults(ax, marks: FaultMarks, *, labels: bool = True) -> None:
    """Shade every window and draw every node event as a vertical line, on one time axis."""
    seen: set[str] = set()

    def label(key: str, text: str) -> str:
        if not labels or key in seen:
            return "_nolegend_"
        seen.add(key)
        return text

    for w in marks.windows:
        alpha = 0.08 if w.kind in TABLE_WINDOWS else 0.15
        ax.axvspan(w.start_s, w.end_s, color=WINDOW_COLOUR.get(w.kind, "0.5"), alpha=alpha, lw=0, zorder=0,
                   gid=f"fault:{w.kind}:{w.who}", label=label("w" + w.kind, f"{w.kind} ({w.who})"
                                                              if w.kind not in ("cut",) else "links cut"))
    for e in marks.lines:
        colour, ls = LINE_STYLE[e.kind]
        ax.axvline(e.t, color=colour, ls=ls, lw=1.3, zorder=1, gid=f"fault:{e.kind}:{e.robot}",
                   label=label("l" + e.kind + e.robot, f"{e.kind} {e.robot}"))


def life_intervals(run: Run) -> dict[str, dict[str, list[tuple[float, float]]]]:
    """Per robot: the intervals it was up (had samples, not paused), paused, and down (no samples)."""
    t = run.ts.t
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    marks = fault_marks(run)
    out: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for i, robot in enumerate(run.ts.robots):
        have = ~np.isnan(run.ts["x"][:, i])
        paused = [(w.start_s, w.end_s) for w in marks.windows if w.kind == "paused" and w.who == robot]
        lives: dict[str, list[tuple[float, float]]] = {"up": [], "paused": paused, "down": []}
        for state, mask in (("up", have), ("down", ~have)):
            k = 0
            while k < t.size:
                if not mask[k]:
                    k += 1
                    continue
                j = k
                while j + 1 < t.size and mask[j + 1]:
                    j += 1
                lives[state].append((float(t[k]), float(t[j]) + dt if j + 1 < t.size else float(t[j])))
                k = j + 1
        out[robot] = lives
    return out


def draw_up_down(ax, run: Run) -> None:
    lives = life_intervals(run)
    robots = list(run.ts.robots)
    for y, robot in enumerate(robots):
        for state in ("up", "down", "paused"):
            iv = [(a, b - a) for a, b in lives[robot][state] if b > a]
            if iv:
                ax.broken_barh(iv, (y - 0.35, 0.7), color=LIFE_COLOUR[state], alpha=0.8, gid=f"life:{state}:{robot}",
                               label=state if y == 0 or not ax.get_legend_handles_labels()[1].count(state) else
                               "_nolegend_")
    draw_faults(ax, FaultMarks(lines=fault_marks(run).lines), labels=False)
    ax.set_yticks(range(len(robots)), robots)
    ax.set_ylim(-0.6, len(robots) - 0.4)
    ax.invert_yaxis()
    ax.set_xlabel("t (s)")
    handles, names = ax.get_legend_handles_labels()
    uniq = dict(zip(names, handles))
    ax.legend([uniq[k] for k in LIFE_COLOUR if k in uniq], [k for k in LIFE_COLOUR if k in uniq], fontsize=8,
              loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)


def fig_up_down(run: Run):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 0.6 * len(run.ts.robots) + 1.6))
    draw_up_down(ax, run)
    kind = "fleet run: telemetry received" if run.is_fleet else "samples recorded"
    ax.set_title(f"{run.sc.name}: each robot up, paused, down ({kind}; lines: node faults)")
    return fig
