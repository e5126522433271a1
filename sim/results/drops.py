"""Which messages each directed link dropped, message by message: the fleet's per-link drop record
(drops.json) and the networked simulator's per-message drop events, and the comparison of the two.

A fleet robot's link-fault receiver notes the seq of every message it saw and of every one it dropped
(`agent.linkfaults.LinkRecord`); the chunks travel in its telemetry (`link_record`) and are merged
here into the run directory's drops.json, keyed by directed link:

    {"runs": "...", "links": {"r1->r2": {"seen": RUNS, "seen_count": n,
                                        "dropped": {"loss": RUNS, "burst": RUNS}, "dropped_count": {...},
                                        "unsequenced": k}}}

RUNS are [first, last, step] arithmetic progressions (`agent.seqruns`).  The events keep their
aggregation per link and second.  The networked simulator logs every drop as one event
("r1->r2 seq=12 loss"), from which `dropped_pairs` reads the same (link, seq) pairs.  Message fates are
a function of (seed, link, seq) (`agent.fate`), so on a scenario whose loss faults have no time windows
the two agree exactly on every seq the fleet saw (`compare_drops`).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from agent.seqruns import decode_runs, encode_runs, runs_size, valid_runs
from sim.results.rundata import read_events
from topology.fields import InputError, Problem

DROPS_FILE = "drops.json"
LOST = ("loss", "burst")  # the drop reasons both engines log per message (cut messages are not)
RUNS_DOC = "[first, last, step]: the seqs first, first + step, ..., last"
# seqs one chunk (one telemetry sample's link_record, one link) may hold: a chunk covers one record period,
# so a larger one is forged or broken, and is left out (counted as rejected_chunks) rather than decoded
MAX_CHUNK_SEQS = 1 << 16
_DROP_DETAIL = re.compile(r"^(\S+->\S+) seq=(\d+) (\w+)$")  # the netsim's per-message drop event


def merge_link_records(telemetry: Mapping[str, Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """drops.json's content from every robot's telemetry samples (the chunks of all its processes)."""
    chunks: dict[str, list[Mapping[str, Any]]] = {}
    for robot in sorted(telemetry):
        for sample in telemetry[robot]:
            record = sample.get("link_record")
            if not isinstance(record, dict):
                continue
            for sender, chunk in record.items():
                if isinstance(chunk, dict):
                    chunks.setdefault(f"{sender}->{robot}", []).append(chunk)
    return {"runs": RUNS_DOC, "links": {link: _merge(cs) for link, cs in sorted(chunks.items())}}


def _merge(chunks: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    seen: set[int] = set()
    dropped: dict[str, set[int]] = {}
    unsequenced = rejected = 0
    for c in chunks:
        by = c.get("dropped", {})
        if not (valid_runs(c.get("seen")) and isinstance(by, dict) and all(valid_runs(r) for r in by.values())
                and runs_size(c["seen"]) + sum(runs_size(r) for r in by.values()) <= MAX_CHUNK_SEQS):
            rejected += 1
            continue
        seen.update(decode_runs(c["seen"]))
        for reason, runs in by.items():
            dropped.setdefault(str(reason), set()).update(decode_runs(runs))
        if isinstance(c.get("unsequenced"), int):
            unsequenced += c["unsequenced"]
    out: dict[str, Any] = {"seen": encode_runs(sorted(seen)), "seen_count": len(seen),
                           "dropped": {k: encode_runs(sorted(v)) for k, v in sorted(dropped.items())},
                           "dropped_count": {k: len(v) for k, v in sorted(dropped.items())}}
    if unsequenced:
        out["unsequenced"] = unsequenced
    if rejected:
        out["rejected_chunks"] = rejected
    return out


def write_drops(d: Path, telemetry: Mapping[str, Sequence[Mapping[str, Any]]]) -> dict[str, Any] | None:
    """Write d/drops.json if any robot's telemetry carries a link record; returns what it wrote."""
    record = merge_link_records(telemetry)
    if not record["links"]:
        return None
    _write_compact(d / DROPS_FILE, record)
    return record


def _write_compact(path: Path, record: Mapping[str, Any]) -> None:
    """drops.json with one line per link (indented JSON would give every int of the runs its own line)."""
    lines = [f"  {json.dumps(link)}: {json.dumps(rec, separators=(',', ':'), sort_keys=True)}"
             for link, rec in record["links"].items()]
    text = '{"runs": ' + json.dumps(record["runs"]) + ',\n "links": {\n' + ",\n".join(lines) + "\n}}\n"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _read_drops(path: Path) -> dict[str, Any]:
    try:
        obj = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError([Problem(os.fspath(path), "links", f"not readable JSON: {exc}")]) from None
    links = obj.get("links") if isinstance(obj, dict) else None
    if not isinstance(links, dict):
        raise InputError([Problem(os.fspath(path), "links", "missing or not a table")])
    for link, rec in links.items():
        if not (isinstance(rec, dict) and valid_runs(rec.get("seen"))
                and isinstance(rec.get("dropped", {}), dict)
                and all(valid_runs(r) for r in rec.get("dropped", {}).values())):
            raise InputError([Problem(os.fspath(path), f"links.{link}", "not a record of seen and dropped runs")])
    return links


def dropped_pairs(run_dir: str | os.PathLike[str], reasons: Sequence[str] = LOST) -> dict[str, dict[int, str]]:
    """link -> {seq: reason} of every message lost for one of `reasons`: from drops.json (a fleet run)
    if the directory has one, else from the per-message drop events of events.csv (the networked
    simulator, either engine)."""
    d = Path(run_dir)
    out: dict[str, dict[int, str]] = {}
    if (d / DROPS_FILE).is_file():
        for link, rec in _read_drops(d / DROPS_FILE).items():
            pairs = out.setdefault(link, {})
            for reason, runs in rec.get("dropped", {}).items():
                if reason in reasons:
                    pairs.update((s, reason) for s in decode_runs(runs))
        return out
    for e in read_events(d / "events.csv"):
        m = _DROP_DETAIL.match(e.detail) if e.kind == "drop" else None
        if m is not None and m.group(3) in reasons:
            out.setdefault(m.group(1), {})[int(m.group(2))] = m.group(3)
    return out


def seen_seqs(run_dir: str | os.PathLike[str]) -> dict[str, list[int]]:
    """link -> the seqs a fleet's link-fault receivers saw, from drops.json."""
    path = Path(run_dir) / DROPS_FILE
    if not path.is_file():
        raise InputError([Problem(os.fspath(path), "links",
                                  "no such file (only a fleet run with link faults has one)")])
    return {link: list(decode_runs(rec["seen"])) for link, rec in _read_drops(path).items()}


def compare_drops(fleet_dir: str | os.PathLike[str], sim_dir: str | os.PathLike[str],
                  reasons: Sequence[str] = LOST, only: Callable[[str, int], bool] | None = None) -> dict[str, Any]:
    """Per link, among the seqs the fleet's receiver saw (and `only(link, seq)` keeps, e.g. outside a
    node fault, where the two need not have sent the same seqs): how many it saw, how many it and the
    simulator dropped, and the seqs where they disagree (fleet_only: the fleet dropped it, the simulator
    did not; sim_only: the other way; reason: both dropped it for different reasons).  `equal` is True
    when no link disagrees."""
    seen = seen_seqs(fleet_dir)
    if only is not None:
        seen = {link: [q for q in seqs if only(link, q)] for link, seqs in seen.items()}
    fleet, sim = dropped_pairs(fleet_dir, reasons), dropped_pairs(sim_dir, reasons)
    links: dict[str, Any] = {}
    for link, seqs in sorted(seen.items()):
        kept = set(seqs)
        f = {q: r for q, r in fleet.get(link, {}).items() if q in kept}
        s = sim.get(link, {})
        s_seen = {q: s[q] for q in seqs if q in s}
        links[link] = {
            "seen": len(seqs), "dropped_fleet": len(f), "dropped_sim": len(s_seen),
            "by_reason_fleet": {r: sum(1 for v in f.values() if v == r) for r in reasons},
            "fleet_only": sorted(set(f) - set(s_seen)), "sim_only": sorted(set(s_seen) - set(f)),
            "reason": sorted(q for q in set(f) & set(s_seen) if f[q] != s_seen[q])}
    equal = all(not (v["fleet_only"] or v["sim_only"] or v["reason"]) for v in links.values())
    return {"equal": equal, "links": links,
            "seen": sum(v["seen"] for v in links.values()),
            "dropped": sum(v["dropped_fleet"] for v in links.values())}
