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


def assert_jacobian_matches_fd(observe, observables, u, J, e0, H=1e-6, tol=1e-4):
    """Each column J[:, k] of an objective's Jacobian equals the central difference
    (observe(u + H e_k) − observe(u − H e_k)) / 2H, relative to each observable's largest
    sensitivity, ≤ ``tol``; the steps must cross no contact or bond event (``events`` of
    the perturbed runs equal those of ``e0``, the unperturbed run's details)."""
    assert np.all(np.isfinite(J)) and np.all(np.abs(J).max(axis=1) > 0)
    for k in range(len(u)):
        du = np.zeros_like(u)
        du[k] = H
        up, dn = observe(u + du), observe(u - du)
        assert np.array_equal(up["events"], e0["events"])
        assert np.array_equal(dn["events"], e0["events"])
        fd = np.array([(up[o] - dn[o]) / (2 * H) for o in observables])
        err = np.abs(fd - J[:, k]) / np.abs(J).max(axis=1)
        assert err.max() <= tol, (k, fd, J[:, k], err)
