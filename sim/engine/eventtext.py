"""The text of the compiled netsim's events: its records, as `sim.results.rundir.write_events` writes them.

`format_details` writes the details of the two kinds of nearly every record (a delay per delayed
copy, a drop per lost message) as one text, for `CompiledResult.events`; `format_csv` writes whole
events.csv lines of the common kinds (delay, drop, duplicate, reorder, messages_dropped), in one
piece or in chunks over the cores (`format_csv_chunks`), so that no Python object is made per event.
`micro_round` is f"{v:.6f}" exactly (tests/test_netkernel.py)."""

from __future__ import annotations

import math

import numpy as np

from sim.engine.netkernel import (E_DELAY, E_DROP, E_DROPS, E_DROPS_PART, E_DUPLICATE, E_REORDER, inline, njit,
                                  parallel_njit, prange)


@inline
def _put_int(out, w, x):
    """The decimal digits of x >= 0 at out[w:], as str(x); returns the position after them."""
    if x == 0:
        out[w] = 48
        return w + 1
    m = 0
    y = x
    while y > 0:
        y //= 10
        m += 1
    for k in range(m):
        out[w + m - 1 - k] = 48 + x % 10
        x //= 10
    return w + m


@njit
def micro_round(v):
    """v * 10^6 rounded to the nearest integer, ties to even, of v's exact binary value (0 <= v < 9e9):
    the digits of f"{v:.6f}" (correctly rounded, as CPython's).  The product v 10^6 is split exactly
    into p + err (Dekker's product: 10^6 has 14 significant bits, so no split of it is needed); the
    fraction p - floor(p) is exact and, unless it is exactly one half, at least an ulp of p away from
    one half, farther than |err| <= ulp(p) / 2."""
    p = v * 1e6
    c = 134217729.0 * v  # Veltkamp's split of v into 26 + 27 bits
    vh = c - (c - v)
    vl = v - vh
    err = (vh * 1e6 - p) + vl * 1e6
    k = math.floor(p)
    r = p - k
    ki = np.int64(k)
    if r > 0.5 or (r == 0.5 and (err > 0.0 or (err == 0.0 and ki % 2 == 1))):
        ki += 1
    return ki


@njit
def format_details(evi, evf, prefix, prefix_ptr, out):
    """The detail of every delay ("{link} seq={seq} {delay:.6f}") and drop ("{link} seq={seq} loss|burst")
    record into out as UTF-8, one line per record (empty for the other kinds); prefix[prefix_ptr[p]:
    prefix_ptr[p + 1]] is link p's "{link} seq=".  Returns the length written."""
    w = 0
    for e in range(evi.shape[0]):
        kind = evi[e, 1]
        if kind == E_DELAY or kind == E_DROP:
            p = evi[e, 3]
            for a in range(prefix_ptr[p], prefix_ptr[p + 1]):
                out[w] = prefix[a]
                w += 1
            w = _put_int(out, w, evi[e, 4])
            out[w] = 32
            w += 1
            if kind == E_DELAY:
                k = micro_round(evf[e])
                w = _put_int(out, w, k // 1000000)
                out[w] = 46
                w += 1
                frac = k % 1000000
                for d in range(6):
                    out[w + 5 - d] = 48 + frac % 10
                    frac //= 10
                w += 6
            elif evi[e, 5] == 1:
                for ch in (108, 111, 115, 115):  # loss
                    out[w] = ch
                    w += 1
            else:
                for ch in (98, 117, 114, 115, 116):  # burst
                    out[w] = ch
                    w += 1
        out[w] = 10
        w += 1
    return w


CSV_KINDS = (E_DELAY, E_DROP, E_DUPLICATE, E_REORDER, E_DROPS, E_DROPS_PART)  # what `format_csv` writes


@inline
def _digit_count(x):
    """The count of decimal digits of x >= 0 (1 for 0)."""
    m = 1
    while x >= 10:
        x //= 10
        m += 1
    return m


@inline
def _put_text(out, w, text, ptr, k):
    a, b = ptr[k], ptr[k + 1]
    out[w:w + b - a] = text[a:b]
    return w + b - a


@inline
def _put_drops(out, w, evi, e, names, names_ptr, name_rank, reasons, reasons_ptr, order):
    """messages_dropped's detail from its part records e + 1, ...: "{sender}: {reason}={k} ...; ..." by
    sender name, then reason (sim/engine/netcompiled.py's close_drops); returns (position, parts)."""
    m = 0
    while e + 1 + m < evi.shape[0] and evi[e + 1 + m, 1] == E_DROPS_PART:
        v = e + 1 + m
        b = m - 1
        while b >= 0 and (name_rank[evi[order[b], 3]] > name_rank[evi[v, 3]] or (
                evi[order[b], 3] == evi[v, 3] and evi[order[b], 4] > evi[v, 4])):
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = v
        m += 1
    for a in range(m):
        r = order[a]
        if a > 0:
            out[w] = 59 if evi[r, 3] != evi[order[a - 1], 3] else 32  # "; " between senders, " " between reasons
            w += 1
            if evi[r, 3] != evi[order[a - 1], 3]:
                out[w] = 32
                w += 1
        if a == 0 or evi[r, 3] != evi[order[a - 1], 3]:
            w = _put_text(out, w, names, names_ptr, evi[r, 3])
            out[w] = 58
            out[w + 1] = 32
            w += 2
        w = _put_text(out, w, reasons, reasons_ptr, evi[r, 4])
        out[w] = 61
        w = _put_int(out, w + 1, evi[r, 5])
    return w, m


@njit
def format_csv(evi, evf, lo, hi, w, dt, kinds, kinds_ptr, names, names_ptr, prefix, prefix_ptr, name_rank, reasons,
               reasons_ptr, out, other, other_at, order):
    """The events.csv lines (rundir.write_events's, "{t:.6f},{kind},{robot},{detail}\n") of every
    CSV_KINDS record e in lo .. hi - 1 into out from w on, as ASCII.  A record of another kind writes
    nothing: its index goes to other[k] and the position of its line to other_at[k] (the caller puts
    its line in there); order is scratch, as long as the records.  kinds[kinds_ptr[k]:kinds_ptr[k + 1]] is
    kind k's name, names the robots', prefix link p's "{link} seq=", reasons the node-side drop
    reasons' (none of them needs quoting).  The details: delay "{link} seq={seq} {delay:.6f}", drop
    "{link} seq={seq} loss|burst", duplicate "{link} seq={seq}", reorder "{link} seq={seq} held",
    messages_dropped `_put_drops`'s.  Returns (the position after the last line, the count of
    others), or (-1, 0) if a time or delay is beyond micro_round's range."""
    no = 0
    e = lo
    tick, tick_at, tick_len = -1, 0, 0  # the last tick whose time was written, where, its length
    while e < hi:
        kind = evi[e, 1]
        if kind != E_DELAY and kind != E_DROP and kind != E_DUPLICATE and kind != E_REORDER and kind != E_DROPS:
            other[no] = e
            other_at[no] = w
            no += 1
            e += 1
            continue
        t = evi[e, 0] * dt
        v = evf[e]
        if not t < 9e9 or (kind == E_DELAY and not (0.0 <= v < 9e9)):
            return -1, 0
        if evi[e, 0] == tick and tick_len > 0:  # the tick's time, as its previous event's line began
            for a in range(tick_len):
                out[w + a] = out[tick_at + a]
        # written out by hand, as in _sends: a helper handed `out` would cost its reference count per call
        for field in range(2 if kind == E_DELAY else 1):  # t, and the delay
            if field == 0 and evi[e, 0] == tick and tick_len > 0:
                w += tick_len
                field_done = True
            else:
                field_done = False
            if not field_done:
                if field == 0:
                    tick, tick_at = evi[e, 0], w
                k = micro_round(t if field == 0 else v)
                x = k // 1000000
                m = _digit_count(x)
                for d in range(m):
                    out[w + m - 1 - d] = 48 + x % 10
                    x //= 10
                out[w + m] = 46
                frac = k % 1000000
                for d in range(6):
                    out[w + m + 6 - d] = 48 + frac % 10
                    frac //= 10
                w += m + 7
                if field == 0:
                    tick_len = w - tick_at
            if field == 0:
                out[w] = 44
                w += 1
                for a in range(kinds_ptr[kind], kinds_ptr[kind + 1]):
                    out[w] = kinds[a]
                    w += 1
                out[w] = 44
                w += 1
                r = evi[e, 2]
                for a in range(names_ptr[r], names_ptr[r + 1]):
                    out[w] = names[a]
                    w += 1
                out[w] = 44
                w += 1
                if kind == E_DROPS:
                    break
                p = evi[e, 3]
                for a in range(prefix_ptr[p], prefix_ptr[p + 1]):
                    out[w] = prefix[a]
                    w += 1
                x = evi[e, 4]
                m = _digit_count(x)
                for d in range(m):
                    out[w + m - 1 - d] = 48 + x % 10
                    x //= 10
                w += m
                if kind == E_DELAY:
                    out[w] = 32
                    w += 1
        if kind == E_DROPS:
            w, m = _put_drops(out, w, evi, e, names, names_ptr, name_rank, reasons, reasons_ptr, order)
            e += m
        elif kind == E_DROP:
            out[w] = 32
            if evi[e, 5] == 1:
                out[w + 1], out[w + 2], out[w + 3], out[w + 4] = 108, 111, 115, 115  # loss
                w += 5
            else:
                out[w + 1], out[w + 2], out[w + 3], out[w + 4], out[w + 5] = 98, 117, 114, 115, 116  # burst
                w += 6
        elif kind == E_REORDER:
            out[w], out[w + 1], out[w + 2], out[w + 3], out[w + 4] = 32, 104, 101, 108, 100  # " held"
            w += 5
        out[w] = 10
        w += 1
        e += 1
    return w, no


@parallel_njit
def format_csv_chunks(evi, evf, bounds, starts, dt, kinds, kinds_ptr, names, names_ptr, prefix, prefix_ptr, name_rank,
                      reasons, reasons_ptr, out, other, other_at, order, ends, n_other):
    """`format_csv` of the records bounds[c] .. bounds[c + 1] - 1 from out[starts[c]] on, each chunk c on
    its own thread (no chunk starts inside a messages_dropped record's parts): ends[c] and n_other[c]
    are what format_csv returned for it, its others at other[bounds[c]:], other_at[bounds[c]:]."""
    for c in prange(bounds.shape[0] - 1):
        lo, hi = bounds[c], bounds[c + 1]
        ends[c], n_other[c] = format_csv(evi, evf, lo, hi, starts[c], dt, kinds, kinds_ptr, names, names_ptr, prefix,
                                         prefix_ptr, name_rank, reasons, reasons_ptr, out, other[lo:hi],
                                         other_at[lo:hi], order[lo:hi])


@njit
def move_left(out, to, lo, hi):
    """out[lo:hi] moved to out[to:] (to <= lo: byte by byte forward is right); returns the end there."""
    for a in range(hi - lo):
        out[to + a] = out[lo + a]
    return to + hi - lo
