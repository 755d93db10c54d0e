"""Normal elastic contact laws (thesis §2.2.1).

Each law is a pure function on one pair::

    law(g, p, s) -> (F_el, K_eff, s_new)

``g`` is the pair geometry (laws/geometry.py), ``p`` the pair parameters, ``s`` the pair
state (a dict, empty for stateless laws). F_el ≥ 0 [N] is the repulsive elastic force,
zero when D_n ≥ 0; K_eff [N/m] is the stiffness used by the viscous damping
(ν_crit = 2√(m_eff K_eff), eq. 2.56).
"""

from __future__ import annotations

import jax.numpy as jnp


def linear(g, p, s):
    """Linear contact, F_el = −K_n D_n for D_n < 0 (eq. 2.1).

    Parameters: K_n [N/m]. Pair state: none.
    """
    D_n = g["D_n"]
    F_el = jnp.where(D_n < 0, -p["K_n"] * D_n, 0.0)
    return F_el, p["K_n"], s


def hertz_modulus(E_i, nu_i, E_j, nu_j):
    """Effective modulus E* = ((1 − ν_i²)/E_i + (1 − ν_j²)/E_j)^−1 [Pa] (eq. 2.2)."""
    return 1.0 / ((1.0 - nu_i**2) / E_i + (1.0 - nu_j**2) / E_j)


def hertz(g, p, s):
    """Hertz contact, F_el = (4/3) E* √R (−D_n)^{3/2} for D_n < 0 (eq. 2.2).

    Parameters: E_star [Pa] (from E, ν of both bodies, see :func:`hertz_modulus`);
    R = g["R_eff"] [m]. K_eff = dF/dδ = 2 E* √(R δ) (tangent stiffness, so that α_n keeps
    the meaning of a damping ratio). Pair state: none.
    """
    D_n = g["D_n"]
    on = D_n < 0
    delta = jnp.where(on, -D_n, 0.0)
    root = jnp.sqrt(jnp.where(on, g["R_eff"] * delta, 1.0))
    F_el = jnp.where(on, (4.0 / 3.0) * p["E_star"] * root * delta, 0.0)
    K_eff = jnp.where(on, 2.0 * p["E_star"] * root, 0.0)
    return F_el, K_eff, s


def plastic(g, p, s):
    """Plastic linear contact with loading/unloading status (fig. 2.5).

    Loading follows F = K_n δ (δ = −D_n); unloading and reloading below the largest force
    reached follow the stiffer line F = K_unload (δ − δ_p) with the plastic overlap
    δ_p = δ_max (1 − K_n/K_unload); reloading joins the loading line at F_max = K_n δ_max.
    The force is never negative. The plastic deformation is forgotten when the grains
    separate geometrically (D_n ≥ 0): a new contact starts virgin (thesis §2.2.1).

    Parameters: K_n, K_unload ≥ K_n [N/m].
    Pair state: ``delta_max`` [m] (largest overlap of the current contact); ``loaded``
    (1.0 while on the loading branch, 0.0 once unloaded) as thesis's Υ_charge.
    """
    D_n = g["D_n"]
    on = D_n < 0
    delta = jnp.where(on, -D_n, 0.0)
    delta_max = jnp.where(on, jnp.maximum(s["delta_max"], delta), 0.0)
    K_n, K_u = p["K_n"], p["K_unload"]
    delta_p = delta_max * (1.0 - K_n / K_u)
    F_el = jnp.maximum(jnp.minimum(K_n * delta, K_u * (delta - delta_p)), 0.0)
    F_el = jnp.where(on, F_el, 0.0)
    loaded = jnp.where(on & (delta >= delta_max), 1.0, 0.0)
    K_eff = jnp.where(loaded > 0, K_n, K_u)
    return F_el, K_eff, dict(s, delta_max=delta_max, loaded=loaded)


def plastic_state(dim):
    return {"delta_max": (), "loaded": ()}
