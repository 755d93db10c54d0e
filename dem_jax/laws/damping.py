"""Viscous normal damping (thesis §2.3.6.2) and restitution helpers.

F_dis = −ν_n dD_n/dt with ν_n = α_n ν_crit, ν_crit = 2√(m_eff K_n) (eqs. 2.3, 2.56, 2.57),
acting only while the grains overlap. Whether the total normal force F_el + F_dis may
become attractive at the end of a damped contact is a model option
(:class:`dem_jax.laws.model.Damping`, ``allow_attractive``): with it, the linear law gives
exactly e = exp(−α_n π/√(1 − α_n²)) (inverse of eq. 2.58 with the sign of DESIGN §4);
clipped at zero (the default, physically a contact cannot pull), the contact ends earlier
and the restitution is higher.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def viscous(g, p, K_eff):
    """F_dis = −α_n 2√(m_eff K_eff) v_n for D_n < 0, else 0 [N] (eqs. 2.3, 2.57).

    Parameters: alpha_n ∈ [0, 1) (dimensionless). Pair state: none.
    """
    on = g["D_n"] < 0
    nu = p["alpha_n"] * 2.0 * jnp.sqrt(jnp.where(on, g["m_eff"] * K_eff, 1.0))
    return jnp.where(on, -nu * g["v_n"], 0.0)


def alpha_from_restitution(e):
    """α_n = −ln e / √(ln² e + π²) (eq. 2.58 with the sign of DESIGN §4; e=0.5 → 0.215)."""
    e = np.asarray(e, dtype=float)
    if np.any((e <= 0) | (e > 1)):
        raise ValueError(f"restitution e must be in (0, 1], got {e}")
    le = np.log(e)
    return -le / np.sqrt(le**2 + np.pi**2)


def restitution_from_alpha(alpha_n):
    """e = exp(−α_n π / √(1 − α_n²)): linear spring–dashpot, attractive force allowed."""
    a = np.asarray(alpha_n, dtype=float)
    if np.any((a < 0) | (a >= 1)):
        raise ValueError(f"alpha_n must be in [0, 1), got {a}")
    return np.exp(-a * np.pi / np.sqrt(1.0 - a**2))
