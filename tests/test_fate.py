"""One fate per message (agent/fate.py): a pure function of (seed, directed link, seq, fault kind).

Properties on any input (hypothesis): the same message gets the same fate whatever the order
in which messages are asked about, and from a restarted channel; the loss rate of Bernoulli
loss and the long-run loss of a Gilbert-Elliott chain are within their statistical bounds.
The laws are also compiled with numba and must give the very same numbers.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent import fate as FT
from agent.faults import (Delay, Duplicate, FaultSchedule, GilbertElliott, GilbertElliottState, Links, LinkChannel,
                          Loss, Reorder, Window, link_key)

LINKS = [("r1", "r2"), ("r2", "r1"), ("r2", "r3"), ("r10", "r1")]
MIXED = FaultSchedule(
    delays=(Delay(Window(), Links.all(), 0.05, 0.01, "uniform"), Delay(Window(1.0, 3.0), Links.all(), 0.0, 0.02, "normal"),
            Delay(Window(), Links.of("r1->r2"), 0.01, 0.005, "exponential")),
    losses=(Loss(Window(), Links.all(), 0.2),),
    bursts=(GilbertElliott(Window(), Links.all(), 0.05, 0.2, 1.0, 0.0),
            GilbertElliott(Window(2.0, 4.0), Links.of("r2<->r3"), 0.3, 0.3, 0.7, 0.1)),
    duplicates_=(Duplicate(Window(), Links.all(), 0.3),),
    reorders=(Reorder(Window(), Links.all(), 0.2, 0.04),))

messages = st.lists(st.tuples(st.sampled_from(LINKS), st.integers(1, 3000), st.floats(0.0, 5.0)), min_size=1,
                    max_size=60)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**63 - 1), msgs=messages, order=st.randoms(use_true_random=False))
def test_same_message_same_fate_in_any_order(seed, msgs, order):
    def fates(seq_of_msgs):
        chans = {l: LinkChannel(MIXED, l, seed) for l in LINKS}
        return {(l, q, t): chans[l].fate(t, q) for l, q, t in seq_of_msgs}

    forward = fates(msgs)
    shuffled = list(msgs)
    order.shuffle(shuffled)
    assert fates(shuffled) == forward
    assert fates(sorted(msgs, key=lambda m: -m[1])) == forward  # every message out of order


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32), cut_at=st.integers(1, 400), n=st.integers(1, 400))
def test_restarted_channel_gives_the_same_fates(seed, cut_at, n):
    link = ("r2", "r3")
    whole = LinkChannel(MIXED, link, seed)
    expected = [whole.fate(2.5, q) for q in range(1, cut_at + n)]
    first = LinkChannel(MIXED, link, seed)
    got = [first.fate(2.5, q) for q in range(1, cut_at)]
    restarted = LinkChannel(MIXED, link, seed)  # a new process: nothing carried over
    got += [restarted.fate(2.5, q) for q in range(cut_at, cut_at + n)]
    assert got == expected


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**63 - 1), p=st.floats(0.01, 0.99), link=st.sampled_from(LINKS))
def test_loss_rate_within_binomial_bounds(seed, p, link):
    s = FaultSchedule(losses=(Loss(Window(), Links.all(), p),))
    ch, n = LinkChannel(s, link, seed), 4000
    lost = sum(ch.fate(0.0, q).dropped == "loss" for q in range(1, n + 1))
    assert abs(lost / n - p) <= 5.0 * math.sqrt(p * (1 - p) / n)  # 5 sigma: false alarm ~ 6e-7 per example


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**63 - 1), p=st.floats(0.02, 0.3), r=st.floats(0.1, 0.6), h=st.floats(0.5, 1.0),
       k=st.floats(0.0, 0.2))
def test_gilbert_elliott_stationary_loss_within_bounds(seed, p, r, h, k):
    ge = GilbertElliott(Window(), Links.all(), p, r, h, k)
    st_ = GilbertElliottState(FT.seed_key(seed), link_key(("r1", "r2")))
    n = 20000
    lost = np.fromiter((st_.lost(0, ge, q) for q in range(1, n + 1)), bool, n)
    pi = ge.stationary_loss
    var = pi * (1 - pi)
    # correlated samples: the chain's autocorrelation rho = 1 - p - r inflates the variance of the
    # mean of the state by (1 + rho) / (1 - rho) (a bound for the loss indicator as well)
    rho = 1.0 - p - r
    inflate = (1.0 + abs(rho)) / (1.0 - abs(rho))
    assert abs(lost.mean() - pi) <= 5.0 * math.sqrt(var * inflate / n) + 1e-9


def test_chain_state_at_a_seq_does_not_depend_on_the_path_to_it():
    ge = GilbertElliott(Window(), Links.all(), 0.1, 0.2)
    a = GilbertElliottState(FT.seed_key(3), link_key(("r1", "r2")))
    forward = [a.lost(0, ge, q) for q in range(1, 10001)]
    b = GilbertElliottState(FT.seed_key(3), link_key(("r1", "r2")))
    b.lost(0, ge, 9000)  # far ahead first (checkpoints on the way), then back, out of order, over the checkpoints
    sample = [*range(1, 10001, 97), *range(4090, 4102), *range(8186, 8198)]
    random.Random(1).shuffle(sample)
    assert [b.lost(0, ge, q) for q in sample] == [forward[q - 1] for q in sample]
    assert sum(forward) > 100  # the chain did go bad


def test_a_forged_seq_far_ahead_costs_nothing_and_is_judged_good():
    ge = GilbertElliott(Window(), Links.all(), 0.5, 0.01)
    c = FT.GilbertElliottChain(FT.seed_key(1), 5, 0, ge.p, ge.r)
    assert c.bad_at(2**62) is False and c.seq == 0


@pytest.mark.parametrize("seed,link,seq,kind,index,copy,which", [
    (0, ("r1", "r2"), 1, FT.LOSS, 0, 0, 0), (2**63 - 1, ("r2", "r1"), 10**9, FT.DELAY, 3, 1, 1),
    (12345, ("a", "b"), 0, FT.GE_MOVE, 1, 0, 0), (7, ("r10", "r1"), 2**40, FT.REORDER, 0, 1, 0)])
def test_compiled_draws_are_the_same_numbers(seed, link, seq, kind, index, copy, which):
    numba = pytest.importorskip("numba")
    from agent.jit import compile_laws
    compile_laws()
    FT.register_numba(numba)

    @numba.njit
    def drawn(seed, lk, seq, kind, index, copy, which):
        sk = FT.seed_key(seed)
        u = FT.draw(sk, FT.u64(lk), seq, kind, index, copy, which)
        bad = FT.ge_advance(sk, FT.u64(lk), index, 0.3, 0.2, 0, False, 50)
        return u, bad, FT.delay_draw(0.05, 0.01, FT.NORMAL, u, 1.0 - u)

    lk = link_key(link)
    sk = FT.seed_key(seed)
    u = FT.draw(sk, lk, seq, kind, index, copy, which)
    assert 0.0 <= u < 1.0
    assert drawn(seed, np.uint64(lk), seq, kind, index, copy, which) == (
        u, FT.ge_advance(sk, lk, index, 0.3, 0.2, 0, False, 50), FT.delay_draw(0.05, 0.01, FT.NORMAL, u, 1.0 - u))
