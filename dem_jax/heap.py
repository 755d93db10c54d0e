"""Free surface and angle of repose of a 2D heap of disks (thesis §4.2.3, fig. 4.22–4.23).

The thesis measures two slopes per run by hand (ImageJ) and reports their mean as θ_R and
their difference as its "variability" (not a standard deviation). Here both slopes are
measured automatically, with one fixed rule and no hand-picked points:

1. *Free surface* (:func:`free_surface`): the domain [lo, hi] is cut into columns of width
   ``bin_width`` (default the mean radius); the surface height h(x_c) of a column is the
   top of the highest disk above its centre line, max_i (y_i + √(R_i² − (x_c − x_i)²)) over
   the disks with |x_c − x_i| < R_i, or ``base`` for an empty column.
2. *Slope of one side* (:func:`side_slope`): on one side of a heap (an interval of columns,
   the heap going up or down across it), with h_min and h_max the lowest and highest
   surface heights there and H = h_max − h_min, the straight line h = a + b x is fitted by
   least squares to every column between the first and the last column whose height is in
   the band h_min + f_lo H ≤ h ≤ h_min + f_hi H (default f_lo = 0.2, f_hi = 0.8), then
   refitted (three times) to the columns of that extent where the fitted line lies in the
   band: the toe (the lowest 20 % of the heap) and the crest (the top 20 %) are left out.
   (The selection is on x: one on h alone would bias the slope towards 0.) A cliff gives
   fewer than ``min_points`` columns in the band: not measurable. The angle is atan|b| [deg]. Fewer than ``min_points`` columns in the
   band, or H below ``min_height`` [m] (default one mean diameter): no measurable slope
   (NaN), as the thesis finds above η ≈ 0.25.
   On synthetic heaps of 0.6–1.4 mm disks with 60 mm long slopes (tests/test_hopper.py)
   one side is within ≈ 0.5° (one standard deviation; 1.5° at worst) of the true slope, and
   the mean of two sides within 1°.
3. *Angle of repose* (:func:`repose_angle`): the two slopes θ_1, θ_2 of two sides (the two
   residual slopes beside a trap, or the two flanks of a cone), θ_R = (θ_1 + θ_2)/2 and the
   variability |θ_1 − θ_2|.

Units: positions, radii, heights [m]; angles [deg].
"""

from __future__ import annotations

import dataclasses

import numpy as np


def _xr(x, R):
    x = np.asarray(x, float)
    R = np.broadcast_to(np.asarray(R, float), (len(x),))
    if x.ndim != 2 or x.shape[1] < 2:
        raise ValueError(f"x must have shape (N, 2) (2D disk centres, m), got {x.shape}")
    if not np.all(R > 0):
        raise ValueError("R must be > 0 (m)")
    return x[:, :2], R


def free_surface(x, R, lo, hi, bin_width=None, base=np.nan):
    """Column centres x_c (n,) and surface heights h (n,) [m] of the disks (x (N, 2), R (N,))
    over [lo, hi] (rule 1 of the module docstring). ``bin_width`` [m] default ⟨R⟩."""
    x, R = _xr(x, R)
    if not hi > lo:
        raise ValueError(f"free_surface needs lo < hi (m), got lo={lo}, hi={hi}")
    w = float(R.mean() if bin_width is None else bin_width)
    if not w > 0:
        raise ValueError(f"bin_width must be > 0 (m), got {bin_width}")
    n = max(1, int(np.floor((hi - lo) / w)))
    xc = lo + (np.arange(n) + 0.5) * (hi - lo) / n
    dx = xc[:, None] - x[None, :, 0]
    inside = np.abs(dx) < R[None, :]
    top = np.where(inside, x[None, :, 1] + np.sqrt(np.clip(R[None, :] ** 2 - dx ** 2, 0, None)),
                   -np.inf)
    h = top.max(1) if len(x) else np.full(n, -np.inf)
    return xc, np.where(np.isfinite(h), h, base)


@dataclasses.dataclass
class Slope:
    """One side's fit: angle [deg] (NaN: not measurable), slope b = dh/dx, intercept a [m],
    the band [h_lo, h_hi] [m] and the number of columns fitted."""

    angle: float
    slope: float
    intercept: float
    h_lo: float
    h_hi: float
    n_points: int


def side_slope(xc, h, fractions=(0.2, 0.8), min_points=4, min_height=0.0, toe=None) -> Slope:
    """Least-squares slope of the surface columns (xc, h) in the height band of rule 2.
    ``toe`` [m]: the height of the heap's foot when it is known (the floor's top beside a
    trap), used for h_min instead of the lowest column."""
    xc, h = np.asarray(xc, float), np.asarray(h, float)
    f_lo, f_hi = fractions
    if not 0 <= f_lo < f_hi <= 1:
        raise ValueError(f"fractions must satisfy 0 <= f_lo < f_hi <= 1, got {fractions}")
    ok = np.isfinite(h)
    nan = Slope(np.nan, np.nan, np.nan, np.nan, np.nan, 0)
    if ok.sum() < 2:
        return nan
    h_min, h_max = (h[ok].min() if toe is None else float(toe)), h[ok].max()
    H = h_max - h_min
    lo, hi = h_min + f_lo * H, h_min + f_hi * H
    inb = ok & (h >= lo) & (h <= hi)
    if H <= min_height or inb.sum() < min_points:
        return dataclasses.replace(nan, h_lo=lo, h_hi=hi, n_points=int(inb.sum()))
    x_lo, x_hi = xc[inb].min(), xc[inb].max()
    band = ok & (xc >= x_lo) & (xc <= x_hi)
    b, a = np.polyfit(xc[band], h[band], 1)
    for _ in range(3):  # refit where the fitted line is inside the band (within that extent)
        if b == 0:
            break
        x1, x2 = sorted(((lo - a) / b, (hi - a) / b))
        sel = ok & (xc >= max(x1, x_lo)) & (xc <= min(x2, x_hi))
        if sel.sum() < min_points:
            break
        band = sel
        b, a = np.polyfit(xc[band], h[band], 1)
    return Slope(float(np.degrees(np.arctan(abs(b)))), float(b), float(a), float(lo), float(hi),
                 int(band.sum()))


@dataclasses.dataclass
class ReposeAngle:
    """θ_R = mean of the two sides' angles [deg], variability = their difference [deg]
    (thesis §4.2.3), the two :class:`Slope` fits and the surface (xc, h) [m]."""

    theta: float
    variability: float
    sides: tuple
    xc: np.ndarray
    h: np.ndarray


def repose_angle(x, R, sides, bin_width=None, fractions=(0.2, 0.8), min_points=4,
                 min_height=None, base=np.nan, toe=None) -> ReposeAngle:
    """Angle of repose from two sides of a heap (rule 3). ``sides``: two intervals
    ((x0, x1), (x2, x3)) [m], each holding one slope (e.g. the residual heaps left and right
    of a trap). min_height default ⟨2R⟩; ``toe``: see :func:`side_slope`."""
    x, R = _xr(x, R)
    if len(sides) != 2:
        raise ValueError(f"sides must hold two intervals ((x0, x1), (x2, x3)) (m), got {sides}")
    d = 2.0 * float(R.mean())
    mh = d if min_height is None else float(min_height)
    fits, XC, HH = [], [], []
    for lo, hi in sides:
        xc, h = free_surface(x, R, lo, hi, bin_width, base)
        fits.append(side_slope(xc, h, fractions, min_points, mh, toe))
        XC.append(xc)
        HH.append(h)
    a1, a2 = fits[0].angle, fits[1].angle
    return ReposeAngle(float(0.5 * (a1 + a2)), float(abs(a1 - a2)), tuple(fits),
                       np.concatenate(XC), np.concatenate(HH))


def cone_sides(x, R, lo, hi, bin_width=None):
    """The two flanks ((lo, x_crest), (x_crest, hi)) of a single heap (a cone) over [lo, hi],
    split at the column of its highest surface point."""
    xc, h = free_surface(x, R, lo, hi, bin_width)
    k = int(np.nanargmax(h))
    return (lo, float(xc[k])), (float(xc[k]), hi)


@dataclasses.dataclass
class EquivalentAngle:
    """θ_eq = mean of the two sides' equivalent angles [deg], variability = their
    difference [deg], the per-side angles and the areas under the free surface [m²]."""

    theta: float
    variability: float
    angles: tuple
    areas: tuple


def equivalent_angle(x, R, sides, base, bin_width=None) -> EquivalentAngle:
    """The equivalent angle of each side of a heap: the slope of the right triangle with
    the same area as the free surface over that side (an integral, so it does not depend
    on which columns a fit keeps; a companion of :func:`repose_angle`, not in the thesis).

    Each side (lo, hi) [m] holds one slope rising from height ``base`` [m] at one end to
    the other end (a residual heap from a trap's edge to its wall); with A = ∫ (h(x) −
    base)⁺ dx over the side (rule 1's surface, empty columns at ``base``) and L = hi − lo,
    A = ½ L² tan θ_eq, so θ_eq = atan(2A/L²) [deg]. A heap whose top is cut (a plateau, a
    cliff short of the end) reads lower than its slope; the surface roughness (≈ R) biases
    tan θ_eq by ≈ −2R/L."""
    x, R = _xr(x, R)
    if len(sides) != 2:
        raise ValueError(f"sides must hold two intervals ((x0, x1), (x2, x3)) (m), got {sides}")
    bw = float(R.mean()) if bin_width is None else float(bin_width)
    angles, areas = [], []
    for lo, hi in sides:
        L = float(hi - lo)
        if not L > 0:
            raise ValueError(f"a side must have lo < hi (m), got {(lo, hi)}")
        xc, h = free_surface(x, R, lo, hi, bw, base)
        h = np.where(np.isfinite(h), h, base)
        A = float(np.sum(np.maximum(h - base, 0.0)) * (L / len(xc)))
        areas.append(A)
        angles.append(float(np.degrees(np.arctan(2.0 * A / L ** 2))))
    return EquivalentAngle(float(0.5 * (angles[0] + angles[1])), float(abs(angles[0] - angles[1])),
                           tuple(angles), tuple(areas))
