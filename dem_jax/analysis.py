"""Post-processing of states: contacts, coordination, compacity, kinetic energy.

Host-side numpy functions on a :class:`~dem_jax.state.SimState` (or arrays), SI units.
"""

from __future__ import annotations

import numpy as np


def contacts(state, model=None):
    """Grain–grain pairs in contact (D_n < 0) as an (Nc, 2) int array (i < j)."""
    P = state.particles
    N = P.n
    idx = np.asarray(state.nbrs.idx)
    ok = idx[0] < N
    i, j = idx[0][ok], idx[1][ok]
    x = np.asarray(P.x)
    R = np.asarray(P.radius)
    d = x[i] - x[j]
    if model is not None and model.space.any_periodic:
        d = np.asarray(model.space.displacement(d, np.zeros_like(d)))
    D_n = np.linalg.norm(d, axis=1) - R[i] - R[j]
    c = D_n < 0
    return np.stack([i[c], j[c]], axis=1)


def coordination(state, model=None, exclude_rattlers=False):
    """Mean coordination number z = 2 N_c / N over grains (grain–grain contacts only).

    With ``exclude_rattlers``, grains with fewer than 2 contacts (and their contacts) are
    removed iteratively and z is the mean over the remaining grains (mechanical z).
    """
    c = contacts(state, model)
    N = state.particles.n
    if not exclude_rattlers:
        return 2.0 * len(c) / N
    keep = np.ones(N, bool)
    while True:
        live = keep[c[:, 0]] & keep[c[:, 1]]
        deg = np.bincount(c[live].ravel(), minlength=N)
        drop = keep & (deg < 2)
        if not drop.any():
            break
        keep &= ~drop
    n = keep.sum()
    return 2.0 * live.sum() / n if n else 0.0


def cap_volume(R, h):
    """Volume of a spherical cap of height h (0 ≤ h ≤ 2R) [m³]."""
    h = np.clip(h, 0.0, 2.0 * R)
    return np.pi * h * h * (3.0 * R - h) / 3.0


def slab_solid_volume(y, R, y1, y2):
    """Exact volume of spheres (centres' vertical coordinates y, radii R) inside y1 ≤ Y ≤ y2."""
    below_top = cap_volume(R, y2 - (y - R))  # part of each sphere below y2
    below_bot = cap_volume(R, y1 - (y - R))  # part below y1
    return np.sum(below_top - below_bot)


def compacity_slab(x, R, y1, y2, area):
    """Solid fraction φ in the horizontal slab y1 ≤ Y ≤ y2 of cross-section ``area`` [m²]
    (3D spheres; exact sphere–slab intersection volumes)."""
    if y2 <= y1:
        raise ValueError(f"y2 must exceed y1, got {y1}, {y2}")
    x, R = np.asarray(x), np.asarray(R)
    return slab_solid_volume(x[:, 1], R, y1, y2) / (area * (y2 - y1))


def bed_compacity(x, R, lo, hi, margin=None):
    """φ of a deposited bed in the box [lo, hi] (Y vertical), measured in a slab that skips
    ``margin`` (default 2 d_max, or a quarter of the bed height for shallow beds) above the
    floor and below the free surface (the mean top of the highest 5 % of grains)."""
    x, R = np.asarray(x), np.asarray(R)
    lo, hi = np.asarray(lo), np.asarray(hi)
    tops = np.sort(x[:, 1] + R)
    surface = tops[int(0.95 * len(tops)):].mean()
    if margin is None:
        margin = min(4.0 * R.max(), 0.25 * (surface - lo[1]))
    area = np.prod(np.delete(hi - lo, 1))
    return compacity_slab(x, R, lo[1] + margin, surface - margin, area)


def kinetic_energy(state, kappa=1.0):
    """Translational + rotational kinetic energy [J] (true masses times κ_m)."""
    P = state.particles
    m, I = np.asarray(P.mass) * kappa, np.asarray(P.inertia) * kappa
    v, w = np.asarray(P.v), np.asarray(P.w)
    return 0.5 * np.sum(m * np.sum(v * v, 1)) + 0.5 * np.sum(I * np.sum(w * w, 1))
