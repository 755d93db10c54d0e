"""Grain–wall interactions (thesis §2.3.5.1): frictional contact only, never cohesion.

A plane wall (a line in 2D) is given by a point p, a unit normal n̂ pointing to the grains
and a prescribed velocity. For grain i: D_n = (x_i − p)·n̂ − R_i, contact normal n̂ (from the
wall, playing j, to the grain). Walls do not interact with each other. The same laws as
between grains apply, with the wall's own parameters (K_n•, α_n•, μ•, K_t•) and
m_eff = m_i (the wall is not moved by the grains here).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .laws.geometry import cross_rf, vdot, wall_geometry
from .params import wall_params


def plane_distance(x, R, point, normal):
    """D_n [m] and normal of grain (x, R) against a plane (point, unit normal)."""
    return vdot(x - point, normal) - R, normal


def wall_forces(model, params, P, walls, m_in, v, w, wall_state):
    """Forces and moments of all plane walls on all grains.

    Returns (force (N, dim), torque (N, r) or None, force of the grains on each wall
    (W, dim), new wall-pair state (N, W, ...)).
    """
    laws = model.laws
    names = laws.required_params(walls=True)
    W = walls.n
    N = P.n

    def geom(x, R, vi, wi, mi, wpoint, wnormal, wvel):
        D_n, n = plane_distance(x, R, wpoint, wnormal)
        return wall_geometry(D_n, n, R, vi, wi, wvel, mi)

    per_wall = jax.vmap(geom, in_axes=(None, None, None, None, None, 0, 0, 0))
    g = jax.vmap(per_wall, in_axes=(0, 0, 0, 0, 0, None, None, None))(
        P.x, P.radius, v, w, m_in, walls.point, walls.normal, walls.velocity)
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
    arm = P.x[:, None, :] - P.radius[:, None, None] * g["n"] - walls.point[None, :, :]
    torque_w = jnp.sum(cross_rf(arm, f_w), axis=0)
    return F, T, jnp.sum(f_w, axis=0), new_state, torque_w
