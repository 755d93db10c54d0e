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


# --- theoretical cohesion (thesis §3.3.3, eqs. 3.22–3.27, table 3.5; App B eqs. 11–13) --

#: κ of water on glass (γ_L = 0.073 N/m, θ = 0): F_coh^seuil = κ √(R1 R2) (eq. 3.23) [N/m]
KAPPA_WATER = 0.4


def _moments_uniform(a, b, powers):
    if b == a:
        return [a**p for p in powers]
    return [(b ** (p + 1) - a ** (p + 1)) / ((p + 1) * (b - a)) for p in powers]


def _moments(dist, fractions, by, powers):
    """Number-weighted moments ⟨D^p⟩ of a distribution (see :func:`size_factor`)."""
    if by not in ("number", "volume"):
        raise ValueError(f"by must be 'number' or 'volume', got {by!r}")
    kind = getattr(dist, "kind", None)
    if kind is not None:  # a dem_jax.prepare.SizeDistribution
        if kind == "uniform":
            return _moments_uniform(float(dist.d_min), float(dist.d_max), powers)
        if kind == "normal":
            if dist.std == 0:
                return [dist.mean**p for p in powers]
            # truncated normal law of SizeDistribution.sample (redraws outside the range)
            d = np.linspace(dist.d_min, dist.d_max, 20001)
            w = np.exp(-0.5 * ((d - dist.mean) / dist.std) ** 2)
            return [np.trapezoid(w * d**p, d) / np.trapezoid(w, d) for p in powers]
        d, f = np.asarray(dist.diameters, float), np.asarray(dist.fractions, float)
    else:
        d = np.asarray(dist, float).ravel()
        f = np.ones_like(d) if fractions is None else np.asarray(fractions, float).ravel()
        if d.size == 0 or f.shape != d.shape:
            raise ValueError(f"diameters and fractions must be non-empty and of the same "
                             f"length, got {d.size} and {f.size}")
        if not np.all(np.isfinite(d) & (d > 0)):
            raise ValueError("diameters must be finite and > 0 (m)")
        if not np.all(np.isfinite(f) & (f >= 0)) or f.sum() <= 0:
            raise ValueError("fractions must be finite, >= 0 and not all 0")
    if by == "volume":  # fractions by volume (or mass, one density) -> by number
        f = f / d**3
    f = f / f.sum()
    return [float(np.dot(f, d**p)) for p in powers]


def size_factor(dist, fractions=None, by="number"):
    """Polydispersity factor s = ⟨D^{1/2}⟩⟨D⟩⟨D^{3/2}⟩ / ⟨D³⟩ (eq. 3.26, App B eq. 12) [–].

    Averages ⟨·⟩ are over grains (by number), assuming uncorrelated radii at the bonds (no
    segregation). s = 1 for a monodisperse sample; for diameters uniform in [a, b] it falls
    from 1 to 8/15 as a/b goes from 1 to 0 (BV45, 0.4–0.5 mm: 0.9888; BV48, 0.4–0.8 mm:
    0.9082; table 3.5 prints 0.99 and 0.91).

    ``dist``: a :class:`dem_jax.prepare.SizeDistribution` ('uniform' and 'classes' exact,
    'normal' the truncated law by quadrature), or diameters [m] with ``fractions`` (None:
    each diameter once, e.g. the grains of a sample). ``by``: what the fractions count,
    'number' (default, as table 3.3) or 'volume' (= mass at one density). Note: table 3.3
    by number gives s = 0.874, not the 0.79 of table 3.5 (see scenes.md §I.2).
    """
    m_half, m1, m32, m3 = _moments(dist, fractions, by, (0.5, 1.0, 1.5, 3.0))
    return m_half * m1 * m32 / m3


def mean_diameter(dist, fractions=None, by="number"):
    """Number-mean diameter ⟨D⟩ [m] of a distribution given as for :func:`size_factor`."""
    return _moments(dist, fractions, by, (1.0,))[0]


def _positive(name, v, allow_zero=False):
    v = np.asarray(v, float)
    ok = np.all(np.isfinite(v) & ((v >= 0) if allow_zero else (v > 0)))
    if not ok:
        raise ValueError(f"{name} must be finite and {'>= 0' if allow_zero else '> 0'}, got {v}")
    return v


def theoretical_tensile_strength(kappa, phi_solid, Z_L, d_mean, s=1.0):
    """σ^th = s (3/4π) κ φ Z_L / ⟨D⟩ [Pa] (eq. 3.25, App B eq. 11): all bonds at the capillary
    threshold κ√(R1R2) (eq. 3.23), bond density Z_L / (2 V_Voronoi), V_Voronoi = π⟨D³⟩/(6φ)
    (eqs. 3.21–3.22). κ [N/m], φ the solid fraction [–], Z_L bonds per grain, ⟨D⟩ [m], s
    (eq. 3.26). Arrays broadcast."""
    kappa, phi_solid = _positive("kappa (N/m)", kappa), _positive("phi_solid", phi_solid)
    Z_L = _positive("Z_L (bonds per grain)", Z_L, allow_zero=True)
    d_mean, s = _positive("d_mean (m)", d_mean), _positive("s", s)
    if np.any(phi_solid > 1):
        raise ValueError(f"phi_solid must be in (0, 1], got {phi_solid}")
    return s * 3.0 / (4.0 * np.pi) * kappa * phi_solid * Z_L / d_mean


def theoretical_cohesion(kappa, phi_solid, Z_L, tan_phi, d_mean, s=1.0):
    """Theoretical cohesion c^th = tan φ σ^th = s (3/4π) κ φ Z_L tan φ / ⟨D⟩ [Pa] (eq. 3.27,
    App B eq. 13).

    κ [N/m] (0.4 for water on glass, :data:`KAPPA_WATER`); ``phi_solid`` the packing
    fraction φ [–]; Z_L the mean number of liquid bonds per grain; ``tan_phi`` the
    MACROSCOPIC friction coefficient tan φ (from the Mohr–Coulomb fit, not the contact μ);
    ``d_mean`` ⟨D⟩ [m]; s the polydispersity factor (:func:`size_factor`). The water content
    enters only through Z_L. Table 3.5: e.g. the simulation (s 0.79, Z_L 9, φ 0.6, tan φ
    0.48, ⟨D⟩ 1.65 mm) gives 118.5 Pa (printed 118). Arrays broadcast.
    """
    tan_phi = _positive("tan_phi", tan_phi, allow_zero=True)
    return tan_phi * theoretical_tensile_strength(kappa, phi_solid, Z_L, d_mean, s)


# --- Mohr–Coulomb fit (eq. 3.1 / App B eq. 1: τ = c + σ tan φ) ----------------------------


@dataclasses.dataclass(frozen=True)
class MohrCoulombFit:
    """Least-squares line τ = c + σ tan φ through yield points.

    c [Pa], tan_phi [–], phi (rad), phi_deg; c_se, tan_phi_se, phi_se (rad) their standard
    errors (NaN with fewer than 3 points: no degree of freedom left); cov the 2×2 covariance
    of (c, tan φ); residuals τ_i − (c + σ_i tan φ) [Pa]; n the number of points.
    """

    c: float
    tan_phi: float
    phi: float
    phi_deg: float
    c_se: float
    tan_phi_se: float
    phi_se: float
    cov: np.ndarray
    residuals: np.ndarray
    n: int

    def predict(self, sigma):
        """τ [Pa] on the fitted line at normal stress σ [Pa]."""
        return self.c + self.tan_phi * np.asarray(sigma, float)


def mohr_coulomb_fit(sigma, tau, weights=None) -> MohrCoulombFit:
    """Fit the Mohr–Coulomb criterion τ = c + σ tan φ (thesis eq. 3.1) to yield points
    (σ_i, τ_i) [Pa] by ordinary least squares (weighted when ``weights`` w_i is given: the
    residuals are multiplied by w_i, as numpy.polyfit does, so w_i = 1/std_i).

    Standard errors come from the covariance s² (XᵀWX)⁻¹ with the residual variance
    s² = Σ w_i² r_i² / (n − 2) (numpy.polyfit(..., cov=True)); they need n ≥ 3 (NaN for
    n = 2, where the line is exact). φ = atan(tan φ), its error by the delta method.
    At least 2 points with distinct σ are required.
    """
    s = np.asarray(sigma, float).ravel()
    t = np.asarray(tau, float).ravel()
    if s.shape != t.shape:
        raise ValueError(f"sigma and tau must have the same length, got {s.size} and {t.size}")
    if s.size < 2:
        raise ValueError(f"mohr_coulomb_fit needs at least 2 points (3 for standard errors), "
                         f"got {s.size}")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(t))):
        raise ValueError("sigma and tau must be finite (Pa)")
    w = np.ones_like(s) if weights is None else np.asarray(weights, float).ravel()
    if w.shape != s.shape or not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError("weights must be finite, > 0 and one per point")
    if np.ptp(s) == 0:
        raise ValueError("sigma must take at least 2 distinct values to fit a line")
    X = np.stack([np.ones_like(s), s], axis=1) * w[:, None]
    y = t * w
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    c, tan_phi = float(beta[0]), float(beta[1])
    res = t - (c + tan_phi * s)
    n = s.size
    if n > 2:
        cov = np.linalg.inv(X.T @ X) * (np.sum((w * res) ** 2) / (n - 2))
    else:
        cov = np.full((2, 2), np.nan)
    c_se, tan_se = float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))
    phi = float(np.arctan(tan_phi))
    phi_se = tan_se / (1.0 + tan_phi**2)
    return MohrCoulombFit(c, tan_phi, phi, float(np.degrees(phi)), c_se, tan_se, phi_se,
                          cov, res, n)
