"""Sample preparation (thesis §3.2.2.2, fig. 3.10, eq. 3.7; §4.1.2.1, §4.2.1): size
distributions, lattice placement, gravity deposition and compaction to a target compacity.

The thesis makes a sample in two phases: the grains, placed on a lattice without overlap,
settle under gravity in a box with friction (sedimentation); then a lid loaded by the normal
force N compresses the sample while the grain–grain friction μ is lowered progressively to
zero, until the compacity computed from the lid height,

    φ(t) = (4/3 π Σ_i R_i³) / (S h(t))                                   (eq. 3.7)

(S the section of the box [m²], h the lid height above the floor [m]; in 2D Σ π R_i² / (W h)),
reaches the target; μ is then restored and the load held for a while to check that φ stays
(fig. 3.10).

* size distributions (numpy, seeded): :func:`uniform`, :func:`normal` (truncated),
  :func:`classes` (fractions by number, tables 3.3 and 4.1 as :data:`TABLE_3_3`,
  :data:`TABLE_4_1`);
* regions and placement: :class:`Box`, :class:`Cylinder` (Y axis), :class:`Rectangle` (2D),
  :func:`lattice` (cubic or hexagonal, jittered without overlap);
* :func:`reserve_neighbors` (size the neighbour list once for the dense end state);
* :func:`deposit` (optional random agitation, then settling until the mean kinetic energy
  per grain is below ``ke_tol`` × m̄ g d̄), :func:`compact` (fig. 3.10),
  :func:`prepare_sample` (all of it in one call).
"""

from __future__ import annotations

import dataclasses
import warnings

import jax.numpy as jnp
import numpy as np

from . import analysis, drivers
from .integrate import refresh_accelerations
from .laws.model import Damping, InteractionModel
from .state import box_walls, make_particles, plane_walls

# --- size distributions -----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SizeDistribution:
    """A grain-size distribution (diameters [m]); draw with :meth:`sample`.

    kind 'uniform' (d_min, d_max), 'normal' (mean, std truncated to [d_min, d_max]) or
    'classes' (``diameters`` with ``fractions`` by number of grains, summing to 1).
    """

    kind: str
    d_min: float
    d_max: float
    mean: float = 0.0
    std: float = 0.0
    diameters: tuple = ()
    fractions: tuple = ()

    def sample(self, n, seed=0):
        """(n,) diameters [m]. Classes give exactly round(n f_k) grains per class (largest
        remainders), in random order; the same seed gives the same diameters."""
        n = int(n)
        if n < 1:
            raise ValueError(f"n must be >= 1 (grains), got {n}")
        rng = np.random.default_rng(seed)
        if self.kind == "uniform":
            return rng.uniform(self.d_min, self.d_max, n)
        if self.kind == "normal":
            if self.std == 0:
                return np.full(n, self.mean)
            d = rng.normal(self.mean, self.std, n)
            for _ in range(10_000):  # redraw the values outside [d_min, d_max]
                bad = (d < self.d_min) | (d > self.d_max)
                if not bad.any():
                    return d
                d[bad] = rng.normal(self.mean, self.std, int(bad.sum()))
            raise ValueError("normal: [d_min, d_max] holds too small a part of the distribution")
        counts = class_counts(self.fractions, n)
        return rng.permutation(np.repeat(np.asarray(self.diameters, float), counts))

    @property
    def number_mean(self) -> float:
        """Mean diameter by number [m] (for 'normal', of the untruncated law)."""
        if self.kind == "uniform":
            return 0.5 * (self.d_min + self.d_max)
        if self.kind == "normal":
            return self.mean
        return float(np.dot(self.diameters, self.fractions))


def class_counts(fractions, n):
    """Grains per class for fractions by number: floor(n f) plus one for the largest
    remainders, so that the counts sum to n."""
    f = np.asarray(fractions, float)
    c = np.floor(n * f).astype(int)
    rem = n * f - c
    c[np.argsort(-rem, kind="stable")[: n - c.sum()]] += 1
    return c


def uniform(d_min, d_max):
    """Diameters uniform in [d_min, d_max] [m]."""
    d_min, d_max = float(d_min), float(d_max)
    if not 0 < d_min <= d_max < np.inf:
        raise ValueError(f"uniform: need 0 < d_min <= d_max (m), got d_min={d_min}, d_max={d_max}")
    return SizeDistribution("uniform", d_min, d_max)


def normal(mean, std, d_min, d_max):
    """Normal diameters (mean, std [m]) truncated to [d_min, d_max] (values outside are
    redrawn); mean must lie in [d_min, d_max]."""
    mean, std, d_min, d_max = map(float, (mean, std, d_min, d_max))
    if not 0 < d_min <= d_max < np.inf:
        raise ValueError(f"normal: need 0 < d_min <= d_max (m), got d_min={d_min}, d_max={d_max}")
    if not d_min <= mean <= d_max:
        raise ValueError(f"normal: mean must be in [d_min, d_max] = [{d_min}, {d_max}] (m), "
                         f"got {mean}")
    if not 0 <= std < np.inf:
        raise ValueError(f"normal: std must be in [0, inf) (m), got {std}")
    return SizeDistribution("normal", d_min, d_max, mean=mean, std=std)


def classes(diameters, fractions):
    """Discrete classes: ``diameters`` [m] (> 0, distinct) and ``fractions`` by NUMBER of
    grains (≥ 0, summing to 1), as in tables 3.3 and 4.1 of the thesis."""
    d = np.asarray(diameters, float).ravel()
    f = np.asarray(fractions, float).ravel()
    if d.size == 0 or d.shape != f.shape:
        raise ValueError(f"classes: diameters and fractions must be non-empty and of the same "
                         f"length, got {d.size} and {f.size}")
    if not np.all(np.isfinite(d) & (d > 0)) or np.unique(d).size != d.size:
        raise ValueError(f"classes: diameters must be distinct and in (0, inf) (m), "
                         f"got {d.tolist()}")
    if not np.all(np.isfinite(f) & (f >= 0)) or abs(f.sum() - 1.0) > 1e-6:
        raise ValueError(f"classes: fractions must be in [0, 1] and sum to 1 (by number), "
                         f"got {f.tolist()} (sum {f.sum():.6g})")
    order = np.argsort(d)
    d, f = d[order], f[order] / f.sum()
    used = d[f > 0]
    return SizeDistribution("classes", float(used.min()), float(used.max()),
                            diameters=tuple(d.tolist()), fractions=tuple(f.tolist()))


#: Table 3.3: glass beads of the sand-like numerical sample (fractions by number).
TABLE_3_3 = classes((1.0e-3, 1.5e-3, 2.0e-3), (0.2, 0.3, 0.5))
#: Table 4.1: beads of 0.8–1.3 mm of the compression samples (fractions by number).
TABLE_4_1 = classes((0.8e-3, 0.9e-3, 1.0e-3, 1.1e-3, 1.2e-3, 1.3e-3),
                    (0.1, 0.2, 0.2, 0.2, 0.2, 0.1))
PRESETS = {"table_3_3": TABLE_3_3, "table_4_1": TABLE_4_1}


# --- regions and lattice placement ------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Box:
    """Axis-aligned box [lo, hi] in 3D [m] (Y vertical); hi[1] may be ``inf`` (as tall as
    needed). Its container walls are the five faces below the top (open top)."""

    lo: tuple
    hi: tuple
    dim = 3

    def __post_init__(self):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        if lo.shape != (self.dim,) or hi.shape != (self.dim,):
            raise ValueError(f"{type(self).__name__}: lo and hi must have {self.dim} entries, "
                             f"got {lo.tolist()}, {hi.tolist()}")
        finite = np.all(np.isfinite(lo)) and np.all(np.isfinite(np.delete(hi, 1)))
        if not (finite and np.all(hi > lo)):
            raise ValueError(f"{type(self).__name__}: need finite lo < hi (hi[1] may be inf) (m), "
                             f"got lo={lo.tolist()}, hi={hi.tolist()}")
        object.__setattr__(self, "lo", tuple(lo.tolist()))
        object.__setattr__(self, "hi", tuple(hi.tolist()))

    @property
    def floor(self) -> float:
        return self.lo[1]

    @property
    def top(self) -> float:
        return self.hi[1]

    @property
    def section(self) -> float:
        """S of eq. 3.7 [m²] (in 2D the width [m], per unit length)."""
        return float(np.prod(np.delete(np.subtract(self.hi, self.lo), 1)))

    def layer_cells(self, a, k=0, packing="cubic"):
        """Horizontal coordinates (K, dim−1) [m] of the cells of layer k of a lattice of
        spacing a [m] (centres at least a/2 inside the side walls)."""
        h = [c for c in range(self.dim) if c != 1]
        lo = np.asarray(self.lo)[h] + 0.5 * a
        hi = np.asarray(self.hi)[h] - 0.5 * a
        return _layer(a, k, packing, lo, hi)

    def contains(self, x, R):
        """Whether every grain (x (N, dim), R (N,)) lies inside the region."""
        x, R = np.asarray(x), np.asarray(R)[:, None]
        lo, hi = np.asarray(self.lo) - 1e-12, np.asarray(self.hi) + 1e-12
        return bool(np.all((x - R >= lo) & (x + R <= hi)))

    def walls(self, top):
        """Container walls up to the height ``top`` [m] (open top)."""
        hi = np.array(self.hi)
        hi[1] = top
        return box_walls(self.lo, hi, open_top=True)


@dataclasses.dataclass(frozen=True)
class Rectangle(Box):
    """2D rectangle [lo, hi] [m] (Y vertical; hi[1] may be ``inf``); walls: floor and sides."""

    dim = 2


@dataclasses.dataclass(frozen=True)
class Cylinder:
    """Vertical cylinder (axis parallel to Y through (x, z) = ``center``) of ``radius`` [m],
    from ``y_min`` up to ``y_min + height`` [m] (height may be ``inf``)."""

    radius: float
    y_min: float = 0.0
    height: float = np.inf
    center: tuple = (0.0, 0.0)
    dim = 3

    def __post_init__(self):
        if not 0 < float(self.radius) < np.inf:
            raise ValueError(f"Cylinder: radius must be in (0, inf) (m), got {self.radius}")
        if not 0 < float(self.height):
            raise ValueError(f"Cylinder: height must be in (0, inf] (m), got {self.height}")
        if len(self.center) != 2:
            raise ValueError(f"Cylinder: center must be (x, z) (m), got {self.center}")

    @property
    def floor(self) -> float:
        return float(self.y_min)

    @property
    def top(self) -> float:
        return float(self.y_min + self.height)

    @property
    def section(self) -> float:
        return float(np.pi * self.radius**2)

    def layer_cells(self, a, k=0, packing="cubic"):
        r = self.radius - 0.5 * a
        c = np.asarray(self.center, float)
        if packing == "cubic":  # a square grid through the axis
            g = np.arange(-int(self.radius // a) - 1, int(self.radius // a) + 2) * a
            xz = c + np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
        else:
            xz = _layer(a, k, packing, c - r, c + r)
        return xz[np.linalg.norm(xz - c, axis=1) <= r + 1e-12 * a]

    def contains(self, x, R):
        x, R = np.asarray(x), np.asarray(R)
        r = np.hypot(x[:, 0] - self.center[0], x[:, 2] - self.center[1])
        return bool(np.all((r + R <= self.radius + 1e-12) & (x[:, 1] - R >= self.y_min - 1e-12)
                           & (x[:, 1] + R <= self.top + 1e-12)))

    def walls(self, top):
        """The floor (a plane) and the lateral wall (an infinite :func:`~dem_jax.walls.
        cylinder_wall`, grains inside); ``top`` is unused (open top)."""
        from .walls import cylinder_wall

        cx, cz = self.center
        floor = plane_walls([[cx, self.y_min, cz]], [[0.0, 1.0, 0.0]])
        return floor + cylinder_wall((cx, self.y_min, cz), (0.0, 1.0, 0.0), self.radius,
                                     inside=True)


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


def reserve_neighbors(sim, phi=0.64, margin=None):
    """Size the neighbour list of ``sim`` for the grains packed at compacity ``phi``.

    A deposit starts loose and ends dense: rather than growing the list (each growth
    recompiles and redoes a chunk), allocate it once for a dense state, and let the first
    step rebuild it at the true positions. The stand-in dense state is a Poisson cloud of the
    grains in their current footprint at ``margin`` × ``phi`` (default margin 1.3 in 3D, 1.6
    in 2D): its pairs within the list radius and its fullest cell exceed those of a packing
    at ``phi`` by about that margin. ``phi``: in 2D an area fraction (about 0.84).
    Returns the new capacity (pairs)."""
    from . import neighbor

    st = sim.state
    P = st.particles
    x, R = np.asarray(P.x), np.asarray(P.radius)
    dim = P.dim
    margin = (1.3 if dim == 3 else 1.6) if margin is None else float(margin)
    if not margin >= 1:
        raise ValueError(f"margin must be >= 1, got {margin}")
    V_s = solid_volume(R, dim)
    lo, hi = x.min(0), x.max(0)
    span = np.maximum(hi - lo, 2.0 * R.max())
    S = float(np.prod(np.delete(span, 1)))
    span[1] = min(span[1], V_s / (S * phi * margin))
    cloud = lo + np.random.default_rng(0).uniform(size=x.shape) * span
    nb, ps = neighbor.reallocate(sim.model, st.nbrs, jnp.asarray(cloud, P.x.dtype), st.pair, 1.0)
    C = nb.idx.shape[1]
    po = {k: jnp.zeros((C,) + v.shape[1:], v.dtype) for k, v in st.pair_out.items()}
    sim.state = dataclasses.replace(st, nbrs=nb, pair=ps, pair_out=po,
                                    since_rebuild=jnp.zeros_like(st.since_rebuild))
    return C


# --- deposition -------------------------------------------------------------------------


def _ke_reference(sim, ke_tol, d_mean=None):
    """ke_tol × m̄ g d̄ [J] (m̄, d̄ the mean grain mass and diameter)."""
    P = sim.state.particles
    g = float(np.linalg.norm(np.asarray(sim.params.gravity))) or 9.81
    d = 2.0 * float(np.mean(np.asarray(P.radius))) if d_mean is None else float(d_mean)
    return ke_tol * float(np.mean(np.asarray(P.mass))) * g * d


def agitate(sim, speed, duration, every=100, seed=0):
    """Random agitation to disorder the lattice before the deposit: for ``duration`` [s],
    every ``every`` steps the free grains get random velocities (normal, rms ``speed`` [m/s]
    per axis). (§4.2.1 disorders the lattice with a cohesion force acting at a distance during
    the first hundred steps; random velocities serve the same purpose without a cohesion
    law.) Returns the number of steps run."""
    if not speed >= 0 or not duration >= 0:
        raise ValueError(f"agitation speed (m/s) and duration (s) must be >= 0, "
                         f"got {speed}, {duration}")
    dt = float(sim.params.dt)
    n_chunks = int(np.ceil(duration / (every * dt))) if speed > 0 else 0
    rng = np.random.default_rng(seed)
    for _ in range(n_chunks):
        P = sim.state.particles
        v = rng.normal(0.0, speed, P.v.shape)
        v = jnp.where(P.blocked[:, None], P.v, jnp.asarray(v, P.v.dtype))
        sim.state = dataclasses.replace(sim.state, particles=dataclasses.replace(P, v=v))
        sim.run(every, every=every, fields=("t",), progress=False)
    return n_chunks * every


def deposit(sim, ke_tol=1e-4, max_time=0.4, min_time=0.02, check_every=1000, d_mean=None,
            agitate_speed=0.0, agitate_time=0.0, seed=0, fields=("t", "x", "v", "wall_force"),
            on_frame=None, progress=True, desc=None):
    """Settle ``sim`` under gravity until the mean kinetic energy per grain is below
    ``ke_tol`` × m̄ g d̄ (after at least ``min_time`` [s]) or ``max_time`` [s] has passed.

    Optionally starts with :func:`agitate` (``agitate_speed`` [m/s], ``agitate_time`` [s]).
    The state is checked every ``check_every`` steps; ``on_frame(frame)`` receives the
    ``fields`` of each check ({name: array}). Returns dict(steps, time [s], ke_ratio
    (KE/reference), converged).
    """
    n = sim.state.particles.n
    dt = float(sim.params.dt)
    ke_ref = _ke_reference(sim, ke_tol, d_mean)
    steps = agitate(sim, agitate_speed, agitate_time, seed=seed) if agitate_speed > 0 else 0
    n_max = int(np.ceil(max_time / dt / check_every)) * check_every
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=n_max, unit="step", desc=desc or f"deposit N={n}")
    done, ratio = 0, np.inf
    try:
        while done < n_max:
            r = sim.run(check_every, every=check_every, fields=fields, progress=False)
            done += check_every
            if on_frame is not None:
                on_frame({k: v[-1] for k, v in r.items()})
            ratio = analysis.kinetic_energy(sim.state) / n / ke_ref
            if bar is not None:
                bar.update(check_every)
                bar.set_postfix(ke_ratio=f"{ratio:.2g}")
            if ratio < 1.0 and done * dt > min_time:
                break
    finally:
        if bar is not None:
            bar.close()
    return dict(steps=steps + done, time=(steps + done) * dt, ke_ratio=ratio,
                converged=bool(ratio < 1.0))


# --- compaction (fig. 3.10) -------------------------------------------------------------


def _plane_index(walls, axis, sign):
    """Indices of plane walls whose normal is sign × e_axis."""
    nrm = np.asarray(walls.normal)
    return [w for w in range(walls.n) if walls.kinds[w] == "plane"
            and nrm[w, axis] * sign > 1 - 1e-6]  # (float32 unit normals: 1 - 6e-8)


def _geometry(sim, lid, section, floor_y):
    """(lid index, floor y [m], section S [m²]) given or found from the walls: the lid is
    the plane of normal −Y, the floor the plane of normal +Y, S the product of the distances
    between the planes of normals ±X (and ±Z), or π R_c² of a vertical cylinder wall."""
    W = sim.state.walls
    d = W.dim
    if lid is None:
        tops = _plane_index(W, 1, -1.0)
        if len(tops) != 1:
            raise ValueError(f"lid: give the index of the lid wall (found {len(tops)} plane walls "
                             "with normal -Y)")
        lid = tops[0]
    if not (0 <= int(lid) < W.n and W.kinds[lid] == "plane"
            and np.asarray(W.normal)[lid, 1] < -1 + 1e-6):
        raise ValueError(f"lid must index a plane wall of normal -Y, got {lid}")
    pts = np.asarray(W.point)
    if floor_y is None:
        fl = _plane_index(W, 1, 1.0)
        if len(fl) != 1:
            raise ValueError("floor_y: give the floor height (m) (no single plane of normal +Y)")
        floor_y = float(pts[fl[0], 1])
    cyl = [w for w in range(W.n) if W.kinds[w] == "cylinder"
           and abs(np.asarray(W.normal)[w, 1]) > 1 - 1e-6]
    if section is None and d == 3 and len(cyl) == 1:  # a vertical cylinder container
        section = float(np.pi * np.asarray(W.size)[cyl[0], 0] ** 2)
    if section is None:
        section = 1.0
        for ax in [a for a in range(d) if a != 1]:
            lo, hi = _plane_index(W, ax, 1.0), _plane_index(W, ax, -1.0)
            if len(lo) != 1 or len(hi) != 1:
                raise ValueError("section: give the section S (m^2) of the container (its side "
                                 "walls are not two planes per horizontal axis)")
            section *= float(pts[hi[0], ax] - pts[lo[0], ax])
    if not section > 0:
        raise ValueError(f"section must be > 0 (m^2), got {section}")
    return int(lid), float(floor_y), float(section)


def solid_volume(R, dim=3):
    """Σ 4/3 π R³ [m³] (3D) or Σ π R² [m² per unit length] (2D)."""
    R = np.asarray(R, float)
    return float(np.sum(4.0 / 3.0 * np.pi * R**3) if dim == 3 else np.sum(np.pi * R**2))


def lid_compacity(lid_y, floor_y, section, V_s):
    """φ = V_s / (S h), h = lid_y − floor_y (eq. 3.7)."""
    return V_s / (section * (np.asarray(lid_y) - floor_y))


@dataclasses.dataclass
class Compaction:
    """Result of :func:`compact`. t, phi, mu: histories (one entry per check) of the time
    [s], the lid compacity (eq. 3.7) and the grain–grain μ; phase: 0 loading, 1 friction
    reduction, 2 hold; phi_held: φ at the end of the hold; reached: whether the target was
    reached; lid_force: the Y force of the grains on the lid at the end [N], to compare with
    load + lid_weight [N]."""

    sim: object
    t: np.ndarray
    phi: np.ndarray
    mu: np.ndarray
    phase: np.ndarray
    phi_held: float
    reached: bool
    lid: int
    load: float
    lid_weight: float
    lid_force: float


def compact(sim, target_phi, load, lid=None, section=None, floor_y=None, lid_mass=None,
            tol=0.001, mu_min=0.0, reduce_time=0.05, ramp_time=0.01, hold_time=0.05,
            check_every=200, max_time=1.0, ke_tol=1e-4, reduce_wall_friction=False,
            progress=True):
    """Compact ``sim`` to the compacity ``target_phi`` under a lid loaded by ``load`` [N]
    (thesis §3.2.2.2, fig. 3.10).

    The lid (the plane wall of normal −Y, or index ``lid``) is put on the highest grain and
    made force-driven: Y = :func:`dem_jax.drivers.force` (−F), X/Z fixed, of mass
    ``lid_mass`` [kg] (default n^(2/3) × the mean grain mass). Phases, checked every
    ``check_every`` steps:
      0. F ramps from 0 to ``load`` over ``ramp_time`` [s], then the sample settles (kinetic
         energy criterion ``ke_tol`` as :func:`deposit`) with the initial friction μ_0;
      1. while φ (eq. 3.7, S = ``section``, h = lid − ``floor_y``; both found from the box
         walls by default) is below target − ``tol``, the grain–grain μ decreases linearly
         towards ``mu_min`` by μ_0 per ``reduce_time`` [s] (μ is a traced parameter: no
         recompilation); the decrease pauses while the compaction still runs on its own
         (φ expected to reach the target at the current μ);
      2. μ_0 is restored and the load held for ``hold_time`` [s].
    ``max_time`` [s] bounds phases 0–1. Returns a :class:`Compaction` (``sim`` advanced).
    """
    if not 0 < float(target_phi) < 1:
        raise ValueError(f"target_phi must be in (0, 1), got {target_phi}")
    if not float(load) >= 0:
        raise ValueError(f"load must be >= 0 (N), got {load}")
    for name, v in (("reduce_time", reduce_time), ("hold_time", hold_time),
                    ("max_time", max_time)):
        if not float(v) > 0:
            raise ValueError(f"{name} must be > 0 (s), got {v}")
    lid, floor_y, section = _geometry(sim, lid, section, floor_y)
    st = sim.state
    P = st.particles
    dim = P.dim
    V_s = solid_volume(P.radius, dim)
    mu0 = sim.params.species["mu"]
    if not float(mu_min) >= 0 or float(mu_min) > float(jnp.min(mu0)):
        raise ValueError(f"mu_min must be in [0, initial mu = {float(jnp.min(mu0))}], got {mu_min}")
    # the lid on the highest grain, at rest, force-driven along Y
    top = float(np.max(np.asarray(P.x)[:, 1] + np.asarray(P.radius)))
    W = st.walls
    pt = np.array(W.point)
    pt[lid, 1] = top
    W = dataclasses.replace(W, point=jnp.asarray(pt, W.point.dtype),
                            origin=jnp.asarray(pt, W.point.dtype),
                            velocity=W.velocity.at[lid].set(0.0), accel=W.accel.at[lid].set(0.0))
    axes = dict(zip("xyz"[:dim], ["fixed"] * dim))
    axes["y"] = drivers.force(0.0)
    W = drivers.drive(W, lid, mass=lid_mass, **axes)
    W = drivers.default_masses(W, P)
    m_lid = float(np.asarray(W.mass)[lid])
    g = float(-np.asarray(sim.params.gravity)[1])
    sim.state = refresh_accelerations(sim.model, sim.params, dataclasses.replace(st, walls=W))

    dt = float(sim.params.dt)
    chunk = check_every * dt
    ke_ref = _ke_reference(sim, ke_tol)
    hist = dict(t=[], phi=[], mu=[], phase=[])

    def set_load(F):
        W = sim.state.walls
        sim.state = dataclasses.replace(sim.state, walls=dataclasses.replace(
            W, drive=W.drive.at[lid, 1, 0].set(-F)))

    mu0_walls = sim.params.walls.get("mu")

    def set_mu(mu, scale=1.0):
        p = dataclasses.replace(sim.params, species={**sim.params.species, "mu": mu})
        if reduce_wall_friction and mu0_walls is not None:
            p = dataclasses.replace(p, walls={**p.walls, "mu": mu0_walls * scale})
        sim.params = p

    def advance(phase, mu_now):
        sim.run(check_every, every=check_every, fields=("t",), progress=False)
        phi = float(lid_compacity(float(sim.state.walls.point[lid, 1]), floor_y, section, V_s))
        hist["t"].append(float(sim.state.t)); hist["phi"].append(phi)
        hist["mu"].append(mu_now); hist["phase"].append(phase)
        if bar is not None:
            bar.update(check_every)
            bar.set_postfix(phase=phase, phi=f"{phi:.4f}", mu=f"{mu_now:.3g}")
        return phi

    n_max = int(np.ceil(max_time / chunk))
    n_hold = int(np.ceil(hold_time / chunk))
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=(n_max + n_hold) * check_every, unit="step", desc="compact")
    mu_scale = 1.0  # current μ / μ_0
    target = float(target_phi)
    k = 0
    try:
        # 0. loading
        n_ramp = max(1, int(np.ceil(ramp_time / chunk)))
        phi = np.nan
        while k < n_max:
            set_load(float(load) * min(1.0, (k + 1) / n_ramp))
            phi = advance(0, float(np.max(np.asarray(mu0))))
            k += 1
            ke = analysis.kinetic_energy(sim.state) / P.n
            still = len(hist["phi"]) > 1 and abs(hist["phi"][-1] - hist["phi"][-2]) < 0.1 * tol
            if k >= n_ramp and (ke < ke_ref or still):
                break
        # 1. friction reduction
        d_scale = chunk / float(reduce_time)
        phi_start = phi
        if phi > target + tol:
            warnings.warn(f"compact: the loaded sample (phi = {phi:.4f}) is already denser than "
                          f"target_phi = {target}: lower the load or loosen the deposit")
        while phi < target - tol and k < n_max:
            rate = (hist["phi"][-1] - hist["phi"][-2]) / chunk if len(hist["phi"]) > 1 else 0.0
            stalled = len(hist["phi"]) > 10 and hist["phi"][-1] - hist["phi"][-11] < 0.1 * tol
            if mu_scale == 0.0 and stalled:
                break  # below the target at mu_min and no longer compacting
            # pause the decrease while φ is heading for the target at the current μ;
            # go 4× faster while φ has not started to respond
            if not (rate > 0 and phi + rate * 5 * chunk >= target):
                idle = rate * chunk < 0.2 * tol and phi - phi_start < 0.25 * (target - phi_start)
                boost = 4.0 if idle else 1.0
                mu_scale = max(mu_scale - boost * d_scale, 0.0)
            mu_now = float(mu_min) + (mu0 - float(mu_min)) * mu_scale
            set_mu(mu_now, mu_scale)
            phi = advance(1, float(np.max(np.asarray(mu_now))))
            k += 1
        reached = bool(phi >= target - tol)
        # 2. hold with the initial friction
        set_mu(mu0, 1.0)
        for _ in range(n_hold):
            phi = advance(2, float(np.max(np.asarray(mu0))))
    finally:
        if bar is not None:
            bar.close()
    lid_force = float(np.asarray(sim.state.wall_force)[lid, 1])
    return Compaction(sim=sim, t=np.array(hist["t"]), phi=np.array(hist["phi"]),
                      mu=np.array(hist["mu"]), phase=np.array(hist["phase"]), phi_held=phi,
                      reached=reached, lid=lid, load=float(load), lid_weight=m_lid * g,
                      lid_force=lid_force)


# --- one call ---------------------------------------------------------------------------


@dataclasses.dataclass
class Sample:
    """Result of :func:`prepare_sample`: the Simulation (lid still loaded), the deposition
    summary (:func:`deposit`), the :class:`Compaction` and the held compacity."""

    sim: object
    deposit: dict
    compaction: Compaction
    phi_held: float
    region: object


def prepare_sample(n, psd, container, target_phi, load=None, pressure=2e3, density=2500.0,
                   K_n=1e3, alpha_n=0.5, mu=0.2, mu_wall=0.3, laws=None, species=None,
                   wall_params=None,
                   dt=None, dt_fraction=0.1, mass_factor=1.0, seed=0, spacing=None, jitter=0.5,
                   packing="cubic",
                   agitate_speed=0.0, agitate_time=0.0, ke_tol=1e-4, deposit_time=0.4,
                   compaction=None, progress=True):
    """Prepare a sample of ``n`` grains: sizes from ``psd`` (a :class:`SizeDistribution` or a
    :data:`PRESETS` name), lattice placement in ``container`` (:class:`Box`,
    :class:`Rectangle` or :class:`Cylinder`; an infinite height is sized to the lattice;
    ``spacing``, ``jitter``, ``packing`` as :func:`lattice`),
    gravity deposition (:func:`deposit`) and compaction to ``target_phi`` (:func:`compact`)
    under ``load`` [N] (default ``pressure`` [Pa] × the section).

    Default laws and values (table 4.2 where it applies): linear contact K_n [N/m], viscous
    damping α_n, spring–slider friction μ (grains) and ``mu_wall`` (walls) with K_t = 2/7 K_n
    [N/m], density [kg/m³], the load of §4.1.2.1 (about 2 kPa); override with ``laws``,
    ``species``, ``wall_params``. dt [s] default ``dt_fraction`` × Δt_c; ``seed`` drives the
    sizes, the placement and the agitation; ``compaction``: extra keyword arguments of
    :func:`compact`. The walls are the container's, then the lid (last).
    """
    from .simulation import Simulation

    if isinstance(psd, str):
        if psd not in PRESETS:
            raise ValueError(f"psd: unknown preset {psd!r}; accepted: {sorted(PRESETS)}")
        psd = PRESETS[psd]
    if not isinstance(psd, SizeDistribution):
        raise ValueError("psd must be a SizeDistribution (uniform, normal, classes) or a "
                         f"preset name {sorted(PRESETS)}")
    d = psd.sample(n, seed)
    x, R = lattice(container, d, seed=seed + 1, spacing=spacing, jitter=jitter, packing=packing)
    a = 1.05 * d.max() if spacing is None else float(spacing)
    top = float(np.max(x[:, 1])) + a
    if np.isfinite(container.top):
        top = min(top, container.top)
    dim = container.dim
    walls = container.walls(top)
    up = np.zeros(dim)
    up[1] = -1.0
    lidw = plane_walls([np.where(np.arange(dim) == 1, top, x.mean(0))], [up])
    lidw = drivers.drive(lidw, 0, **dict(zip("xyz"[:dim], ["fixed"] * dim)))
    walls = walls + lidw
    P = make_particles(x, R, density=density)
    laws = laws or InteractionModel("linear", Damping(), tangential="spring_slider")
    if species is None:
        species = dict(K_n=K_n, alpha_n=alpha_n, mu=mu, K_t=2.0 / 7.0 * K_n)
    if wall_params is None and "mu" in species:
        wall_params = dict(mu=mu_wall)
    sim = Simulation.create(P, laws=laws, species=species, walls=walls, wall_params=wall_params,
                            dt=dt, dt_fraction=dt_fraction, mass_factor=mass_factor)
    reserve_neighbors(sim, phi=0.64 if dim == 3 else 0.84)
    dep = deposit(sim, ke_tol=ke_tol, max_time=deposit_time, agitate_speed=agitate_speed,
                  agitate_time=agitate_time, seed=seed + 2, fields=("t",), progress=progress,
                  desc=f"deposit N={n}")
    F = float(pressure) * container.section if load is None else float(load)
    res = compact(sim, target_phi, F, lid=walls.n - 1, section=container.section,
                  floor_y=container.floor, ke_tol=ke_tol, progress=progress, **(compaction or {}))
    return Sample(sim=sim, deposit=dep, compaction=res, phi_held=res.phi_held, region=container)
