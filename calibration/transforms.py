"""Unconstrained coordinates for calibrated parameters.

Gradient descent moves freely in R^k; physical parameters live in ranges. Each parameter
gets a smooth bijection u ∈ R → θ in its range:

* ``log``      θ = exp(u)                 θ > 0        (stiffnesses K_n [N/m], K_t)
* ``logit``    θ = lo + (hi − lo) σ(u)      lo < θ < hi  (bridge density p ∈ (0, 1))
* ``softplus`` θ = lo + log(1 + e^u)       θ > lo       (friction μ ≥ 0)
* ``identity`` θ = u

The chain rule through the bijection is JAX's: differentiate ``loss(Unconstrained.to_params(u))``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

KINDS = ("log", "logit", "softplus", "identity")


@dataclasses.dataclass(frozen=True)
class Transform:
    """The bijection of one parameter: ``kind`` in :data:`KINDS`, range [lo, hi]."""

    kind: str
    lo: float = 0.0
    hi: float = 1.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "logit" and not float(self.lo) < float(self.hi):
            raise ValueError(f"logit needs lo < hi, got lo={self.lo}, hi={self.hi}")

    def forward(self, u):
        """u (unconstrained) -> θ."""
        if self.kind == "log":
            return jnp.exp(u)
        if self.kind == "logit":
            return self.lo + (self.hi - self.lo) * jax.nn.sigmoid(u)
        if self.kind == "softplus":
            return self.lo + jax.nn.softplus(u)
        return u

    def inverse(self, theta):
        """θ -> u; refuses θ outside the open range (naming it)."""
        t = np.asarray(theta, float)
        if self.kind == "log":
            if not np.all(t > 0):
                raise ValueError(f"a 'log' parameter must be > 0, got {theta}")
            return np.log(t)
        if self.kind == "logit":
            if not np.all((t > self.lo) & (t < self.hi)):
                raise ValueError(f"a 'logit' parameter must be in ({self.lo}, {self.hi}), "
                                 f"got {theta}")
            z = (t - self.lo) / (self.hi - self.lo)
            return np.log(z) - np.log1p(-z)
        if self.kind == "softplus":
            if not np.all(t > self.lo):
                raise ValueError(f"a 'softplus' parameter must be > {self.lo}, got {theta}")
            y = t - self.lo
            return y + np.log(-np.expm1(-y))  # log(e^y − 1), stable for large y
        return t


DEFAULTS = {"K_n": Transform("log"), "K_t": Transform("log"), "mu": Transform("softplus"),
            "bridge_density": Transform("logit", 0.0, 1.0), "alpha_n": Transform("logit", 0, 1)}


@dataclasses.dataclass(frozen=True)
class Unconstrained:
    """A named set of calibrated parameters and their transforms.

    ``Unconstrained({"K_n": Transform("log"), ...})`` or ``Unconstrained.of("K_n", "mu")``
    (the :data:`DEFAULTS` transforms). ``to_unconstrained(values)`` -> jnp vector u;
    ``to_params(u)`` -> {name: θ} (differentiable)."""

    transforms: dict

    @classmethod
    def of(cls, *names):
        bad = [n for n in names if n not in DEFAULTS]
        if bad:
            raise ValueError(f"no default transform for {bad}; accepted: {sorted(DEFAULTS)} "
                             "(or give Unconstrained({name: Transform(...)}))")
        return cls({n: DEFAULTS[n] for n in names})

    @property
    def names(self) -> tuple:
        return tuple(self.transforms)

    def to_unconstrained(self, values: dict):
        missing = [n for n in self.names if n not in values]
        if missing:
            raise ValueError(f"values for {missing} are missing")
        return jnp.asarray([float(self.transforms[n].inverse(values[n])) for n in self.names])

    def to_params(self, u) -> dict:
        return {n: self.transforms[n].forward(u[k]) for k, n in enumerate(self.names)}
