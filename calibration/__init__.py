"""Calibration of dem_jax micro parameters against macroscopic measurements (thesis §3.3).

* :mod:`calibration.transforms` — parameters in unconstrained coordinates (log K_n,
  logit p, softplus μ) for gradient descent;
* :mod:`calibration.sweep` — batched (``vmap``ped, jitted, optionally sharded over devices)
  direct-shear runs over water contents and normal stresses: τ(δℓ) of every run in one call,
  then c(w), tan φ(w), Z_L(w), η(w).
"""

from . import sweep, transforms
from .sweep import ShearSweep, shear_sweep, stack_states
from .transforms import Transform, Unconstrained

__all__ = ["sweep", "transforms", "ShearSweep", "shear_sweep", "stack_states", "Transform",
           "Unconstrained"]
