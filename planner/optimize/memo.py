"""A full optimisation's rollouts flown once each (the search of docs/method.md §6.6).

Within one search (flowtrack.planner.optimize.pso_kernel.search_packed) the problem stays the
same, so a candidate's cost and J_avoid depend on its coefficients alone: the same bits however
the candidates are batched (flowtrack.planner.optimize.chunks).  Yet the search meets many a
candidate twice: the swarm's first batch holds the best points of the screen, and the compass
refinement steps onto its own start where a bound clips the step, and back onto earlier
candidates.  :func:`evaluate_memo` looks every candidate up by its exact bits in a table of
the search's earlier ones and flies only those it has not seen, so the search's choices, its
counts and every later cycle are the same bits, for fewer rollouts.

The table is kept by the caller between searches (:func:`memo_table`, one per number of
decision variables D) and emptied per search by a new stamp (:func:`memo_begin`), not cleared.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flowtrack.planner.optimize.chunks import evaluate_chunks

MEMO_SLOTS = 4096
"""Slots of the table (a power of two); at most half are filled, then further candidates are
flown without being kept (a search of so many rollouts is a small problem)."""

_HASH_SEED = -7046029254386353131  # 0x9E3779B97F4A7C15 as a signed 64-bit integer
_HASH_MUL = 1099511628211  # the 64-bit FNV prime

# The table's arrays, in order (a plain tuple crosses into numba typed in C):
# keys (S, D) int64 the candidates' bits; vals (S, 2) their cost and J_avoid; stamp (S,) the
# search that filled the slot; bstamp (S,) the batch that claimed it, bj (S,) its row in that
# batch's flown candidates; ctr (3,) (search, batch, filled slots); kbuf (D,) one candidate;
# then per batch of at most ``cap`` candidates: where (cap,) each one's flown row (≥ 0) or
# −1 − its slot, claim (cap,) the slot of each flown row (−1: not kept), Xc (cap, D) the flown
# candidates, tmp (2, cap) their costs and J_avoid.


@njit(cache=True)
def memo_table(D, cap):
    """An empty table for candidates of D decision variables, batches of at most ``cap``
    (from Python once per D, or inside a kernel)."""
    S = MEMO_SLOTS
    return (
        np.zeros((S, D), np.int64),
        np.zeros((S, 2)),
        np.full(S, -1, np.int64),
        np.full(S, -1, np.int64),
        np.zeros(S, np.int64),
        np.zeros(3, np.int64),
        np.zeros(D),
        np.zeros(cap, np.int64),
        np.zeros(cap, np.int64),
        np.zeros((cap, D)),
        np.zeros((2, cap)),
    )


@njit(cache=True)
def memo_begin(memo):
    """Empty the table for a new search (a new stamp: no slot of an earlier search counts)."""
    ctr = memo[5]
    ctr[0] += 1
    ctr[2] = 0


@njit(cache=True, inline="always")
def _slot(keys, stamp, sid, kbits, mask):
    """The slot holding ``kbits`` in this search, or the free slot where it would go."""
    D = kbits.shape[0]
    h = np.int64(_HASH_SEED)
    for d in range(D):
        h = (h ^ kbits[d]) * np.int64(_HASH_MUL)
    h = h ^ (h >> 29)
    s = h & mask
    while stamp[s] == sid:
        same = True
        for d in range(D):
            if keys[s, d] != kbits[d]:
                same = False
                break
        if same:
            return s
        s = (s + 1) & mask
    return s


@njit(cache=True, inline="always")
def evaluate_memo(X, pp, ws, memo):
    """flowtrack.planner.optimize.chunks.evaluate_chunks of the candidates X (P, D) into
    ``ws.out`` (2, P), flying only those this search has not flown yet (``memo``: a
    :func:`memo_table`, begun by :func:`memo_begin`); the others' cost and J_avoid come from
    the table (the same bits: the problem is the search's, and a cost does not depend on the
    batch).  Inlined into the search's steps, as they are into search_packed: compiled apart,
    it would cost one more optimisation of the whole rollout (cold compile time)."""
    keys, vals, stamp, bstamp, bj, ctr, kbuf, where, claim, Xc, tmp = memo
    P, D = X.shape
    S = stamp.shape[0]
    mask = np.int64(S - 1)
    sid = ctr[0]
    ctr[1] += 1
    bid = ctr[1]
    kbits = kbuf.view(np.int64)
    nc = 0
    for k in range(P):
        for d in range(D):
            kbuf[d] = X[k, d]
        s = _slot(keys, stamp, sid, kbits, mask)
        if stamp[s] == sid:  # seen: in an earlier batch, or earlier in this one
            where[k] = bj[s] if bstamp[s] == bid else -1 - s
            continue
        for d in range(D):
            Xc[nc, d] = X[k, d]
        claim[nc] = -1
        if 2 * ctr[2] < S:  # room: keep it
            stamp[s] = sid
            bstamp[s] = bid
            bj[s] = nc
            for d in range(D):
                keys[s, d] = kbits[d]
            claim[nc] = s
            ctr[2] += 1
        where[k] = nc
        nc += 1
    if nc > 0:
        evaluate_chunks(Xc[:nc], pp, ws)
    out = ws.out
    for j in range(nc):
        tmp[0, j] = out[0, j]
        tmp[1, j] = out[1, j]
        s = claim[j]
        if s >= 0:
            vals[s, 0] = out[0, j]
            vals[s, 1] = out[1, j]
    for k in range(P):
        w = where[k]
        if w >= 0:
            out[0, k] = tmp[0, w]
            out[1, k] = tmp[1, w]
        else:
            out[0, k] = vals[-1 - w, 0]
            out[1, k] = vals[-1 - w, 1]
