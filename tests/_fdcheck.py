"""Gradient check with one compilation: the value and the reverse-mode gradient of a rollout
observable, and the central differences, all from one compiled ``value_and_grad``.

The same rule as ``_gradcheck.assert_grad_matches_fd`` (relative step ``rel``, tolerance
``rtol``, every argument checked, non-zero gradients); it only avoids compiling the plain
function a second time next to its gradient (for a rollout, the costly part of the check).
"""

import jax
import jax.numpy as jnp
import numpy as np


def assert_value_and_grad_matches_fd(f, args, rel=1e-6, rtol=1e-4, vg=None):
    """jax.grad of f w.r.t. every positional arg equals (f(a+h) − f(a−h))/2h, h = rel a.

    ``f(*args) -> (scalar, aux)``; returns the aux of the unperturbed call. ``vg``: an
    already compiled ``jit(value_and_grad(f, argnums=all, has_aux=True))`` to reuse."""
    if vg is None:
        vg = jax.jit(jax.value_and_grad(f, argnums=tuple(range(len(args))), has_aux=True))
    (_, aux), g = vg(*args)
    for k in range(len(args)):
        h = rel * args[k]
        up = [a + (h if m == k else 0.0) for m, a in enumerate(args)]
        dn = [a - (h if m == k else 0.0) for m, a in enumerate(args)]
        fd = (vg(*up)[0][0] - vg(*dn)[0][0]) / (2 * h)
        assert float(jnp.abs(g[k])) > 0, f"zero gradient for argument {k}"
        np.testing.assert_allclose(g[k], fd, rtol=rtol)
    return aux
