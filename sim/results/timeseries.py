"""A run's time series: one row per robot per record step (long format in CSV, a grid in memory)."""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass

import numpy as np

from agent.record import RECORD_COLUMNS as COLUMNS
HEADER = ("t", "robot") + COLUMNS


def fmt(x: float) -> str:
    return "" if math.isnan(x) else f"{x:.12g}"


@dataclass
class Timeseries:
    """t has shape (K,); each column has shape (K, N), NaN where a robot has no sample."""

    t: np.ndarray
    robots: tuple[str, ...]
    data: dict[str, np.ndarray]

    def __getitem__(self, column: str) -> np.ndarray:
        return self.data[column]

    def until(self, t_s: float) -> "Timeseries":
        """The records at or before t_s."""
        k = int(np.searchsorted(self.t, t_s + 1e-9, side="right"))
        return Timeseries(self.t[:k], self.robots, {c: v[:k] for c, v in self.data.items()})

    def to_csv_text(self) -> str:
        buf = io.StringIO()
        buf.write(",".join(HEADER) + "\n")
        cols = [self.data[c] for c in COLUMNS]
        for k, tk in enumerate(self.t):
            ts = fmt(float(tk))
            for i, robot in enumerate(self.robots):
                vals = [float(c[k, i]) for c in cols]
                if all(math.isnan(v) for v in vals):
                    continue
                buf.write(ts + "," + robot + "," + ",".join(fmt(v) for v in vals) + "\n")
        return buf.getvalue()

    def write_csv(self, path: str | os.PathLike[str]) -> None:
        with open(path, "w", newline="") as fh:
            fh.write(self.to_csv_text())

    @classmethod
    def read_csv(cls, path: str | os.PathLike[str]) -> "Timeseries":
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        times = sorted({float(r["t"]) for r in rows})
        robots: list[str] = []
        for r in rows:
            if r["robot"] not in robots:
                robots.append(r["robot"])
        ti = {t: k for k, t in enumerate(times)}
        ri = {r: i for i, r in enumerate(robots)}
        data = {c: np.full((len(times), len(robots)), np.nan) for c in COLUMNS}
        for r in rows:
            k, i = ti[float(r["t"])], ri[r["robot"]]
            for c in COLUMNS:
                if r.get(c) not in (None, ""):
                    data[c][k, i] = float(r[c])
        return cls(np.array(times), tuple(robots), data)
