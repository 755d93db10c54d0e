"""Grain-size distributions (thesis tables 3.3 and 4.1): uniform, truncated normal and
classes by number of grains; the solid volume of a set of grains."""

from __future__ import annotations

import dataclasses

import numpy as np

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


def solid_volume(R, dim=3):
    """Σ 4/3 π R³ [m³] (3D) or Σ π R² [m² per unit length] (2D)."""
    R = np.asarray(R, float)
    return float(np.sum(4.0 / 3.0 * np.pi * R**3) if dim == 3 else np.sum(np.pi * R**2))
