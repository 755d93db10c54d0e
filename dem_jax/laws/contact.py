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
import numpy as np

from ..timestep import (contact_duration, hertz_contact_duration, stiffness_rule,
                        system_effective_mass)
from .cohesion import jkr_simplified_parts, jkr_simplified_state
from .registry import Law, register, species_max, species_min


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


def jkr_simplified_normal(g, p, s):
    """Normal-slot form of :func:`~dem_jax.laws.cohesion.jkr_simplified` (model law
    ``'jkr_simplified'``).

    Returns (F_rep, K_tan, s_new, F_adh) of
    :func:`~dem_jax.laws.cohesion.jkr_simplified_parts`: the model damps and clips F_rep
    like an elastic force (damping acts for D_n < 0 with K_eff = K_tan) and adds F_adh as a
    cohesive term, so F_n = F_rep + F_dis + F_adh equals eq. 2.6 without damping and the
    slip threshold is μ F_rep (eq. 2.16). Parameters: K_jkr [N/m²], w_adh [J/m²].
    Pair state: ``bonded``.
    """
    F_rep, F_adh, K_tan, s = jkr_simplified_parts(g, p, s)
    return F_rep, K_tan, s, F_adh


# --- time-step rules (thesis §2.3.6.1) -------------------------------------------------


def hertz_time_step(params, particles, v_max=1.0):
    """Duration of a Hertz impact at ``v_max`` [m/s] of the lightest pair, with the
    largest E* (grain–grain or grain–wall) and the smallest R_eff = R_min/2 [s]."""
    sp = params.species
    E, nu = np.asarray(sp["E"]), np.asarray(sp["nu"])
    E, nu = (np.diag(E), np.diag(nu)) if E.ndim == 2 else (E, nu)
    E_star = float(np.max(hertz_modulus(E, nu, E, nu)))
    if params.walls:
        Ew, nuw = np.asarray(params.walls["E"]), np.asarray(params.walls["nu"])
        E_star = max(E_star, float(np.max(hertz_modulus(E.max(), nu.min(), Ew, nuw))))
    R_min = float(np.min(np.asarray(particles.radius)))
    return float(hertz_contact_duration(system_effective_mass(params, particles), R_min / 2.0,
                                        E_star, v_max))


def jkr_simplified_time_step(params, particles, v_max=1.0):
    """Eq. 2.6 = Hertz-like repulsion K_jkr √R δ^{3/2} (E* ≡ 3/4 K_jkr) minus adhesion: the
    smaller of the Hertz impact duration at v_max and π√(m_eff/K_eq) [s], K_eq the tangent
    stiffness at the force-free overlap δ_0 = (6πw/K)^{2/3} R^{1/3}, i.e.
    K_eq = 3/4 K^{2/3} (6πw)^{1/3} R^{2/3}, at the largest pair R_eff = R_max/2."""
    sp = params.species
    m_eff = system_effective_mass(params, particles)
    K_max = float(np.max(np.asarray(sp["K_jkr"])))
    if params.walls:  # walls are not adhesive: Hertz-like only
        K_max = max(K_max, float(np.max(np.asarray(params.walls["K_jkr"]))))
    R = np.asarray(particles.radius)
    dt_c = float(hertz_contact_duration(m_eff, float(R.min()) / 2.0, 0.75 * K_max, v_max))
    w_max = float(np.max(np.asarray(sp["w_adh"])))
    if w_max > 0:
        K_eq = 0.75 * (K_max * R.max() / 2) ** (2 / 3) * (6 * np.pi * w_max) ** (1 / 3)
        dt_c = min(dt_c, float(contact_duration(m_eff, K_eq)))
    return dt_c


def jkr_simplified_range(species, bridge_volume=None, R_max=None):
    """Largest JKR rupture distance (eq. 2.6) [m]: R_eff = R_max/2, largest w_adh, smallest
    K_jkr, so that a stretched bond stays listed."""
    if R_max is None:
        raise ValueError("interaction_range needs R_max (m) for normal='jkr_simplified'")
    K_min = species_min(species, "K_jkr")
    if not K_min > 0:  # (bad values are reported by make_params)
        return 0.0
    w = species_max(species, "w_adh")
    return float((0.5 * R_max * (6 * np.pi * w) ** 2 / (4 * K_min**2)) ** (1 / 3))


# --- registry rows (laws/registry.py) --------------------------------------------------

register("normal", "linear", Law(
    linear, ("K_n",), doc="F = −K_n D_n (eq. 2.1)", dt=stiffness_rule("K_n"),
    dt_fraction=0.05, native=0, native_cols=("K_n",)))
register("normal", "hertz", Law(
    hertz, ("E", "nu"), doc="Hertz (eq. 2.2)", dt=hertz_time_step, dt_fraction=0.02,
    native=1, native_cols=("E_star",)))
register("normal", "plastic", Law(
    plastic, ("K_n", "K_unload"), plastic_state, "fig. 2.5", dt=stiffness_rule("K_unload"),
    dt_fraction=0.05))
register("normal", "jkr_simplified", Law(
    jkr_simplified_normal, ("K_jkr", "w_adh"), jkr_simplified_state,
    "simplified JKR (eq. 2.6)", range=jkr_simplified_range, dt=jkr_simplified_time_step,
    dt_fraction=0.02, adhesive=True, wall_zero=("w_adh",)))
