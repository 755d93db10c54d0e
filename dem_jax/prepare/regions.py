"""Regions that hold a sample: :class:`Box` (3D), :class:`Rectangle` (2D) and the vertical
:class:`Cylinder`, with their lattice layers, containment test and container walls."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..state import box_walls, plane_walls
from .placement import _layer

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
        from ..walls import cylinder_wall

        cx, cz = self.center
        floor = plane_walls([[cx, self.y_min, cz]], [[0.0, 1.0, 0.0]])
        return floor + cylinder_wall((cx, self.y_min, cz), (0.0, 1.0, 0.0), self.radius,
                                     inside=True)
