"""The terminal's live table of a running fleet: rendering only.

`render` is a pure function of the latest telemetry sample of each robot (what the
launcher's monitor already holds), the liveliness set and the topology; the launcher
writes its text about 4 times a second when stdout is a TTY (REFRESH_S), and keeps its
plain progress lines otherwise.

    t =  12.30 / 60 s   spread 1.23e-03   alive 4/4
    robot          s        v       vd   nbrs  drops  misses
    r1         12.34    1.000    1.000    2/2      0       0
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

REFRESH_S = 0.25
HOME_CLEAR = "\x1b[H\x1b[J"  # cursor home, clear to the end of the screen


def _num(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else math.nan


def _f(x: float, width: int, fmt: str) -> str:
    return f"{'-':>{width}}" if math.isnan(x) else f"{x:>{width}{fmt}}"


def _count(d: Any) -> int:
    return sum(v for v in d.values() if isinstance(v, int) and not isinstance(v, bool)) if isinstance(d, dict) else 0


def render(latest: Mapping[str, Mapping[str, Any]], alive: set[str] | frozenset[str], order: Sequence[str],
           neighbours: Mapping[str, int], end_s: float, *, max_rows: int = 40) -> str:
    """The table's text (no escape codes): a header line, one row per robot, at most max_rows robots.

    latest: robot -> its latest telemetry (keys of agent.node's sample: t, s, v, vd, gamma, degree,
    drops, deadline_misses); neighbours: robot -> its degree in the topology."""
    ts = [_num(m.get("t")) for m in latest.values()]
    ts = [t for t in ts if not math.isnan(t)]
    gs = [g for g in (_num(m.get("gamma")) for r, m in latest.items() if r in alive) if not math.isnan(g)]
    t = max(ts) if ts else 0.0
    spread = max(gs) - min(gs) if len(gs) > 1 else math.nan
    lines = [f"t = {t:7.2f} / {end_s:g} s   spread {'-' if math.isnan(spread) else format(spread, '.3g')}"
             f"   alive {len(alive & set(order))}/{len(order)}",
             f"{'robot':<8}{'s':>10}{'v':>9}{'vd':>9}{'nbrs':>7}{'drops':>7}{'misses':>8}"]
    for robot in list(order)[:max_rows]:
        m = latest.get(robot, {})
        deg = m.get("degree")
        nbrs = f"{deg if isinstance(deg, int) else '-'}/{neighbours.get(robot, 0)}"
        state = "" if robot in alive else "  down"
        lines.append(f"{robot:<8}{_f(_num(m.get('s')), 10, '.2f')}{_f(_num(m.get('v')), 9, '.3f')}"
                     f"{_f(_num(m.get('vd')), 9, '.3f')}{nbrs:>7}{_count(m.get('drops')):>7}"
                     f"{_count({'m': m.get('deadline_misses')}):>8}{state}")
    if len(order) > max_rows:
        lines.append(f"... and {len(order) - max_rows} more robots")
    return "\n".join(lines)


def frame(text: str) -> str:
    """The text as one terminal frame: drawn from the top-left corner over the previous one."""
    return HOME_CLEAR + text + "\n"
