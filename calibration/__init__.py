"""Calibration of dem_jax micro parameters against macroscopic measurements (thesis §3.3).

* :mod:`calibration.transforms` — parameters in unconstrained coordinates (log K_n,
  logit p, softplus μ) for gradient descent;
* :mod:`calibration.sweep` — batched (``vmap``ped, jitted, optionally sharded over devices)
  direct-shear runs over water contents and normal stresses: τ(δℓ) of every run in one call,
  then c(w), tan φ(w), Z_L(w), η(w);
* :mod:`calibration.objective` — a differentiable objective from shear runs: (c, tan φ) of
  the steady τ at several σ, the pre-peak slope (K_n), the dilatancy; forward- and
  reverse-mode Jacobians;
* :mod:`calibration.fit` — :func:`fit`: optax Adam / L-BFGS or Levenberg–Marquardt in
  unconstrained coordinates, history on disk after each step, resume, early stopping,
  a clear stop on a non-finite loss;
* :mod:`calibration.identify` — the Jacobian's singular values/vectors: which parameter
  combinations the observables pin down;
* :mod:`calibration.recover` — the synthetic recovery; :mod:`calibration.materials` — fits
  to the thesis materials (tables 3.2, 3.5) with the capillary scaling and c_th (eq. 3.27).
"""

from . import fit as fitting, identify, objective, sweep, transforms
from .fit import FitResult, NonFiniteError, fit, load_history
from .identify import Identifiability, identifiability
from .objective import ShearObjective, bridge_temperature_bias, mohr_coulomb_lsq
from .sweep import ShearSweep, shear_sweep, stack_states
from .transforms import Transform, Unconstrained

__all__ = ["fit", "fitting", "FitResult", "NonFiniteError", "load_history", "identify", "objective", "sweep", "transforms", "Identifiability", "identifiability",
           "ShearObjective", "bridge_temperature_bias", "mohr_coulomb_lsq", "ShearSweep",
           "shear_sweep", "stack_states", "Transform", "Unconstrained"]
