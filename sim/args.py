"""Argument types of the `pathsync` command line, shared by every subcommand's parser.

Each raises argparse.ArgumentTypeError with the message argparse prints (exit 2)."""

from __future__ import annotations

import argparse
import math


def positive(text: str) -> float:
    """A finite number > 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not x > 0 or not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return x


def robot_seconds(text: str) -> tuple[str, float]:
    """ROBOT=SECONDS, the seconds positive (`--late r3=15`, `--crash r2=20`)."""
    robot, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected ROBOT=SECONDS, got {text!r}")
    return robot, positive(value)


def robot_at(text: str) -> tuple[str, float]:
    """ROBOT=SECONDS, the seconds at least 0 (`compose-faults --crash r2=0`)."""
    robot, sep, value = text.partition("=")
    try:
        at = float(value)
    except ValueError:
        at = -1.0
    if not sep or not at >= 0:
        raise argparse.ArgumentTypeError(f"expected ROBOT=SECONDS, got {text!r}")
    return robot, at
