"""Parameter sweeps: a grid of simulator runs, in parallel over the cores.

    pathsync sweep scenarios/faults/delay.toml --param faults.delay[0].delay_s=0:0.2:0.05 \\
        --param faults.loss[0].p=0:0.8:0.2 --out runs/sweep [--workers N] [--duration T] [--seed N]

Each `--param NAME=START:STOP:STEP` names a field of the scenario file by a dotted path
(`speed.vb_hat`, `gains.k1`, `robots.r1.lambda`, `faults.delay[0].delay_s`) and gives the
values START, START + STEP, ... up to STOP inclusive, computed in decimal so that 0:0.3:0.1
is exactly 0, 0.1, 0.2, 0.3.  The grid is the Cartesian product of the params, the first
param varying slowest.  A param naming a fault entry one past the last (`faults.loss[0].p`
on a scenario without loss) creates it; an index further on is an error.

Every grid point is validated before anything runs, as a scenario file is.  The whole grid
runs on one simulator: the networked one (`sim.engine.netsim`) when the scenario has a [faults]
table or a param is under `faults.`, else the ideal one (`sim.engine.ideal`).  Every point uses the
same root seed (common random numbers), so points differ only by their parameters.  Only the
metrics of each run are kept; DIR gets sweep.csv, sweep.json and figures.
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import math
import multiprocessing
import os
import re
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from itertools import product
from pathlib import Path
from typing import Any, Sequence

from topology.fields import Errors, InputError, Problem, read_toml

MAX_POINTS = 10_000
MAX_ANNOTATED = 15  # heatmap cells carry their value up to this many rows and columns
BOOLEAN_KEYS = ("allow_disconnected", "detect_failures", "compensate_delay", "liveliness")
CSV_METRICS = ("final_spread", "settling_time_1e-2_s", "settling_time_1e-3_s", "final_speed_error_max_mps",
               "vd_out_of_range_count")

_SEGMENT = re.compile(r"([A-Za-z0-9_-]+)((?:\[\d+\])*)")
_INDEX = re.compile(r"\[(\d+)\]")


def _fail(message: str, where: str = "--param") -> InputError:
    return InputError([Problem(where, "", message)])


# -- the grid ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    name: str  # the dotted path as given
    path: tuple[str | int, ...]  # keys (str) and array indices (int)
    values: tuple[float, ...]
    spec: str  # START:STOP:STEP as given


def parse_path(name: str) -> tuple[str | int, ...]:
    """'faults.delay[0].delay_s' -> ('faults', 'delay', 0, 'delay_s').  ValueError if malformed."""
    out: list[str | int] = []
    for seg in name.split("."):
        m = _SEGMENT.fullmatch(seg)
        if not m:
            raise ValueError(f"{name!r} is not a dotted path like speed.vb_hat or faults.delay[0].delay_s")
        out.append(m.group(1))
        out += [int(i) for i in _INDEX.findall(m.group(2))]
    return tuple(out)


def _decimal(text: str, what: str, spec: str) -> Decimal:
    try:
        d = Decimal(text.strip())
    except InvalidOperation:
        d = Decimal("NaN")
    if not d.is_finite():
        raise _fail(f"{spec!r}: {what} must be a finite number, got {text.strip()!r}")
    return d


def expand(start: str, stop: str, step: str, spec: str = "") -> tuple[float, ...]:
    """START, START + STEP, ... <= STOP (inclusive), in decimal arithmetic: no float drift."""
    spec = spec or f"{start}:{stop}:{step}"
    a, b, h = (_decimal(x, w, spec) for x, w in ((start, "START"), (stop, "STOP"), (step, "STEP")))
    if not h > 0:
        raise _fail(f"{spec!r}: STEP must be positive, got {step.strip()}")
    if b < a:
        raise _fail(f"{spec!r}: STOP must not be below START")
    n = int((b - a) / h) + 1
    if n > MAX_POINTS:
        raise _fail(f"{spec!r}: {n} values, more than the {MAX_POINTS} allowed")
    return tuple(float(a + i * h) for i in range(n))


def parse_param(text: str) -> Param:
    """'NAME=START:STOP:STEP' -> Param.  InputError (one line, '--param: ...') if malformed."""
    name, sep, spec = text.partition("=")
    name, spec = name.strip(), spec.strip()
    if not sep or not name:
        raise _fail(f"{text!r}: expected NAME=START:STOP:STEP")
    try:
        path = parse_path(name)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    parts = spec.split(":")
    if len(parts) != 3:
        raise _fail(f"{text!r}: expected NAME=START:STOP:STEP")
    return Param(name, path, expand(*parts, spec=text), spec)


def grid_points(params: Sequence[Param]) -> list[tuple[float, ...]]:
    """The Cartesian product, the first param varying slowest."""
    total = math.prod(len(p.values) for p in params)
    if total > MAX_POINTS:
        raise _fail(f"the grid has {total} points, more than the {MAX_POINTS} allowed")
    return list(product(*(p.values for p in params)))


def value_text(x: Any) -> str:
    return repr(x) if isinstance(x, float) else str(x).lower() if isinstance(x, bool) else str(x)


# -- applying a grid point to the scenario dict ------------------------------------------------
def _show(path: Sequence[str | int]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def set_path(data: dict[str, Any], param: Param, value: float) -> None:
    """Set one field of a scenario dict, creating missing tables, and a fault entry one past the last."""
    path = param.path
    node: Any = data
    for k, key in enumerate(path):
        last = k == len(path) - 1
        here = _show(path[:k + 1])
        nxt = None if last else path[k + 1]
        if isinstance(key, int):
            if not isinstance(node, list):
                raise _fail(f"{param.name}: {_show(path[:k])} is not an array of tables")
            if key > len(node):
                raise _fail(f"{param.name}: {_show(path[:k])} has {len(node)} "
                            f"entr{'y' if len(node) == 1 else 'ies'}, so there is no {here} to set "
                            f"(the next one, [{len(node)}], would be created)")
            if key == len(node):
                node.append({})
        else:
            if not isinstance(node, dict):
                raise _fail(f"{param.name}: {_show(path[:k])} is not a table")
            if key not in node and not last:
                node[key] = [] if isinstance(nxt, int) else {}
            elif not last and isinstance(nxt, int) and isinstance(node[key], dict):
                node[key] = [node[key]]  # a single [faults.X] table is an array of one
        if last:
            node[key] = _typed(node.get(key) if isinstance(node, dict) else node[key], key, value, param)
        else:
            node = node[key]


def _typed(old: Any, key: str | int, value: float, param: Param) -> Any:
    """A value of the field's type: integers stay integers, booleans take 0 and 1."""
    if isinstance(old, bool) or (old is None and key in BOOLEAN_KEYS):
        if value not in (0.0, 1.0):
            raise _fail(f"{param.name}: a boolean takes the values 0 (false) and 1 (true), got {value_text(value)}")
        return value == 1.0
    if isinstance(old, int):
        if value != int(value):
            raise _fail(f"{param.name}: an integer field, got {value_text(value)}")
        return int(value)
    return value


def point_data(base: dict[str, Any], params: Sequence[Param], point: Sequence[float]) -> dict[str, Any]:
    data = copy.deepcopy(base)
    for p, v in zip(params, point):
        set_path(data, p, v)
    return data


def point_text(params: Sequence[Param], point: Sequence[Any]) -> str:
    return ", ".join(f"{p.name}={value_text(v)}" for p, v in zip(params, point))


def validate(data: dict[str, Any], name: str) -> None:
    """Raise InputError if the scenario dict (with its faults: parse_scenario checks them) is not valid."""
    from sim.scenario import parse_scenario

    errors = Errors(name)
    parse_scenario(data, name, Path(name).parent, errors)
    errors.raise_if_any()


# -- one grid point (runs in a worker process) -------------------------------------------------
def run_point(data: dict[str, Any], name: str, netsim: bool) -> dict[str, Any]:
    """Simulate one scenario dict and return its metrics (no time series is kept)."""
    from sim.results.metrics import scenario_metrics
    from sim.scenario import parse_scenario

    errors = Errors(name)
    sc = parse_scenario(data, name, Path(name).parent, errors)
    errors.raise_if_any()
    assert sc is not None
    if netsim:
        from sim.engine.netsim import simulate_network

        res = simulate_network(sc)
        ts, out_of_range = res.timeseries, res.vd_out_of_range
    else:
        from sim.engine.ideal import simulate

        res = simulate(sc)
        ts, out_of_range = res.timeseries, res.vd_out_of_range
    m = scenario_metrics(sc, ts, out_of_range)
    settle = {k: None if v is None else round(v, 6) for k, v in m["settling_time_s"].items()}  # record times
    return {"final_spread": m["final_spread"], "settling_time_1e-2_s": settle["0.01"],
            "settling_time_1e-3_s": settle["0.001"],
            "final_speed_error_max_mps": m["final_speed_error_max_mps"],
            "vd_out_of_range_count": m["vd_out_of_range_count"]}


def _run_indexed(args: tuple[int, dict[str, Any], str, bool]) -> tuple[int, dict[str, Any]]:
    i, data, name, netsim = args
    return i, run_point(data, name, netsim)


# -- progress on stderr --------------------------------------------------------------------------
class Progress:
    """A live line on a terminal; otherwise plain lines (every point, or every 2% of a large grid)."""

    def __init__(self, total: int, stream: Any = None) -> None:
        self.total = total
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self.done = 0
        self.every = 1 if total <= 50 else max(1, total // 50)

    def step(self, label: str) -> None:
        self.done += 1
        el = time.monotonic() - self.t0
        eta = el / self.done * (self.total - self.done)
        if self.tty:
            bar = "#" * int(30 * self.done / self.total)
            self.stream.write(f"\rsweep [{bar:<30}] {self.done}/{self.total} points, {el:.0f} s, eta {eta:.0f} s ")
        elif self.done % self.every == 0 or self.done == self.total:
            self.stream.write(f"sweep: {self.done}/{self.total} points done ({el:.0f} s, eta {eta:.0f} s): {label}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


# -- the sweep -----------------------------------------------------------------------------------
@dataclass
class SweepResult:
    out: Path
    params: list[Param]
    points: list[tuple[Any, ...]]
    rows: list[dict[str, Any]]
    simulator: str
    figures: list[Path]


def prepare(scenario: str, param_texts: Sequence[str], *, seed: int | None = None,
            duration_s: float | None = None) -> tuple[list[Param], list[tuple[float, ...]], list[dict[str, Any]], bool]:
    """Parse the params, build and validate every grid point's scenario dict.  InputError if any is wrong."""
    from sim.scenario import load_scenario

    if not param_texts:
        raise _fail("give at least one --param NAME=START:STOP:STEP")
    params = [parse_param(t) for t in param_texts]
    names = [p.name for p in params]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise _fail(f"{dup} is given twice")
    if duration_s is not None and not (duration_s > 0 and math.isfinite(duration_s)):
        raise _fail(f"must be a positive number, got {duration_s:g}", "--duration")
    if seed is not None and seed < 0:
        raise _fail(f"must be a non-negative integer, got {seed}", "--seed")
    sc = load_scenario(scenario)  # the file itself, with the usual one-line-per-problem errors
    base = read_toml(scenario)
    base["topology"] = sc.to_dict()["topology"]  # embedded: the points do not depend on the file's folder
    if seed is not None:
        base["seed"] = seed
    if duration_s is not None:
        base["duration_s"] = duration_s
    netsim = sc.faults is not None or any(p.path[0] == "faults" for p in params)
    points = grid_points(params)
    datas = []
    for pt in points:
        data = point_data(base, params, pt)
        try:
            validate(data, scenario)
        except InputError as exc:
            raise _fail(f"{point_text(params, pt)} makes the scenario invalid: {exc.problems[0]}") from None
        datas.append(data)
    return params, points, datas, netsim


def _one_kernel_thread() -> None:
    """In a sweep's worker process: the workers already fill the cores, so the compiled
    fleet kernel (sim/engine/kernel.py) must not start threads of its own."""
    os.environ["PATHSYNC_JIT_THREADS"] = "1"


def run_sweep(scenario: str, param_texts: Sequence[str], out: str | os.PathLike[str], *, workers: int | None = None,
              seed: int | None = None, duration_s: float | None = None, progress: bool = True,
              command: Sequence[str] | None = None) -> SweepResult:
    from sim.results import rundir

    t0 = time.time()
    params, points, datas, netsim = prepare(scenario, param_texts, seed=seed, duration_s=duration_s)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise _fail(f"must be a positive integer, got {workers}", "--workers")
    d = rundir.begin(out)
    bar = Progress(len(points)) if progress else None
    results: list[dict[str, Any] | None] = [None] * len(points)
    jobs = [(i, data, scenario, netsim) for i, data in enumerate(datas)]
    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            i, m = _run_indexed(job)
            results[i] = m
            if bar:
                bar.step(point_text(params, points[i]))
    else:
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                                   initializer=_one_kernel_thread)
        try:
            pending = {pool.submit(_run_indexed, job) for job in jobs}
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    i, m = f.result()
                    results[i] = m
                    if bar:
                        bar.step(point_text(params, points[i]))
        except BaseException:  # Ctrl-C or a failed point: run no more points (DIR keeps INCOMPLETE)
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    if bar:
        bar.close()
    seeds = sorted({int(data.get("seed", 0)) for data in datas})
    typed = [tuple(_lookup(data, p.path) for p in params) for data in datas]
    rows = [dict(zip([p.name for p in params], pt)) | (m or {}) for pt, m in zip(typed, results)]
    (d / "sweep.csv").write_text(sweep_csv(params, rows))
    figures = write_figures(d, params, rows)
    rundir.write_json(d / "sweep.json", {
        "scenario": scenario,
        "simulator": "netsim" if netsim else "sim",
        "seed": seeds[0] if len(seeds) == 1 else seeds,
        "duration_s": float(datas[0].get("duration_s")),
        "grid": [{"name": p.name, "spec": p.spec, "values": sorted({_lookup(data, p.path) for data in datas}, key=float)}
                 for p in params],
        "points": len(points),
        "order": "row-major: the first param varies slowest",
        "columns": [p.name for p in params] + list(CSV_METRICS),
        "workers": workers,
        "versions": rundir.versions(),
        "command": list(command) if command is not None else [os.path.basename(sys.argv[0])] + sys.argv[1:],
        "wall_time_s": time.time() - t0,
        "figures": [f.name for f in figures],
    })
    rundir.finish(d)
    return SweepResult(d, params, typed, rows, "netsim" if netsim else "sim", figures)


def _lookup(data: Any, path: Sequence[str | int]) -> Any:
    for k in path:
        data = data[k]
    return data


def _cell(x: Any) -> str:
    if x is None:
        return ""
    return value_text(x)


def sweep_csv(params: Sequence[Param], rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = [p.name for p in params] + list(CSV_METRICS)
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])
    return buf.getvalue()


# -- figures -------------------------------------------------------------------------------------
def write_figures(d: Path, params: Sequence[Param], rows: Sequence[dict[str, Any]]) -> list[Path]:
    """Two params: heatmaps of settling time to 1e-2 and of final spread (log colour); one: line plots.
    A param with a single value is a constant, not an axis."""
    consts = [p for p in params if len(p.values) == 1]
    params = [p for p in params if len(p.values) > 1] or list(params[:1])
    note = ", ".join(f"{p.name}={value_text(rows[0][p.name])}" for p in consts if p not in params) if rows else ""
    note = f"\n({note})" if note else ""
    if len(params) not in (1, 2):
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    def arr(key: str) -> np.ndarray:
        return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows])

    out: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        p = d / name
        fig.savefig(p, dpi=100, metadata={"Software": None})
        plt.close(fig)
        out.append(p)

    if len(params) == 1:
        x = np.array([float(r[params[0].name]) for r in rows])
        fig, ax = plt.subplots(figsize=(6.5, 4))
        for key, label in (("settling_time_1e-2_s", "to 1e-2"), ("settling_time_1e-3_s", "to 1e-3")):
            y = arr(key)
            line, = ax.plot(x, y, "o-", label=label)
            never = np.isnan(y)
            if never.any():
                ax.plot(x[never], np.zeros(never.sum()), "x", color=line.get_color())
        ax.set_xlabel(params[0].name)
        ax.set_ylabel("settling time of the spread (s)")
        ax.set_title("settling time (x on the axis: never settled by the horizon)" + note, fontsize=9)
        ax.legend(fontsize=8)
        save(fig, "sweep_settling_time.png")
        fig, ax = plt.subplots(figsize=(6.5, 4))
        y = arr("final_spread")
        ax.semilogy(x, np.maximum(y, 1e-16), "o-")
        ax.axhline(1e-2, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel(params[0].name)
        ax.set_ylabel("final spread max gamma - min gamma")
        ax.set_title("final coordination spread (dotted: 1e-2)" + note, fontsize=9)
        save(fig, "sweep_final_spread.png")
        return out

    p0, p1 = params
    n0, n1 = len(p0.values), len(p1.values)
    xs = [value_text(v) for v in sorted({r[p1.name] for r in rows}, key=float)]
    ys = [value_text(v) for v in sorted({r[p0.name] for r in rows}, key=float)]
    annotate = n0 <= MAX_ANNOTATED and n1 <= MAX_ANNOTATED

    def heat(key: str, name: str, title: str, log: bool, fmt: str) -> None:
        z = arr(key).reshape(n0, n1)
        fig, ax = plt.subplots(figsize=(1.2 + 0.9 * max(n1, 4), 1.0 + 0.7 * max(n0, 4)))
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
        masked = np.ma.masked_invalid(np.maximum(z, 1e-16) if log else z)
        norm = None
        if log and masked.count():
            norm = LogNorm(vmin=float(masked.min()), vmax=max(float(masked.max()), float(masked.min()) * 10))
        im = ax.imshow(masked, origin="lower", aspect="auto", cmap=cmap, norm=norm)
        fig.colorbar(im, ax=ax, label=title)
        ax.set_xticks(range(n1), xs, rotation=45 if n1 > 6 else 0, fontsize=8)
        ax.set_yticks(range(n0), ys, fontsize=8)
        ax.set_xlabel(p1.name)
        ax.set_ylabel(p0.name)
        ax.set_title(title + ("  (grey: never settled)" if not log else "") + note, fontsize=9)
        if annotate:
            for i in range(n0):
                for j in range(n1):
                    v = z[i, j]
                    ax.text(j, i, "never" if np.isnan(v) else format(v, fmt), ha="center", va="center",
                            fontsize=7, color="w" if not np.isnan(v) else "k")
        save(fig, name)

    heat("settling_time_1e-2_s", "heatmap_settling_time_1e-2.png", "settling time to spread < 1e-2 (s)", False, ".1f")
    heat("final_spread", "heatmap_final_spread.png", "final spread (log scale)", True, ".1e")
    return out


# -- the command ---------------------------------------------------------------------------------
def add_subcommand(sub: Any) -> None:
    s = sub.add_parser("sweep", help="run a grid of simulations over scenario parameters, in parallel")
    s.add_argument("scenario")
    s.add_argument("--param", action="append", default=[], metavar="NAME=START:STOP:STEP",
                   help="a dotted path into the scenario (speed.vb_hat, faults.delay[0].delay_s) and its values, "
                        "STOP included (repeatable: the grid is the product)")
    s.add_argument("--out", required=True, help="directory for sweep.csv, sweep.json and the figures")
    s.add_argument("--workers", help="worker processes (default: the number of cores)")
    s.add_argument("--duration", help="simulated seconds of every run (default: the scenario's)")
    s.add_argument("--seed", help="root seed of every run (default: the scenario's)")
    s.set_defaults(func=cmd_sweep)


def _int_option(text: str | None, opt: str, minimum: int) -> int | None:
    if text is None:
        return None
    try:
        x = int(text)
    except ValueError:
        raise _fail(f"expected an integer, got {text!r}", opt) from None
    if x < minimum:
        raise _fail(f"must be at least {minimum}, got {x}", opt)
    return x


def cmd_sweep(args: argparse.Namespace) -> int:
    workers = _int_option(args.workers, "--workers", 1)
    seed = _int_option(args.seed, "--seed", 0)
    duration = None
    if args.duration is not None:
        try:
            duration = float(args.duration)
        except ValueError:
            raise _fail(f"expected a number, got {args.duration!r}", "--duration") from None
        if not (duration > 0 and math.isfinite(duration)):
            raise _fail(f"must be a positive number, got {args.duration}", "--duration")
    res = run_sweep(args.scenario, args.param, args.out, workers=workers, seed=seed, duration_s=duration)
    settled = sum(r.get("settling_time_1e-2_s") is not None for r in res.rows)
    print(f"wrote {res.out}: {len(res.rows)} points on {res.simulator}, {settled} settled to 1e-2; "
          + ", ".join(["sweep.csv", "sweep.json"] + [f.name for f in res.figures]))
    return 0
