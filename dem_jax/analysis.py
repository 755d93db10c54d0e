"""Post-processing of states: contacts, coordination, compacity, kinetic energy, classes of
interactions (z^{c+}, z^{c−}, z^−), liquid coordination Z_L, cohesion index η, force PDFs
and their fit (App B eq. 6), the share of gap bridges, steady-state means with their scatter;
for the direct shear tests (§3.2–3.3): stress tensor (eq. 3.15), wall stresses, fabric
tensor (eq. 3.8) and α_DPM, Mohr–Coulomb fit, theoretical cohesion (eqs. 3.25–3.27) and
the partial coordinations over a run (App B fig. 11).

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
    d = _branch(np.asarray(P.x), i, j, _space(model))
    R = np.asarray(P.radius)
    D_n = np.linalg.norm(d, axis=1) - R[i] - R[j]
    F_n = np.asarray(state.pair_out["F_n"])[col]
    return i, j, D_n, F_n, col


def _space(model):
    """The :class:`~dem_jax.space.Space` of ``model`` (a Model or a Space), or None."""
    if model is None:
        return None
    return getattr(model, "space", model)


def _branch(x, i, j, space):
    """Branch vectors ℓ = x_i − x_j (K, dim) [m], minimum image on periodic axes."""
    d = x[i] - x[j]
    if space is not None and space.any_periodic:
        d = np.asarray(space.displacement(d, np.zeros_like(d)))
    return d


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


def gap_bridge_fraction(state, model=None) -> float:
    """Share of the liquid bridges that hold across a gap (D_n ≥ 0) [–] (App B fig. 11:
    always below 15 % in the low-stress shear). Bridges are the listed pairs with an active
    ``bonded`` status and, when the pair state has a volume, V > 0 (as
    :func:`liquid_coordination`); minimum image through ``model``'s periodic space. NaN
    without bridges (or without a cohesion status)."""
    if "bonded" not in state.pair:
        return float("nan")
    _, _, D_n, _, col = _listed_pairs(state, model)
    b = np.asarray(state.pair["bonded"])[col] > 0
    if "V" in state.pair:
        b &= np.asarray(state.pair["V"])[col] > 0
    nb = int(b.sum())
    return float(np.count_nonzero(b & (D_n >= 0)) / nb) if nb else float("nan")


@dataclasses.dataclass(frozen=True)
class ForcePDFFit:
    """The three parts of the normal-force PDF of App B eq. 6 (thesis eq. 3.14, fig. 3.34),
    fitted on the joint density P(f) of f = F_n / ⟨F_n^+⟩ over all interactions
    (∫P df = 1, ⟨F_n^+⟩ the mean compressive force):

    tensile, −f0 < f < 0: P = γ (f + f0) + P0 (gamma, P0; f0 = the largest tensile |f|);
    weak compressive, f_lo < f < 1: P ∝ f^−α (alpha);
    strong compressive, f > 1: P ∝ exp(−β f) (beta);
    f_max: the largest f (thesis: ≈ 15). NaN where a part has fewer than 3 non-empty bins.
    Thesis values (σ = 300 Pa, w = 2 %): α ≈ 0.4, β ≈ 0.16, γ ≈ 0.15.
    """

    alpha: float
    beta: float
    gamma: float
    P0: float
    f0: float
    f_max: float
    count: int


def _weighted_line(x, y, n):
    """Slope and intercept of y(x) weighted by √n (Poisson counts); NaN with < 3 points."""
    ok = n > 0
    if ok.sum() < 3:
        return float("nan"), float("nan")
    slope, icpt = np.polyfit(x[ok], y[ok], 1, w=np.sqrt(n[ok]))
    return float(slope), float(icpt)


def fit_force_pdf(source, bins=12, f_lo=0.1, f_hi=None, mean=None) -> ForcePDFFit:
    """Fit the PDF shape of App B eq. 6 (see :class:`ForcePDFFit`) to the normal forces of
    ``source``: a SimState (its listed grain–grain pairs' ``F_n`` [N]) or an array of
    normal forces [N] (> 0 repulsive). ``bins`` per part: log-spaced on [f_lo, 1] for the
    power law (fit of log P on log f), linear on [1, f_hi] (default the largest f) for the
    exponential (log P on f), linear on [−f0, 0] for the tensile line (P on f); each bin
    weighted by the square root of its count. ``mean`` [N]: the force unit (default
    ⟨F_n^+⟩, as the thesis)."""
    if hasattr(source, "pair_out"):
        F = _listed_pairs(source)[3]
    else:
        F = np.asarray(source, float).ravel()
    F = F[F != 0]
    pos = F[F > 0]
    nan = float("nan")
    if pos.size == 0:
        return ForcePDFFit(nan, nan, nan, nan, 0.0, nan, int(F.size))
    f = F / (pos.mean() if mean is None else float(mean))
    N = f.size
    f_max = float(f.max())

    def density(edges):
        n, _ = np.histogram(f, bins=edges)
        return n, n / (N * np.diff(edges)), 0.5 * (edges[1:] + edges[:-1])

    alpha = beta = gamma = P0 = nan
    if f_max > f_lo:
        e = np.geomspace(f_lo, min(1.0, f_max), bins + 1)
        n, P, c = density(e)
        ok = P > 0
        slope, _ = _weighted_line(np.log(np.sqrt(e[1:] * e[:-1]))[ok], np.log(P[ok]), n[ok])
        alpha = -slope
    top = f_max if f_hi is None else float(f_hi)
    if top > 1.0:
        n, P, c = density(np.linspace(1.0, top, bins + 1))
        ok = P > 0
        slope, _ = _weighted_line(c[ok], np.log(P[ok]), n[ok])
        beta = -slope
    neg = f[f < 0]
    f0 = float(-neg.min()) if neg.size else 0.0
    if neg.size:
        n, P, c = density(np.linspace(-f0, 0.0, bins + 1))
        gamma, icpt = _weighted_line(c, P, n)
        P0 = icpt - gamma * f0 if np.isfinite(gamma) else nan  # P at f = −f0
    return ForcePDFFit(float(alpha), float(beta), float(gamma), float(P0), f0, f_max, int(N))


@dataclasses.dataclass(frozen=True)
class SteadyMean:
    """Mean of a steady-state series and its scatter over consecutive windows: the series is
    cut into ``blocks`` equal consecutive windows; scatter = the standard deviation (ddof 1)
    of the window means (what a run of one window's length would scatter by), se =
    scatter/√blocks (the standard error of the mean, for correlated frames)."""

    mean: float
    scatter: float
    se: float
    blocks: int


def steady_mean(y, blocks=4) -> SteadyMean:
    """:class:`SteadyMean` of the 1-D series ``y`` (e.g. the steady-state τ of a shear run)
    over ``blocks`` consecutive windows (fewer when y is shorter; NaN scatter below 2)."""
    y = np.asarray(y, float).ravel()
    if y.size == 0:
        raise ValueError("steady_mean needs at least one value")
    k = int(min(max(int(blocks), 1), y.size))
    means = np.array([b.mean() for b in np.array_split(y, k)])
    sc = float(means.std(ddof=1)) if k >= 2 else float("nan")
    return SteadyMean(float(y.mean()), sc, sc / np.sqrt(k), k)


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


# --- stress and fabric tensors (eqs. 3.15 and 3.8), wall stresses ---------------------


def _frame(state):
    """The arrays of a SimState that the pair analyses read (numpy)."""
    opt = lambda k: None if state.pair.get(k) is None else np.asarray(state.pair[k])
    return {"x": np.asarray(state.particles.x), "radius": np.asarray(state.particles.radius),
            "pair_idx": np.asarray(state.nbrs.idx),
            "pair_F_n": np.asarray(state.pair_out["F_n"]),
            "pair_force": np.asarray(state.pair_out["force"]),
            "pair_bonded": opt("bonded"), "pair_V": opt("V")}


def _frames(traj, radius, need):
    """Per-frame dicts (as :func:`_frame`) of a Simulation.run record or of SimStates;
    ``need``: the fields that must have been recorded."""
    if not isinstance(traj, dict):
        return [_frame(s) for s in traj]
    missing = [k for k in need if traj.get(k) is None]
    if missing:
        raise ValueError(f"this analysis needs the recorded fields {missing}; run with "
                         f"fields=(..., {', '.join(repr(m) for m in missing)})")
    R = np.asarray(radius, float).ravel()
    keys = ("x", "pair_idx", "pair_F_n", "pair_force", "pair_bonded", "pair_V")
    out = []
    for f in range(len(traj["x"])):
        fr = {k: (None if traj.get(k) is None else np.asarray(traj[k][f])) for k in keys}
        if fr["x"].shape[0] != R.size:
            raise ValueError(f"radius has {R.size} entries for {fr['x'].shape[0]} grains")
        out.append(dict(fr, radius=R))
    return out


def _pairs(fr, space):
    """Valid listed pairs of a frame: (i, j, ℓ = x_i − x_j, D_n, F_n, column)."""
    N = fr["radius"].shape[0]
    idx = fr["pair_idx"]
    col = np.nonzero(idx[0] < N)[0]
    i, j = idx[0][col], idx[1][col]
    ell = _branch(np.asarray(fr["x"], float), i, j, space)
    R = fr["radius"]
    D_n = np.linalg.norm(ell, axis=1) - R[i] - R[j]
    return i, j, ell, D_n, np.asarray(fr["pair_F_n"], float)[col], col


def _bridges(fr, col, D_n, F_n):
    """Listed pairs holding a bond across a gap (D_n ≥ 0): cohesion status ``bonded``
    active (and V > 0 when the pair state has a bridge volume); without a status, the
    pairs with a tensile force F_n < 0 at a gap."""
    gap = D_n >= 0
    if fr["pair_bonded"] is None:
        return gap & (F_n < 0)
    b = fr["pair_bonded"][col] > 0
    if fr["pair_V"] is not None:
        b &= fr["pair_V"][col] > 0
    return gap & b


def _volume(state, model, volume, disk_length):
    if volume is not None:
        v = float(volume)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"volume must be finite and > 0 (m^3), got {volume}")
        return v
    P = state.particles
    space = _space(model)
    if space is not None and all(space.periodic):
        ext = space.length
    else:  # bounding box of the grains
        x, R = np.asarray(P.x), np.asarray(P.radius)[:, None]
        ext = (x + R).max(0) - (x - R).min(0)
    return float(np.prod(ext)) * (disk_length if P.dim == 2 else 1.0)


def stress_tensor(state, volume=None, model=None, bridges=True, wall_forces=None,
                  disk_length=1.0):
    """Mean stress tensor σ_αβ = (1/V) Σ_k F_α^k ℓ_β^k [Pa] (eq. 3.15, App B eq. 7).

    Sum over the grain–grain contacts (D_n < 0) and, with ``bridges`` (default), every other
    listed pair, i.e. those that carry a force across a gap (capillary bridges, stretched
    bonds: "the list of contact points extended to the bridges", §3.3.3). F^k = ``pair_out["force"]``
    is the total (normal + tangential) force on grain i [N] and ℓ^k = x_i − x_j the branch
    vector from j to i [m] (minimum image through ``model``'s periodic space; a Model or
    a Space).

    Sign: COMPRESSION POSITIVE, as in the thesis (a repulsive contact force on i points
    from j to i, along ℓ): two grains pressed together along X with force F at centre
    distance ℓ give σ_XX = F ℓ / V > 0; a stretched bridge gives σ_XX < 0. (The mechanics,
    tension-positive, tensor is −σ.) σ is symmetric when no torque is transmitted.

    ``wall_forces``: optional (N, W, dim) forces of the walls on the grains [N]
    (:func:`wall_contact_forces`; the state keeps only their sums per wall); each acts at
    the contact point x_c = x_i − R_i n (n the wall normal towards the grain,
    :func:`dem_jax.walls.distances`) and adds F ⊗ (x_i − x_c) = R_i F ⊗ n: the branch
    vector runs from the contact point to the centre (as ℓ, the wall playing j). For a
    sample in equilibrium, σ V then equals the boundary term Σ (force of the grains on the
    walls) ⊗ x_c.
    ``volume`` V [m³]; default the box of a fully periodic ``model`` or else the bounding box
    of the grains; in 2D V = area × ``disk_length`` [m] (unit-length disks, §2).
    Returns a (dim, dim) array.
    """
    P = state.particles
    S = _stress_sum(_frame(state), _space(model), bridges)
    if wall_forces is not None:
        from .walls import distances
        fw = np.asarray(wall_forces, float)
        if fw.shape != (P.n, state.walls.n, P.dim):
            raise ValueError(f"wall_forces must have shape (N, W, dim) = "
                             f"{(P.n, state.walls.n, P.dim)}, got {fw.shape}")
        _, n = distances(state.walls, P.x, P.radius, _space(model))
        arm = np.asarray(P.radius)[:, None, None] * np.asarray(n)  # x_i − x_c
        S = S + np.einsum("nwa,nwb->ab", fw, arm)
    return S / _volume(state, model, volume, disk_length)


def wall_contact_forces(sim, params=None, model=None):
    """Forces of the walls on each grain at the last step, (N, W, dim) [N], for the wall
    term of :func:`stress_tensor` (the state keeps only their sums per wall).

    Exact for any law: the wall force on grain i is its total contact force minus its pair
    forces, κ_m m_i a_i − m_i g − Σ_pairs F (from the stored accelerations and
    ``pair_out["force"]``), assigned to the one wall it touches (D_n < 0). ``sim``: a
    Simulation, or a SimState with ``params`` and ``model``. Raises ValueError when a grain
    touches several walls (its share per wall is not recorded) or a blocked grain touches
    one (its acceleration is not computed).
    """
    if hasattr(sim, "state") and hasattr(sim, "params"):
        state, params, model = sim.state, sim.params, sim.model
    else:
        state = sim
        if params is None or model is None:
            raise ValueError("wall_contact_forces needs a Simulation, or a state with params "
                             "and model")
    from .walls import distances
    P = state.particles
    N, dim, W = P.n, P.dim, state.walls.n
    out = np.zeros((N, W, dim))
    if W == 0:
        return out
    D_n, _ = distances(state.walls, P.x, P.radius, _space(model))
    touch = np.asarray(D_n) < 0
    k = touch.sum(1)
    if np.any(k > 1):
        bad = np.nonzero(k > 1)[0]
        raise ValueError(f"grains {bad[:10].tolist()} touch several walls: their force per "
                         "wall is not recorded")
    blocked = np.asarray(P.blocked) & (k > 0)
    if np.any(blocked):
        raise ValueError(f"blocked grains {np.nonzero(blocked)[0][:10].tolist()} touch walls: "
                         "their wall forces are not recorded")
    m = np.asarray(P.mass, float)
    F = (float(params.mass_factor) * m[:, None] * np.asarray(P.a, float)
         - m[:, None] * np.asarray(params.gravity, float))
    idx = np.asarray(state.nbrs.idx)
    col = np.nonzero(idx[0] < N)[0]
    f = np.asarray(state.pair_out["force"], float)[col]
    np.add.at(F, idx[0][col], -f)
    np.add.at(F, idx[1][col], f)
    g, w = np.nonzero(touch)
    out[g, w] = F[g]
    return out


def _unit_or_axis(v, dim, name):
    if np.ndim(v) == 0:
        a = int(v)
        if not 0 <= a < dim:
            raise ValueError(f"{name} axis must be in [0, {dim - 1}], got {v}")
        return np.eye(dim)[a]
    u = np.asarray(v, float).ravel()
    if u.shape != (dim,) or not np.all(np.isfinite(u)) or not np.any(u):
        raise ValueError(f"{name} must be an axis index or a non-zero {dim}-vector, got {v}")
    return u / np.linalg.norm(u)


def wall_stresses(source, walls, section, normal=1, shear=0):
    """Wall stresses σ = N/S and τ = T/S [Pa] (eqs. 3.12–3.13; the stresses the thesis
    reports for the shear tests, App B §III).

    ``source``: a SimState (its ``wall_force``) or an array (..., W, dim) of forces of the
    grains on the walls [N], e.g. the "wall_force" field of a trajectory (frames, W, dim):
    the result then has the leading shape (a time series). ``walls``: one wall index or a
    sequence of them (their forces are summed, e.g. the pieces of a box half). ``section``
    S [m²]. N = F·n̂ and T = F·t̂ with ``normal`` n̂ and ``shear`` t̂ an axis index (unit
    vector +e) or a vector: for a top plate pushed up by the sample, normal=+Y (1) gives
    σ > 0 in compression; T is positive along t̂. Returns (sigma, tau).
    """
    F = np.asarray(source.wall_force if hasattr(source, "wall_force") else source, float)
    if F.ndim < 2:
        raise ValueError(f"wall forces must have shape (..., W, dim), got {F.shape}")
    W, dim = F.shape[-2:]
    w = np.atleast_1d(np.asarray(walls, int))
    if w.size == 0 or w.min() < -W or w.max() >= W:
        raise ValueError(f"walls must be indices in [0, {W}), got {np.asarray(walls).tolist()}")
    S = float(section)
    if not (np.isfinite(S) and S > 0):
        raise ValueError(f"section must be finite and > 0 (m^2), got {section}")
    Ft = F[..., w, :].sum(-2)
    n, t = _unit_or_axis(normal, dim, "normal"), _unit_or_axis(shear, dim, "shear")
    return Ft @ n / S, Ft @ t / S


FORCE_CLASSES = (None, "compressive", "tensile", "strong", "weak")


def fabric_tensor(state, model=None, bridges=False, force_class=None):
    """Fabric tensor F_αβ = (1/N_c) Σ n_α n_β [–] (eq. 3.8; Satake 1982), trace 1.

    Over the active grain–grain contacts (D_n < 0) and, with ``bridges``, the bonds across
    a gap (cohesion status ``bonded``, V > 0, as :func:`liquid_coordination`); n the unit
    branch vector (minimum image through ``model``'s periodic space). ``force_class``
    restricts to F_n > 0 ('compressive'), F_n < 0 ('tensile'), F_n > ⟨F_n⟩ ('strong') or
    0 < F_n ≤ ⟨F_n⟩ ('weak'), ⟨F_n⟩ the mean compressive force (App B fig. 13b). Returns a
    (dim, dim) array; zeros when no pair is selected.
    """
    _check_class(force_class)
    return _fabric(_frame(state), _space(model), bridges, force_class)


def _check_class(force_class):
    if force_class not in FORCE_CLASSES:
        raise ValueError(f"force_class must be one of {FORCE_CLASSES}, got {force_class!r}")


def _fabric(fr, space, bridges, force_class):
    _, _, ell, D_n, F_n, col = _pairs(fr, space)
    keep = (D_n < 0) | (_bridges(fr, col, D_n, F_n) if bridges else False)
    if force_class is not None:
        pos = F_n[keep & (F_n > 0)]
        mean = pos.mean() if pos.size else 0.0
        cls = {"compressive": F_n > 0, "tensile": F_n < 0, "strong": F_n > mean,
               "weak": (F_n > 0) & (F_n <= mean)}[force_class]
        keep &= cls
    ell = ell[keep]
    dim = ell.shape[1]
    if ell.shape[0] == 0:
        return np.zeros((dim, dim))
    n = ell / np.linalg.norm(ell, axis=1, keepdims=True)
    return n.T @ n / n.shape[0]


def _stress_sum(fr, space, bridges):
    """Σ F ⊗ ℓ over the contacts (and bridges) of a frame [N·m]."""
    _, _, ell, D_n, _, col = _pairs(fr, space)
    keep = (D_n < 0) | bridges  # with bridges: every listed pair (no force, no term)
    return np.asarray(fr["pair_force"], float)[col][keep].T @ ell[keep]


def fabric_series(traj, radius, model=None, bridges=False, force_class=None):
    """:func:`fabric_tensor` in every frame of a run: (frames, dim, dim). ``traj``: a
    :meth:`~dem_jax.Simulation.run` record with "x", "pair_idx", "pair_F_n" (and
    "pair_bonded", "pair_V" for bridges), or a sequence of SimStates; ``radius`` (N,) [m]
    or a Simulation (its radii and model). With :func:`principal_direction` per frame:
    α_DPM over the shear (fig. 3.17)."""
    _check_class(force_class)
    radius, model = _sim_args(radius, model)
    frames = _frames(traj, radius, ("x", "pair_idx", "pair_F_n"))
    return np.stack([_fabric(fr, _space(model), bridges, force_class) for fr in frames])


def stress_series(traj, radius, volume, model=None, bridges=True):
    """:func:`stress_tensor` (grain–grain and bridge terms, compression positive) in every
    frame of a run: (frames, dim, dim) [Pa]. ``traj`` as :func:`fabric_series` with
    "pair_force" recorded too; ``volume`` V [m³] (scalar, or one per frame)."""
    radius, model = _sim_args(radius, model)
    frames = _frames(traj, radius, ("x", "pair_idx", "pair_F_n", "pair_force"))
    V = np.broadcast_to(np.asarray(volume, float), (len(frames),))
    if not np.all(np.isfinite(V) & (V > 0)):
        raise ValueError(f"volume must be finite and > 0 (m^3), got {volume}")
    return np.stack([_stress_sum(fr, _space(model), bridges) / v for fr, v in zip(frames, V)])


def _sim_args(radius, model):
    if hasattr(radius, "state") and hasattr(radius, "model"):  # a Simulation
        return radius.state.particles.radius, (radius.model if model is None else model)
    return radius, model


def principal_direction(F, plane=(0, 1), degrees=True):
    """Angle α of the major principal direction of a symmetric tensor (fabric or stress)
    within a plane, measured from the plane's first axis towards its second.

    ``plane`` = (a, b): axis indices, default (X, Y) — the vertical plane containing the
    shear direction X in the thesis, α_DPM from the horizontal (§3.2.4, fig. 3.17: about
    80° after the vertical consolidation, then about 40° in shear). Uses the (a, b) block:
    α = ½ atan2(2 F_ab, F_aa − F_bb), in [0°, 180°) (degrees, default) or [0, π) rad.
    """
    F = np.asarray(F, float)
    if F.ndim != 2 or F.shape[0] != F.shape[1] or F.shape[0] not in (2, 3):
        raise ValueError(f"F must be a (2, 2) or (3, 3) tensor, got shape {F.shape}")
    a, b = (int(p) for p in plane)
    if a == b or not (0 <= a < F.shape[0] and 0 <= b < F.shape[0]):
        raise ValueError(f"plane must be two distinct axes in [0, {F.shape[0] - 1}], got {plane}")
    Fab = 0.5 * (F[a, b] + F[b, a])
    alpha = np.mod(0.5 * np.arctan2(2.0 * Fab, F[a, a] - F[b, b]), np.pi)
    return float(np.degrees(alpha)) if degrees else float(alpha)


# --- partial coordinations over a run (App B fig. 11) ----------------------------------


@dataclasses.dataclass(frozen=True)
class PartialCoordinations:
    """Partial coordination numbers per frame (arrays (n_frames,)), App B figs. 6 and 11.

    z_c_plus: compressive contacts (D_n < 0, F_n > 0) per grain, z^{c+}; z_c_minus: tensile
    contacts (D_n < 0, F_n < 0), z^{c−}; z_minus: tensile interactions across a gap
    (D_n ≥ 0, F_n < 0: the bridges without contact), z^−; each 2 × (pairs of the class)/N,
    as :func:`interaction_classes`. Z_L: liquid bridges per grain 2 N_b / N (pairs with an
    active ``bonded`` status and, when recorded, V > 0; as :func:`liquid_coordination`);
    gap_fraction: the share of those bridges at a gap (App B: always < 15 %; NaN in frames
    without bridges). Z_L and gap_fraction are None when the run did not record
    "pair_bonded".
    """

    z_c_plus: np.ndarray
    z_c_minus: np.ndarray
    z_minus: np.ndarray
    Z_L: np.ndarray | None
    gap_fraction: np.ndarray | None

    @property
    def z(self) -> np.ndarray:
        """Wet coordination z = z^− + z^{c−} + z^{c+} (App B §IV; = Z_L when every contact
        carries a bridge)."""
        return self.z_c_plus + self.z_c_minus + self.z_minus


def _frame_classes(fr, space):
    N = fr["radius"].shape[0]
    _, _, _, D_n, F_n, col = _pairs(fr, space)
    touch = D_n < 0
    z = [2.0 * np.count_nonzero(m) / N for m in
         (touch & (F_n > 0), touch & (F_n < 0), ~touch & (F_n < 0))]
    if fr["pair_bonded"] is None:
        return z + [np.nan, np.nan]
    b = fr["pair_bonded"][col] > 0
    if fr["pair_V"] is not None:
        b &= fr["pair_V"][col] > 0
    nb = np.count_nonzero(b)
    gap = np.count_nonzero(b & ~touch) / nb if nb else np.nan
    return z + [2.0 * nb / N, gap]


def partial_coordinations(traj, radius, model=None) -> PartialCoordinations:
    """Partial coordinations z^{c+}, z^{c−}, z^− and the liquid coordination Z_L in every
    frame of a run (App B fig. 11: against the shear distance).

    ``traj``: the dict returned by :meth:`dem_jax.Simulation.run` (or read back from its
    HDF5 output) with the fields "x" (frames, N, dim) [m], "pair_idx" (frames, 2, C),
    "pair_F_n" (frames, C) [N] and optionally "pair_bonded" and "pair_V" (frames, C) — i.e.
    ``fields=("t", "x", "pair_idx", "pair_F_n", "pair_bonded", "pair_V")`` — or a sequence
    of SimStates. ``radius``: the grains' radii (N,) [m], or a Simulation (its radii and,
    unless ``model`` is given, its model). ``model``: a Model or Space for the periodic
    minimum image. Frames may have different list capacities C. Grain–grain pairs only.
    """
    radius, model = _sim_args(radius, model)
    frames = _frames(traj, radius, ("x", "pair_idx", "pair_F_n"))
    space = _space(model)
    rows = [_frame_classes(fr, space) for fr in frames]
    a = np.asarray(rows, float).reshape(-1, 5)
    known = frames and frames[0]["pair_bonded"] is not None
    return PartialCoordinations(a[:, 0], a[:, 1], a[:, 2], a[:, 3] if known else None,
                                a[:, 4] if known else None)


# polar diagrams of force directions, barrel profile, immobile zone (thesis §4.1, figs. 4.5, 4.7)
from .scenes.compression import (BarrelProfile, PolarDiagram, barrel_profile,  # noqa: E402
                                 force_directions, immobile_cone)
