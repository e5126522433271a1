"""The compiled networked simulator's kernel: the RobotNode netsim's tick loop, in numba.

Nothing here is a law.  Each robot's rates are `agent.closedloop.closed_loop` (as in
sim/engine/kernel.py), each message's fate is drawn by `agent.fate`'s laws, and what this
module adds is, per tick, exactly what sim/engine/netsim.py and agent/node.py do with
objects, in the same order (so the events come out in the same order, with the same
numbers):

  1. the network's time: each directed link's cut state, an event when it changes;
  2. node changes due (crash, restart fresh/resume, pause, unpause), liveliness to neighbours;
  3. every running robot polls: the messages due, oldest first, at most the ring's capacity
     per sender, each checked (future, replay, jump) as RobotNode.receive checks it;
  4. every running robot steps: drops report, Laplacian row (staleness, liveliness,
     re-admission), RK4 of the closed loop, then its s message on each directed link to a
     neighbour: cut, lost, duplicated, delayed, held back.

Events go to integer records (decoded into text by sim/engine/netcompiled.py).  The kernel
stops early, at a tick boundary, when an in-flight pool or the event buffer might overflow
during the next tick; the caller grows them and calls again.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agent import fate as FT
from sim.engine.kernel import CIRCLE, LINE, Fleet, _jit as njit, numba  # compiles the laws; cached njit

FT.register_numba(numba)

# The helpers are inlined into run_ticks (numba IR inlining): a call passing the State, Plan and Net
# tuples would cost an atomic reference count per array in them, dozens per robot and tick.
inline = numba.njit(inline="always", error_model="numpy")

from agent.closedloop import Coordination, closed_loop  # noqa: E402
from agent.frenet import wrap_angle  # noqa: E402
from agent.fate import (DELAY, DUPLICATE, GE_LOSS, LOSS, REORDER, delay_draw, ge_advance, ge_lost,  # noqa: E402
                        message_key, stream, uniform)
from agent.paths import (CircleParams, LineParams, SineCurvatureParams, circle_frame, line_frame,  # noqa: E402
                         sine_curvature_frame)
from agent.rk4 import rk4_combine, rk4_stage  # noqa: E402
from agent.speed import outside_limits  # noqa: E402

# robot status
UP, CRASHED, PAUSED = 0, 1, 2
# node changes
CH_CRASH, CH_RESTART, CH_PAUSE, CH_UNPAUSE = 0, 1, 2, 3
# node-side drop reasons, in the order of their names ("future" < "jump" < "replay")
R_FUTURE, R_JUMP, R_REPLAY = 0, 1, 2
# why a neighbour is out of the Laplacian row
W_NOT_ALIVE, W_LOST, W_SILENT = 0, 1, 2
# event kinds
(E_CUT, E_UNCUT, E_CRASH, E_RESTART, E_PAUSE, E_UNPAUSE, E_OVERFLOW, E_DROPS, E_DROPS_PART, E_NB_DROPPED,
 E_NB_READMITTED, E_DROP, E_DUPLICATE, E_REORDER, E_DELAY) = range(15)

# agent.node's constants (checked equal by tests/test_netkernel.py)
FUTURE_TOLERANCE_S = 0.5
S_MARGIN_M = 1.0
DROP_REPORT_S = 1.0
DUE_TOL = 1e-9


class Net(NamedTuple):
    """The fleet's wiring and the nodes' options.  A directed link is the position p of its receiver
    in its sender's neighbour list (CSR: nbr_ptr, nbr_idx); rev[p] is the position of the sender in
    the receiver's list (where the receiver keeps what it knows of that neighbour)."""

    nbr_ptr: np.ndarray
    nbr_idx: np.ndarray
    rev: np.ndarray
    link_k: np.ndarray  # uint64 key per directed link p (agent.fate)
    cut_order: np.ndarray  # the links p in the order SimNetwork watches them
    name_rank: np.ndarray  # rank of each robot's id in sorted order
    lam: np.ndarray
    phi: np.ndarray
    s0: np.ndarray
    seed_k: np.uint64
    dt: float
    ring_cap: int
    liveliness: bool
    detect: bool
    compensate: bool
    stale_s: float
    va_hat: float
    s_rate_bound: float
    record_every: int
    watch_cuts: bool


class Plan(NamedTuple):
    """The fault plan as arrays: per fault, its window [start, end), parameters and the links it covers."""

    loss_w: np.ndarray
    loss_p: np.ndarray
    loss_cov: np.ndarray
    ge_w: np.ndarray
    ge_p: np.ndarray
    ge_r: np.ndarray
    ge_h: np.ndarray
    ge_k: np.ndarray
    ge_cov: np.ndarray
    dup_w: np.ndarray
    dup_p: np.ndarray
    dup_cov: np.ndarray
    del_w: np.ndarray
    del_d: np.ndarray
    del_j: np.ndarray
    del_dist: np.ndarray
    del_cov: np.ndarray
    ro_w: np.ndarray
    ro_p: np.ndarray
    ro_hold: np.ndarray
    ro_cov: np.ndarray
    cut_w: np.ndarray
    cut_cov: np.ndarray
    sw_w: np.ndarray
    sw_period: np.ndarray
    sw_on: np.ndarray
    e_sw: np.ndarray
    e_periodic: np.ndarray
    e_phase: np.ndarray
    e_ptr: np.ndarray
    e_iv: np.ndarray
    e_cov: np.ndarray
    ch_tick: np.ndarray
    ch_kind: np.ndarray
    ch_robot: np.ndarray
    ch_resume: np.ndarray


class State(NamedTuple):
    """Everything that changes: robots, what each knows of its neighbours (per receiver-side position),
    the links' chains and cut states, counters; `ints` = [next change, message counter, vd out of range,
    events written]."""

    y: np.ndarray
    y0: np.ndarray
    status: np.ndarray
    has_eval: np.ndarray
    ev_last: np.ndarray  # x1, y1, psi1, vd, F, N, V2 of the last evaluation
    ticks: np.ndarray
    published: np.ndarray
    drops: np.ndarray  # (N, 3) per reason
    reported_s: np.ndarray
    unrep: np.ndarray  # (P, 3) drops not yet reported, per sender position and reason
    nb_has: np.ndarray
    nb_seq: np.ndarray
    nb_s: np.ndarray
    nb_t: np.ndarray
    nb_rx: np.ndarray
    nb_alive: np.ndarray
    nb_lost: np.ndarray  # nan: never lost
    nb_inrow: np.ndarray  # -1 not yet held, 0 out, 1 in
    rx: np.ndarray
    cut_now: np.ndarray
    ge_seq: np.ndarray
    ge_bad: np.ndarray
    ints: np.ndarray


class Pool(NamedTuple):
    """Messages in flight, per receiver (unordered slots; pool_n[j] used)."""

    due: np.ndarray
    k: np.ndarray
    q: np.ndarray  # the sender's position in the receiver's neighbour list
    seq: np.ndarray
    s: np.ndarray
    t: np.ndarray
    n: np.ndarray


class Work(NamedTuple):
    """Scratch room, allocated once per kernel call (none inside the tick loop)."""

    partials: np.ndarray
    delays: np.ndarray
    gam: np.ndarray
    comp: np.ndarray
    idx: np.ndarray
    counts: np.ndarray
    skip: np.ndarray
    order: np.ndarray
    seqs: np.ndarray
    ss: np.ndarray
    ts: np.ndarray
    qs: np.ndarray


@inline
def _active(w, f, t):
    return w[f, 0] <= t < w[f, 1]


@inline
def correctly_rounded_sum(x, n, partials):
    """math.fsum of x[:n] (Shewchuk's partials, CPython's final rounding): the correctly rounded sum.
    `partials` is room for n + 1 floats.  One or two terms: the IEEE sum is already correctly rounded."""
    if n <= 2:
        return 0.0 if n == 0 else x[0] if n == 1 else x[0] + x[1]
    m = 0
    for a in range(n):
        v = x[a]
        i = 0
        for b in range(m):
            w = partials[b]
            if abs(v) < abs(w):
                v, w = w, v
            hi = v + w
            lo = w - (hi - v)
            if lo != 0.0:
                partials[i] = lo
                i += 1
            v = hi
        partials[i] = v
        m = i + 1
    hi = partials[m - 1]
    lo = 0.0
    j = m - 1
    while j > 0:
        v = hi
        w = partials[j - 1]
        j -= 1
        hi = v + w
        yr = hi - v
        lo = w - yr
        if lo != 0.0:
            break
    if j > 0 and ((lo < 0.0 and partials[j - 1] < 0.0) or (lo > 0.0 and partials[j - 1] > 0.0)):
        w = lo * 2.0
        v = hi + w
        yr = v - hi
        if w == yr:
            hi = v
    return hi


@inline
def _rates(fl, i, y0, y1, y2, y3, y4, y5, deg, nsum):
    """closed_loop of robot i at (y0 .. y5), its target's frame by its kind of path."""
    coord = Coordination(fl.lam[i], fl.phi[i], fl.va_hat, fl.vb_hat)
    j = fl.slot[i]
    if fl.kind[i] == CIRCLE:
        c = fl.circles
        f = circle_frame(CircleParams(c.cx[j], c.cy[j], c.radius[j], c.direction[j], c.start_angle[j]), y5)
        return closed_loop(y0, y1, y2, y3, y4, y5, f, fl.gains, coord, deg, nsum)
    if fl.kind[i] == LINE:
        ln = fl.lines
        f = line_frame(LineParams(ln.x0[j], ln.y0[j], ln.heading[j]), y5)
        return closed_loop(y0, y1, y2, y3, y4, y5, f, fl.gains, coord, deg, nsum)
    q = fl.sines
    f = sine_curvature_frame(SineCurvatureParams(q.x0[j], q.y0[j], q.heading[j], q.c0[j], q.amplitude[j],
                                                 q.period[j], q.table, q.row[j]), y5)
    return closed_loop(y0, y1, y2, y3, y4, y5, f, fl.gains, coord, deg, nsum)


@inline
def _is_cut(pl, p, t):
    for c in range(pl.cut_w.shape[0]):
        if _active(pl.cut_w, c, t) and pl.cut_cov[c, p]:
            return True, c
    for sw in range(pl.sw_w.shape[0]):
        if not _active(pl.sw_w, sw, t):
            continue
        mine = False
        on = False
        for e in range(pl.e_sw.shape[0]):
            if pl.e_sw[e] != sw or not pl.e_cov[e, p]:
                continue
            mine = True
            if pl.e_periodic[e]:
                if (t - pl.e_phase[e]) % pl.sw_period[sw] < pl.sw_on[sw]:
                    on = True
            else:
                for a in range(pl.e_ptr[e], pl.e_ptr[e + 1]):
                    if pl.e_iv[a, 0] <= t < pl.e_iv[a, 1]:
                        on = True
        if mine and not on:
            return True, -1
    return False, -1


@inline
def _event(evi, evf, st, n, kind, robot, a, b, c, v):
    e = st.ints[3]
    evi[e, 0] = n
    evi[e, 1] = kind
    evi[e, 2] = robot
    evi[e, 3] = a
    evi[e, 4] = b
    evi[e, 5] = c
    evf[e] = v
    st.ints[3] = e + 1


@inline
def _restart(net, st, r, resume):
    """A new RobotNode for r: fresh from the initial state, or resuming the crashed one; it knows nothing
    of its neighbours and has counted nothing."""
    if not resume:
        for c in range(6):
            st.y[c, r] = st.y0[c, r]
    st.has_eval[r] = False
    st.ticks[r] = 0
    st.published[r] = 0
    st.reported_s[r] = -np.inf
    for c in range(3):
        st.drops[r, c] = 0
    for q in range(net.nbr_ptr[r], net.nbr_ptr[r + 1]):
        st.nb_has[q] = False
        st.nb_rx[q] = 0.0
        st.nb_alive[q] = True
        st.nb_lost[q] = np.nan
        st.nb_inrow[q] = -1
        st.rx[q] = 0
        for c in range(3):
            st.unrep[q, c] = 0


@inline
def _liveliness(net, st, r, alive, t):
    if not net.liveliness:
        return
    for p in range(net.nbr_ptr[r], net.nbr_ptr[r + 1]):
        j = net.nbr_idx[p]
        if st.status[j] != CRASHED:
            q = net.rev[p]
            st.nb_alive[q] = alive
            if not alive:
                st.nb_lost[q] = t


@inline
def _receive(net, st, j, q, seq, s, tm, now):
    """RobotNode.receive of one message from the neighbour at position q of robot j's list."""
    reason = -1
    if max(tm, seq * net.dt) > now + FUTURE_TOLERANCE_S:
        reason = R_FUTURE
    elif st.nb_has[q] and seq <= st.nb_seq[q]:
        reason = R_REPLAY
    else:
        if st.nb_has[q]:
            ref_s, ref_t = st.nb_s[q], st.nb_rx[q]
        else:
            ref_s, ref_t = net.s0[net.nbr_idx[q]], 0.0
        elapsed = now - ref_t
        if not elapsed > 0.0:
            elapsed = 0.0
        if abs(s - ref_s) > net.s_rate_bound * elapsed + S_MARGIN_M:
            reason = R_JUMP
    if reason >= 0:
        st.drops[j, reason] += 1
        st.unrep[q, reason] += 1
        return
    st.nb_has[q] = True
    st.nb_seq[q] = seq
    st.nb_s[q] = s
    st.nb_t[q] = tm
    st.nb_rx[q] = now
    st.rx[q] += 1


@inline
def _deliver(net, st, pool, evi, evf, j, n, now, work):
    """SimNetwork.deliver: every message due for j, in order of (due, arrival), past the ring dropped."""
    m = pool.n[j]
    limit = now + DUE_TOL
    idx = work.idx
    nd = 0
    for a in range(m):
        if pool.due[j, a] <= limit:
            idx[nd] = a
            nd += 1
    if nd == 0:
        return
    for a in range(1, nd):  # insertion sort by (due, k): a handful per tick
        v = idx[a]
        b = a - 1
        while b >= 0 and (pool.due[j, idx[b]] > pool.due[j, v]
                          or (pool.due[j, idx[b]] == pool.due[j, v] and pool.k[j, idx[b]] > pool.k[j, v])):
            idx[b + 1] = idx[b]
            b -= 1
        idx[b + 1] = v
    lo, hi = net.nbr_ptr[j], net.nbr_ptr[j + 1]
    deg = hi - lo
    counts = work.counts
    skip = work.skip
    for c in range(deg):
        counts[c] = 0
        skip[c] = 0
    for a in range(nd):
        counts[pool.q[j, idx[a]] - lo] += 1
    order = work.order
    no = 0
    for c in range(deg):
        if counts[c] > net.ring_cap:
            skip[c] = counts[c] - net.ring_cap
            order[no] = c
            no += 1
    for a in range(1, no):  # overflow events in order of the sender's name
        v = order[a]
        b = a - 1
        while b >= 0 and net.name_rank[net.nbr_idx[lo + order[b]]] > net.name_rank[net.nbr_idx[lo + v]]:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = v
    for a in range(no):
        c = order[a]
        _event(evi, evf, st, n, E_OVERFLOW, j, net.nbr_idx[lo + c], skip[c], 0, 0.0)
    seqs, ss, ts, qs = work.seqs, work.ss, work.ts, work.qs
    for a in range(nd):
        b = idx[a]
        seqs[a], ss[a], ts[a], qs[a] = pool.seq[j, b], pool.s[j, b], pool.t[j, b], pool.q[j, b]
    w = 0  # compact what stays in flight
    for a in range(m):
        if pool.due[j, a] > limit:
            pool.due[j, w], pool.k[j, w], pool.q[j, w] = pool.due[j, a], pool.k[j, a], pool.q[j, a]
            pool.seq[j, w], pool.s[j, w], pool.t[j, w] = pool.seq[j, a], pool.s[j, a], pool.t[j, a]
            w += 1
    pool.n[j] = w
    for a in range(nd):
        c = qs[a] - lo
        if skip[c] > 0:
            skip[c] -= 1
            continue
        _receive(net, st, j, qs[a], seqs[a], ss[a], ts[a], now)


@inline
def _send(net, pl, st, pool, evi, evf, i, n, t, seq, s, tm, work):
    """SimNetwork.send of robot i's message on each directed link to a neighbour."""
    for p in range(net.nbr_ptr[i], net.nbr_ptr[i + 1]):
        j = net.nbr_idx[p]
        if st.status[j] == CRASHED:
            continue
        if net.watch_cuts and st.cut_now[p]:
            continue
        key = message_key(net.seed_k, net.link_k[p], seq)
        reason = 0
        for f in range(pl.loss_p.shape[0]):
            if _active(pl.loss_w, f, t) and pl.loss_cov[f, p] and uniform(key, stream(LOSS, f, 0, 0)) < pl.loss_p[f]:
                reason = 1
                break
        if reason == 0:
            for g in range(pl.ge_p.shape[0]):
                if not (_active(pl.ge_w, g, t) and pl.ge_cov[g, p]):
                    continue
                bad = st.ge_bad[g, p]
                if seq >= st.ge_seq[g, p]:
                    bad = ge_advance(net.seed_k, net.link_k[p], g, pl.ge_p[g], pl.ge_r[g], st.ge_seq[g, p], bad, seq)
                    st.ge_seq[g, p] = seq
                    st.ge_bad[g, p] = bad
                else:  # never in this engine (a sender's seqs only grow), but exact anyway
                    bad = ge_advance(net.seed_k, net.link_k[p], g, pl.ge_p[g], pl.ge_r[g], 0, False, seq)
                if ge_lost(bad, pl.ge_h[g], pl.ge_k[g], uniform(key, stream(GE_LOSS, g, 0, 0))):
                    reason = 2
                    break
        if reason:
            _event(evi, evf, st, n, E_DROP, j, p, seq, reason, 0.0)
            continue
        copies = 1
        for f in range(pl.dup_p.shape[0]):
            if _active(pl.dup_w, f, t) and pl.dup_cov[f, p] and uniform(key, stream(DUPLICATE, f, 0, 0)) < pl.dup_p[f]:
                copies = 2
                break
        if copies == 2:
            _event(evi, evf, st, n, E_DUPLICATE, j, p, seq, 0, 0.0)
        for c in range(copies):
            nv = 0
            for f in range(pl.del_d.shape[0]):
                if _active(pl.del_w, f, t) and pl.del_cov[f, p]:
                    work.delays[nv] = delay_draw(pl.del_d[f], pl.del_j[f], pl.del_dist[f],
                                             uniform(key, stream(DELAY, f, c, 0)), uniform(key, stream(DELAY, f, c, 1)))
                    nv += 1
            d = correctly_rounded_sum(work.delays, nv, work.partials)
            if not d > 0.0:
                d = 0.0
            h = 0.0
            for f in range(pl.ro_p.shape[0]):
                if _active(pl.ro_w, f, t) and pl.ro_cov[f, p] and uniform(key, stream(REORDER, f, c, 0)) < pl.ro_p[f]:
                    h += pl.ro_hold[f]
            d = d + h
            if h > 0.0:
                _event(evi, evf, st, n, E_REORDER, j, p, seq, 0, 0.0)
            if d > 0.0:
                _event(evi, evf, st, n, E_DELAY, j, p, seq, 0, d)
            st.ints[1] += 1
            a = pool.n[j]
            pool.due[j, a] = t + d
            pool.k[j, a] = st.ints[1]
            pool.q[j, a] = net.rev[p]
            pool.seq[j, a] = seq
            pool.s[j, a] = s
            pool.t[j, a] = tm
            pool.n[j] = a + 1


@inline
def _row(net, st, evi, evf, i, n, t, work):
    """RobotNode.neighbour_information: (degree, sum of gamma_j) over the neighbours in the row."""
    m = 0
    for q in range(net.nbr_ptr[i], net.nbr_ptr[i + 1]):
        if not st.nb_has[q]:
            continue
        if net.detect:
            why = -1
            silent = 0.0
            if not st.nb_alive[q]:
                why = W_NOT_ALIVE
            elif not math.isnan(st.nb_lost[q]) and st.nb_rx[q] <= st.nb_lost[q]:
                why = W_LOST
            else:
                silent = t - st.nb_rx[q]
                if silent > net.stale_s:
                    why = W_SILENT
            now_in = 1 if why < 0 else 0
            if st.nb_inrow[q] >= 0 and st.nb_inrow[q] != now_in:
                if now_in:
                    _event(evi, evf, st, n, E_NB_READMITTED, i, net.nbr_idx[q], 0, 0, 0.0)
                else:
                    _event(evi, evf, st, n, E_NB_DROPPED, i, net.nbr_idx[q], why, 0, silent)
            st.nb_inrow[q] = now_in
            if not now_in:
                continue
        jn = net.nbr_idx[q]
        work.gam[m] = st.nb_s[q] / net.lam[jn] - net.phi[jn]
        work.comp[m] = net.va_hat * (t - st.nb_t[q])
        m += 1
    total = correctly_rounded_sum(work.gam, m, work.partials)
    if net.compensate:
        total += correctly_rounded_sum(work.comp, m, work.partials)
    return m, total


@inline
def _report_drops(net, st, evi, evf, i, n, t):
    lo, hi = net.nbr_ptr[i], net.nbr_ptr[i + 1]
    anything = False
    for q in range(lo, hi):
        for c in range(3):
            if st.unrep[q, c] > 0:
                anything = True
    if not anything or t - st.reported_s[i] < DROP_REPORT_S:
        return
    _event(evi, evf, st, n, E_DROPS, i, 0, 0, 0, 0.0)
    for q in range(lo, hi):
        for c in range(3):
            if st.unrep[q, c] > 0:
                _event(evi, evf, st, n, E_DROPS_PART, i, net.nbr_idx[q], c, st.unrep[q, c], 0.0)
                st.unrep[q, c] = 0
    st.reported_s[i] = t


@inline
def _step(fl, net, pl, st, pool, evi, evf, i, n, rec, rk, work):
    """RobotNode.step(n) of robot i (and the netsim's recording of it)."""
    dt = net.dt
    t = n * dt
    _report_drops(net, st, evi, evf, i, n, t)
    deg, nsum = _row(net, st, evi, evf, i, n, t, work)
    degf = float(deg)
    y = st.y
    a0, a1, a2, a3, a4, a5 = y[0, i], y[1, i], y[2, i], y[3, i], y[4, i], y[5, i]
    q1 = _rates(fl, i, a0, a1, a2, a3, a4, a5, degf, nsum)
    h = 0.5 * dt
    q2 = _rates(fl, i, rk4_stage(a0, q1.dX, h), rk4_stage(a1, q1.dY, h), rk4_stage(a2, q1.dpsi, h),
                rk4_stage(a3, q1.dv, h), rk4_stage(a4, q1.dr, h), rk4_stage(a5, q1.ds, h), degf, nsum)
    q3 = _rates(fl, i, rk4_stage(a0, q2.dX, h), rk4_stage(a1, q2.dY, h), rk4_stage(a2, q2.dpsi, h),
                rk4_stage(a3, q2.dv, h), rk4_stage(a4, q2.dr, h), rk4_stage(a5, q2.ds, h), degf, nsum)
    q4 = _rates(fl, i, rk4_stage(a0, q3.dX, dt), rk4_stage(a1, q3.dY, dt), rk4_stage(a2, q3.dpsi, dt),
                rk4_stage(a3, q3.dv, dt), rk4_stage(a4, q3.dr, dt), rk4_stage(a5, q3.ds, dt), degf, nsum)
    if rk >= 0:
        _record(fl, rec, rk, i, a0, a1, a2, a3, a4, a5, q1.x1, q1.y1, q1.psi1, q1.vd, q1.F, q1.N, q1.V2)
    y[0, i] = rk4_combine(a0, q1.dX, q2.dX, q3.dX, q4.dX, dt)
    y[1, i] = rk4_combine(a1, q1.dY, q2.dY, q3.dY, q4.dY, dt)
    y[2, i] = rk4_combine(a2, q1.dpsi, q2.dpsi, q3.dpsi, q4.dpsi, dt)
    y[3, i] = rk4_combine(a3, q1.dv, q2.dv, q3.dv, q4.dv, dt)
    y[4, i] = rk4_combine(a4, q1.dr, q2.dr, q3.dr, q4.dr, dt)
    y[5, i] = rk4_combine(a5, q1.ds, q2.ds, q3.ds, q4.ds, dt)
    st.ticks[i] += 1
    ev = st.ev_last
    ev[0, i], ev[1, i], ev[2, i], ev[3, i], ev[4, i], ev[5, i], ev[6, i] = (q1.x1, q1.y1, q1.psi1, q1.vd, q1.F,
                                                                           q1.N, q1.V2)
    st.has_eval[i] = True
    st.published[i] += 1
    _send(net, pl, st, pool, evi, evf, i, n, t, n + 1, y[5, i], (n + 1) * dt, work)
    return 1 if outside_limits(q1.vd, fl.vmin, fl.vmax) else 0


@inline
def _record(fl, rec, rk, i, x, yy, psi, v_, r_, s, x1, y1, psi1, vd, F, N, V2):
    """One robot's row, in sim.results.timeseries.COLUMNS order (v_, r_: state rows v and r)."""
    rec[rk, 0, i] = x
    rec[rk, 1, i] = yy
    rec[rk, 2, i] = wrap_angle(psi)
    rec[rk, 3, i] = s
    rec[rk, 4, i] = s / fl.lam[i] - fl.phi[i]
    rec[rk, 5, i] = x1
    rec[rk, 6, i] = y1
    rec[rk, 7, i] = psi1
    rec[rk, 8, i] = v_
    rec[rk, 9, i] = vd
    rec[rk, 10, i] = r_
    rec[rk, 11, i] = F
    rec[rk, 12, i] = N
    rec[rk, 13, i] = V2


@njit
def run_ticks(n0, n1, fl, net, pl, st, pool, evi, evf, rec, max_deg):
    """Ticks n0 .. n1 - 1; returns the first tick not run (n1, or earlier when a buffer needs room)."""
    N = st.y.shape[1]
    P = net.nbr_idx.shape[0]
    cap = pool.due.shape[1]
    room = max(pl.del_d.shape[0], max_deg) + 2
    work = Work(np.empty(room), np.empty(room), np.empty(room), np.empty(room), np.empty(cap, dtype=np.int64),
                np.empty(room, dtype=np.int64), np.empty(room, dtype=np.int64), np.empty(room, dtype=np.int64),
                np.empty(cap, dtype=np.int64), np.empty(cap), np.empty(cap), np.empty(cap, dtype=np.int64))
    ev_cap = evi.shape[0]
    per_tick = 10 * P + 2 * N + pl.ch_tick.shape[0] + 8
    for n in range(n0, n1):
        if st.ints[3] + per_tick > ev_cap:
            return n
        for j in range(N):
            if pool.n[j] + 2 * (net.nbr_ptr[j + 1] - net.nbr_ptr[j]) > cap:
                return n
        t = n * net.dt
        if net.watch_cuts:  # SimNetwork.advance
            for a in range(P):
                p = net.cut_order[a]
                cut, label = _is_cut(pl, p, t)
                if cut != st.cut_now[p]:
                    st.cut_now[p] = cut
                    j = net.nbr_idx[p]
                    _event(evi, evf, st, n, E_CUT if cut else E_UNCUT, j, p, label, 0, 0.0)
        while st.ints[0] < pl.ch_tick.shape[0] and pl.ch_tick[st.ints[0]] == n:
            c = st.ints[0]
            r = pl.ch_robot[c]
            kind = pl.ch_kind[c]
            if kind == CH_CRASH:
                st.status[r] = CRASHED
                _event(evi, evf, st, n, E_CRASH, r, 0, 0, 0, 0.0)
                pool.n[r] = 0
                _liveliness(net, st, r, False, t)
            elif kind == CH_RESTART:
                _event(evi, evf, st, n, E_RESTART, r, pl.ch_resume[c], 0, 0, 0.0)
                _restart(net, st, r, pl.ch_resume[c] == 1)
                st.status[r] = UP
                _liveliness(net, st, r, True, t)
            elif kind == CH_PAUSE:
                st.status[r] = PAUSED
                _event(evi, evf, st, n, E_PAUSE, r, 0, 0, 0, 0.0)
            else:
                st.status[r] = UP
                _event(evi, evf, st, n, E_UNPAUSE, r, 0, 0, 0, 0.0)
            st.ints[0] = c + 1
        for j in range(N):
            if st.status[j] == UP:
                _deliver(net, st, pool, evi, evf, j, n, t, work)
        rk = n // net.record_every if n % net.record_every == 0 else -1
        for i in range(N):
            if st.status[i] == UP:
                st.ints[2] += _step(fl, net, pl, st, pool, evi, evf, i, n, rec, rk, work)
            elif st.status[i] == PAUSED and rk >= 0 and st.has_eval[i]:
                ev = st.ev_last
                _record(fl, rec, rk, i, st.y[0, i], st.y[1, i], st.y[2, i], st.y[3, i], st.y[4, i], st.y[5, i],
                        ev[0, i], ev[1, i], ev[2, i], ev[3, i], ev[4, i], ev[5, i], ev[6, i])
    return n1
