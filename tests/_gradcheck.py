"""Shared check: reverse-mode gradient of a rollout observable against central differences."""

import jax
import jax.numpy as jnp
import numpy as np


def assert_grad_matches_fd(f, args, rel=1e-6, rtol=1e-4):
    """jax.grad of scalar f w.r.t. every positional arg equals (f(a+h) − f(a−h))/2h.

    The discrete DEM map is piecewise smooth (stick/slip, contact onset): a large step
    straddles such events, hence the small relative step ``rel`` (float64).
    """
    g = jax.jit(jax.grad(f, argnums=tuple(range(len(args)))))(*args)
    fj = jax.jit(f)
    for k in range(len(args)):
        h = rel * args[k]
        up = [a + (h if m == k else 0.0) for m, a in enumerate(args)]
        dn = [a - (h if m == k else 0.0) for m, a in enumerate(args)]
        fd = (fj(*up) - fj(*dn)) / (2 * h)
        assert float(jnp.abs(g[k])) > 0, f"zero gradient for argument {k}"
        np.testing.assert_allclose(g[k], fd, rtol=rtol)
