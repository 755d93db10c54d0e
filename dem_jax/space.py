"""Simulation domains: free, mono-periodic (one axis) and fully periodic, in 2D or 3D.

A :class:`Space` is static (hashable): it changes the trace. Periodic axes use the
minimum-image convention and positions are wrapped when a centre crosses a boundary
(thesis §2.3.5.2: image grains are implicit in the minimum-image displacement).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class Space:
    """Domain of a simulation.

    Attributes:
      dim: 2 (disks in the XY plane, rotation about Z) or 3 (spheres).
      lo, hi: domain corners [m] (tuples of length dim). For a periodic axis they are the
        bounds X_period^min, X_period^max; for a free axis they only size the cell list
        (particles may leave them, at some cost in neighbour search).
      periodic: one bool per axis.
    """

    dim: int
    lo: tuple
    hi: tuple
    periodic: tuple

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {self.dim}")
        for name in ("lo", "hi", "periodic"):
            v = getattr(self, name)
            if len(v) != self.dim:
                raise ValueError(f"Space.{name} must have {self.dim} entries, got {v}")
        object.__setattr__(self, "lo", tuple(float(x) for x in self.lo))
        object.__setattr__(self, "hi", tuple(float(x) for x in self.hi))
        object.__setattr__(self, "periodic", tuple(bool(p) for p in self.periodic))
        if any(h <= l for l, h in zip(self.lo, self.hi)):
            raise ValueError(f"Space.hi must exceed Space.lo on every axis, got lo={self.lo}, hi={self.hi}")

    @property
    def length(self) -> np.ndarray:
        return np.asarray(self.hi) - np.asarray(self.lo)

    @property
    def any_periodic(self) -> bool:
        return any(self.periodic)

    def displacement(self, xa, xb):
        """x_a − x_b with the minimum image on periodic axes (last axis = components)."""
        d = xa - xb
        if not self.any_periodic:
            return d
        L = jnp.asarray(self.length, d.dtype)
        per = jnp.asarray(self.periodic)
        return jnp.where(per, d - L * jnp.round(d / L), d)

    def wrap(self, x):
        """Translate centres that crossed a periodic boundary by ±L (thesis §2.3.5.2)."""
        if not self.any_periodic:
            return x
        lo = jnp.asarray(self.lo, x.dtype)
        L = jnp.asarray(self.length, x.dtype)
        per = jnp.asarray(self.periodic)
        return jnp.where(per, lo + jnp.mod(x - lo, L), x)


def free(lo, hi) -> Space:
    """Non-periodic domain; ``lo``/``hi`` bound the region where grains are expected."""
    return Space(len(lo), tuple(lo), tuple(hi), (False,) * len(lo))


def mono_periodic(lo, hi, axis: int = 0) -> Space:
    """Periodic along one axis (default X, as in the thesis fig. 2.25), free elsewhere."""
    dim = len(lo)
    if not 0 <= axis < dim:
        raise ValueError(f"axis must be in [0, {dim - 1}], got {axis}")
    return Space(dim, tuple(lo), tuple(hi), tuple(a == axis for a in range(dim)))


def periodic(lo, hi) -> Space:
    """Fully periodic box."""
    return Space(len(lo), tuple(lo), tuple(hi), (True,) * len(lo))
