"""Time-step helpers (thesis §2.3.6.1).

Linear contact: the contact of a mass m on a spring K lasts Δt_c = π√(m/K) (eq. 2.54);
the time step is taken as 5–10 % of Δt_c computed with the smallest effective mass and the
largest stiffness. Hertz: the contact duration for an impact at v is
t_H = 2.8683 (m_eff² / (R_eff E*² v))^{1/5} (Johnson, Contact Mechanics §11.4; the
coefficient is 2·(15/16)^{2/5}·1.4716); its linear equivalent stiffness is K = m_eff π²/t_H².
"""

from __future__ import annotations

import warnings

import numpy as np

HERTZ_DURATION_COEF = 2.0 * 1.4716 * (15.0 / 16.0) ** 0.4


def contact_duration(m_eff, K_n):
    """Δt_c = π√(m_eff/K_n) [s] (eq. 2.54)."""
    m_eff, K_n = np.asarray(m_eff, float), np.asarray(K_n, float)
    if np.any(m_eff <= 0) or np.any(K_n <= 0):
        raise ValueError("m_eff (kg) and K_n (N/m) must be > 0")
    return np.pi * np.sqrt(m_eff / K_n)


def hertz_contact_duration(m_eff, R_eff, E_star, v_impact):
    """Duration of a Hertz impact [s] at normal velocity v_impact [m/s]."""
    v = np.abs(np.asarray(v_impact, float))
    if np.any(v <= 0):
        raise ValueError("v_impact must be non-zero (m/s)")
    return HERTZ_DURATION_COEF * (np.asarray(m_eff) ** 2 / (np.asarray(R_eff) * np.asarray(E_star) ** 2 * v)) ** 0.2


def smallest_effective_mass(mass, with_walls=True):
    """m_eff,min: the two lightest grains against each other (m_1 m_2/(m_1 + m_2))."""
    m = np.sort(np.asarray(mass, float).ravel())
    if m.size == 1:
        return float(m[0]) if with_walls else np.inf
    return float(m[0] * m[1] / (m[0] + m[1]))


def system_effective_mass(params, particles) -> float:
    """m_eff,min [kg] of the two lightest grains, masses scaled by the mass factor κ."""
    return smallest_effective_mass(float(params.mass_factor) * np.asarray(particles.mass))


def stiffness_rule(name):
    """The time-step rule of a law whose stiffness [N/m] is the parameter ``name``:
    Δt_c = π√(m_eff,min/K_max) (eq. 2.54), K_max the largest grain or wall value."""

    def rule(params, particles, v_max=1.0):
        K = float(np.max(np.asarray(params.species[name])))
        if params.walls and name in params.walls:
            K = max(K, float(np.max(np.asarray(params.walls[name]))))
        return float(contact_duration(system_effective_mass(params, particles), K))

    rule.__qualname__ = f"stiffness_rule({name!r})"
    return rule


def critical_time_step(laws, params, particles, v_max=1.0):
    """Δt_c of the system: the smallest of the bounds of the model's laws (each law's
    ``Law.dt`` rule, laws/registry.py): π√(m_eff,min/K_max) for linear/plastic laws
    (:func:`stiffness_rule`); for Hertz the impact duration at ``v_max`` [m/s] (the
    largest expected normal velocity); for the simplified JKR law the smaller of its
    Hertz-like impact duration and the period about its force-free overlap; with solid
    joints, at most their half-periods (:func:`dem_jax.laws.joint.delenne_time_step`)."""
    rules = [law.dt for law in laws.laws() if law.dt is not None]
    return min(rule(params, particles, v_max) for rule in rules)


def check_time_step(dt, dt_c, fraction=0.1):
    """Warn when dt exceeds ``fraction`` × Δt_c (the thesis uses 5–10 %)."""
    if dt > fraction * dt_c:
        warnings.warn(
            f"dt = {dt:.3g} s exceeds {fraction:.0%} of the contact duration "
            f"Δt_c = {dt_c:.3g} s (dt/Δt_c = {dt / dt_c:.3f}); the integration may be "
            "inaccurate or unstable (thesis §2.3.6.1)", RuntimeWarning, stacklevel=2)
        return False
    return True
