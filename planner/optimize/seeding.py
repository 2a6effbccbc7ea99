"""``numpy.random.default_rng(entropy)`` for a list of non-negative ints, reseeding one Generator.

The optimiser draws from a new Generator every full optimisation (docs/method.md §6.6,
"Determinism"): ``default_rng([seed, round(time_s·1000)])``.  Building one costs a
SeedSequence (its entropy pool hashed in Cython), a PCG64 and a Generator, several times more
inside a flight than in a tight loop, where their code stays in the caches.  The same state is
computed here by numpy's own algorithm (numpy/random/bit_generator.pyx: the pool of
4 words, ``hashmix``, ``mix`` and ``generate_state``; numpy/random/src/pcg64: the seeding of
PCG64) in one small kernel, and written into a Generator kept for reuse, so every number it
then draws is the one ``default_rng`` would draw (tests/planner/test_seeding.py, over thousands of
seeds and every kind of draw the optimiser makes).
"""

from __future__ import annotations

import numpy as np
from numba import njit

POOL_SIZE = 4
INIT_A = 0x43B0D7E5
MULT_A = 0x931E8875
INIT_B = 0x8B51F9DD
MULT_B = 0x58F38DED
MIX_MULT_L = 0xCA01F9DD
MIX_MULT_R = 0x4973F715
XSHIFT = 16
MASK32 = 0xFFFFFFFF
MASK128 = (1 << 128) - 1
PCG_MULTIPLIER_128 = (2549297995355413924 << 64) + 4865540595714422341


def entropy_words(values) -> list[int]:
    """The uint32 words SeedSequence makes of a sequence of non-negative ints (each int's
    little-endian 32-bit words, 0 as one word), concatenated."""
    words: list[int] = []
    for v in values:
        n = int(v)
        if n < 0:
            raise ValueError(f"seeding: entropy must be non-negative, not {n}")
        if n == 0:
            words.append(0)
        while n > 0:
            words.append(n & MASK32)
            n >>= 32
    return words


@njit(cache=True)
def _hashmix(value, h):
    """(hashed value, next hash constant); uint32 arithmetic in int64 with masks."""
    value = (value ^ h) & MASK32
    h = (h * MULT_A) & MASK32
    value = (value * h) & MASK32
    value ^= value >> XSHIFT
    return value, h


@njit(cache=True)
def _mix(x, y):
    result = (MIX_MULT_L * x - MIX_MULT_R * y) & MASK32
    result ^= result >> XSHIFT
    return result


@njit(cache=True)
def generate_state4(entropy, out):
    """SeedSequence(entropy).generate_state(4, np.uint64) as eight uint32 words into ``out``
    (int64 (8,), little-endian pairs): the pool mixed from ``entropy`` (int64 words < 2**32)."""
    pool = np.zeros(POOL_SIZE, np.int64)
    h = INIT_A
    n = entropy.shape[0]
    for i in range(POOL_SIZE):
        pool[i], h = _hashmix(entropy[i] if i < n else 0, h)
    for i_src in range(POOL_SIZE):
        for i_dst in range(POOL_SIZE):
            if i_src != i_dst:
                v, h = _hashmix(pool[i_src], h)
                pool[i_dst] = _mix(pool[i_dst], v)
    for i_src in range(POOL_SIZE, n):
        for i_dst in range(POOL_SIZE):
            v, h = _hashmix(entropy[i_src], h)
            pool[i_dst] = _mix(pool[i_dst], v)
    hb = INIT_B
    for i in range(8):
        d = (pool[i % POOL_SIZE] ^ hb) & MASK32
        hb = (hb * MULT_B) & MASK32
        d = (d * hb) & MASK32
        d ^= d >> XSHIFT
        out[i] = d


class ReseededGenerator:
    """One numpy Generator (PCG64) reseeded in place: :meth:`seeded` is
    ``np.random.default_rng(values)`` for a sequence of non-negative ints."""

    def __init__(self):
        self._bitgen = np.random.PCG64(0)
        self._generator = np.random.Generator(self._bitgen)
        self._words = np.zeros(8, np.int64)

    def seeded(self, values) -> np.random.Generator:
        """The Generator, in the state ``np.random.default_rng(list(values))`` starts in."""
        generate_state4(np.array(entropy_words(values), np.int64), self._words)
        w = [int(x) for x in self._words]
        seed = (((w[1] << 32) | w[0]) << 64) | ((w[3] << 32) | w[2])
        inc = (((w[5] << 32) | w[4]) << 64) | ((w[7] << 32) | w[6])
        # pcg_setseq_128_srandom_r: state 0, inc = 2·initseq + 1, one step, + initstate, one step.
        inc = ((inc << 1) | 1) & MASK128
        state = inc  # 0·multiplier + inc
        state = (state + seed) & MASK128
        state = (state * PCG_MULTIPLIER_128 + inc) & MASK128
        self._bitgen.state = {
            "bit_generator": "PCG64",
            "state": {"state": state, "inc": inc},
            "has_uint32": 0,
            "uinteger": 0,
        }
        return self._generator
