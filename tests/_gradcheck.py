"""Shared check: reverse-mode gradient of a rollout observable against central differences."""

import jax
import jax.numpy as jnp
import numpy as np


def assert_value_and_grad_matches_fd(f, args, rel=1e-6, rtol=1e-4, vg=None):
    """jax.grad of f w.r.t. every positional arg equals (f(a+h) − f(a−h))/2h, h = rel a.

    ``f(*args) -> (scalar, aux)``; returns the aux of the unperturbed call. The value, the
    gradient and the differences all come from ONE compiled ``value_and_grad`` (for a
    rollout the compilation is the costly part of the check); ``vg``: an already compiled
    ``jit(value_and_grad(f, argnums=all, has_aux=True))`` to reuse. The discrete DEM map is
    piecewise smooth (stick/slip, contact onset): a large step straddles such events, hence
    the small relative step ``rel`` (float64).
    """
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


def assert_grad_matches_fd(f, args, rel=1e-6, rtol=1e-4):
    """The same check for a scalar ``f`` without aux."""
    assert_value_and_grad_matches_fd(lambda *a: (f(*a), None), args, rel, rtol)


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
