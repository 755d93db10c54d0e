"""Carry per-pair state across neighbour-list rebuilds (DESIGN §5).

The pair list holds each unordered pair once with i < j (jax-md OrderedSparse), so a pair
keeps its orientation across rebuilds and vector state needs no sign change. Old pairs are
sorted lexicographically by (i, j) and every new pair looks its key up by a vectorised
binary search on the two int32 keys (no i·N + j product, so no int64 is needed for large N).
Pairs not found start from the law's initial state (zeros).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def _lower_bound(si, sj, qi, qj):
    """First position p with (si[p], sj[p]) >= (qi, qj) in the sorted keys."""
    C = si.shape[0]
    lo = jnp.zeros(qi.shape, jnp.int32)
    hi = jnp.full(qi.shape, C, jnp.int32)

    def body(_, lohi):
        lo, hi = lohi
        mid = (lo + hi) // 2
        mc = jnp.minimum(mid, C - 1)
        a, b = si[mc], sj[mc]
        less = (a < qi) | ((a == qi) & (b < qj))
        go = lo < hi
        return jnp.where(go & less, mid + 1, lo), jnp.where(go & ~less, mid, hi)

    lo, hi = jax.lax.fori_loop(0, max(1, math.ceil(math.log2(C + 1))), body, (lo, hi))
    return lo


def match_pairs(old_idx, new_idx, N):
    """For each new pair, (source column in the old list, found flag)."""
    oi, oj = old_idx[0], old_idx[1]
    order = jnp.lexsort((oj, oi))
    si, sj = oi[order], oj[order]
    ni, nj = new_idx[0], new_idx[1]
    pos = jnp.minimum(_lower_bound(si, sj, ni, nj), si.shape[0] - 1)
    found = (si[pos] == ni) & (sj[pos] == nj) & (ni < N)
    return order[pos], found


def remap(old_idx, new_idx, state, N):
    """Per-pair ``state`` (dict of (C_old, ...) arrays) re-aligned to ``new_idx``."""
    if not state:
        return state
    src, found = match_pairs(old_idx, new_idx, N)

    def take(v):
        f = found.reshape(found.shape + (1,) * (v.ndim - 1))
        return jnp.where(f, v[src], jnp.zeros((), v.dtype))

    return {k: take(v) for k, v in state.items()}
