"""The wall stage of a step: grain–wall geometry over (N, W) grouped by kind, the grain laws
with the walls' parameters, the reaction force and moment on each wall."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..laws.geometry import cross_rf, wall_geometry
from ..params import wall_params
from .primitives import _GEOMETRY

_WALL_ARGS = ("point", "normal", "edge", "size", "velocity")


def _over_pairs(walls, pair_fn, grain_args):
    """vmap ``pair_fn(geometry, *grain, point, normal, edge, size, velocity)`` over (N, W):
    one vmap per geometry present (walls grouped statically by kind), outputs in wall order."""
    kinds = walls.kinds or ("plane",) * walls.n
    groups = {}
    for k, kind in enumerate(kinds):
        groups.setdefault(_GEOMETRY[kind], []).append(k)
    if "segment" in kinds and walls.dim != 2:
        raise ValueError(f"segment walls are 2D only, got a {walls.dim}D scene")
    outs, order = [], []
    for fn, idx in groups.items():
        wargs = [getattr(walls, a) for a in _WALL_ARGS]
        if len(groups) > 1:
            wargs = [a[np.asarray(idx)] for a in wargs]
        ng = len(grain_args)
        per_wall = jax.vmap(functools.partial(pair_fn, fn), in_axes=(None,) * ng + (0,) * 5)
        outs.append(jax.vmap(per_wall, in_axes=(0,) * ng + (None,) * 5)(*grain_args, *wargs))
        order += idx
    if len(outs) == 1:
        return outs[0]
    out = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a, axis=1), *outs)
    if order != sorted(order):
        inv = np.argsort(order)
        out = jax.tree_util.tree_map(lambda a: a[:, inv], out)
    return out


def distances(walls, x, radius, space=None):
    """Contact distances D_n (N, W) [m] and unit normals n (N, W, dim) (from the wall to the
    grain) of grains at x (N, dim) [m] of radii ``radius`` [m] against ``walls``; ``space``
    (default free) gives the periodic images."""
    from ..space import free
    x = jnp.atleast_2d(jnp.asarray(x, walls.point.dtype))
    R = jnp.broadcast_to(jnp.asarray(radius, x.dtype), x.shape[:1])
    space = space or free((-1.0,) * x.shape[1], (1.0,) * x.shape[1])
    return _distances(space, walls, x, R)


@functools.partial(jax.jit, static_argnums=0)
def _distances(space, walls, x, R):
    def pair(fn, xi, Ri, point, normal, edge_, size, vel):
        D_n, n, _ = fn(space, xi, Ri, point, normal, edge_, size)
        return D_n, n

    return _over_pairs(walls, pair, (x, R))


def wall_forces(model, params, P, walls, m_in, v, w, wall_state, with_overlap=False, a=None):
    """Forces and moments of all walls on all grains.

    Returns (force (N, dim), torque (N, r) or None, force of the grains on each wall
    (W, dim) [N], new wall-pair state (N, W, ...), moment of the grains' forces on each wall
    about its ``point`` (W, r) [N·m], r = 3 in 3D, 1 (about Z) in 2D). The forces act at the
    contact points x_i − R_i n. ``with_overlap`` adds max(−D_n / R_i) (0 without contact).
    ``a`` (N, dim): the grains' accelerations of the previous step, for the dashpot's velocity
    predictor (laws/damping.py viscous; None: none).
    """
    laws = model.laws
    names = laws.required_params(walls=True)
    W = walls.n
    N = P.n
    space = model.space

    def geom(fn, x, R, vi, wi, mi, *rest):
        ai = rest[0] if a is not None else None
        wpoint, wnormal, wedge, wsize, wvel = rest[-5:]
        D_n, n, dx = fn(space, x, R, wpoint, wnormal, wedge, wsize)
        return wall_geometry(D_n, n, R, vi, wi, wvel, mi, ai), dx

    g, dx = _over_pairs(walls, geom, (P.x, P.radius, v, w, m_in)
                        + ((a,) if a is not None else ()))
    p = wall_params(names, params.species, params.walls, P.species[:, None],
                    jnp.arange(W)[None, :])
    p = {k: jnp.broadcast_to(val, (N, W)) for k, val in p.items()}
    g, p = jax.lax.optimization_barrier((g, p))  # see integrate.pair_forces
    def one(g, p, s, dt):
        return laws.evaluate(g, p, s, dt, cohesive=False)

    ev = jax.vmap(jax.vmap(one, in_axes=(0, 0, 0, None)), in_axes=(0, 0, 0, None))
    out, new_state = ev(g, p, wall_state, params.dt)
    out, new_state = jax.lax.optimization_barrier((out, new_state))
    F = jnp.sum(out["force"], axis=1)
    T = jnp.sum(out["torque_i"], axis=1) if laws.has_torque else None
    # reaction of the grains on each wall: force, and moment about the wall's reference
    # point of the forces applied at the contact points x_i − R_i n
    f_w = -out["force"]                                       # (N, W, dim) on the walls
    if all(k == "plane" for k in walls.kinds):  # the plane-only scene, as benchmarked
        arm = space.displacement(P.x[:, None, :] - P.radius[:, None, None] * g["n"],
                                 walls.point[None, :, :])
    else:
        arm = dx - P.radius[:, None, None] * g["n"]
    torque_w = jnp.sum(cross_rf(arm, f_w), axis=0)
    if with_overlap:  # largest overlap over the grain radius (integrity check)
        ov = jnp.max(-g["D_n"] / P.radius[:, None], initial=0.0)
        return F, T, jnp.sum(f_w, axis=0), new_state, torque_w, jax.lax.stop_gradient(ov)
    return F, T, jnp.sum(f_w, axis=0), new_state, torque_w
