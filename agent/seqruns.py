"""Sets of sequence numbers written compactly, as runs of arithmetic progressions.

A run `[first, last, step]` stands for first, first + step, ..., last (a single seq is
`[seq, seq, 1]`).  The seqs a robot receives from one neighbour go up by the sender's publish
step, so everything a link delivered in a run of 60 s is one run, and a set with gaps costs
three integers per run, at most about two per member (`encode_runs`).  The fleet's per-link drop
record (`agent.linkfaults.LinkRecord`, `drops.json` in the run directory) is written this way.
"""

from __future__ import annotations

from typing import Iterable, Iterator

Run = list[int]  # [first, last, step]


class SeqRuns:
    """A set of ints built in increasing order, held as runs; an int out of order is kept aside and
    merged in when the set is written (`runs`)."""

    def __init__(self) -> None:
        self._runs: list[Run] = []
        self._aside: list[int] = []
        self.count = 0

    def add(self, seq: int) -> None:
        self.count += 1
        runs = self._runs
        if not runs:
            runs.append([seq, seq, 1])
            return
        last = runs[-1]
        if seq <= last[1]:
            self._aside.append(seq)
            return
        if last[0] == last[1]:  # a single seq: the second one sets the step
            last[1], last[2] = seq, seq - last[0]
        elif seq - last[1] == last[2]:
            last[1] = seq
        else:
            runs.append([seq, seq, 1])

    def runs(self) -> list[Run]:
        if not self._aside:
            return [list(r) for r in self._runs]
        return encode_runs(sorted(set(decode_runs(self._runs)) | set(self._aside)))

    def __bool__(self) -> bool:
        return self.count > 0


def encode_runs(seqs: Iterable[int]) -> list[Run]:
    """The runs of an increasing sequence of distinct ints."""
    out = SeqRuns()
    for s in seqs:
        out.add(s)
    return out.runs()


def decode_runs(runs: Iterable[Run]) -> Iterator[int]:
    """Every seq of the runs, in their order."""
    for first, last, step in runs:
        yield from range(first, last + 1, step)


def runs_size(runs: Iterable[Run]) -> int:
    """How many seqs the runs hold."""
    return sum((last - first) // step + 1 for first, last, step in runs)


def valid_runs(obj: object) -> bool:
    """Whether obj is a list of [first, last, step] ints with first <= last and step >= 1."""
    return isinstance(obj, list) and all(
        isinstance(r, list) and len(r) == 3 and all(isinstance(x, int) and not isinstance(x, bool) for x in r)
        and r[0] <= r[1] and r[2] >= 1 for r in obj)
