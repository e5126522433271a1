"""The fault model: what the network and the robots do wrong, when, and to which links.

Pure data and pure functions: no I/O and no clock.  The simulated network
(`sim.engine.network`) and, later, each robot's receive path in the fleet ask the same
questions of the same `FaultSchedule`, per directed link (sender -> receiver),
so one message can reach one neighbour and not another.

Every fault holds for a window of time [start_s, end_s) (end_s defaults to
forever) and, for link faults, to a link selector: one directed link
"r1->r2", both directions "r1<->r2", a list of those, or "all".

Randomness: every draw about a message is a pure function of (root seed, directed
link, the message's seq, fault kind) (`agent.fate`), so a message's fate depends on
neither the order in which links, robots or messages are handled nor on restarts.

The `[faults]` table of a scenario file
---------------------------------------

Every sub-table is optional; each fault kind is an array of tables.

    [faults.agent]                  # failure handling in every robot (agent.node.NodeOptions)
    detect_failures = true          # staleness timeout and liveliness decide who is alive
    stale_timeout_s = 0.5           # a neighbour silent this long leaves the Laplacian row
    compensate_delay = false        # predict s_j forward from its timestamp
    liveliness = true               # crashes and restarts are announced at once (Zenoh liveliness);
                                    # false: only the staleness timeout finds a dead neighbour

    [[faults.delay]]                # netem's delay TIME JITTER distribution ...
    start_s = 0.0                   # window [start_s, end_s); defaults 0 and forever
    end_s = 30.0
    links = "all"                   # or link = "r1->r2", or links = ["r1->r2", "r2<->r3"]
    delay_s = 0.05                  # constant part
    jitter_s = 0.01                 # spread of the random part (0: none)
    distribution = "uniform"        # uniform: +U(-jitter, jitter); normal: +N(0, jitter^2);
                                    # exponential: +Exp(mean jitter).  The total is clipped at 0.

    [[faults.loss]]                 # Bernoulli loss: each message lost with probability p
    p = 0.3

    [[faults.gilbert_elliott]]      # netem's loss gemodel p r 1-h 1-k
    p = 0.05                        # P(good -> bad) per message
    r = 0.2                         # P(bad -> good) per message (default 1 - p)
    1-h = 1.0                       # loss probability in the bad state (default 1)
    1-k = 0.0                       # loss probability in the good state (default 0)

    [[faults.duplicate]]            # each message delivered twice with probability p
    p = 0.1                         # (the copy draws its own delay; the receiver drops it as a replay)

    [[faults.reorder]]              # with probability p a message is held back hold_s more, so
    p = 0.1                         # those sent after it overtake it (netem instead sends the
    hold_s = 0.05                   # chosen ones early; holding back needs no delay to reorder)

    [[faults.cut]]                  # the links carry nothing during the window
    links = ["r1<->r2"]

    [[faults.partition]]            # a cut of every link between groups (Jepsen's grudge)
    shape = "halves"                # halves: robots in topology order split at N // 2
    start_s = 10.0                  # isolate: robot = "r2" hears and is heard by no one
    end_s = 30.0                    # bridge: halves, with bridge = "r3" (default: the first of
                                    #   the second half) linked to both sides
                                    # groups: groups = [["r1", "r2"], ["r3", "r4"]]; a robot in
                                    #   no group is isolated

    [[faults.switching]]            # switching topology: edges on and off over time; during the
    start_s = 0.0                   # window, each listed edge is cut whenever it is off
    period_s = 4.0                  # periodic: an edge is on when (t - phase_s) mod period_s < on_s
    on_s = 1.0
    edges = [{ link = "r1<->r2", phase_s = 0.0 }, { link = "r2<->r3", phase_s = 1.0 }]
    # or listed intervals, per edge:  edges = [{ link = "r1<->r2", on = [[0.0, 5.0], [10.0, 15.0]] }]

    [[faults.crash]]                # crash-stop at at_s
    robot = "r2"
    at_s = 20.0

    [[faults.restart]]              # restart a crashed robot at at_s
    robot = "r2"
    at_s = 30.0
    state = "fresh"                 # fresh: from its initial state; resume: from the crashed state

    [[faults.pause]]                # the robot stops for the window, then resumes its state
    robot = "r3"
    start_s = 20.0
    end_s = 25.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence, Union

from agent.fate import (DELAY, DUPLICATE, GE_LOSS, LOSS, REORDER, GilbertElliottChain, delay_draw, draw, ge_lost,
                        name_key, seed_key)
from topology.fields import Errors, Table

INF = math.inf
Link = tuple[str, str]  # (sender, receiver): one directed link

DISTRIBUTIONS = ("none", "uniform", "normal", "exponential")
SHAPES = ("halves", "isolate", "bridge", "groups")
RESTART_STATES = ("fresh", "resume")


def link_name(link: Link) -> str:
    return f"{link[0]}->{link[1]}"


# -- windows and link selectors ----------------------------------------------------------------
@dataclass(frozen=True)
class Window:
    """[start_s, end_s): a fault holds from start_s, up to but excluding end_s."""

    start_s: float = 0.0
    end_s: float = INF

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


@dataclass(frozen=True)
class Links:
    """A link selector: a set of directed links, or every link (links None)."""

    links: frozenset[Link] | None = None

    def covers(self, link: Link) -> bool:
        return self.links is None or link in self.links

    @staticmethod
    def all() -> "Links":
        return Links(None)

    @staticmethod
    def of(*specs: str) -> "Links":
        """Links.of("r1->r2", "r3<->r4")."""
        out: set[Link] = set()
        for s in specs:
            out |= parse_link(s)
        return Links(frozenset(out))


def parse_link(spec: str) -> frozenset[Link]:
    """'a->b' is one directed link; 'a<->b' both directions.  ValueError if neither."""
    if "<->" in spec:
        a, b = (x.strip() for x in spec.split("<->", 1))
        if a and b and a != b and "->" not in b:
            return frozenset({(a, b), (b, a)})
    elif "->" in spec:
        a, b = (x.strip() for x in spec.split("->", 1))
        if a and b and a != b and "->" not in b:
            return frozenset({(a, b)})
    raise ValueError(f"expected 'SENDER->RECEIVER' or 'A<->B', got {spec!r}")


# -- link faults -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Delay:
    window: Window
    links: Links
    delay_s: float
    jitter_s: float = 0.0
    distribution: str = "none"

    def draw(self, u0: float, u1: float) -> float:
        """This fault's delay for one message from its two uniforms (before clipping the total at 0)."""
        return delay_draw(self.delay_s, self.jitter_s, DISTRIBUTIONS.index(self.distribution), u0, u1)


@dataclass(frozen=True)
class Loss:
    window: Window
    links: Links
    p: float


@dataclass(frozen=True)
class GilbertElliott:
    """netem's `loss gemodel p r 1-h 1-k`: a two-state Markov chain stepped once per message."""

    window: Window
    links: Links
    p: float  # P(good -> bad)
    r: float  # P(bad -> good)
    loss_bad: float = 1.0  # 1-h
    loss_good: float = 0.0  # 1-k

    @property
    def stationary_bad(self) -> float:
        return self.p / (self.p + self.r) if self.p + self.r > 0 else 0.0

    @property
    def stationary_loss(self) -> float:
        """The long-run loss rate: pi_good (1-k) + pi_bad (1-h)."""
        b = self.stationary_bad
        return (1.0 - b) * self.loss_good + b * self.loss_bad


class GilbertElliottState:
    """The Gilbert-Elliott chains of one directed link, one per burst fault (agent.fate): the state at
    seq k depends on the seed, the link and k only."""

    def __init__(self, seed_k: int, link_k: int) -> None:
        self.seed_k, self.link_k = seed_k, link_k
        self.chains: dict[int, GilbertElliottChain] = {}

    def lost(self, k: int, ge: GilbertElliott, seq: int) -> bool:
        """Message seq, on the chain of burst fault k: lost in the state of its own seq (as netem,
        the loss is drawn in the state the message finds)."""
        chain = self.chains.get(k)
        if chain is None:
            chain = self.chains[k] = GilbertElliottChain(self.seed_k, self.link_k, k, ge.p, ge.r)
        u_loss = draw(self.seed_k, self.link_k, seq, GE_LOSS, k, 0, 0)
        return bool(ge_lost(chain.bad_at(seq), ge.loss_bad, ge.loss_good, u_loss))


@dataclass(frozen=True)
class Duplicate:
    window: Window
    links: Links
    p: float


@dataclass(frozen=True)
class Reorder:
    window: Window
    links: Links
    p: float
    hold_s: float


@dataclass(frozen=True)
class Cut:
    """The links carry nothing during the window; `label` says where the cut came from."""

    window: Window
    links: Links
    label: str = "cut"


@dataclass(frozen=True)
class SwitchedEdge:
    links: frozenset[Link]
    on: tuple[tuple[float, float], ...] | None = None  # listed [a, b) intervals; None: periodic
    phase_s: float = 0.0

    def is_on(self, t: float, period_s: float, on_s: float) -> bool:
        if self.on is not None:
            return any(a <= t < b for a, b in self.on)
        return (t - self.phase_s) % period_s < on_s


@dataclass(frozen=True)
class Switching:
    """Switching topology: during the window, each listed edge is cut whenever it is off."""

    window: Window
    edges: tuple[SwitchedEdge, ...]
    period_s: float = 0.0
    on_s: float = 0.0

    def cuts(self, link: Link, t: float) -> bool:
        if not self.window.active(t):
            return False
        mine = [e for e in self.edges if link in e.links]
        return bool(mine) and not any(e.is_on(t, self.period_s, self.on_s) for e in mine)


LinkFault = Union[Delay, Loss, GilbertElliott, Duplicate, Reorder, Cut]


# -- partitions as cut sets --------------------------------------------------------------------
def _between(groups: Sequence[Sequence[str]], robots: Sequence[str]) -> frozenset[Link]:
    """Every directed link between robots not in a common group."""
    home: dict[str, set[int]] = {r: set() for r in robots}
    for g, members in enumerate(groups):
        for r in members:
            home.setdefault(r, set()).add(g)
    return frozenset((a, b) for a in robots for b in robots if a != b and not (home[a] & home[b]))


def halves(robots: Sequence[str]) -> frozenset[Link]:
    """Robots in order, split at N // 2; every link across is cut."""
    k = len(robots) // 2
    return _between([robots[:k], robots[k:]], robots)


def isolate(robots: Sequence[str], robot: str) -> frozenset[Link]:
    return frozenset(l for r in robots if r != robot for l in ((robot, r), (r, robot)))


def bridge(robots: Sequence[str], via: str | None = None) -> frozenset[Link]:
    """Jepsen's bridge: two halves, with one robot linked to both sides (by default the first
    robot of the second half; otherwise the others are split in half around `via`)."""
    if via is None:
        k = len(robots) // 2
        via = robots[k] if robots[k:] else robots[0]
        a, b = list(robots[:k]), list(robots[k:])
    else:
        rest = [r for r in robots if r != via]
        k = len(rest) // 2
        a, b = rest[:k], rest[k:]
    return _between([a + [via], b + [via]], robots)


def groups_cut(robots: Sequence[str], groups: Sequence[Sequence[str]]) -> frozenset[Link]:
    return _between(groups, robots)


# -- node faults -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Crash:
    robot: str
    at_s: float


@dataclass(frozen=True)
class Restart:
    robot: str
    at_s: float
    state: str = "fresh"  # fresh | resume


@dataclass(frozen=True)
class Pause:
    robot: str
    window: Window


@dataclass(frozen=True)
class NodeChange:
    """One transition of a robot's life: crash, restart (state fresh|resume), pause, unpause."""

    t: float
    kind: str
    robot: str
    state: str = ""


@dataclass(frozen=True)
class AgentSettings:
    detect_failures: bool = True
    stale_timeout_s: float = 0.5
    compensate_delay: bool = False
    liveliness: bool = True  # the transport announces a neighbour's crash and restart at once


# -- one message's fate on one link ------------------------------------------------------------
@dataclass(frozen=True)
class Fate:
    """What the network does to one message on one directed link."""

    cut: bool = False
    dropped: str = ""  # "" or the reason: "loss", "burst"
    delays_s: tuple[float, ...] = ()  # one delay per copy delivered (two when duplicated)
    held: tuple[bool, ...] = ()  # per copy: held back by a reorder fault

    @property
    def delivered(self) -> bool:
        return bool(self.delays_s)


def link_key(link: Link) -> int:
    """The 64-bit key of a directed link, from its name (agent.fate)."""
    return name_key(link_name(link))


@dataclass(frozen=True)
class FaultSchedule:
    delays: tuple[Delay, ...] = ()
    losses: tuple[Loss, ...] = ()
    bursts: tuple[GilbertElliott, ...] = ()
    duplicates_: tuple[Duplicate, ...] = ()
    reorders: tuple[Reorder, ...] = ()
    cuts: tuple[Cut, ...] = ()
    switching: tuple[Switching, ...] = ()
    crashes: tuple[Crash, ...] = ()
    restarts: tuple[Restart, ...] = ()
    pauses: tuple[Pause, ...] = ()
    agent: AgentSettings = field(default_factory=AgentSettings)
    raw: Any = field(default=None, compare=False, repr=False)  # the [faults] table it was read from

    # named predicates, each about one directed link at time t
    def is_cut(self, link: Link, t: float) -> bool:
        """Cut by a cut, a partition, or a switched-off edge."""
        return (any(c.window.active(t) and c.links.covers(link) for c in self.cuts)
                or any(s.cuts(link, t) for s in self.switching))

    def cut_label(self, link: Link, t: float) -> str:
        for c in self.cuts:
            if c.window.active(t) and c.links.covers(link):
                return c.label
        return "switching" if any(s.cuts(link, t) for s in self.switching) else ""

    def drops(self, link: Link, t: float, seq: int, ch: "GilbertElliottState") -> str:
        """'' if message seq survives, else why it is lost ('loss' or 'burst').  Each fault draws
        its own uniform of this message (agent.fate), so one fault's draw never moves another's."""
        sk, lk = ch.seed_k, ch.link_k
        for i, f in enumerate(self.losses):
            if f.window.active(t) and f.links.covers(link) and draw(sk, lk, seq, LOSS, i, 0, 0) < f.p:
                return "loss"
        for k, f in enumerate(self.bursts):
            if f.window.active(t) and f.links.covers(link) and ch.lost(k, f, seq):
                return "burst"
        return ""

    def duplicates(self, link: Link, t: float, seq: int, seed_k: int, link_k: int) -> bool:
        return any(f.window.active(t) and f.links.covers(link) and draw(seed_k, link_k, seq, DUPLICATE, i, 0, 0) < f.p
                   for i, f in enumerate(self.duplicates_))

    def delay_s(self, link: Link, t: float, seq: int, seed_k: int, link_k: int, copy: int = 0) -> float:
        """The sum of the active delays' draws for this copy of message seq, clipped at 0."""
        return max(0.0, math.fsum(f.draw(draw(seed_k, link_k, seq, DELAY, i, copy, 0),
                                         draw(seed_k, link_k, seq, DELAY, i, copy, 1))
                                  for i, f in enumerate(self.delays) if f.window.active(t) and f.links.covers(link)))

    def reorder_hold_s(self, link: Link, t: float, seq: int, seed_k: int, link_k: int, copy: int = 0) -> float:
        hold = 0.0
        for i, f in enumerate(self.reorders):
            if f.window.active(t) and f.links.covers(link) and draw(seed_k, link_k, seq, REORDER, i, copy, 0) < f.p:
                hold += f.hold_s
        return hold

    def fate(self, link: Link, t: float, seq: int, ch: "GilbertElliottState") -> Fate:
        """Message seq sent on `link` at t: cut, else lost, else one or two copies with their delays.
        A pure function of (seed, link, seq, t) and the schedule."""
        if self.is_cut(link, t):
            return Fate(cut=True)
        reason = self.drops(link, t, seq, ch)
        if reason:
            return Fate(dropped=reason)
        sk, lk = ch.seed_k, ch.link_k
        copies = 2 if self.duplicates(link, t, seq, sk, lk) else 1
        delays, held = [], []
        for c in range(copies):
            d = self.delay_s(link, t, seq, sk, lk, c)
            h = self.reorder_hold_s(link, t, seq, sk, lk, c)
            delays.append(d + h)
            held.append(h > 0.0)
        return Fate(delays_s=tuple(delays), held=tuple(held))

    @property
    def has_link_faults(self) -> bool:
        return bool(self.delays or self.losses or self.bursts or self.duplicates_ or self.reorders
                    or self.cuts or self.switching)

    def change_times(self) -> list[float]:
        """Every time at which a cut set may change (window edges, switching edges)."""
        out: set[float] = set()
        for c in self.cuts:
            out |= {c.window.start_s, c.window.end_s}
        for s in self.switching:
            out |= {s.window.start_s, s.window.end_s}
        return sorted(x for x in out if math.isfinite(x))

    def node_changes(self) -> list[NodeChange]:
        """Every robot transition in time order (a restart after the crash at the same time)."""
        ev = [NodeChange(c.at_s, "crash", c.robot) for c in self.crashes]
        ev += [NodeChange(r.at_s, "restart", r.robot, r.state) for r in self.restarts]
        for p in self.pauses:
            ev += [NodeChange(p.window.start_s, "pause", p.robot), NodeChange(p.window.end_s, "unpause", p.robot)]
        order = {"unpause": 0, "restart": 1, "crash": 2, "pause": 3}
        return sorted(ev, key=lambda e: (e.t, order[e.kind], e.robot))


class LinkChannel:
    """One directed link's fates: its keys and its Gilbert-Elliott chains.  A fate depends on the
    message's seq, not on the order of the calls, so a restarted channel gives the same fates."""

    def __init__(self, schedule: FaultSchedule, link: Link, root_seed: int) -> None:
        self.schedule = schedule
        self.link = link
        self.ge = GilbertElliottState(seed_key(root_seed), link_key(link))

    def fate(self, t: float, seq: int | None) -> Fate:
        """The fate of message seq at t (None: a message without a readable seq, judged as seq -1)."""
        return self.schedule.fate(self.link, t, -1 if seq is None else seq, self.ge)


# -- parsing the [faults] table ----------------------------------------------------------------
def _window(t: Table, *, require_end: bool = False) -> Window:
    start = t.number("start_s", 0.0, nonnegative=True)
    end = t.number("end_s", nonnegative=True) if require_end else t.number("end_s", INF, nonnegative=True)
    if not isinstance(end, float):
        end = INF
    if isinstance(start, float) and not end > start:
        t.errors.add(t.field("end_s"), f"must be after start_s = {start:g}, got {end:g}")
    return Window(start if isinstance(start, float) else 0.0, end)


def _links_value(t: Table, key: str, value: Any, robots: Sequence[str]) -> frozenset[Link] | None:
    specs = [value] if isinstance(value, str) else value if isinstance(value, list) else None
    if specs is None or not all(isinstance(s, str) for s in specs):
        t.errors.add(t.field(key), "expected 'A->B', 'A<->B', a list of those, or \"all\"")
        return frozenset()
    if specs == ["all"]:
        return None
    out: set[Link] = set()
    known = set(robots)
    for i, s in enumerate(specs):
        f = t.field(key) + (f"[{i}]" if isinstance(value, list) else "")
        try:
            links = parse_link(s)
        except ValueError as exc:
            t.errors.add(f, str(exc))
            continue
        bad = sorted({r for l in links for r in l} - known)
        if bad:
            t.errors.add(f, f"no robot {bad[0]!r} in this scenario (robots: {', '.join(robots)})")
            continue
        out |= links
    return frozenset(out)


def _selector(t: Table, robots: Sequence[str], *, default_all: bool = True) -> Links:
    if t.has("link") and t.has("links"):
        t.errors.add(t.field("links"), "give either link or links, not both")
    for key in ("link", "links"):
        if t.has(key):
            return Links(_links_value(t, key, t.raw(key), robots))
    if not default_all:
        t.errors.add(t.field("links"), "missing (give link or links)")
        return Links(frozenset())
    return Links(None)


def _probability(t: Table, key: str, default: Any = None) -> float:
    p = t.number(key) if default is None else t.number(key, default)
    if isinstance(p, float) and math.isfinite(p) and not 0.0 <= p <= 1.0:
        t.errors.add(t.field(key), f"must be a probability in [0, 1], got {p:g}")
    return p


def _robot(t: Table, robots: Sequence[str], key: str = "robot") -> str:
    r = t.string(key)
    if isinstance(r, str) and r and r not in robots:
        t.errors.add(t.field(key), f"no robot {r!r} in this scenario (robots: {', '.join(robots)})")
    return r


def _entries(top: Table, key: str) -> list[Table]:
    raw = top.raw(key, [])
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list):
        top.errors.add(top.field(key), "expected an array of tables ([[faults." + key + "]])")
        return []
    return [Table(x, f"{top.field(key)}[{i}]", top.errors) for i, x in enumerate(raw)]


def parse_faults(table: Table, robots: Sequence[str]) -> FaultSchedule | None:
    """Read a [faults] table against the scenario's robots; problems go to table.errors
    (one line each, 'FILE: faults.KIND[i].FIELD: message').  None if anything was wrong."""
    errors = table.errors
    n0 = len(errors.problems)
    robots = tuple(robots)

    a = table.table("agent", required=False)
    agent = AgentSettings(a.boolean("detect_failures", True), a.number("stale_timeout_s", 0.5, positive=True),
                          a.boolean("compensate_delay", False), a.boolean("liveliness", True))
    a.finish()

    delays = []
    for t in _entries(table, "delay"):
        w, links = _window(t), _selector(t, robots)
        d = t.number("delay_s", 0.0, nonnegative=True)
        j = t.number("jitter_s", 0.0, nonnegative=True)
        dist = t.string("distribution", "uniform" if t.has("jitter_s") else "none", choices=DISTRIBUTIONS)
        t.finish()
        delays.append(Delay(w, links, d, j, dist))

    losses = []
    for t in _entries(table, "loss"):
        w, links = _window(t), _selector(t, robots)
        p = _probability(t, "p")
        t.finish()
        losses.append(Loss(w, links, p))

    bursts = []
    for t in _entries(table, "gilbert_elliott"):
        w, links = _window(t), _selector(t, robots)
        p = _probability(t, "p")
        r = _probability(t, "r", 1.0 - p if isinstance(p, float) and math.isfinite(p) else 1.0)
        h = _probability(t, "1-h", 1.0)
        k = _probability(t, "1-k", 0.0)
        t.finish()
        bursts.append(GilbertElliott(w, links, p, r, h, k))

    dups = []
    for t in _entries(table, "duplicate"):
        w, links = _window(t), _selector(t, robots)
        p = _probability(t, "p")
        t.finish()
        dups.append(Duplicate(w, links, p))

    reorders = []
    for t in _entries(table, "reorder"):
        w, links = _window(t), _selector(t, robots)
        p = _probability(t, "p")
        hold = t.number("hold_s", positive=True)
        t.finish()
        reorders.append(Reorder(w, links, p, hold))

    cuts = []
    for t in _entries(table, "cut"):
        w, links = _window(t), _selector(t, robots, default_all=False)
        t.finish()
        cuts.append(Cut(w, links, "cut"))

    for t in _entries(table, "partition"):
        w = _window(t)
        shape = t.string("shape", choices=SHAPES)
        cut: frozenset[Link] = frozenset()
        label = f"partition {shape}"
        if shape == "halves":
            cut = halves(robots)
        elif shape == "isolate":
            r = _robot(t, robots)
            if r in robots:
                cut = isolate(robots, r)
                label += f" {r}"
        elif shape == "bridge":
            via = _robot(t, robots, "bridge") if t.has("bridge") else None
            if via is None or via in robots:
                cut = bridge(robots, via)
                label += f" {via}" if via else ""
        elif shape == "groups":
            groups = t.array("groups")
            ok = isinstance(groups, list) and all(isinstance(g, list) and all(isinstance(r, str) for r in g)
                                                  for g in groups) and groups
            if not ok:
                errors.add(t.field("groups"), "expected an array of arrays of robot ids")
            else:
                seen: set[str] = set()
                for gi, g in enumerate(groups):
                    for r in g:
                        if r not in robots:
                            errors.add(f"{t.field('groups')}[{gi}]", f"no robot {r!r} in this scenario")
                        elif r in seen:
                            errors.add(f"{t.field('groups')}[{gi}]", f"robot {r!r} is in two groups")
                        seen.add(r)
                cut = groups_cut(robots, groups)
        t.finish()
        cuts.append(Cut(w, Links(cut), label))

    switching = []
    for t in _entries(table, "switching"):
        w = _window(t)
        periodic = t.has("period_s") or t.has("on_s")
        period = t.number("period_s", positive=True) if periodic else 0.0
        on_s = t.number("on_s", positive=True) if periodic else 0.0
        if periodic and isinstance(period, float) and isinstance(on_s, float) and on_s > period:
            errors.add(t.field("on_s"), f"must not exceed period_s = {period:g}, got {on_s:g}")
        edges = []
        raw = t.array("edges")
        if isinstance(raw, list) and not raw:
            errors.add(t.field("edges"), "must list at least one edge")
        for i, e in enumerate(raw if isinstance(raw, list) else []):
            et = Table(e, f"{t.field('edges')}[{i}]", errors)
            sel = _selector(et, robots, default_all=False).links or frozenset()
            if periodic:
                phase = et.number("phase_s", 0.0)
                edges.append(SwitchedEdge(sel, None, phase))
            else:
                on = et.array("on")
                iv = []
                for k, pair in enumerate(on if isinstance(on, list) else []):
                    if (not isinstance(pair, list) or len(pair) != 2
                            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in pair)
                            or not pair[1] > pair[0]):
                        errors.add(f"{et.field('on')}[{k}]", "expected [start_s, end_s] with end_s > start_s")
                    else:
                        iv.append((float(pair[0]), float(pair[1])))
                edges.append(SwitchedEdge(sel, tuple(iv)))
            et.finish()
        t.finish()
        switching.append(Switching(w, tuple(edges), period, on_s))

    crashes = []
    for t in _entries(table, "crash"):
        crashes.append(Crash(_robot(t, robots), t.number("at_s", nonnegative=True)))
        t.finish()
    restarts = []
    for t in _entries(table, "restart"):
        restarts.append(Restart(_robot(t, robots), t.number("at_s", nonnegative=True),
                                t.string("state", "fresh", choices=RESTART_STATES)))
        t.finish()
    pauses = []
    for t in _entries(table, "pause"):
        r = _robot(t, robots)
        pauses.append(Pause(r, _window(t, require_end=True)))
        t.finish()
    table.finish()
    if len(errors.problems) > n0:
        return None
    sched = FaultSchedule(tuple(delays), tuple(losses), tuple(bursts), tuple(dups), tuple(reorders), tuple(cuts),
                          tuple(switching), tuple(crashes), tuple(restarts), tuple(pauses), agent, table.data)
    _check_lives(sched, errors, table.where)
    return None if len(errors.problems) > n0 else sched


def _check_lives(sched: FaultSchedule, errors: Errors, where: str) -> None:
    """Each robot's life must make sense: crash when up, restart when crashed, pause when up."""
    state: dict[str, str] = {}
    for ch in sched.node_changes():
        cur = state.get(ch.robot, "up")
        need = {"crash": "up", "restart": "crashed", "pause": "up", "unpause": "paused"}[ch.kind]
        if cur != need:
            kind = "pause" if ch.kind == "unpause" else ch.kind
            errors.add(f"{where}.{kind}", f"{ch.robot} cannot {ch.kind} at t = {ch.t:g} s: it is {cur} then")
            return
        state[ch.robot] = {"crash": "crashed", "restart": "up", "pause": "paused", "unpause": "up"}[ch.kind]


def links_of(topology_edges: Iterable[tuple[str, str]]) -> list[Link]:
    """The directed links of an undirected edge list, in a fixed order."""
    out: list[Link] = []
    for a, b in topology_edges:
        out += [(a, b), (b, a)]
    return out
