"""What a run records per frame: the named fields of the state (:data:`FIELDS`), the
hashable observe function of a set of names (:func:`observer`), and per-pair frames kept
across neighbour-list re-allocations (padded with the list's empty slots)."""

from __future__ import annotations

import functools

import numpy as np


FIELDS = {
    "x": lambda s: s.particles.x,
    "v": lambda s: s.particles.v,
    "w": lambda s: s.particles.w,
    "a": lambda s: s.particles.a,
    "q": lambda s: s.particles.q,
    "t": lambda s: s.t,
    "wall_force": lambda s: s.wall_force,
    "wall_point": lambda s: s.walls.point,
    "wall_velocity": lambda s: s.walls.velocity,
    "wall_torque": lambda s: s.wall_torque,
    "clump_point": lambda s: None if s.clumps is None else s.clumps.point,
    "clump_force": lambda s: s.clump_force,
    "pair_idx": lambda s: s.nbrs.idx,
    "pair_force": lambda s: s.pair_out["force"],
    "pair_F_n": lambda s: s.pair_out["F_n"],
    "pair_bonded": lambda s: s.pair.get("bonded"),
    "pair_V": lambda s: s.pair.get("V"),
    "pair_joint": lambda s: s.pair.get("joint"),  # 1.0: intact solid joint
    "reserve": lambda s: s.liquid.get("reserve"),
    "liquid_total": lambda s: _liquid_total(s),
}


def _liquid_total(s):
    from .liquid import total
    return total(s) if s.liquid else None
DEFAULT_FIELDS = ("t", "x", "v", "w", "wall_force")


@functools.lru_cache(maxsize=None)
def observer(fields: tuple):
    """A hashable observe function returning {name: value} for names of :data:`FIELDS`."""
    bad = [f for f in fields if f not in FIELDS]
    if bad:
        raise ValueError(f"unknown output fields {bad}; accepted: {sorted(FIELDS)}")

    def observe(s):
        return {f: FIELDS[f](s) for f in fields}

    return observe


def _pair_fill(name, n):
    """Value of an empty slot of a per-pair field: the list's own sentinel index N for
    ``pair_idx``, 0 otherwise."""
    return n if name == "pair_idx" else 0


def _pad_pairs(name, a, n, shape):
    """Pad the per-pair field ``a`` (a frame or a block of frames) with empty slots up to
    ``shape`` (the capacity of the neighbour list only grows during a run)."""
    if not name.startswith("pair_") or shape is None or a.shape == tuple(shape):
        return a
    pad = [(0, int(t) - int(c)) for c, t in zip(a.shape, shape)]
    return np.pad(a, pad, constant_values=_pair_fill(name, n))


def _concat_frames(name, chunks, n):
    """Frames of the chunks of one run as one array; per-pair fields recorded before and
    after a list re-allocation are padded to the largest capacity with empty slots."""
    if not chunks or chunks[0] is None:
        return None
    if name.startswith("pair_"):
        shape = np.max([c.shape for c in chunks], axis=0)
        chunks = [_pad_pairs(name, c, n, (c.shape[0], *shape[1:])) for c in chunks]
    return np.concatenate(chunks)
