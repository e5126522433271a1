"""A run directory read back for the figures: scenario, time series, events, metrics and meta.

Also the quantities the paper plots that are not columns of timeseries.csv: the
normalised pairwise errors along the topology's edges (Figs. 5 and 6).
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.results.timeseries import Timeseries
from sim.scenario import Scenario, load_scenario
from topology.fields import InputError, Problem


@dataclass(frozen=True)
class Event:
    t: float
    kind: str
    robot: str
    detail: str


@dataclass
class Run:
    dir: Path
    sc: Scenario
    ts: Timeseries
    events: list[Event] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def is_fleet(self) -> bool:
        return self.meta.get("kind") == "fleet"

    @property
    def lam(self) -> dict[str, float]:
        return {r.id: r.lam for r in self.sc.robots}

    def edges(self) -> list[tuple[str, str]]:
        """The topology's edges between robots that have samples, in the topology's order."""
        have = set(self.ts.robots)
        return [(a, b) for a, b in self.sc.topology.edges if a in have and b in have]


def read_events(path: Path) -> list[Event]:
    if not path.is_file():
        return []
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            try:
                out.append(Event(float(row["t"]), row["kind"], row.get("robot") or "", row.get("detail") or ""))
            except (KeyError, TypeError, ValueError):
                raise InputError([Problem(os.fspath(path), "t", f"not a number: {row.get('t')!r}")]) from None
    return out


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        obj = json.loads(path.read_text())
    except ValueError as exc:
        raise InputError([Problem(os.fspath(path), "", f"not JSON: {exc}")]) from None
    return obj if isinstance(obj, dict) else {}


def load_run(run_dir: str | os.PathLike[str]) -> Run:
    d = Path(run_dir)
    for name in ("scenario.toml", "timeseries.csv"):
        if not (d / name).is_file():
            raise InputError([Problem(os.fspath(d / name), "", "missing: not a pathsync run directory")])
    sc = load_scenario(d / "scenario.toml")
    ts = Timeseries.read_csv(d / "timeseries.csv")
    if ts.t.size == 0:
        raise InputError([Problem(os.fspath(d / "timeseries.csv"), "", "no samples")])
    return Run(d, sc, ts, read_events(d / "events.csv"), _read_json(d / "metrics.json"), _read_json(d / "meta.json"))


def pairwise(ts: Timeseries, edges: list[tuple[str, str]], values: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    """values[:, i] - values[:, j] along each edge (i, j): the paper's s_ij and v_ij of Figs. 5 and 6."""
    idx = {r: i for i, r in enumerate(ts.robots)}
    return {(a, b): values[:, idx[a]] - values[:, idx[b]] for a, b in edges}


def normalised_speed(run: Run) -> np.ndarray:
    """v_hat_i = v_i / lambda_i (rad/s on the paper's circles, where lambda_i is the radius)."""
    lam = np.array([run.lam.get(r, np.nan) for r in run.ts.robots])
    return run.ts["v"] / lam
