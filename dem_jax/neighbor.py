"""Neighbour lists (thesis §2.3.7.1) over jax-md, with per-pair state carried across rebuilds.

The list (jax-md ``OrderedSparse``: each unordered pair once, i < j, padded with N) holds
the pairs whose centres are closer than cutoff + skin. It is allocated on the host and
updated inside jit. We decide ourselves when to rebuild (largest displacement since the
last build > skin/2, or every n_regen steps) so that the rebuild is known and the pair state
can be remapped by pair key in the same branch. Overflow (pair capacity or cell capacity)
is reported by jax-md as data; the host driver re-allocates and redoes the chunk.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.util
import sys

import jax
import jax.numpy as jnp
import numpy as np


def _import_partition():
    """``jax_md.partition`` without running jax-md's package ``__init__``, which imports every
    jax-md module (``rigid_body``, ``energy`` and its neural networks: about 11 s) although we
    use only the neighbour lists (``partition`` needs ``space``, ``util``, ``dataclasses``).

    If jax_md is not imported yet it is registered unexecuted, with a module ``__getattr__``
    that imports a submodule on first access, so ``import jax_md; jax_md.energy`` and
    ``from jax_md import energy`` still work in the same process (the package ``__init__``
    only imports its submodules)."""
    if "jax_md" not in sys.modules:
        spec = importlib.util.find_spec("jax_md")
        if spec is not None and spec.submodule_search_locations is not None:
            pkg = importlib.util.module_from_spec(spec)

            def __getattr__(name):
                if name.startswith("__"):
                    raise AttributeError(name)
                try:
                    return importlib.import_module(f"jax_md.{name}")
                except ModuleNotFoundError as e:
                    if e.name != f"jax_md.{name}":
                        raise
                    raise AttributeError(f"module 'jax_md' has no attribute {name!r}") from None

            pkg.__getattr__ = __getattr__
            sys.modules["jax_md"] = pkg
    return importlib.import_module("jax_md.partition")


partition = _import_partition()

from . import history
from .laws.geometry import vdot


@functools.lru_cache(maxsize=64)
def _neighbor_fns(space, r_list, capacity_multiplier):
    """jax-md neighbour functions, cached per (space, list radius, multiplier) so that the
    static fields of the NeighborList are identical objects between calls."""
    L = space.length.copy()
    # jax-md needs >= 3 cells per side for its cell list; pad free axes (harmless there).
    for a in range(space.dim):
        if not space.periodic[a]:
            L[a] = max(L[a], 3.0 * r_list * 1.001)
    use_cells = bool(np.all(L >= 3.0 * r_list))

    def displacement(ra, rb, **kw):
        return space.displacement(ra, rb)

    return partition.neighbor_list(
        displacement,
        jnp.asarray(L),
        r_cutoff=r_list,
        dr_threshold=0.0,  # always rebuild when asked: we test the displacement ourselves
        capacity_multiplier=capacity_multiplier,
        disable_cell_list=not use_cells,
        format=partition.OrderedSparse,
    )


def neighbor_fns(model, capacity_multiplier=None):
    cm = model.capacity_multiplier if capacity_multiplier is None else capacity_multiplier
    return _neighbor_fns(model.space, float(model.cutoff + model.skin), float(cm))


def _shifted(model, x):
    return x - jnp.asarray(model.space.lo, x.dtype)


_CELL_FNS = {}


def allocate(model, x, capacity_multiplier=None, min_capacity=None):
    """Allocate a list on the host for positions ``x`` (not jittable).

    The capacity is jax-md's (pairs now × multiplier), raised to ``min_capacity`` (default
    N, so that a dilute start with no pair in range still has room) by padding with empty
    slots. jax-md builds a new cell-list closure at every allocation; it is a static field
    of the list, so we swap in one shared closure per configuration: lists allocated for the
    same model then have identical static fields (no recompilation, checkpoints reload).
    """
    cm = model.capacity_multiplier if capacity_multiplier is None else capacity_multiplier
    fns = neighbor_fns(model, cm)
    nbrs = fns.allocate(jax.lax.stop_gradient(_shifted(model, x)))
    N = x.shape[0]
    C = nbrs.idx.shape[1]
    limit = N * (N - 1) // 2
    if nbrs.cell_list_capacity is not None:  # jax-md's candidate buffer bounds the list
        limit = min(limit, N * 3**model.dim * nbrs.cell_list_capacity)
    target = min(max(C, N if min_capacity is None else int(min_capacity)), limit)
    if target > C:
        pad = jnp.full((2, target - C), N, nbrs.idx.dtype)
        nbrs = dataclasses.replace(nbrs, idx=jnp.concatenate([nbrs.idx, pad], axis=1),
                                   max_occupancy=target)
    if nbrs.cell_list_fn is not None:
        key = (model.space, float(model.cutoff + model.skin), float(cm), float(np.max(nbrs.cell_size)))
        nbrs = dataclasses.replace(nbrs, cell_list_fn=_CELL_FNS.setdefault(key, nbrs.cell_list_fn))
    return nbrs


def capacity(nbrs) -> int:
    return int(nbrs.idx.shape[1])


def overflowed(nbrs) -> bool:
    return bool(nbrs.did_buffer_overflow)


def needs_rebuild(model, nbrs, xs, since_rebuild):
    """Rebuild test on positions ``xs`` already shifted to the list's frame (x − lo)."""
    d = model.space.displacement(xs, nbrs.reference_position)
    need = jnp.max(vdot(d, d)) > (0.5 * model.skin) ** 2
    if model.n_regen is not None:
        need = need | (since_rebuild + 1 >= model.n_regen)
    return need


def update(model, nbrs, x, pair_state, since_rebuild, radius=None):
    """Rebuild when needed and carry the pair state. Returns (nbrs, pair_state, rebuilt,
    released): with a liquid model, ``released`` (N,) is the liquid of the bridges that
    left the list at this rebuild, split onto their grains (eq. 3.4); otherwise None."""
    N = x.shape[0]
    xs = jax.lax.stop_gradient(_shifted(model, x))
    need = needs_rebuild(model, nbrs, xs, since_rebuild)
    wet = model.liquid is not None

    def rebuild(args):
        nb, ps = args[:2]
        new = nb.update(xs)
        # jax-md may return the reference in another precision (float32 grains under x64)
        new = dataclasses.replace(new, reference_position=new.reference_position.astype(
            nb.reference_position.dtype))
        out = (new, history.remap(nb.idx, new.idx, ps, N))
        if wet:
            from .liquid import released_by_drop
            out = out + (released_by_drop(nb.idx, new.idx, ps, radius, N),)
        return out

    def keep(args):
        if wet:
            return args[0], args[1], jnp.zeros((N,), x.dtype)
        return args

    out = jax.lax.cond(need, rebuild, keep, (nbrs, pair_state))
    released = out[2] if wet else None
    return out[0], out[1], need, released


def reallocate(model, nbrs, x, pair_state, capacity_multiplier, min_capacity=None):
    """Host-side: a new list at positions ``x`` (at least ``min_capacity`` slots) with the
    pair state carried over by pair key."""
    new = allocate(model, x, capacity_multiplier, min_capacity)
    ps = history.remap(nbrs.idx, new.idx, pair_state, x.shape[0])
    return new, ps
