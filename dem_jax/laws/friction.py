"""Sliding and rolling friction (thesis §2.2.3).

Tangential laws have the signature ``law(g, p, s, F_rep, dt) -> (F_t, s_new)``: F_t [N] is
the friction force on grain i (on j it is −F_t), ``F_rep = max(F_n − F_coh, 0)`` [N] is the
repulsive part of the normal force that sets the slip threshold μ F_rep (eq. 2.16: with
cohesion the threshold is μ(F_n − F_coh), never negative). The force opposes the sliding
velocity v_t of i relative to j (contact point of i minus that of j).

Rolling laws have the signature ``law(g, p, s, F_rep) -> (M_i, M_j, s_new)`` with the
moments [N·m] on i and j.
"""

from __future__ import annotations

import jax.numpy as jnp

from .geometry import safe_norm, unit, vdot
from .registry import Law, register


def coulomb(g, p, s, F_rep, dt):
    """Regularized Coulomb friction on the sliding velocity (eqs. 2.15–2.16).

    F_t = −min(K_t |v_t|, μ F_rep) v_t/|v_t|.
    Parameters: mu (–), K_t [N·s/m] (a viscosity, the regularization coefficient).
    Pair state: none.
    """
    return _capped(-p["K_t"] * g["v_t"], p["mu"] * F_rep), s


def _capped(F, thr):
    """F scaled down to |F| ≤ thr; 0 where thr ≤ 0. Written on F itself (not |F|·F/|F|) so
    that the Jacobian at F = 0 is that of the regularized branch (double where, STYLE 5)."""
    f = safe_norm(F)
    slip = f > thr
    scale = jnp.where(slip, thr / jnp.where(slip, f, 1.0), 1.0)
    return F * jnp.where(thr > 0, scale, 0.0)[..., None]


def spring_slider(g, p, s, F_rep, dt):
    """Coulomb friction on the tangential displacement (spring–slider with history).

    The elastic tangential displacement ξ is first rotated into the current tangent plane
    (its norm kept), then incremented by v_t dt; F_t = −K_t ξ, and if |F_t| > μ F_rep the
    force is set to the threshold and ξ is shortened to −F_t/K_t (sliding). ξ is reset when
    the grains separate (D_n ≥ 0).
    Parameters: mu (–), K_t [N/m]. Pair state: ``xi`` (dim-vector) [m].
    """
    n = g["n"]
    on = g["D_n"] < 0
    xi = s["xi"]
    xi_t = xi - vdot(xi, n)[..., None] * n
    old = safe_norm(xi)
    new = safe_norm(xi_t)
    # ratio 1 (not 0) at ξ_t = 0: the value is the same and dξ_new/dξ stays the projection
    xi_t = xi_t * jnp.where(new > 0, old / jnp.where(new > 0, new, 1.0), 1.0)
    xi_new = xi_t + g["v_t"] * dt
    F_t = -p["K_t"] * xi_new
    thr = p["mu"] * F_rep
    ft = safe_norm(F_t)
    slip = ft > thr
    scale = jnp.where(slip, thr / jnp.where(slip, ft, 1.0), 1.0)
    F_t = F_t * scale
    xi_new = xi_new * scale
    F_t = jnp.where(on, F_t, 0.0)
    xi_new = jnp.where(on, xi_new, 0.0)
    return F_t, dict(s, xi=xi_new)


def spring_slider_state(dim):
    return {"xi": (dim,)}


def norton_hoff(g, p, s, F_rep, dt):
    """Norton–Hoff friction, F_t = −μ F_rep |v_t|^{p−1} v_t (eq. 2.17), 0 < p ≤ 1.

    v_t in m/s (the law is not dimensionally homogeneous, as in the thesis).
    Parameters: mu (–), p_nh (–). Pair state: none.
    """
    u, vt = unit(g["v_t"])
    pos = vt > 0
    mag = jnp.where(pos, jnp.power(jnp.where(pos, vt, 1.0), p["p_nh"]), 0.0)
    return -(p["mu"] * F_rep * mag)[..., None] * u, s


def rolling(g, p, s, F_rep):
    """Rolling friction (eq. 2.18).

    M_i = −min(K_roll |ω_r|, μ_roll F_rep) R_i ω_r/|ω_r| on i and the opposite direction
    with R_j on j, where ω_r = ω_i − ω_j (in 3D its component along n, the twist, is
    removed). Parameters: mu_roll (–), K_roll [N·s/rad]. Pair state: none.
    """
    w = g["w_rel"]
    if w.shape[-1] == 3:
        w = w - vdot(w, g["n"])[..., None] * g["n"]
    M = _capped(-p["K_roll"] * w, p["mu_roll"] * F_rep)
    return M * g["R_i"], -M * g["R_j"], s


# --- registry rows (laws/registry.py) --------------------------------------------------

register("tangential", "coulomb", Law(
    coulomb, ("mu", "K_t"), doc="regularized Coulomb (eq. 2.16)", native=1,
    native_cols=("mu", "K_t"), torque=True))
register("tangential", "spring_slider", Law(
    spring_slider, ("mu", "K_t"), spring_slider_state, "Coulomb with history", native=2,
    native_cols=("mu", "K_t"), torque=True))
register("tangential", "norton_hoff", Law(
    norton_hoff, ("mu", "p_nh"), doc="eq. 2.17", torque=True))
register("rolling", "rolling", Law(
    rolling, ("mu_roll", "K_roll"), doc="eq. 2.18", torque=True))
