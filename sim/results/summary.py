"""The one line every kind of run prints when its run directory is written."""

from __future__ import annotations

import os
from typing import Any


def summary_line(d: str | os.PathLike[str], metrics: dict[str, Any]) -> str:
    """'wrote DIR: final spread X, speeds r1=..., r2=...' (spread 'n/a' when there is none)."""
    sp = metrics.get("final_spread")
    speeds = metrics.get("final_speed_mps") or {}
    return (f"wrote {os.fspath(d)}: final spread {'n/a' if sp is None else format(sp, '.3g')}, speeds "
            + ", ".join(f"{r}={v:.4f}" for r, v in speeds.items() if v is not None))
