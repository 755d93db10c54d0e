"""Post-processing of states: contacts, coordination, compacity, kinetic energy, classes of
interactions (z^{c+}, z^{c−}, z^−), liquid coordination Z_L, cohesion index η, force PDFs.

Host-side numpy functions on a :class:`~dem_jax.state.SimState` (or arrays), SI units.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def contacts(state, model=None):
    """Grain–grain pairs in contact (D_n < 0) as an (Nc, 2) int array (i < j)."""
    i, j, D_n, _, _ = _listed_pairs(state, model)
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


# --- interaction classes, liquid coordination, cohesion index, force PDFs -------------
# (thesis §3.2.4, eqs. 3.9 and 3.21; Appendix B figs. 6, 11, 12)


def _listed_pairs(state, model=None):
    """Listed grain–grain pairs: (i, j, D_n [m], F_n [N], column index) of the valid
    columns of ``state.nbrs.idx`` (padding = N dropped); minimum image when ``model`` has a
    periodic space. F_n is the last total normal force (> 0 repulsive)."""
    P = state.particles
    N = P.n
    idx = np.asarray(state.nbrs.idx)
    col = np.nonzero(idx[0] < N)[0]
    i, j = idx[0][col], idx[1][col]
    x = np.asarray(P.x)
    R = np.asarray(P.radius)
    d = x[i] - x[j]
    if model is not None and model.space.any_periodic:
        d = np.asarray(model.space.displacement(d, np.zeros_like(d)))
    D_n = np.linalg.norm(d, axis=1) - R[i] - R[j]
    F_n = np.asarray(state.pair_out["F_n"])[col]
    return i, j, D_n, F_n, col


def _per_grain(i, j, mask, N):
    return np.bincount(i[mask], minlength=N) + np.bincount(j[mask], minlength=N)


@dataclasses.dataclass(frozen=True)
class InteractionClasses:
    """Partial coordination numbers of Appendix B (figs. 6 and 11).

    z_c_plus: mean number per grain of compressive contacts (D_n < 0, F_n > 0), z^{c+};
    z_c_minus: tensile contacts (D_n < 0, F_n < 0), z^{c−};
    z_minus: tensile interactions across a gap (D_n ≥ 0, F_n < 0: liquid bridges or other
    stretched bonds), z^−. Each mean is 2 × (pairs of the class)/N. The per-grain counts
    (N,) are in c_plus, c_minus, minus (their means are the z's). Contacts with F_n = 0
    exactly belong to no class.
    """

    z_c_plus: float
    z_c_minus: float
    z_minus: float
    c_plus: np.ndarray
    c_minus: np.ndarray
    minus: np.ndarray

    @property
    def z(self) -> float:
        """z^{c+} + z^{c−} + z^−: the wet coordination number of Appendix B when every
        contact carries a bridge."""
        return self.z_c_plus + self.z_c_minus + self.z_minus


def interaction_classes(state, model=None) -> InteractionClasses:
    """Count, per grain and on average, the three classes of interactions of Appendix B
    (fig. 11): compressive contacts z^{c+}, tensile contacts z^{c−} and tensile gap
    interactions z^−, from the gaps D_n of the listed pairs (minimum image when ``model``
    is periodic) and the last normal forces ``state.pair_out["F_n"]`` [N]. Grain–grain
    pairs only (walls are not interactions here)."""
    N = state.particles.n
    i, j, D_n, F_n, _ = _listed_pairs(state, model)
    touch = D_n < 0
    per = [_per_grain(i, j, m, N) for m in (touch & (F_n > 0), touch & (F_n < 0),
                                            ~touch & (F_n < 0))]
    return InteractionClasses(*(float(c.mean()) for c in per), *per)  # mean = 2 n_class/N


def liquid_coordination(state) -> float:
    """Z_L = 2 N_b / N: mean number of liquid bridges per grain (context of eq. 3.21).

    N_b counts the listed pairs whose cohesion status ``state.pair["bonded"]`` is active
    and, when the pair state has a bridge volume ``V``, that hold liquid (V > 0). 0 for a
    model without a status. (With 'uniform'/'affine' cohesion or the 'jkr_simplified'
    normal law, ``bonded`` marks their bonds, counted the same way.)
    """
    N = state.particles.n
    if "bonded" not in state.pair:
        return 0.0
    idx = np.asarray(state.nbrs.idx)
    b = (idx[0] < N) & (np.asarray(state.pair["bonded"]) > 0)
    if "V" in state.pair:
        b &= np.asarray(state.pair["V"]) > 0
    return 2.0 * float(b.sum()) / N


def cohesion_index(state) -> float:
    """Cohesion index η = ⟨|F_n^−|⟩ / ⟨F_n^+⟩ (eq. 3.9, Radjai et al. 2000) ≥ 0.

    ⟨|F_n^−|⟩ is the mean magnitude of the attractive (F_n < 0) and ⟨F_n^+⟩ the mean of the
    compressive (F_n > 0) normal forces, each over all the grain–grain interactions of its
    sign in the sample ("moyennées sur toutes les interactions"). η = 0 without attractive
    forces; inf with attractive but no compressive ones.
    """
    _, _, _, F_n, _ = _listed_pairs(state)
    neg, pos = F_n[F_n < 0], F_n[F_n > 0]
    if neg.size == 0:
        return 0.0
    if pos.size == 0:
        return float("inf")
    return float(np.mean(-neg) / np.mean(pos))


@dataclasses.dataclass(frozen=True)
class ForcePDF:
    """Histogram density of one class of normal forces.

    centres, edges: bins (in units of the mean when normalised); density: P, with
    sum(density · diff(edges)) = 1 (empty arrays when the class is empty); mean [N]: the
    mean of the class's magnitudes (the normalisation); count: number of forces.
    """

    centres: np.ndarray
    density: np.ndarray
    edges: np.ndarray
    mean: float
    count: int


def force_pdf(state, bins=50, normalize="mean"):
    """Probability density functions of the normal forces (Appendix B fig. 12, eq. 6).

    Returns {"compressive": ForcePDF, "tensile": ForcePDF} over the grain–grain
    interactions with F_n > 0 and F_n < 0. normalize='mean': each class is divided by the
    mean magnitude of its own class, compressive f = F_n/⟨F_n^+⟩ > 0, tensile
    f = F_n/⟨|F_n^−|⟩ < 0 (sign kept); 'compressive': both divided by ⟨F_n^+⟩ (the axis of
    fig. 12); None: forces in N. ``bins``: number of bins or edges (numpy.histogram).
    Each density integrates to 1 over its bins (over the forces inside given edges; all
    zeros if none is inside).
    """
    if normalize not in ("mean", "compressive", None):
        raise ValueError(f"normalize must be 'mean', 'compressive' or None, got {normalize!r}")
    _, _, _, F_n, _ = _listed_pairs(state)
    pos, neg = F_n[F_n > 0], F_n[F_n < 0]
    m_pos = float(pos.mean()) if pos.size else 0.0
    m_neg = float(-neg.mean()) if neg.size else 0.0
    out = {}
    for name, f, m in (("compressive", pos, m_pos), ("tensile", neg, m_neg)):
        scale = {"mean": m, "compressive": m_pos, None: 1.0}[normalize]
        if f.size == 0 or not scale > 0:
            e = np.zeros(0)
            out[name] = ForcePDF(e, e, e, m, int(f.size))
            continue
        counts, edges = np.histogram(f / scale, bins=bins)
        n_in = counts.sum()  # forces outside given edges are left out (as numpy does)
        density = counts / (n_in * np.diff(edges)) if n_in else np.zeros(len(counts))
        out[name] = ForcePDF(0.5 * (edges[1:] + edges[:-1]), density, edges, m, int(f.size))
    return out
