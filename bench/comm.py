"""Event-triggered sending against periodic 100 Hz on the paper scenario: fault-free, 30 % loss, 50 +- 10 ms.

    python bench/comm.py [--out DIR] [--figure docs/figures/comm-compare.png] [--duration T]

Runs `pathsync netsim` on each pair of scenarios/comm/ (periodic: scenarios/paper.toml,
scenarios/comm/loss30.toml, scenarios/comm/delay.toml and delay-compensated.toml, which predicts as
every receiver does in event mode; event: the event*.toml beside them), prints a
markdown table (messages sent, their reduction, final spread and its ratio, settling time to 1e-2 and
its change) and one JSON line, and draws the three comparisons as bars.  It asserts nothing; the
claims are checked in tests/test_comm.py.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sim.runs import run_netsim  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

PAIRS = (("fault-free", "scenarios/paper.toml", "scenarios/comm/event.toml"),
         ("30 % loss", "scenarios/comm/loss30.toml", "scenarios/comm/event-loss30.toml"),
         ("50 ± 10 ms delay", "scenarios/comm/delay.toml", "scenarios/comm/event-delay.toml"),
         ("50 ± 10 ms, compensated", "scenarios/comm/delay-compensated.toml", "scenarios/comm/event-delay.toml"))


def measure(out: Path, duration_s: float | None) -> list[dict]:
    rows = []
    for label, periodic, event in PAIRS:
        got = {}
        for mode, path in (("periodic", periodic), ("event", event)):
            _, m = run_netsim(load_scenario(REPO / path), out / Path(path).stem, duration_s=duration_s)
            got[mode] = {"scenario": path, "messages": m["comm"]["messages_sent_total"],
                         "messages_per_robot_per_s": m["comm"]["messages_per_robot_per_s"],
                         "final_spread": m["final_spread"], "settling_1e-2_s": m["settling_time_s"]["0.01"],
                         "send_intervals": m["comm"]["send_intervals"]}
        p, e = got["periodic"], got["event"]
        rows.append({"case": label, **{f"{k}_{mode}": got[mode][k] for mode in got for k in
                                       ("messages", "final_spread", "settling_1e-2_s")},
                     "reduction": 1 - e["messages"] / p["messages"],
                     "spread_ratio": e["final_spread"] / p["final_spread"],
                     "settling_change": e["settling_1e-2_s"] / p["settling_1e-2_s"] - 1,
                     "event_send_intervals": e["send_intervals"]})
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| case | messages periodic | messages event | fewer | final spread periodic | event | ratio | "
             "settling 1e-2 periodic (s) | event (s) | change |", "|" + " --- |" * 10]
    for r in rows:
        lines.append(f"| {r['case']} | {r['messages_periodic']} | {r['messages_event']} | {100 * r['reduction']:.1f} % | "
                     f"{r['final_spread_periodic']:.3g} | {r['final_spread_event']:.3g} | {r['spread_ratio']:.2f} | "
                     f"{r['settling_1e-2_s_periodic']:g} | {r['settling_1e-2_s_event']:g} | "
                     f"{100 * r['settling_change']:+.1f} % |")
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    x = np.arange(len(rows))
    for ax, key, title, log in ((axes[0], "messages", "s messages sent (4 robots)", True),
                                (axes[1], "final_spread", "final spread max γ − min γ", True),
                                (axes[2], "settling_1e-2_s", "settling time to 1e-2 (s)", False)):
        for k, (mode, colour) in enumerate((("periodic", "tab:gray"), ("event", "tab:blue"))):
            vals = [r[f"{key}_{mode}"] for r in rows]
            bars = ax.bar(x + (k - 0.5) * 0.38, vals, 0.38, label=mode if key == "messages" else None, color=colour)
            ax.bar_label(bars, labels=[f"{v:.3g}" for v in vals], fontsize=7)
        ax.set_xticks(x, [r["case"].replace(", ", ",\n").replace(" delay", "\ndelay") for r in rows], fontsize=8)
        ax.set_title(title)
        if log:
            ax.set_yscale("log")
            ax.set_ylim(bottom=min(r[f"{key}_{m}"] for r in rows for m in ("periodic", "event")) / 5)
    axes[0].legend()
    fig.suptitle("paper scenario: event-triggered sending (threshold 0.05 m, 0.02–0.25 s) vs periodic 100 Hz")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", help="where the six run directories go (default: a temporary directory)")
    ap.add_argument("--figure", help="the bar chart to write (e.g. docs/figures/comm-compare.png)")
    ap.add_argument("--duration", type=float, help="simulated seconds (default: the scenarios' 60)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = measure(Path(args.out or tmp), args.duration)
    print(table(rows))
    if args.figure:
        figure(rows, Path(args.figure))
        print(f"wrote {args.figure}")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
