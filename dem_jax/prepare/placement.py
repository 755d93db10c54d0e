"""Lattice placement without overlap (cubic as in thesis §4.2.1, or hexagonal), filled from
the bottom of a region, jittered within each cell's ball."""

from __future__ import annotations

import numpy as np

PACKINGS = ("cubic", "hexagonal")


def _layer(a, k, packing, lo, hi):
    """Cells (K, len(lo)) of layer k in the horizontal box [lo, hi] of allowed centres.

    cubic: a square grid of step a centred in the box; hexagonal: triangular rows (step a,
    rows a√3/2 apart, every other row shifted by a/2), odd layers shifted by (a/2, a√3/6)
    (hcp stacking; in 2D: rows of step a, odd rows shifted by a/2)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(hi < lo - 1e-12 * a):
        return np.zeros((0, lo.size))
    eps = 1e-9 * a
    if packing == "cubic":
        axes = []
        for l, h in zip(lo, hi):
            m = int(np.floor((h - l + eps) / a)) + 1
            axes.append(l + 0.5 * (h - l - (m - 1) * a) + np.arange(m) * a)
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, lo.size)
    if lo.size == 1:
        x = np.arange(lo[0] + (k % 2) * 0.5 * a, hi[0] + eps, a)
        return x[:, None]
    dz = a * np.sqrt(3.0) / 2.0
    pts = []
    for j, z in enumerate(np.arange(lo[1] + (k % 2) * a * np.sqrt(3.0) / 6.0, hi[1] + eps, dz)):
        x = np.arange(lo[0] + ((j + k) % 2) * 0.5 * a, hi[0] + eps, a)
        pts.append(np.column_stack([x, np.full(x.size, z)]))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def lattice(region, diameters, seed=0, spacing=None, jitter=0.5, packing="cubic"):
    """Place grains of the given ``diameters`` [m] on a lattice inside ``region``, filling
    layers from the bottom (the top layer's cells chosen at random).

    spacing: the distance a [m] between neighbouring cells (default 1.05 d_max, ≥ d_max);
    packing: 'cubic' (square in 2D; the thesis's "réseau carré", §4.2.1) or 'hexagonal'
    (hcp layers, triangular in 2D: √2 denser in 3D, so a lower column to settle);
    jitter ∈ [0, 1]: each grain moves by a random vector of length ≤ jitter × (a − d_i)/2,
    which keeps it inside its cell's ball of diameter a, hence no overlap and inside the
    region. Returns (x (N, dim), R (N,)) [m]; ValueError if the region cannot hold them.
    """
    d = np.asarray(diameters, float).ravel()
    n = d.size
    if n == 0 or not np.all(np.isfinite(d) & (d > 0)):
        raise ValueError("diameters must be a non-empty array of values in (0, inf) (m)")
    a = 1.05 * d.max() if spacing is None else float(spacing)
    if not d.max() <= a < np.inf:
        raise ValueError(f"spacing must be in [d_max, inf) = [{d.max()}, inf) (m), got {a}")
    if not 0 <= float(jitter) <= 1:
        raise ValueError(f"jitter must be in [0, 1], got {jitter}")
    if packing not in PACKINGS:
        raise ValueError(f"packing must be one of {list(PACKINGS)}, got {packing!r}")
    dy = a
    if packing == "hexagonal":  # hcp layer spacing; rows of a triangular lattice in 2D
        dy = a * (np.sqrt(2.0 / 3.0) if region.dim == 3 else np.sqrt(3.0) / 2.0)
    height = region.top - region.floor
    n_layers = int(np.floor((height - a) / dy + 1e-9)) + 1 if np.isfinite(height) else None
    per = [len(region.layer_cells(a, k, packing)) for k in (0, 1)]
    if n_layers is not None:
        capacity = sum(per[k % 2] for k in range(max(n_layers, 0)))
        if n > capacity:
            raise ValueError(f"{type(region).__name__} holds at most {capacity} grains on a "
                             f"{packing} lattice of spacing {a:.4g} m (d_max = {d.max():.4g} m); "
                             f"{n} requested")
    elif min(per) == 0:
        raise ValueError(f"{type(region).__name__} holds no grain of d_max = {d.max():.4g} m on a "
                         f"lattice of spacing {a:.4g} m")
    rng = np.random.default_rng(seed)
    rows, placed, k = [], 0, 0
    while placed < n:
        c = region.layer_cells(a, k, packing)
        if placed + len(c) > n:
            c = c[np.sort(rng.choice(len(c), n - placed, replace=False))]
        y = np.full((len(c), 1), region.floor + 0.5 * a + k * dy)
        rows.append(np.concatenate([c[:, :1], y, c[:, 1:]], axis=1))
        placed += len(c)
        k += 1
    x = np.concatenate(rows)
    u = rng.normal(size=x.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = jitter * 0.5 * (a - d) * rng.uniform(size=n) ** (1.0 / region.dim)
    return x + u * r[:, None], 0.5 * d
