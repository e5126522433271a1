"""The fate of one message as a pure function of (root seed, directed link, sequence number, fault kind).

Every random decision the fault model makes about a message (lost or not, its delay,
duplicated or not, held back or not) is a uniform in [0, 1) drawn from a counter-based
generator (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3", SC'11): a keyed
hash of the message's identity, not the next number of a sequential stream.  So every
engine (the robot process's receive path, the RobotNode netsim, the compiled netsim)
gives the same fate to the same message, in any order of arrival and across restarts.

The hash is splitmix64's finaliser (Steele, Lea, Flood, "Fast splittable pseudorandom
number generators", OOPSLA 2014):

    seed_key  = splitmix64(seed)                         once per run
    link_key  = blake2b-64("sender->receiver")           once per directed link
    msg_key   = splitmix64(splitmix64(seed_key ^ link_key) ^ seq)
    u(stream) = top 53 bits of splitmix64(msg_key ^ splitmix64(stream)) / 2^53     in [0, 1)

with one stream number per fault kind, per fault of that kind (its index in the
schedule), per copy (0, or 1 for a duplicate's second copy) and per draw (0, 1).

Gilbert-Elliott bursts stay a Markov chain, over a link's sequence numbers: the chain is
good at seq 0 and moves from seq k to k + 1 with the uniform u(GE_MOVE) of seq k, so its
state at seq k depends on the seed, the link and k only; a message is lost with the
uniform u(GE_LOSS) of its own seq, in the state of its own seq.

Delays: uniform jitter is delay + jitter (2 u - 1); normal jitter uses Box-Muller
(delay + jitter sqrt(-2 ln(1 - u0)) cos(2 pi u1), exact for any pair of uniforms, no
rejection, so one message always takes exactly two draws); exponential jitter is the
inverse CDF, delay - jitter ln(1 - u0).

Every function marked `@law` is plain Python on ints and floats here (integers kept in
[0, 2^64) by `u64`) and compiles with numba from the same source (`register_numba`
gives `u64` its uint64 meaning there).
"""

from __future__ import annotations

import hashlib
import math

from agent.jit import law

MASK64 = 0xFFFF_FFFF_FFFF_FFFF
GOLDEN = 0x9E37_79B9_7F4A_7C15  # splitmix64's increment, 2^64 / golden ratio
MIX1 = 0xBF58_476D_1CE4_E5B9
MIX2 = 0x94D0_49BB_1331_11EB
TWO_M53 = 1.0 / 9007199254740992.0  # 2^-53

# fault kinds: the first word of a stream number
LOSS, GE_MOVE, GE_LOSS, DUPLICATE, DELAY, REORDER = 1, 2, 3, 4, 5, 6
# delay distributions, as codes (agent.faults.DISTRIBUTIONS in order)
NONE, UNIFORM, NORMAL, EXPONENTIAL = 0, 1, 2, 3


def u64(x):
    """x as an unsigned 64-bit integer: x mod 2^64 for a Python int; numpy.uint64(x) in compiled code."""
    return x & MASK64


def name_key(name: str) -> int:
    """A 64-bit key for a name (a directed link "r1->r2"): computed once per link, outside any kernel."""
    return int.from_bytes(hashlib.blake2b(name.encode(), digest_size=8).digest(), "big")


@law
def splitmix64(z):
    """splitmix64's output function of state z (one step of its Weyl sequence, then the finaliser)."""
    z = (z + GOLDEN) & MASK64
    z = ((z ^ (z >> 30)) * MIX1) & MASK64
    z = ((z ^ (z >> 27)) * MIX2) & MASK64
    return z ^ (z >> 31)


@law
def seed_key(seed):
    """The root seed, mixed once."""
    return splitmix64(u64(seed))


@law
def message_key(seed_k, link_k, seq):
    """The key of one message: (root seed, directed link, sequence number)."""
    return splitmix64(splitmix64(seed_k ^ link_k) ^ u64(seq))


@law
def stream(kind, index, copy, draw):
    """The stream number of one draw: fault kind, the fault's index among its kind, copy, draw."""
    return u64(kind * 281474976710656 + index * 65536 + copy * 256 + draw)  # kind << 48 | index << 16 | ...


@law
def uniform(msg_k, stream_no):
    """The uniform in [0, 1) of one message's stream: the top 53 bits of the hash."""
    return (splitmix64(msg_k ^ splitmix64(stream_no)) >> 11) * TWO_M53


@law
def draw(seed_k, link_k, seq, kind, index, copy, which):
    """One message's uniform for (fault kind, fault index, copy, draw)."""
    return uniform(message_key(seed_k, link_k, seq), stream(kind, index, copy, which))


@law
def delay_draw(delay_s, jitter_s, dist, u0, u1):
    """One delay fault's delay for one message, before the total is clipped at 0."""
    if jitter_s <= 0.0 or dist == NONE:
        return delay_s
    if dist == UNIFORM:
        return delay_s + jitter_s * (2.0 * u0 - 1.0)
    if dist == NORMAL:  # Box-Muller; 1 - u0 is in (0, 1], so the log is finite
        return delay_s + jitter_s * math.sqrt(-2.0 * math.log(1.0 - u0)) * math.cos(2.0 * math.pi * u1)
    return delay_s - jitter_s * math.log(1.0 - u0)  # exponential, mean jitter_s


@law
def ge_step(bad, p, r, u_move):
    """The Gilbert-Elliott chain from one seq to the next: good -> bad with p, bad -> good with r."""
    if bad:
        return not u_move < r
    return u_move < p


@law
def ge_advance(seed_k, link_k, index, p, r, seq_from, bad, seq_to):
    """The chain's state at seq_to, from its state `bad` at seq_from (seq_from <= seq_to)."""
    for k in range(seq_from, seq_to):
        bad = ge_step(bad, p, r, draw(seed_k, link_k, k, GE_MOVE, index, 0, 0))
    return bad


@law
def ge_lost(bad, loss_bad, loss_good, u_loss):
    """Lost in the state the message finds: 1-h in the bad state, 1-k in the good one (netem's gemodel)."""
    return u_loss < (loss_bad if bad else loss_good)


def register_numba(numba) -> None:
    """In compiled code `u64` is a cast to uint64 (called by the kernels that compile these laws)."""
    import numpy as np
    from numba.extending import overload

    if getattr(register_numba, "done", False):
        return

    @overload(u64)
    def _u64(x):
        return lambda x: np.uint64(x)

    register_numba.done = True


# -- the Gilbert-Elliott chain of one link, cached ---------------------------------------------
CHECKPOINT_EVERY = 4096  # seqs between two remembered states of a chain
MAX_ADVANCE = 1 << 21  # a seq this far past what the chain reached is a forged one: judged good, not cached


class GilbertElliottChain:
    """One Gilbert-Elliott fault's chain on one directed link: its state at any seq, computed forward
    from the last seq reached (or from the closest remembered state before an older seq)."""

    def __init__(self, seed_k: int, link_k: int, index: int, p: float, r: float) -> None:
        self.seed_k, self.link_k, self.index, self.p, self.r = seed_k, link_k, index, p, r
        self.seq = 0
        self.bad = False
        self.checkpoints: dict[int, bool] = {0: False}

    def _advance(self, seq_from: int, bad: bool, seq_to: int, remember: bool) -> bool:
        k = seq_from
        while k < seq_to:
            nxt = min(seq_to, (k // CHECKPOINT_EVERY + 1) * CHECKPOINT_EVERY)
            bad = ge_advance(self.seed_k, self.link_k, self.index, self.p, self.r, k, bad, nxt)
            k = nxt
            if remember and k % CHECKPOINT_EVERY == 0:
                self.checkpoints[k] = bad
        return bad

    def bad_at(self, seq: int) -> bool:
        if seq <= 0 or seq - self.seq > MAX_ADVANCE:
            return False
        if seq >= self.seq:
            self.bad = self._advance(self.seq, self.bad, seq, True)
            self.seq = seq
            return self.bad
        base = (seq // CHECKPOINT_EVERY) * CHECKPOINT_EVERY  # an older seq: from its checkpoint
        return self._advance(base, self.checkpoints[base], seq, False)
